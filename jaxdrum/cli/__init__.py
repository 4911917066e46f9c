"""The ``jaxdrum`` command line: ``jaxdrum run [SCENE] [--out DIR]``, ``jaxdrum warm [SCENE ...]`` and plug-in commands.

Other packages add subcommands through the ``jaxdrum.commands`` entry-point group (a callable
taking the argparse subparsers object); ``fitting`` adds ``jaxdrum fit`` this way, so jaxdrum
itself never imports the inverse layer.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from importlib.metadata import entry_points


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
    from .._execution.cluster import connect, scene_compute, task_chunk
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


def _warm_scene(scene) -> None:
    """Everything ``jaxdrum run SCENE`` compiles, with nothing written: the solve and the figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .. import run_scene
    from .._outputs.plots import scene_figures

    results = run_scene(scene, progress=False)
    for fig in scene_figures(results).values():
        plt.close(fig)


def _cmd_warm(args) -> int:
    """``jaxdrum warm [SCENE ...]``: compile (and store) the programs of the scenes (default: Table I)
    into the persistent caches, each scene in its own thread (XLA compiles release the GIL, so one
    scene's compile runs beside another's trace), so that the next ``jaxdrum run`` of them starts warm."""
    from concurrent.futures import ThreadPoolExecutor

    from .. import enable_compilation_cache, load_scene

    scenes = [load_scene(s) for s in (args.scenes or [None])]  # validates before anything is compiled
    cache = enable_compilation_cache()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=max(1, min(len(scenes), args.threads))) as pool:
        for f in [pool.submit(_warm_scene, s) for s in scenes]:
            f.result()
    if not args.quiet:
        names = ", ".join(s or "Table I (default scene)" for s in (args.scenes or [None]))
        print(f"jaxdrum warm: {names}: programs compiled into {cache}  ({time.perf_counter() - t0:.2f} s)")
    return 0


def _cmd_sensitivity(args) -> int:
    from .. import enable_compilation_cache, load_sensitivity_scene, sensitivity_study, write_sobol
    from .._execution.cluster import connect, scene_compute

    scene, ranges, options = load_sensitivity_scene(args.scene)  # validates before anything is compiled
    compute = scene_compute(scene, args.scheduler, args.workers)
    enable_compilation_cache()
    with connect(compute, quiet=args.quiet) as cluster:
        on = {} if cluster is None else {"cluster": cluster}
        result = sensitivity_study(scene, ranges, options, progress=None if not args.quiet else False, **on)
    files = write_sobol(result, args.out, scene, figures=not args.no_figures)
    if not args.quiet:
        print(
            f"jaxdrum sensitivity: {args.scene}: {result.n_samples} samples (N = {result.n_base}, {len(ranges)} inputs), "
            f"evaluated in {result.seconds['evaluate']:.1f} s"
        )
        width = max(len(n) for n in result.names)
        for o in result.outputs:
            print(f"{o}:  {'input':{width}s}   S1 (+-{int(result.conf_level * 100)} %)    ST (+-)")
            for i, n in enumerate(result.names):
                print(
                    f"  {' ' * len(o)}{n:{width}s}  {result.S1[o][i]:7.4f} +- {result.S1_conf[o][i]:.4f}  "
                    f"{result.ST[o][i]:7.4f} +- {result.ST_conf[o][i]:.4f}"
                )
        print(f"wrote {', '.join(str(f) for f in files)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    from .._execution.cluster import add_cluster_arguments

    parser = argparse.ArgumentParser(
        prog="jaxdrum",
        description="Free surface of granular beds in rotating drums (Zik model, axial profile Eq. [2]).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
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
    warm = sub.add_parser(
        "warm",
        help="compile the programs of scenes (default: Table I) into the caches, so that their first run starts warm",
    )
    warm.add_argument("scenes", nargs="*", help="scene TOML files (default: Table I)")
    warm.add_argument("--threads", type=int, default=2, help="scenes compiled at once (default: 2)")
    warm.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    warm.set_defaults(func=_cmd_warm)
    sens = sub.add_parser(
        "sensitivity", help="Sobol indices over the [ranges] of a scene ([sobol]: samples, outputs, ...)"
    )
    sens.add_argument("scene", help="scene TOML file with a [ranges] table")
    sens.add_argument("--out", default="jaxdrum-sensitivity", help="output directory (default: ./jaxdrum-sensitivity)")
    sens.add_argument("--no-figures", action="store_true", help="write no bar chart")
    sens.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_cluster_arguments(sens)
    sens.set_defaults(func=_cmd_sensitivity)
    from .dem import register as register_dem

    register_dem(sub)
    from .surface import register as register_surface

    register_surface(sub)  # jaxdrum surface: free surfaces from particle data
    for ep in entry_points(group="jaxdrum.commands"):
        ep.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .._errors import InputError
    from .._execution.batch import use_host_devices

    try:  # every core a JAX device, before JAX starts its CPU backend
        use_host_devices(getattr(args, "devices", None))
    except ValueError as err:
        print(f"jaxdrum {args.command}: error: --devices: {err}", file=sys.stderr)
        return 2

    try:
        return args.func(args)
    except InputError as err:
        print(f"jaxdrum {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("jaxdrum: interrupted; nothing written", file=sys.stderr)
        return 130


import numpy as np  # noqa: E402  (used by _summary; kept below to keep `jaxdrum --help` light)

if __name__ == "__main__":
    sys.exit(main())
