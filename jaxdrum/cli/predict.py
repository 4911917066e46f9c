"""``jaxdrum predict SCENE.toml``: the semi-empirical closure of the long-drum DEM campaign
(``jaxdrum._axial.closure``) at a scene's drum: V_disp, the shoulder and toe of the mid-length
cross-section and the dynamic angle, each with the closure's leave-one-case-out error; inputs outside
the campaign's range are refused (exit 2, nothing printed but the error)."""

from __future__ import annotations

import json


def _cmd_predict(args) -> int:
    import numpy as np

    from .._axial.closure import CLOSURE_OUTPUTS, describe, predict
    from .._errors import InputError
    from .._scene.scene import load_scene

    if args.coefficients:
        print(describe())
        return 0
    if args.scene is None:
        raise InputError("predict: give a scene file (or --coefficients)")
    scene = load_scene(args.scene)
    x = scene.inputs()
    mu_w = args.end_wall_friction
    if mu_w is None:
        dem = scene.extra.get("dem") or {}
        mu_w = dem.get("end_wall_friction")
    if mu_w is None:
        raise InputError(
            f"{args.scene}: end-wall friction: not given; set [dem] end_wall_friction or --end-wall-friction"
        )
    try:
        out = predict(x.radius, x.length, x.speed, x.fill, x.particle_diameter, mu_w, x.gravity)
    except InputError as err:
        raise InputError(f"{args.scene}: {err}") from None
    if args.json:
        print(json.dumps({k: np.asarray(v).tolist() for k, v in out.items()}, indent=2))
        return 0
    units = {"angle": "deg"}
    for q in CLOSURE_OUTPUTS:
        v, e = np.atleast_1d(out[q]), np.atleast_1d(out[q + "_loo"])
        u = units.get(q, "m")
        print(
            f"{q}: {', '.join(f'{a:.5g}' for a in v)} {u} "
            f"(leave-one-case-out RMS error {', '.join(f'{a:.3g}' for a in e)} {u})"
        )
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "predict",
        help="the semi-empirical closure (V_disp, shoulder, toe, dynamic angle) of the long-drum DEM campaign at a scene",
        description=__doc__,
    )
    p.add_argument("scene", nargs="?", help="scene TOML file (its drum, fill, speed and particle diameter)")
    p.add_argument(
        "--end-wall-friction", type=float, default=None, help="mu_w (default: the scene's [dem] end_wall_friction)"
    )
    p.add_argument("--json", action="store_true", help="print the outputs as JSON (SI units, angle in degrees)")
    p.add_argument("--coefficients", action="store_true", help="print the closure's coefficients and errors")
    p.set_defaults(func=_cmd_predict)
