"""Cluster and streaming benchmark (issue 14): cases per second on a local Dask cluster of two
worker processes against in-process, the overhead per chunk, the peak memory of streamed sweeps,
and a projection for 10^8 cases on 10, 100 and 1,000 workers.

Run from the repository root (one command; ~10-15 min on a loaded 2-core machine):

    python benchmarks/cluster.py                 # sweep of 2^17 cases, streamed 10^5 and 10^6
    python benchmarks/cluster.py --quick         # 2^15 cases, streamed 10^4 and 10^5

It writes ``benchmarks/results/cluster.md``. The scene is Table I with only the ``azimuthal``
effect (the surface solve, which is what costs), speed 1-85 % of critical and fill 0.1-0.8 on a
grid, default accuracy, through the batched driver (``jaxdrum.batched_simulator``, what
``jaxdrum run`` uses) in-process (sharded over the host devices, one per core) and on the
cluster. Timings are of warm programs (each worker's first chunks, which load the program, are
timed apart); the machine's load average is printed beside them, since other processes share
the two cores.

Per-task overhead: 400 tasks of 8 cases each (about 1 ms of work), on the cluster and in-process.
Chunk sizes: the in-process default (256 cases per device) and the cluster's default
(``jaxdrum._execution.compute.CLUSTER_CHUNK``), which runs the same 256-lane programs (bit-identical).
Calibration ensembles: 64 bootstrap refits of the shipped two-profile example (``fitting``), in
process and on the cluster. Peak memory: each streamed sweep runs in a subprocess of its own
(``--memory N``), which reports its peak resident set (``VmHWM``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _scene_text(n_speed: int, n_fill: int, chunk: int) -> str:
    return f"""
[simulate]
effects = ["azimuthal"]
chunk_size = {chunk}
[sweep]
mode = "grid"
"operation.critical_speed_fraction" = {[round(0.01 + 0.84 * i / max(1, n_speed - 1), 12) for i in range(n_speed)]}
"operation.fill" = {[round(0.1 + 0.7 * i / max(1, n_fill - 1), 12) for i in range(n_fill)]}
"""


def _scene(n: int, chunk: int):
    import jaxdrum

    side = int(round(n**0.5))
    return jaxdrum.parse_scene(__import__("tomllib").loads(_scene_text(side, n // side, chunk)))


def _memory(n: int) -> None:
    """Child: a streamed in-process sweep of about n cases; prints JSON with its peak RSS."""
    import jaxdrum
    from jaxdrum._outputs.stream import stream_scene

    jaxdrum.enable_compilation_cache()
    scene = _scene(n, 2048)
    rss0 = _status_kb("VmHWM")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        summary = stream_scene(scene, Path(tmp) / "out", progress=False, csv=False)
        seconds = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in (Path(tmp) / "out").rglob("*") if f.is_file())
    print(
        json.dumps(
            {
                "n": scene.n_cases,
                "seconds": seconds,
                "peak_rss_mb": _status_kb("VmHWM") / 1024,
                "rss_before_mb": rss0 / 1024,
                "store_mb": size / 2**20,
                "ok": summary["status_counts"].get("ok", 0),
            }
        )
    )


def _status_kb(field: str) -> int:
    """A field of /proc/self/status in kB (VmHWM: the peak resident set of this process; unlike
    ru_maxrss it is not inherited across fork and exec from the parent)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise KeyError(field)


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--memory", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--keep-rows", action="store_true", help="reuse the chunk-size rows of cluster.json")
    parser.add_argument("--keep-memory", action="store_true", help="reuse the memory rows of cluster.json")
    parser.add_argument("--report", action="store_true", help="only write cluster.md again from cluster.json")
    args = parser.parse_args()
    if args.report:
        saved = json.loads((ROOT / "benchmarks" / "results" / "cluster.json").read_text())
        rows = {int(k): v for k, v in saved["rows"].items()}
        load = saved["load"]
        _report(
            rows, saved["overhead"], saved["ensembles"], saved["mem"], load, saved.get("load_end", load), args.quick
        )
        return
    if args.memory is not None:
        _memory(args.memory)
        return
    import numpy as np

    import jaxdrum

    jaxdrum.use_host_devices()
    import jax

    from jaxdrum._execution.batch import batched_simulator
    from jaxdrum._execution.cluster import Cluster, run_batched_on
    from jaxdrum._execution.compute import CLUSTER_CHUNK
    from jaxdrum._execution.sweep import run_batched
    from jaxdrum._execution.tasks import Program

    jaxdrum.enable_compilation_cache()
    n = 1 << (15 if args.quick else 17)
    mem_sizes = (10_000, 100_000) if args.quick else (100_000, 1_000_000)
    load = os.getloadavg()
    rows = {}
    saved = ROOT / "benchmarks" / "results" / "cluster.json"
    old = json.loads(saved.read_text()) if saved.exists() else {}
    if args.keep_rows:  # (the chunk-size rows of an earlier run)
        rows, load = {int(k): v for k, v in old["rows"].items()}, old["load"]
    default_chunk = 256 * jax.local_device_count()
    reference = None
    for chunk in () if args.keep_rows else (default_chunk, CLUSTER_CHUNK):
        scene = _scene(n, chunk)
        inputs = scene.inputs()
        fn_args = (scene.effects, scene.sensitivities, scene.settings, scene.axial_points, True, scene.models)
        fn_args += (jax.local_device_count(),)
        fn = batched_simulator(*fn_args)
        warm = jaxdrum.Inputs(**{f: np.asarray(getattr(inputs, f))[:default_chunk] for f in jaxdrum.INPUT_FIELDS})
        t_compile, _ = _timed(lambda: fn(warm))
        t_in, ref = _timed(lambda: run_batched(fn, inputs, chunk, progress=False))
        reference = ref if reference is None else reference
        with Cluster(workers=2) as cluster:
            program = Program(batched_simulator, fn_args)
            small = jaxdrum.Inputs(**{f: np.asarray(getattr(inputs, f))[: 2 * chunk] for f in jaxdrum.INPUT_FIELDS})
            t_load, _ = _timed(lambda: run_batched_on(cluster, program, small, chunk, progress=False))
            t_cl, got = _timed(lambda: run_batched_on(cluster, program, inputs, chunk, progress=False))
        same = all(
            np.asarray(a).tobytes() == np.asarray(b).tobytes() for a, b in zip(jax_leaves(reference), jax_leaves(got))
        )
        rows[chunk] = {
            "n": scene.n_cases,
            "chunks": -(-scene.n_cases // chunk),
            "compile_s": t_compile,
            "inprocess_s": t_in,
            "first_chunks_s": t_load,
            "cluster_s": t_cl,
            "identical": same,
        }
        print(chunk, rows[chunk], flush=True)
    # overhead per task, directly: 8-lane chunks (about 1 ms of work each), many of them
    tiny = _scene(16, 8)
    fn_args = (tiny.effects, tiny.sensitivities, tiny.settings, tiny.axial_points, True, tiny.models, 1)
    fn = batched_simulator(*fn_args)
    many = jaxdrum.Inputs(
        **{f: np.resize(np.asarray(getattr(tiny.inputs(), f)), 8 * 400) for f in jaxdrum.INPUT_FIELDS}
    )
    run_batched(fn, many, 8, progress=False)
    t_tiny_in, _ = _timed(lambda: run_batched(fn, many, 8, progress=False))
    with Cluster(workers=2) as cluster:
        program = Program(batched_simulator, fn_args)
        run_batched_on(cluster, program, many, 8, progress=False)  # load the program on both workers
        t_tiny_cl, _ = _timed(lambda: run_batched_on(cluster, program, many, 8, progress=False))
    overhead = {"chunks": 400, "inprocess_s": t_tiny_in, "cluster_s": t_tiny_cl}
    ensembles = _ensembles()
    print(ensembles, flush=True)
    # the streaming client's own cost per case: one block of 65,536 cases (real outputs, tiled)
    # turned into a Dataset and written to a Zarr store
    from jaxdrum._outputs.stream import _block_dataset, _create_store, _write_block

    big = _scene(1 << 16, 2048)
    raw = jax_tree_map(
        lambda a: np.resize(np.asarray(a), big.n_cases),
        fn(jaxdrum.Inputs(**{f: np.asarray(getattr(many, f))[:8] for f in jaxdrum.INPUT_FIELDS})),
    )
    with tempfile.TemporaryDirectory() as tmp:
        ds = _block_dataset(big, 0, big.n_cases, raw)  # (imports xarray and zarr: not timed)
        _create_store(Path(tmp) / "s.zarr", big, ds, big.n_cases, big.n_cases, {})
        _write_block(Path(tmp) / "s.zarr", ds, 0, big.n_cases)
        t0 = time.perf_counter()
        _write_block(Path(tmp) / "s.zarr", _block_dataset(big, 0, big.n_cases, raw), 0, big.n_cases)
        overhead["client_per_case_s"] = (time.perf_counter() - t0) / big.n_cases
    print(overhead, flush=True)
    mem = old["mem"] if args.keep_memory else []
    for m in () if args.keep_memory else mem_sizes:
        res = subprocess.run(
            [sys.executable, __file__, "--memory", str(m)], capture_output=True, text=True, env=os.environ, check=True
        )
        mem.append(json.loads(res.stdout.strip().splitlines()[-1]))
        print(mem[-1], flush=True)
    saved.write_text(
        json.dumps(
            {
                "rows": rows,
                "overhead": overhead,
                "ensembles": ensembles,
                "mem": mem,
                "load": load,
                "load_end": os.getloadavg(),
            },
            indent=1,
        )
    )
    _report(rows, overhead, ensembles, mem, load, os.getloadavg(), args.quick)


def _ensembles() -> dict:
    """64 bootstrap refits of the shipped example calibration, in-process and on 2 workers (each
    timed warm: after a first run that compiles or loads the programs)."""
    import dataclasses

    import fitting
    from jaxdrum import Cluster

    cal = fitting.load_calibration(ROOT / "fitting" / "data" / "example_calibration.toml")
    cal = dataclasses.replace(cal, bootstrap=64)
    t_first, _ = _timed(lambda: fitting.fit(cal))
    t_in, a = _timed(lambda: fitting.fit(cal))
    with Cluster(workers=2) as cluster:
        t_load, _ = _timed(lambda: fitting.fit(cal, cluster=cluster))
        t_cl, b = _timed(lambda: fitting.fit(cal, cluster=cluster))
    t_single, _ = _timed(lambda: fitting.fit(dataclasses.replace(cal, bootstrap=0)))
    return {
        "refits": 64,
        "first_s": t_first,
        "inprocess_s": t_in,
        "cluster_first_s": t_load,
        "cluster_s": t_cl,
        "single_fit_s": t_single,
        "identical": a.bootstrap == b.bootstrap,
    }


def jax_block(x):
    import jax

    return jax.block_until_ready(x)


def jax_tree_map(f, x):
    import jax

    return jax.tree_util.tree_map(f, x)


def jax_leaves(x):
    import jax

    return jax.tree_util.tree_leaves(x)


def _report(rows, overhead, ensembles, mem, load0, load1, quick) -> None:
    from jaxdrum._execution.compute import CLUSTER_CHUNK

    big = CLUSTER_CHUNK
    b = rows[big]
    t_w = 2 * b["cluster_s"] / b["n"]  # per case per worker on the cluster, default task (overhead included)
    # round trip per task: each of the 2 workers is busy 2 T / n_chunks per chunk; minus the work
    o_cl = (2 * overhead["cluster_s"] - overhead["inprocess_s"]) / overhead["chunks"]
    client_per_case = overhead["client_per_case_s"]  # streaming's own cost per case (inputs, Dataset, write)
    lines = [
        "# Cluster and streaming benchmark (issue 14)",
        "",
        f"`python benchmarks/cluster.py{' --quick' if quick else ''}` on a 2-core machine shared with other jobs "
        f"(load average {load0[0]:.1f} at the start, {load1[0]:.1f} at the end). Table I, only the azimuthal effect, "
        "speed 1-85 % of critical x fill 0.1-0.8 grid, default accuracy, through the batched driver; a local "
        "Dask cluster of 2 worker processes (1 thread, 1 device each) against the in-process run (one host "
        "device per core), warm programs.",
        "",
        "| chunk size | cases | chunks | in-process (s) | cases/s | 2 workers (s) | cases/s | speed-up | "
        "first 2 chunks on the cluster (s: both workers load the exported programs) | bit-identical to in-process default |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, r in rows.items():
        lines.append(
            f"| {c} | {r['n']} | {r['chunks']} | {r['inprocess_s']:.2f} | {r['n'] / r['inprocess_s']:.0f} | "
            f"{r['cluster_s']:.2f} | {r['n'] / r['cluster_s']:.0f} | {r['inprocess_s'] / r['cluster_s']:.2f} | "
            f"{r['first_chunks_s']:.2f} | {r['identical']} |"
        )
    small = min(rows)
    t_small = rows[small]["inprocess_s"] / rows[small]["n"]
    lines += [
        "",
        f"Overhead per task, measured directly with 400 chunks of 8 cases (about "
        f"{overhead['inprocess_s'] / overhead['chunks'] * 1e3:.1f} ms of work each in-process): the 2 workers took "
        f"{overhead['cluster_s']:.2f} s, so each chunk occupied a worker for "
        f"{2 * overhead['cluster_s'] / overhead['chunks'] * 1e3:.1f} ms, i.e. o = {o_cl * 1e3:.1f} ms of "
        "overhead per task (serialisation, scheduler round trip, transfer, on this loaded machine; the window of "
        f"4 chunks per worker thread hides part of the latency). Per case: {t_small * 1e6:.0f} us in-process at "
        f"chunk {small} (both cores), {t_w * 1e6:.0f} us per worker on the cluster at chunk {big}. "
        f"With o = {o_cl * 1e3:.0f} ms against about {t_w * 1e6:.0f} us of work per case and worker, a task of "
        f"{small} cases loses {100 * o_cl / (o_cl + small * t_w):.0f} % of its time to the overhead and one of "
        f"{big} {100 * o_cl / (o_cl + big * t_w):.0f} %: the cluster's default task is {big} cases "
        "(`CLUSTER_CHUNK`; `[compute] chunk_size` overrides it). With the driver a hard lane no longer costs "
        "its chunk (it is re-solved alone), so nothing argues for small tasks, and a task of more than 256 cases "
        "per device runs as 256-lane programs, the in-process ones: the results stay bit-identical (last column). "
        "Two workers cannot be twice the in-process run here: the in-process run already uses both cores (one "
        "host device each).",
        "",
        "## Calibration ensembles",
        "",
        f"{ensembles['refits']} bootstrap refits of the shipped two-profile example (`fitting/data/"
        "example_calibration.toml`, eta and mu; 8 fits per task), warm: in-process "
        f"{ensembles['inprocess_s']:.2f} s, on the 2 workers {ensembles['cluster_s']:.2f} s (their first run, "
        f"loading the exported lane program: {ensembles['cluster_first_s']:.1f} s), bit-identical: "
        f"{ensembles['identical']}; the fit itself (L-BFGS + Levenberg-Marquardt polish, no ensemble) "
        f"{ensembles['single_fit_s']:.2f} s; the first ensemble run in a process (trace and compile, or load, of the "
        f"lane program) {ensembles['first_s']:.1f} s. A refit costs milliseconds: an ensemble of this size is "
        "bound by the compile and by the per-task overhead, and pays on a cluster only for calibrations whose "
        "objective is expensive (many experiments, cross-sections) or for thousands of refits.",
        "",
        "## Streamed sweeps: peak memory",
        "",
        "| cases | wall time (s) | cases/s | peak RSS (MB) | RSS after imports (MB) | results.zarr (MB) |",
        "|---|---|---|---|---|---|",
    ]
    for m in mem:
        lines.append(
            f"| {m['n']} | {m['seconds']:.1f} | {m['n'] / m['seconds']:.0f} | {m['peak_rss_mb']:.0f} | "
            f"{m['rss_before_mb']:.0f} | {m['store_mb']:.1f} |"
        )
    lines += [
        "",
        "In-process, chunk 2048 (256-lane programs), blocks of 65,536 cases; the peak resident set is the process's whole "
        "(JAX, XLA and the compiled program included).",
        "",
        "## Projection: 10^8 cases",
        "",
        f"Assumptions: each worker is one core like these, at the cluster's cost per case and worker measured above "
        f"(t = {t_w * 1e6:.0f} us per case and worker at the default task of {big} cases, overhead included, "
        f"under load, so a quiet core is faster); tasks of {big} cases ({1e8 / big:,.0f} tasks); the overhead o per task as measured above, paid by each worker in parallel; the Dask scheduler spends about 1 ms on "
        'each task (distributed\'s documentation: "each task suffers about 1ms of overhead"), serially; one client writes the Zarr '
        f"store at {client_per_case * 1e6:.1f} us per case (measured: one block of 65,536 cases made into a "
        "Dataset and written), serially, so it caps the rate unless the store is written by the workers); every worker loads the "
        "exported program once (first-chunk time above, in parallel). Compute cost: 10^8 t / W.",
        "",
        "| workers | compute (h) | scheduler (h) | client writes (h) | expected (h) | bound by |",
        "|---|---|---|---|---|---|",
    ]
    n_big = 1e8
    tasks = n_big / big
    for w in (10, 100, 1000):
        compute = n_big * t_w / w / 3600
        sched = tasks * 1e-3 / 3600
        client = n_big * max(client_per_case, 0.0) / 3600
        total = max(compute, sched, client) + b["first_chunks_s"] / 3600
        bound = max((compute, "compute"), (sched, "scheduler"), (client, "client writes"))[1]
        lines.append(f"| {w} | {compute:.3f} | {sched:.3f} | {client:.3f} | {total:.3f} | {bound} |")
    out = ROOT / "benchmarks" / "results" / "cluster.md"
    out.write_text("\n".join(lines) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
