"""``jaxdrum surface DATA --drum SCENE.toml --out DIR``: free surfaces from particle data."""

from __future__ import annotations

import sys
import time

import numpy as np

#: tables a scene may carry besides the model's (DEM set-up, calibration), ignored here
_EXTRA_TABLES = ("dem", "fit", "experiment", "surface")


def _cmd_surface(args) -> int:
    try:
        import skimage  # noqa: F401
    except ImportError:
        print("jaxdrum surface: needs scikit-image: pip install 'jaxdrum[surface]' (or scikit-image)", file=sys.stderr)
        return 1
    from .._particles.extract import extract_free_surface
    from .._particles.layer import dump_has_velocities, extract_flowing_layer
    from .._particles.readers import read_particle_data
    from .._particles.surface_output import write_free_surface
    from .._scene.scene import load_scene

    scene = load_scene(args.drum, extra_tables=_EXTRA_TABLES)
    t0 = time.perf_counter()
    opts = {}
    if args.centre is not None or args.radius_px is not None:
        opts.update(centre_px=args.centre, radius_px=args.radius_px)
    if args.blocks is not None:
        opts["n_blocks"] = args.blocks
    data = read_particle_data(args.data, kind=args.kind, **opts)
    t1 = time.perf_counter()
    surf = extract_free_surface(
        data, scene, clockwise=args.clockwise, central_fraction=args.central_fraction, origin=args.origin
    )
    layer = None
    if data.kind == "lammps" and dump_has_velocities(args.data):  # the flowing layer needs velocities
        layer = extract_flowing_layer(
            args.data, scene, surf, clockwise=args.clockwise, central_fraction=args.central_fraction
        )
    t2 = time.perf_counter()
    files = write_free_surface(surf, args.out, figures=not args.no_figures, layer=layer)
    if not args.quiet:
        cm = 100.0
        sg = surf.sigmas
        print(
            f"jaxdrum surface: {args.data} ({data.kind}, {surf.n_frames} {surf.unit}{', mirrored x -> -x' if surf.mirrored else ''})"
        )
        print(
            f"y_mid = {surf.y_mid * cm:.3f} +- {sg['y_mid'] * cm:.3f} cm   y_end = {surf.y_end * cm:.3f} +- {sg['y_end'] * cm:.3f} cm   "
            f"toe = ({surf.x_start * cm:.2f}, {surf.y_start * cm:.2f}) cm   angle = {surf.repose_angle:.2f} deg   fill = {surf.fill:.4f}"
        )
        af = surf.axial_features
        if af is not None:
            print(
                f"axial features: {len(af.z)} of {af.n_slabs} slabs of {af.slab_width * cm:.3g} cm; y_mid "
                f"{af.values['y_mid'].min() * cm:.3f}..{af.values['y_mid'].max() * cm:.3f} cm, angle "
                f"{af.values['angle'].min():.1f}..{af.values['angle'].max():.1f} deg (axial_features.csv)"
            )
        if layer is not None:
            ok = np.isfinite(layer.h)
            k = int(np.nanargmin(np.where(ok, np.abs(layer.xi), np.inf))) if ok.any() else None
            mid = (
                f"h = {layer.h[k] * cm:.3f} +- {layer.sigma_h[k] * cm:.3f} cm near the chord's middle"
                if k is not None
                else "no station with h"
            )
            print(f"flowing layer: {int(ok.sum())} of {len(layer.h)} stations, {mid} (layer_profile.csv)")
        elif data.kind == "lammps":
            print("flowing layer: the dump has no velocities (vx vy vz): no layer_profile.csv written")
        print(f"wrote {', '.join(str(f) for f in files)}  (read {t1 - t0:.2f} s, extract {t2 - t1:.2f} s)")
    return 0


def register(subparsers) -> None:
    """Add the ``surface`` subcommand to jaxdrum's argparse subparsers."""
    p = subparsers.add_parser(
        "surface", help="free surfaces (azimuthal and axial profiles, features) from particle, tracer or photo data"
    )
    p.add_argument(
        "data",
        help="LAMMPS custom dump (.gz ok), CSV snapshots (t,id,x,y,z[,radius]), tracer CSV (t,x,y,z), or PNG/JPEG photo",
    )
    p.add_argument(
        "--drum", required=True, help="scene TOML giving the drum (radius, length) and the particle diameter"
    )
    p.add_argument("--out", default="jaxdrum-surface", help="output directory (default: ./jaxdrum-surface)")
    p.add_argument(
        "--kind", choices=("lammps", "csv", "tracer", "image"), default=None, help="data kind (default: from the file)"
    )
    p.add_argument(
        "--clockwise",
        action="store_true",
        help="the drum turned clockwise seen from +z: mirror x -> -x (said in the outputs)",
    )
    p.add_argument(
        "--central-fraction",
        type=float,
        default=0.5,
        help="central part of the length whose particles give the azimuthal profile (default 0.5: the central half)",
    )
    p.add_argument(
        "--centre",
        type=float,
        nargs=2,
        metavar=("COL", "ROW"),
        default=None,
        help="photo: drum centre in pixels, rows downwards; pixel centres at integer coordinates "
        "(a W x H image spans -0.5..W-0.5: its middle is ((W-1)/2, (H-1)/2))",
    )
    p.add_argument(
        "--radius-px",
        type=float,
        default=None,
        help="photo: drum radius in pixels; the circle must lie in the image to within half a pixel",
    )
    p.add_argument("--blocks", type=int, default=None, help="tracer: number of time blocks for sigma (default 8)")
    p.add_argument(
        "--origin", default=None, help='what the data are, for the provenance (e.g. "DEM output", "measurement")'
    )
    p.add_argument("--no-figures", action="store_true", help="write no PNG figures")
    p.add_argument("-q", "--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_cmd_surface)
