"""``jaxdrum dem SCENE.toml --out DIR``: run the DEM drum of a scene on LAMMPS (``jaxdrum._dem.driver``);
a scene with a ``[sweep]`` is a campaign (``jaxdrum._dem.campaign.run_campaign``), one case per Dask task
with ``--workers N`` / ``--scheduler ADDRESS`` / ``[compute]``, ``--resume`` skipping finished cases."""

from __future__ import annotations

import signal
import sys


def _cmd_campaign(args, raw) -> int:
    """A campaign scene (a [sweep] over DEM scenes): each case into OUT/<case>/, on the Dask backend
    with --workers / --scheduler / [compute]; --resume skips finished cases."""
    from .._dem.campaign import campaign_cases, run_campaign
    from .._errors import InputError
    from .._execution.compute import parse_compute

    try:
        compute = parse_compute(raw.get("compute"))
        if args.scheduler is not None or args.workers is not None:
            import dataclasses

            compute = dataclasses.replace(compute, scheduler=args.scheduler, workers=args.workers)
        cases = campaign_cases(raw, str(args.scene))
    except InputError as err:
        raise InputError(f"{args.scene}: {err}") from None
    if not args.quiet:
        where = compute.scheduler or (f"{compute.workers} local workers" if compute.workers else "this process")
        print(f"jaxdrum dem: campaign {args.scene}: {len(cases)} cases on {where}, into {args.out}")
    summary = run_campaign(
        raw,
        args.out,
        source=str(args.scene),
        compute=compute,
        resume=args.resume,
        extract=not args.no_extract,
        figures=not args.no_figures,
        progress=None if not args.quiet else False,
    )
    if not args.quiet:
        for c in summary["cases"]:
            sw = ", ".join(f"{k} = {v}" for k, v in c["swept"].items())
            print(f"  {c['name']} ({sw}): {c['status']}")
    return 0


def _cmd_dem(args) -> int:
    from .._dem.driver import run_dem
    from .._dem.setup import dem_setup
    from .._scene.scene import load_scene, read_toml

    def _terminate(signum, frame):  # SIGTERM like Ctrl-C: the output directory is removed, nothing written
        raise KeyboardInterrupt

    try:
        signal.signal(signal.SIGTERM, _terminate)
    except ValueError:  # not the main thread (main() called from a thread): its caller handles signals
        pass
    raw = read_toml(args.scene)
    if "sweep" in raw:
        return _cmd_campaign(args, raw)
    scene = load_scene(args.scene)  # validates the scene tables; [dem] is validated next
    try:
        setup = dem_setup(scene)
    except Exception as err:
        from .._errors import InputError

        if isinstance(err, InputError):
            raise InputError(f"{args.scene}: {err}") from None
        raise
    try:
        from .._dem.lammps import load_lammps

        load_lammps()
    except ImportError as err:
        print(f"jaxdrum dem: error: {err}", file=sys.stderr)
        return 3
    settle, avg = setup.revolutions
    if not args.quiet:
        print(
            f"jaxdrum dem: {args.scene}: {setup.n_particles} particles at material.solids_fraction"
            f"{' (pre-runs then place the count for the fill)' if setup.dem['fill_prerun_revolutions'] > 0 else ''}, dt = {setup.time_step:.4g} s "
            f"({setup.time_step / setup.rayleigh_time:.3g} Rayleigh times), {setup.total_steps} steps "
            f"({settle:g} + {avg:g} revolutions at {setup.omega:.4g} rad/s), {setup.dem['ranks']} MPI rank(s)"
        )

    extract = None
    if not args.no_extract:
        from functools import partial

        from .._dem.measure import extract_surfaces

        extract = partial(extract_surfaces, figures=not args.no_figures)
    prov = run_dem(scene, args.out, progress=None if not args.quiet else False, extract=extract)
    ex = prov.get("extraction")
    if ex and "error" in ex:
        print(
            f"jaxdrum dem: warning: surface extraction failed, DEM output written without it: {ex['error']}",
            file=sys.stderr,
        )
    if not args.quiet:
        if ex and "error" not in ex:
            print(
                f"surface: y_mid = {ex['y_mid_m'] * 100:.3f} cm, y_end = {ex['y_end_m'] * 100:.3f} cm, "
                f"dynamic angle of repose = {ex['repose_angle_deg']:.2f} deg, measured fill = {ex['fill']:.4f}"
            )
        phi = prov["bed_solids_fraction"].get("value")
        if phi is not None:
            print(
                f"{prov['particles']} particles: measured fill {prov['fill']['measured']:.4f} (target "
                f"{prov['fill']['target']:g}), bed solids fraction {phi:.4f} (in scene.toml), "
                f"shell slip ratio {prov['shell_slip'].get('slip_ratio', float('nan')):.3f}"
            )
        print(
            f"{prov['particle_steps_per_s']:.4g} particle-steps per second "
            f"({prov['wall_time_s']:.1f} s wall, LAMMPS {prov['lammps_version']}); wrote {args.out}"
        )
    return 0


def register(subparsers) -> None:
    """Add ``jaxdrum dem`` to the jaxdrum command line."""
    p = subparsers.add_parser("dem", help="run a DEM drum of the scene on LAMMPS ([dem] table; needs the [dem] extra)")
    p.add_argument("scene", help="scene TOML file ([drum], [material], [operation] and an optional [dem] table)")
    p.add_argument("--out", default="jaxdrum-dem", help="output directory (default: ./jaxdrum-dem)")
    p.add_argument(
        "--no-extract", action="store_true", help="write the DEM output only (no jaxdrum surface extraction)"
    )
    p.add_argument("--no-figures", action="store_true", help="write no PNG figures of the extracted surfaces")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.add_argument("--resume", action="store_true", help="campaign: skip the cases whose output directory is complete")
    from .._execution.compute import add_cluster_arguments

    add_cluster_arguments(p, devices=False)
    p.set_defaults(func=_cmd_dem)
