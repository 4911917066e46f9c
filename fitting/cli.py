"""``jaxdrum fit`` (registered through the ``jaxdrum.commands`` entry point)."""


def register(subparsers) -> None:
    p = subparsers.add_parser("fit", help="calibrate parameters against measured axial profiles")
    p.add_argument("calibration", help="calibration TOML file")
    p.add_argument("--out", default="jaxdrum-fit", help="output directory")
    p.set_defaults(func=_cmd_fit)


def _cmd_fit(args) -> int:
    raise SystemExit("jaxdrum fit: not yet available")
