"""The ``jaxdrum`` command line: the parser and ``main``; each command is a module with a
``register(subparsers)``: ``run``, ``warm``, ``sensitivity``, ``dem``, ``surface``, ``predict``.

Other packages add subcommands through the ``jaxdrum.commands`` entry-point group (a callable
taking the argparse subparsers object); ``fitting`` adds ``jaxdrum fit`` this way, so jaxdrum
itself never imports the inverse layer.
"""

from __future__ import annotations

import argparse
import sys
from importlib.metadata import entry_points

from .dem import register as register_dem
from .predict import register as register_predict
from .run import register as register_run
from .sensitivity import register as register_sensitivity
from .surface import register as register_surface
from .warm import register as register_warm


def build_parser() -> argparse.ArgumentParser:
    """The parser of every ``jaxdrum`` command: run, warm, sensitivity, dem, surface, and those of the
    ``jaxdrum.commands`` entry points (``jaxdrum fit``)."""
    parser = argparse.ArgumentParser(
        prog="jaxdrum",
        description="Free surface of granular beds in rotating drums (Zik model, axial profile Eq. [2]).",
    )
    sub = parser.add_subparsers(dest="command", required=True)
    for register in (register_run, register_warm, register_sensitivity, register_dem):
        register(sub)
    register_surface(sub)  # jaxdrum surface: free surfaces from particle data
    register_predict(sub)  # jaxdrum predict: the semi-empirical closure of the DEM campaign
    for ep in entry_points(group="jaxdrum.commands"):
        ep.load()(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the ``jaxdrum`` command of ``argv`` (default: ``sys.argv[1:]``).

    Returns:
        The exit status: 0 on success, 2 for invalid input (one ``error:`` line on stderr), 130
        when interrupted.
    """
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


if __name__ == "__main__":
    sys.exit(main())
