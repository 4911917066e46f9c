"""Streamed sweeps: results written block by block to a Zarr store, memory flat in the sweep size.

A sweep too large for memory (``[compute] stream = true``, ``jaxdrum run --stream``, or more than
``STREAM_THRESHOLD`` cases) is evaluated in the same padded chunks as ``run_batched``, in-process
or on a Dask cluster (``jaxdrum._execution.cluster``), and never held whole: the cases of a chunk are made
from the scene when the chunk is sent (``Scene.inputs(lo, hi)``), and finished chunks are
gathered into blocks of ``block_chunks`` chunks, each written to ``results.zarr`` as soon as it is
complete (one Zarr chunk per variable per block, so nothing is read back and rewritten). Memory is
bounded by the chunks in flight plus the blocks being filled.

The store is an xarray Dataset (Zarr format 2) with one dimension ``case`` (case order, C order
for a grid), the swept keys as coordinates along it, and the same variables, names, units and
attributes as ``results.nc`` (``jaxdrum._outputs.netcdf.sweep_dataset``); a grid sweep's shape is in the
``grid_dims`` / ``grid_shape`` attributes (``open_results`` unstacks it). ``xarray.open_zarr``
reads it lazily.

Resuming: the store is built in ``.NAME.stream/`` beside the output directory ``NAME`` and every
block is recorded in its ``blocks_done.txt`` after its data is written; a run interrupted (Ctrl-C,
a crash, a lost client) leaves that directory and nothing at ``NAME``, and ``--resume`` computes
only the blocks not recorded (a half-written block is recomputed and overwritten whole), so the
result is bit-identical to an uninterrupted run. When every block is written, ``results.json``
(the resolved scene and per-status counts, no per-case lists), ``results.csv`` (optional at this
size) and ``results.zarr`` are moved into ``NAME`` whole (``atomic_output_dir``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .._errors import InputError

#: sweeps with more cases are streamed by default
STREAM_THRESHOLD = 1_000_000
#: streamed sweeps with more cases write no results.csv unless asked (``[compute] csv = true``)
CSV_LIMIT = 100_000
#: cases per block (rounded to whole chunks): the Zarr chunk along ``case``
BLOCK_CASES = 1 << 16
#: fixed widths of the string variables
_STRING_WIDTH = {"status": 24, "regime": 16, "warnings": 96}


def stream_dir(out_dir: str | os.PathLike) -> Path:
    """The resumable staging directory of a streamed run into ``out_dir``: ``.NAME.stream`` beside it."""
    out = Path(out_dir)
    return out.parent / f".{out.name}.stream"


def _chunks(scene, chunk: int, todo: list[int], block_chunks: int) -> Iterator[tuple[int, dict]]:
    """(chunk index, padded input arrays) of every chunk of the blocks ``todo``, made from the scene."""
    from .._execution.sweep import input_arrays, pad_chunk

    n = scene.n_cases
    first = {f: a[:1].copy() for f, a in input_arrays(scene.inputs(0, 1))[0].items()}
    for b in todo:
        for c in range(b * block_chunks, min((b + 1) * block_chunks, -(-n // chunk))):
            lo, hi = c * chunk, min((c + 1) * chunk, n)
            yield c, pad_chunk(input_arrays(scene.inputs(lo, hi))[0], chunk, first)


def _block_results(scene, lo: int, hi: int, raw: dict):
    """The ``Results`` of cases ``lo:hi`` (a zip-mode view of the scene: one dimension ``case``)."""
    from .._inputs.params import regime, validity_warnings
    from .._scene.run import Results, flatten, withhold_unsolved
    from .._solve import STATUS_NAMES

    raw = dict(raw)
    codes = np.asarray(raw.pop("status")).astype(int)
    flat = flatten(raw)
    status = np.array([STATUS_NAMES.get(int(s), "unknown") for s in codes], dtype=object)
    if not scene.keep_unsolved:
        flat = withhold_unsolved(flat, status)
    varying = scene.swept_values(lo, hi)
    # a zip-mode view (one dimension, case); its sweep lists are only a marker here (the block's
    # values are ``varying``; the store's attributes are written from the real scene)
    view = dataclasses.replace(scene, sweep={k: [float(v[0])] for k, v in varying.items()}, sweep_mode="zip")
    return Results(
        scene=view,
        outputs=flat,
        varying=varying,
        status=status,
        regime=regime(flat["froude"]),
        warnings=validity_warnings(scene.inputs(lo, hi)),
    )


def _block_dataset(scene, lo: int, hi: int, raw: dict):
    from .netcdf import sweep_dataset

    ds = sweep_dataset(_block_results(scene, lo, hi, raw))
    if "warnings" not in ds:  # (sweep_dataset leaves it out when no case has a list)
        ds["warnings"] = ("case", np.full(hi - lo, "", dtype=object))
    return ds.assign_coords(case=np.arange(lo, hi, dtype=np.int64))


def _create_store(path: Path, scene, block_ds, n: int, block: int, meta: dict) -> None:
    """Write the store's metadata (no data): every variable of ``block_ds`` over all ``n`` cases."""
    import dask.array as da
    import xarray as xr

    from .._scene.scene import resolved_scene
    from .._version import __version__

    def lazy(v):
        dtype = f"<U{_STRING_WIDTH[v.name]}" if v.name in _STRING_WIDTH else v.dtype
        return xr.Variable(("case",), da.zeros(n, chunks=block, dtype=dtype), v.attrs)

    data = {k: lazy(v) for k, v in block_ds.data_vars.items()}
    coords = {k: lazy(v) for k, v in block_ds.coords.items()}
    attrs = {
        "title": "jaxdrum results",
        "source": f"jaxdrum {__version__}",
        "sweep_mode": scene.sweep_mode if scene.sweep else "none",
        "scene": json.dumps(resolved_scene(scene)),
        "grid_dims": json.dumps(list(scene.sweep) if scene.sweep_mode == "grid" else ["case"]),
        "grid_shape": json.dumps(list(scene.grid_shape)),
        "streamed": json.dumps(meta),
        "unsolved_features": block_ds.attrs["unsolved_features"],
    }
    if scene.source:
        attrs["scene_file"] = str(scene.source)
    xr.Dataset(data, coords=coords, attrs=attrs).to_zarr(
        path, compute=False, mode="w", zarr_format=2, consolidated=True
    )


def _write_block(path: Path, ds, lo: int, hi: int) -> None:
    import zarr

    g = zarr.open_group(path, mode="r+", zarr_format=2)
    for name in list(ds.data_vars) + list(ds.coords):
        values = np.asarray(ds[name].values)
        if values.dtype.kind in "OU":
            values = values.astype(f"<U{_STRING_WIDTH.get(name, 96)}")
        g[name][lo:hi] = values


def _done_blocks(sdir: Path) -> set[int]:
    done = set()
    f = sdir / "blocks_done.txt"
    if f.is_file():
        for line in f.read_text().splitlines():
            if line.strip().isdigit():
                done.add(int(line))
    return done


def _mark_done(sdir: Path, b: int) -> None:
    with open(sdir / "blocks_done.txt", "a") as fh:
        fh.write(f"{b}\n")
        fh.flush()
        os.fsync(fh.fileno())


def stream_scene(
    scene,
    out_dir: str | os.PathLike,
    *,
    cluster=None,
    chunk_size: int | None = None,
    resume: bool = False,
    csv: bool | None = None,
    block_chunks: int | None = None,
    progress: bool | None = None,
    max_chunks: int | None = None,
) -> dict:
    """Evaluate every case of ``scene`` and stream the results to ``out_dir/results.zarr``.

    Args:
        scene: a validated ``Scene``.
        out_dir: output directory, written whole at the end (``atomic_output_dir``).
        cluster: a connected ``jaxdrum._execution.cluster.Cluster``, or None for in-process.
        chunk_size: cases per compiled call (default: the scene's ``chunk_size``).
        resume: continue from the blocks in ``.NAME.stream`` (a different scene is refused);
            without it an earlier interrupted store is discarded.
        csv: write results.csv too (default: only up to ``CSV_LIMIT`` cases).
        block_chunks: chunks per written block (default: ``BLOCK_CASES`` cases' worth).
        max_chunks: stop (raising ``KeyboardInterrupt``, as Ctrl-C would) after this many chunks
            have been evaluated in this call: for tests of resuming.

    Returns a summary dict (the content of results.json without the scene).
    """
    import jax

    from .._execution.batch import batched_simulator
    from .._execution.sweep import chunk_length
    from .._execution.tasks import Program
    from .._scene.scene import resolved_scene

    n = scene.n_cases
    chunk = chunk_length(n, chunk_size or scene.chunk_cases)
    n_chunks = -(-n // chunk)
    block_chunks = block_chunks or max(1, BLOCK_CASES // chunk)
    block = block_chunks * chunk
    n_blocks = -(-n_chunks // block_chunks)
    meta = {"chunk": chunk, "block_chunks": block_chunks, "n_cases": n}
    if scene.cases is not None:  # (its scene names the table, not its rows: --resume checks the rows)
        import hashlib

        meta["cases_sha256"] = hashlib.sha256(scene.cases.data).hexdigest()
    out = Path(out_dir)
    from .results import check_replaceable

    check_replaceable(out)  # refuse a directory of the user's before any work
    sdir = stream_dir(out)
    store = sdir / "results.zarr"
    done: set[int] = set()
    if resume and (sdir / "meta.json").is_file():
        old = json.loads((sdir / "meta.json").read_text())
        if old != {"scene": resolved_scene(scene), **meta}:
            raise InputError(
                f"{sdir}: the interrupted run there is of another scene or chunk size; run without --resume to start over"
            )
        done = _done_blocks(sdir) if store.exists() else set()
    else:
        shutil.rmtree(sdir, ignore_errors=True)
        sdir.mkdir(parents=True)
        (sdir / "meta.json").write_text(json.dumps({"scene": resolved_scene(scene), **meta}))
    todo = [b for b in range(n_blocks) if b not in done]

    from .._scene.run import simulator_args

    program = Program(batched_simulator, simulator_args(scene))
    chunks = _chunks(scene, chunk, todo, block_chunks)
    n_todo = sum(min((b + 1) * block_chunks, n_chunks) - b * block_chunks for b in todo)
    if cluster is not None:
        results = cluster.map_chunks(program, chunks, n_todo, progress, f"{n} cases", chunk)
    else:
        results = _local(program, chunks, n_todo, progress, f"{n} cases")

    pending: dict[int, dict[int, dict]] = {}
    evaluated = 0
    for c, raw in results:
        b = c // block_chunks
        pending.setdefault(b, {})[c] = raw
        evaluated += 1
        first, last = b * block_chunks, min((b + 1) * block_chunks, n_chunks)
        if len(pending[b]) == last - first:
            parts = pending.pop(b)
            lo, hi = b * block, min((b + 1) * block, n)
            joined = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *(parts[i] for i in range(first, last)))
            joined = jax.tree_util.tree_map(lambda x: np.asarray(x)[: hi - lo], joined)
            ds = _block_dataset(scene, lo, hi, joined)
            if not store.exists():
                _create_store(store, scene, ds, n, block, meta)
            _write_block(store, ds, lo, hi)
            _mark_done(sdir, b)
        if max_chunks is not None and evaluated >= max_chunks:
            results.close()
            raise KeyboardInterrupt
    if len(_done_blocks(sdir)) != n_blocks:
        raise RuntimeError(f"{sdir}: {n_blocks - len(_done_blocks(sdir))} blocks missing after the run")
    return _finish(scene, out, sdir, store, csv if csv is not None else n <= CSV_LIMIT, block)


def _local(program, chunks, n_chunks, progress, desc):
    """In-process evaluation of the chunks, in order."""
    import jax

    from .._inputs.params import Inputs

    fn = program.build()
    it = chunks
    if progress if progress is not None else n_chunks > 4:
        from tqdm.auto import tqdm

        it = tqdm(chunks, total=n_chunks, desc=desc, unit="chunk")
    for c, arrays in it:
        yield c, jax.device_get(fn(Inputs(**arrays)))


def _finish(scene, out: Path, sdir: Path, store: Path, csv: bool, block: int) -> dict:
    """results.json (+ results.csv) and the store, into ``out`` whole; the staging directory removed."""
    import xarray as xr

    from .._scene.cases import CASES_FILE
    from .._scene.scene import resolved_scene
    from .results import atomic_output_dir

    ds = xr.open_zarr(store)
    n = ds.sizes["case"]
    counts: dict[str, int] = {}
    for lo in range(0, n, block):
        names, k = np.unique(ds["status"][lo : lo + block].values, return_counts=True)
        for s, c in zip(names.tolist(), k.tolist()):
            counts[s] = counts.get(s, 0) + c
    summary = {
        "n_cases": n,
        "streamed": True,
        "results": "results.zarr",
        "status_counts": counts,
        "outputs": [k for k in ds.data_vars if k not in ("status", "regime", "warnings")],
        "swept": list(scene.sweep),
        "grid_shape": list(scene.grid_shape),
    }
    with atomic_output_dir(out) as tmp:
        with open(tmp / "results.json", "w") as fh:
            json.dump({"scene": resolved_scene(scene), **summary}, fh, indent=2)
        if scene.cases is not None:  # the case table, which results.json's scene names
            (tmp / CASES_FILE).write_bytes(scene.cases.data)
        if csv:
            _write_csv(ds, tmp / "results.csv", list(scene.sweep), block)
        ds.close()
        os.replace(store, tmp / "results.zarr")
    shutil.rmtree(sdir, ignore_errors=True)
    return summary


def _write_csv(ds, path: Path, swept: list[str], block: int) -> None:
    """results.csv from the store, block by block: the same columns as ``write_csv``."""
    import csv

    names = [k for k in ds.data_vars if k not in ("status", "regime", "warnings")]
    cols = swept + ["status", "regime", "warnings"] + names
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for lo in range(0, ds.sizes["case"], block):
            part = {c: ds[c][lo : lo + block].values for c in cols}
            for i in range(len(part["status"])):
                w.writerow([repr(float(part[c][i])) if part[c].dtype.kind == "f" else part[c][i] for c in cols])


def open_results(path: str | os.PathLike):
    """A streamed ``results.zarr`` (or the directory holding it) as an xarray Dataset, lazily;
    a grid sweep is unstacked to one dimension per swept key, as in results.nc."""
    import xarray as xr

    path = Path(path)
    if (path / "results.zarr").exists():
        path = path / "results.zarr"
    ds = xr.open_zarr(path)
    dims = json.loads(ds.attrs.get("grid_dims", '["case"]'))
    if dims == ["case"]:
        return ds
    sweep = json.loads(ds.attrs["scene"])["sweep"]
    shape = tuple(json.loads(ds.attrs["grid_shape"]))
    data = {k: (tuple(dims), v.data.reshape(shape), v.attrs) for k, v in ds.data_vars.items()}
    coords = {k: (k, np.asarray(sweep[k], np.float64), ds[k].attrs) for k in dims}
    return xr.Dataset(data, coords=coords, attrs=ds.attrs)
