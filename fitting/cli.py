"""``jaxdrum fit CALIB.toml [--out DIR]`` (registered through the ``jaxdrum.commands`` entry point).

Validates the calibration file and its profiles before anything is compiled, fits with a
progress bar on stderr, prints a summary, and writes fit.json and one figure per experiment
into DIR, all or nothing. Errors are ``jaxdrum.InputError`` one-liners (jaxdrum's main prints
them without a traceback and exits with status 2).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "fit",
        help="calibrate parameters (e.g. eta, mu) against measured axial profiles and cross-sections",
        description=(
            "Fit the [fit] parameters of a calibration TOML to its [[experiment]] profiles (CSV: z, y[, sigma] in m) "
            "and cross-sections (azimuthal_profile CSV: x, y[, sigma] in m, origin on the drum axis)."
        ),
    )
    p.add_argument("calibration", help="calibration TOML file (a scene with [fit] and [[experiment]] tables)")
    p.add_argument("--out", default="jaxdrum-fit", help="output directory (default: ./jaxdrum-fit)")
    p.add_argument("--no-figures", action="store_true", help="write fit.json only")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no summary")
    from jaxdrum._internal import add_cluster_arguments

    add_cluster_arguments(p, devices=False)  # (the fits run on one device: fitting/_ensemble/program.py)
    p.set_defaults(func=_cmd_fit)


def _fmt(v: float, s: float, bounded: bool = False, scale: float = 1.0) -> str:
    """``v ± s (relative)``, and the unscaled error beside it when the errors were scaled (``scale`` > 1)."""
    if not math.isfinite(s):
        return f"{v:.6g} (only bounded by the data: see the warning)" if bounded else f"{v:.6g} (not identifiable)"
    text = f"{v:.6g} ± {s:.3g}  ({s / abs(v):.2%})" if v else f"{v:.6g} ± {s:.3g}"
    return text + (f"  [unscaled ± {s / scale:.3g}]" if scale > 1.0 else "")


def goodness_line(result) -> str:
    """chi^2, dof, the Birge factor and the goodness-of-fit p-value of a fit, for the summary."""
    unc = result.uncertainty
    if unc.chi2 is None:
        return "  no sigma column: noise variance estimated from the residuals; no goodness-of-fit test"
    if unc.dof <= 0:
        return f"  chi^2 = {unc.chi2:.6g} with no degrees of freedom: no goodness-of-fit test"
    verdict = "the model is REJECTED by the data (p < 0.01)" if unc.rejected else "not rejected (p >= 0.01)"
    scaled = (
        f"standard errors scaled by sqrt(chi^2 / dof) = {unc.scale:.3g}"
        if unc.scale > 1.0
        else "standard errors from the stated sigmas (chi^2 / dof <= 1: not scaled)"
    )
    return (
        f"  chi^2 = {unc.chi2:.6g} for {unc.dof} degrees of freedom (chi^2 / dof = {unc.chi2 / unc.dof:.3g}), "
        f"goodness-of-fit p = {unc.p_value:.3g}: {verdict}; {scaled}"
    )


def summary(result) -> str:
    """Plain-text summary of a ``FitResult``."""
    from ._problem.parameters import unit

    lines = []
    bounded = getattr(result, "lambda_bounded", None)
    scale = result.stderr_scale
    for f, v, s in zip(result.parameters, result.value, result.stderr):
        shown = _fmt(float(v), float(s), bool(bounded) and bounded["parameter"] == f, scale)
        lines.append(f"  {f} = {shown} {unit(f)}")
    for e, lam, ls in zip(result.calibration.experiments, result.Lambda, result.Lambda_stderr):
        shown = (
            _fmt(float(lam), float(ls), bool(bounded), scale)
            if math.isfinite(lam)
            else f"{float(lam)} (no lumped parameter: a straight chord)"
        )
        lines.append(f"  Lambda[{e.name}] = {shown}")
    state = "converged" if result.converged else "NOT converged"
    lines.append(
        f"  loss = {result.loss:.6g}, {state} ({result.message}) after {result.iterations} iterations "
        f"({result.lbfgs_iterations} L-BFGS + {result.lm_iterations} Levenberg-Marquardt, {result.evaluations} evaluations)"
    )
    lines.append(goodness_line(result))
    lines += _ensemble_lines(result)
    for w in result.warnings:
        lines.append(f"  warning: {w}")
    return "\n".join(lines)


def _ensemble_lines(result) -> list[str]:
    """The multi-start's minima and the bootstrap's intervals, for the summary."""
    from ._problem.parameters import unit

    lines = []
    starts = getattr(result, "starts", None)
    if starts:
        lines.append(
            f"  multi-start: {starts['n_starts']} starts, {starts['converged']} converged, "
            f"{len(starts['minima'])} distinct minim{'um' if len(starts['minima']) == 1 else 'a'}:"
        )
        for m in starts["minima"][:5]:
            vals = ", ".join(f"{f} = {_g(p['value'])}" for f, p in m["parameters"].items())
            lines.append(
                f"    loss {m['loss']:.6g} (Delta chi^2 {m['delta_chi2']:.3g}) from {m['starts']} starts: {vals}"
            )
    boot = getattr(result, "bootstrap", None)
    if boot:
        lines.append(f"  bootstrap: {boot['converged']} of {boot['n']} refits; 95 % percentile intervals:")
        for f, q in boot["parameters"].items():
            if "withheld" in q:
                lines.append(f"    {f}: no interval ({q['withheld']})")
            elif q["median"] is not None:
                sd = "" if q["std"] is None else f" (bootstrap sd {q['std']:.3g})"
                lines.append(f"    {f}: [{_g(q['p2.5'])}, {_g(q['p97.5'])}] {unit(f)}{sd}")
    return lines


def _g(v) -> str:
    """A number of fit.json (None where it is not finite) for the summary."""
    return "inf" if v is None else f"{v:.6g}"


def _cmd_fit(args) -> int:
    import warnings

    import jaxdrum

    from ._problem.calibration_file import load_calibration

    with warnings.catch_warnings(record=True) as caught:  # (a ProfileWarning: one line each)
        warnings.simplefilter("always")
        cal = load_calibration(args.calibration)  # validates everything before any compile
    for w in caught:
        print(f"jaxdrum fit: warning: {w.message}", file=sys.stderr)
    jaxdrum.enable_compilation_cache()
    if args.scheduler is not None or args.workers is not None:  # (they replace the [compute] table's)
        cal = dataclasses.replace(
            cal, compute=dataclasses.replace(cal.compute, scheduler=args.scheduler, workers=args.workers)
        )
    if not cal.compute.in_process and not (cal.starts or cal.bootstrap) and not args.quiet:
        print(
            "jaxdrum fit: nothing to run on a cluster without [fit] starts or bootstrap; fitting in-process",
            file=sys.stderr,
        )
    from ._fit.fit import fit
    from ._outputs.write import write_fit

    if cal.comparison:  # (fit and compare connect to the cluster themselves, once)
        return _cmd_compare(args, cal)
    t0 = time.perf_counter()
    result = fit(cal, progress=not args.quiet)
    t1 = time.perf_counter()
    files = write_fit(result, args.out, figures=not args.no_figures)
    if not args.quiet:
        print(
            f"jaxdrum fit: {args.calibration}: {len(cal.experiments)} experiments, {cal.n_points} points, fitting {', '.join(cal.parameters)}"
        )
        print(summary(result))
        print(
            f"wrote {', '.join(str(f) for f in files)}  (fit {t1 - t0:.1f} s, write {time.perf_counter() - t1:.1f} s)"
        )
    for w in result.warnings:
        if args.quiet:
            print(f"jaxdrum fit: warning: {w}", file=sys.stderr)
    return 0


def _cmd_compare(args, cal) -> int:
    """``[fit] models``: fit every pair, print each fit and the comparison table, write all."""
    from ._comparison.compare_pairs import compare
    from ._comparison.comparison_table import comparison_table
    from ._outputs.write import write_comparison

    t0 = time.perf_counter()
    result = compare(cal, progress=not args.quiet)
    t1 = time.perf_counter()
    files = write_comparison(result, args.out, figures=not args.no_figures)
    if not args.quiet:
        print(
            f"jaxdrum fit: {args.calibration}: {len(cal.experiments)} experiments, {cal.n_points} points, "
            f"comparing {len(result.fits)} pairs of models"
        )
        for lab, r in zip(result.labels, result.fits):
            print(f"{lab} (fitting {', '.join(r.parameters)}):")
            print(summary(r))
        print("comparison (best first):")
        print(comparison_table(result))
        print(
            f"wrote {len(files)} files into {args.out}  (fits {t1 - t0:.1f} s, write {time.perf_counter() - t1:.1f} s)"
        )
    else:
        for lab, r in zip(result.labels, result.fits):
            for w in r.warnings:
                print(f"jaxdrum fit: {lab}: warning: {w}", file=sys.stderr)
    return 0
