"""``jaxdrum sensitivity SCENE``: Sobol indices over the ``[ranges]`` of a scene, written to
sobol.csv, sobol.json and sobol.png."""

from __future__ import annotations


def _cmd_sensitivity(args) -> int:
    from .. import enable_compilation_cache, load_sensitivity_scene, sensitivity_study, write_sobol
    from .._execution.cluster import connect
    from .._execution.compute import scene_compute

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


def register(sub) -> None:
    """Add ``jaxdrum sensitivity`` to the subparsers ``sub``."""
    from .._execution.compute import add_cluster_arguments

    sens = sub.add_parser(
        "sensitivity", help="Sobol indices over the [ranges] of a scene ([sobol]: samples, outputs, ...)"
    )
    sens.add_argument("scene", help="scene TOML file with a [ranges] table")
    sens.add_argument("--out", default="jaxdrum-sensitivity", help="output directory (default: ./jaxdrum-sensitivity)")
    sens.add_argument("--no-figures", action="store_true", help="write no bar chart")
    sens.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    add_cluster_arguments(sens)
    sens.set_defaults(func=_cmd_sensitivity)
