"""``jaxdrum warm [SCENE ...]``: compile the programs of scenes into the persistent caches, so that
their first ``jaxdrum run`` starts warm."""

from __future__ import annotations

import time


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


def register(sub) -> None:
    """Add ``jaxdrum warm`` to the subparsers ``sub``."""
    warm = sub.add_parser(
        "warm",
        help="compile the programs of scenes (default: Table I) into the caches, so that their first run starts warm",
    )
    warm.add_argument("scenes", nargs="*", help="scene TOML files (default: Table I)")
    warm.add_argument("--threads", type=int, default=2, help="scenes compiled at once (default: 2)")
    warm.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    warm.set_defaults(func=_cmd_warm)
