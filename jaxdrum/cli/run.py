"""``jaxdrum run [SCENE] [--out DIR]``: solve a scene (default: the paper's Table I) and write its
results, in-process, streamed to results.zarr, or on a Dask cluster."""

from __future__ import annotations

import dataclasses
import sys
import time

import numpy as np


def _summary(results) -> str:
    o = results.outputs
    lines = []
    if results.n_cases == 1 and not results.scene.sweep:
        lines.append(
            f"Lambda = {o['Lambda'][0]:.6g}   omega = {o['omega'][0]:.6g} rad/s   Fr = {o['froude'][0]:.4g} ({results.regime[0]})   status: {results.status[0]}"
        )
        if "azimuthal.y_mid" in o:
            lines.append(
                f"azimuthal: y_mid = {o['azimuthal.y_mid'][0] * 100:.4f} cm   y_end = {o['azimuthal.y_end'][0] * 100:.4f} cm   "
                f"toe = ({o['azimuthal.x_start'][0] * 100:.3f}, {o['azimuthal.y_start'][0] * 100:.3f}) cm   fill = {o['azimuthal.fill'][0]:.12g}"
            )
        if "axial.V_disp" in o:
            lines.append(
                f"axial:     V_disp = {o['axial.V_disp'][0] * 100:.4f} cm   y_center = {o['axial.y_center'][0] * 100:.4f} cm"
            )
        if "chou_lee.alpha_z" in o:
            lines.append(
                f"chou_lee:  y_c = {o['chou_lee.y_c'][0] * 100:.4f} cm   alpha_z = {o['chou_lee.alpha_z'][0]:.6g} 1/m"
            )
        for k, v in o.items():
            if k.startswith("sensitivities."):
                lines.append(f"{k} = {v[0]:.6g}")
    else:
        ok = int((results.status == "ok").sum())
        lines.append(f"{results.n_cases} cases ({ok} ok) over {', '.join(results.varying)}")
        from .._scene.run import unsolved

        n_bad = int(unsolved(results.status).sum())
        if n_bad:
            kept = "kept (last iterates)" if results.scene.keep_unsolved else "NaN"
            lines.append(f"{n_bad} cases not solved: their features are {kept}")
        for k in ("azimuthal.y_end", "axial.V_disp"):
            if k in o and np.isfinite(o[k]).any():
                lines.append(f"{k}: min {np.nanmin(o[k]) * 100:.4f} cm, max {np.nanmax(o[k]) * 100:.4f} cm")
    return "\n".join(lines)


def _warning_lines(results) -> list[str]:
    """One line per validity warning (``jaxdrum._inputs.params.WARNINGS``): per code, how many cases."""
    from .._inputs.params import WARNINGS

    codes = [c for w in results.warnings for c in w]
    if results.n_cases == 1 and not results.scene.sweep:
        return [f"warning: {WARNINGS[c]}" for c in codes]
    return [f"warning: {codes.count(c)} of {results.n_cases} cases: {WARNINGS[c]}" for c in WARNINGS if c in codes]


def _cmd_run(args) -> int:
    from .. import enable_compilation_cache, load_scene, run_scene, write_results
    from .._execution.cluster import connect
    from .._execution.compute import scene_compute, task_chunk
    from .._outputs.stream import STREAM_THRESHOLD, stream_dir, stream_scene

    scene = load_scene(args.scene)  # validates before anything is compiled
    if args.accuracy is not None:
        from .._scene.scene import ACCURACY

        scene = dataclasses.replace(scene, settings=ACCURACY[args.accuracy])
    if args.keep_unsolved:
        scene = dataclasses.replace(scene, keep_unsolved=True)
    compute = scene_compute(scene, args.scheduler, args.workers)
    stream = (
        args.stream
        or args.resume
        or (compute.stream if compute.stream is not None else scene.n_cases > STREAM_THRESHOLD)
    )
    enable_compilation_cache()
    t0 = time.perf_counter()
    with connect(compute, quiet=args.quiet) as cluster:
        if stream:
            chunk = task_chunk(scene, compute)  # the same in-process and on a cluster: --resume either way
            try:
                summary = stream_scene(
                    scene,
                    args.out,
                    cluster=cluster,
                    chunk_size=chunk,
                    resume=args.resume,
                    csv=compute.csv,
                    progress=None if not args.quiet else False,
                )
            except KeyboardInterrupt:
                print(
                    f"jaxdrum: interrupted; nothing written to {args.out}; the finished blocks are in "
                    f"{stream_dir(args.out)}: rerun with --resume to continue",
                    file=sys.stderr,
                )
                return 130
            if not args.quiet:
                counts = ", ".join(f"{v} {k}" for k, v in summary["status_counts"].items())
                print(
                    f"jaxdrum run: {args.scene}: {summary['n_cases']} cases ({counts}), streamed to "
                    f"{args.out}/results.zarr  ({time.perf_counter() - t0:.2f} s)"
                )
            return 0
        on = {} if cluster is None else {"cluster": cluster}
        results = run_scene(scene, progress=None if not args.quiet else False, **on)
    t1 = time.perf_counter()
    files = write_results(results, args.out, figures=not args.no_figures)
    t2 = time.perf_counter()
    if not args.quiet:
        print(f"jaxdrum run: {args.scene or 'Table I (default scene)'}")
        print(_summary(results))
        for line in _warning_lines(results):
            print(line, file=sys.stderr)
        print(f"wrote {', '.join(str(f) for f in files)}  (solve {t1 - t0:.2f} s, write {t2 - t1:.2f} s)")
    return 0


def register(sub) -> None:
    """Add ``jaxdrum run`` to the subparsers ``sub``."""
    from .._execution.compute import add_cluster_arguments

    run = sub.add_parser("run", help="solve a scene (default: the paper's Table I) and write results")
    run.add_argument("scene", nargs="?", default=None, help="scene TOML file (default: Table I)")
    run.add_argument("--out", default="jaxdrum-out", help="output directory (default: ./jaxdrum-out)")
    run.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    run.add_argument(
        "--accuracy",
        choices=("fast", "default", "high"),
        default=None,
        help="solver preset, overriding the scene's [simulate] accuracy/solver/n_steps/rtol "
        "(see benchmarks/results/work_precision.md)",
    )
    run.add_argument(
        "--keep-unsolved",
        action="store_true",
        help="write the last iterate's features of cases whose solve did not succeed (default: NaN; "
        "the scene's [simulate] keep_unsolved)",
    )
    run.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_cluster_arguments(run)
    run.add_argument(
        "--stream", action="store_true", help="write results chunk by chunk to results.zarr (default above 10^6 cases)"
    )
    run.add_argument(
        "--resume", action="store_true", help="continue an interrupted streamed run from the blocks on disk"
    )
    run.set_defaults(func=_cmd_run)
