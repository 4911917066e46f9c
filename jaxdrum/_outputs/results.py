"""Writing results: results.json, results.csv and figures, whole or not at all."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._inputs.params import WARNINGS
from .._scene.cases import CASES_FILE
from .._scene.run import Results, unsolved
from .._scene.scene import resolved_scene


def _nest(flat: dict[str, object]) -> dict:
    out: dict = {}
    for key, value in flat.items():
        parts = key.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return out


class _Raw(str):
    """JSON text written as it is (a list already rendered by ``_FloatText``)."""


class _FloatText:
    """The text of each float column, made once and shared by results.json and results.csv: the
    shortest repr that round-trips (what ``json.dumps`` and ``repr`` write; formatting the floats
    is most of the writing)."""

    def __init__(self):
        self._memo: dict[int, tuple[np.ndarray, list[str]]] = {}

    def strings(self, a: np.ndarray) -> list[str]:
        """``repr`` of each float of the (N,) array ``a`` (``nan``, ``inf`` as Python writes them)."""
        hit = self._memo.get(id(a))
        if hit is None or hit[0] is not a:
            hit = (a, list(map(repr, np.asarray(a, float).tolist())))
            self._memo[id(a)] = hit
        return hit[1]

    def json(self, a: np.ndarray) -> _Raw:
        """The JSON list of the floats of ``a``, non-finite values as null."""
        text = self.strings(a)
        bad = ~np.isfinite(np.asarray(a, float))
        if bad.any():
            text = list(text)
            for i in np.flatnonzero(bad).tolist():
                text[i] = "null"
        return _Raw("[" + ", ".join(text) + "]")


def _jsonable(a: np.ndarray, single: bool, floats: _FloatText | None = None):
    a = np.asarray(a)
    if floats is not None and not single and a.dtype.kind == "f":
        return floats.json(a)
    vals = [None if (isinstance(v, float) and not math.isfinite(v)) else v for v in a.tolist()]
    return vals[0] if single else vals


def _json_text(value, indent: str = "") -> str:
    """JSON with every table on its own indented lines and every list on one line: the layout
    of ``json.dumps(indent=2)`` for tables, while the lists of a sweep go through the C encoder
    (``indent=2``'s encoder is pure Python, and slow for 10^5 cases) or are already rendered
    (``_Raw``)."""
    if isinstance(value, _Raw):
        return str(value)
    if isinstance(value, dict) and value:
        inner = indent + "  "
        items = [f"{inner}{json.dumps(str(k))}: {_json_text(v, inner)}" for k, v in value.items()]
        return "{\n" + ",\n".join(items) + "\n" + indent + "}"
    return json.dumps(value)


def results_dict(results: Results, floats: _FloatText | None = None) -> dict:
    """The content of results.json: the resolved scene, then the outputs (scalars for one case,
    lists in case order for a sweep). The features of a lane whose status is not ok are null
    unless the scene keeps them (``unsolved`` says how many and which way). ``floats`` (internal):
    render the float lists once, shared with results.csv (``write_results``)."""
    single = results.n_cases == 1 and not results.scene.sweep
    flat = {k: _jsonable(v, single, floats) for k, v in results.outputs.items()}
    top = {"scene": resolved_scene(results.scene), "n_cases": results.n_cases}
    nested = _nest(flat)
    for key in ("Lambda", "omega", "froude"):
        top[key] = nested.pop(key)
    top["status"] = _jsonable(results.status, single)
    top["regime"] = _jsonable(results.regime, single)
    warnings = [list(w) for w in results.warnings]
    top["warnings"] = (warnings[0] if warnings else []) if single else warnings
    top["warning_text"] = {c: WARNINGS[c] for c in WARNINGS if any(c in w for w in warnings)}
    n_unsolved = int(unsolved(results.status).sum())
    if n_unsolved:
        top["unsolved"] = {
            "cases": n_unsolved,
            "features": "last iterate (simulate.keep_unsolved)" if results.scene.keep_unsolved else "withheld (null)",
        }
    if results.scene.sweep:
        top["swept"] = {k: floats.json(v) if floats is not None else v.tolist() for k, v in results.varying.items()}
    top.update(nested)
    return top


def write_csv(results: Results, path: Path, floats: _FloatText | None = None) -> None:
    """One row per case: the inputs that vary, then every output by its dotted path (floats as
    the shortest repr that round-trips; the layout of ``csv.writer``: comma-separated, CRLF)."""
    floats = floats or _FloatText()
    cols = list(results.varying) + ["status", "regime", "warnings"] + list(results.outputs)
    warnings = np.array(
        [";".join(w) for w in results.warnings] if results.warnings else [""] * results.n_cases, dtype=object
    )
    data = (
        [results.varying[c] for c in results.varying]
        + [results.status, results.regime, warnings]
        + list(results.outputs.values())
    )
    columns = []
    plain = all(not set(c) & set(',"\r\n') for c in cols)
    for d in data:  # whole columns of text (float: the shortest repr that round-trips)
        a = np.asarray(d)
        if a.dtype.kind == "f":
            columns.append(floats.strings(d if isinstance(d, np.ndarray) else a))
        else:
            col = list(map(str, a.tolist()))
            plain = plain and not any(set(v) & set(',"\r\n') for v in set(col))
            columns.append(col)
    with open(path, "w", newline="") as fh:
        if plain and results.n_cases > 1:  # nothing to quote: the rows joined at once (what csv.writer writes)
            fh.write(",".join(cols) + "\r\n")
            fh.write("\r\n".join(map(",".join, zip(*columns))) + "\r\n")
        else:
            w = csv.writer(fh)
            w.writerow(cols)
            w.writerows(zip(*columns))


#: written into every output directory; only a directory holding it is ever replaced
MARKER = ".jaxdrum-output"


def check_replaceable(out: Path) -> None:
    """An existing ``out`` is replaced whole, so it must be one jaxdrum wrote (or empty): never a
    directory of the user's (``--out .``) that would lose its files."""
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir() or out.is_symlink():
        raise InputError(f"{out}: exists and is not a directory; choose another output directory")
    if any(out.iterdir()) and not (out / MARKER).is_file():
        raise InputError(
            f"{out}: exists, is not empty and was not written by jaxdrum (no {MARKER} in it), and an output "
            "directory is replaced whole; choose another output directory or empty it"
        )


def _exchange(a: Path, b: Path) -> bool:
    """Swap two directories in one atomic step (Linux ``renameat2(RENAME_EXCHANGE)``); False where
    the platform or file system does not offer it (the caller then renames twice)."""
    import ctypes
    import sys

    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        fn = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd, rename_exchange = -100, 2
    return fn(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), rename_exchange) == 0


@contextlib.contextmanager
def atomic_output_dir(out_dir: str | os.PathLike):
    """Yield a staging directory beside ``out_dir``; on success swap it in whole for ``out_dir``
    (an earlier run's files do not survive beside the new ones), on any error delete it, so that
    ``out_dir`` holds either the earlier results or the new ones, never a mixture and never a part.

    The swap is one atomic exchange of the two directories (Linux ``renameat2``), else two
    renames (the earlier directory aside as ``.NAME.old-*``, the staging one in; a process killed
    between them leaves both complete, under their own names). An existing
    ``out_dir`` that jaxdrum did not write (it lacks ``MARKER``) and is not empty is refused
    (``InputError``) before anything is written.
    """
    out = Path(out_dir)
    check_replaceable(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    old = None
    try:
        yield tmp
        (tmp / MARKER).write_text("written by jaxdrum; the next run into this directory replaces it whole\n")
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o777 & ~umask)  # mkdtemp's 0700 -> what mkdir would have made
        check_replaceable(out)
        if out.exists() and _exchange(tmp, out):
            old = tmp  # now holds the earlier results, deleted below
        else:
            if out.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{out.name}.old-", dir=out.parent))
                os.replace(out, old)  # (renaming a directory onto an empty one replaces it)
            os.replace(tmp, out)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)


def save_figures(figures: dict, directory: Path, dpi: int = 120) -> None:
    """Save ``{file name: matplotlib Figure}`` as PNGs into ``directory`` and close them."""
    import matplotlib.pyplot as plt

    for name, fig in figures.items():
        fig.savefig(directory / name, dpi=dpi)
        plt.close(fig)


def write_results(results: Results, out_dir: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write a run into ``out_dir``, all or nothing.

    Args:
        results: the run.
        out_dir: the output directory (replaced whole; ``check_replaceable`` says which may be).
        figures: also write the PNG figures.

    Returns:
        The paths written: results.json, results.csv, results.nc (sweeps only), the scene's case
        table (``cases.csv``, if it has one) and the figures.

    Raises:
        InputError: ``out_dir`` exists and is not a directory jaxdrum wrote (nor empty).
    """
    with atomic_output_dir(out_dir) as tmp:
        floats = _FloatText()
        with open(tmp / "results.json", "w") as fh:
            fh.write(_json_text(results_dict(results, floats)) + "\n")
        write_csv(results, tmp / "results.csv", floats)
        if results.scene.cases is not None:  # the case table, which results.json's scene names
            (tmp / CASES_FILE).write_bytes(results.scene.cases.data)
        if results.scene.sweep:
            from .netcdf import write_netcdf

            write_netcdf(results, tmp / "results.nc")
        if figures:
            from .plots import scene_figures

            save_figures(scene_figures(results), tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]
