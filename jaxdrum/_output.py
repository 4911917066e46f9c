"""Writing results: results.json, results.csv and figures, whole or not at all."""

from __future__ import annotations

import contextlib
import csv
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ._params import WARNINGS
from ._run import Results
from ._scene import resolved_scene


def _nest(flat: dict[str, object]) -> dict:
    out: dict = {}
    for key, value in flat.items():
        parts = key.split(".")
        d = out
        for p in parts[:-1]:
            d = d.setdefault(p, {})
        d[parts[-1]] = value
    return out


def _jsonable(a: np.ndarray, single: bool):
    vals = [None if (isinstance(v, float) and not np.isfinite(v)) else v for v in a.tolist()]
    return vals[0] if single else vals


def results_dict(results: Results) -> dict:
    """The content of results.json: the resolved scene, then the outputs (scalars for one case,
    lists in case order for a sweep)."""
    single = results.n_cases == 1 and not results.scene.sweep
    flat = {k: _jsonable(v, single) for k, v in results.outputs.items()}
    top = {"scene": resolved_scene(results.scene), "n_cases": results.n_cases}
    nested = _nest(flat)
    for key in ("Lambda", "omega", "froude"):
        top[key] = nested.pop(key)
    top["status"] = _jsonable(results.status, single)
    top["regime"] = _jsonable(results.regime, single)
    warnings = [list(w) for w in results.warnings]
    top["warnings"] = (warnings[0] if warnings else []) if single else warnings
    top["warning_text"] = {c: WARNINGS[c] for c in WARNINGS if any(c in w for w in warnings)}
    if results.scene.sweep:
        top["swept"] = {k: v.tolist() for k, v in results.varying.items()}
    top.update(nested)
    return top


def write_csv(results: Results, path: Path) -> None:
    """One row per case: the inputs that vary, then every output by its dotted path."""
    cols = list(results.varying) + ["status", "regime", "warnings"] + list(results.outputs)
    warnings = np.array([";".join(w) for w in results.warnings] if results.warnings else [""] * results.n_cases, dtype=object)
    data = [results.varying[c] for c in results.varying] + [results.status, results.regime, warnings] + list(results.outputs.values())
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for i in range(results.n_cases):
            w.writerow([repr(float(d[i])) if isinstance(d[i], (float, np.floating)) else d[i] for d in data])


@contextlib.contextmanager
def atomic_output_dir(out_dir: str | os.PathLike):
    """Yield a temporary directory beside ``out_dir``; on success move its files into ``out_dir``
    (each by an atomic rename), on any error delete it, so that no partial result appears."""
    out = Path(out_dir)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.tmp-", dir=out.parent))
    try:
        yield tmp
        out.mkdir(exist_ok=True)
        for f in sorted(tmp.iterdir()):
            os.replace(f, out / f.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def save_figures(figures: dict, directory: Path, dpi: int = 120) -> None:
    """Save ``{file name: matplotlib Figure}`` as PNGs into ``directory`` and close them."""
    import matplotlib.pyplot as plt

    for name, fig in figures.items():
        fig.savefig(directory / name, dpi=dpi)
        plt.close(fig)


def write_results(results: Results, out_dir: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write results.json, results.csv, results.nc (sweeps only) and (optionally) PNG figures into ``out_dir``."""
    with atomic_output_dir(out_dir) as tmp:
        with open(tmp / "results.json", "w") as fh:
            json.dump(results_dict(results), fh, indent=2)
        write_csv(results, tmp / "results.csv")
        if results.scene.sweep:
            from ._netcdf import write_netcdf

            write_netcdf(results, tmp / "results.nc")
        if figures:
            from ._plots import scene_figures

            save_figures(scene_figures(results), tmp)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]
