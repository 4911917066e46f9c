"""Is Lambda only bounded by the data? The flat (straight-chord) limit test of a fit.

At large Lambda the surface tends to the straight chord at slope mu and the data stop depending
on Lambda: a fit can then report a finite Lambda with an error bar that means nothing.
``lambda_bounds`` tests for it and locates the one-sided bound (its docstring gives the test).
"""

from __future__ import annotations

import math

import jax
import numpy as np

from .._problem.calibration import Calibration
from .._problem.parameters import unit

#: Factor by which Lambda is raised to test the flat (straight-chord) limit.
FLAT_FACTOR = 1e3
#: Delta chi^2 of a two-sided 95 % interval of one parameter (the reported bound).
DCHI2 = 3.841
#: Delta chi^2 (3 sigma) below which the flat limit counts as consistent with the data.
DCHI2_FLAT = 9.0
#: Standard error of ln Lambda above which a Gauss-Newton error bar means nothing (100 %).
MAX_LN_LAMBDA_SE = 1.0


#: Fitted parameters that the azimuthal model's Lambda may scale with, in order of preference
#: (Zik: Lambda ~ 1 / (eta omega); Rajchenbach: Lambda_R = 2 C / (omega R^2)).
LAMBDA_FIELDS = ("granular_viscosity", "flux_coefficient", "speed")


def lambda_field(fields, dlnlam_du=None) -> tuple[str | None, float]:
    """(field, s): the fitted parameter that Lambda of every experiment scales with, and
    s = d ln Lambda / d u of it (u = ln of the parameter: -1 for eta and omega, +1 for
    Rajchenbach's C), taken from the fit's feature Jacobian ``dlnlam_du`` (E, p) where given; a
    parameter that Lambda does not depend on (|s| < 0.5, e.g. eta under Rajchenbach) is skipped."""
    for f in LAMBDA_FIELDS:
        if f in fields:
            if dlnlam_du is None:
                return f, -1.0
            col = np.asarray(dlnlam_du)[:, fields.index(f)]
            col = col[np.isfinite(col)]
            s = float(np.median(col)) if col.size else 0.0
            if abs(s) >= 0.5:
                return f, s
    return None, 0.0


def lambda_bounds(cal: Calibration, evaluate, data, u, loss, unc, Lambda, dlnlam_du=None) -> dict:
    """Is Lambda only bounded (from below) by these data?

    At large Lambda the surface tends to the straight chord at slope mu and the data stop
    depending on Lambda: a fit can then report a finite Lambda with an error bar that means
    nothing. The test: raise Lambda of every experiment by ``FLAT_FACTOR`` (through eta, or omega
    when eta is not fitted; the other parameters at their fitted values) and compare the loss:
    if 2 Delta loss / s^2 < ``DCHI2_FLAT`` (3 sigma), the data cannot exclude the flat limit; and
    if the Gauss-Newton standard error of ln Lambda exceeds ``MAX_LN_LAMBDA_SE`` (100 %), the
    quadratic approximation behind the error bar does not hold. Either way Lambda is only
    bounded. Then
    the lower bound on Lambda (upper bound on eta) is located on the same line towards small
    Lambda, along the linearised profile direction (the other parameters following their
    Gauss-Newton conditional optimum), where 2 Delta loss / s^2 reaches DCHI2. s^2 is the fit's
    variance factor (``Uncertainty.residual_variance``): c-hat = max(1, chi^2 / dof) with sigma, so
    that Delta chi^2 is measured in units of the actual scatter about the model, as the standard
    errors are (a fit with chi^2 / dof = 70 needs Delta chi^2 = 70 x 3.84 for a 95 % bound).

    Returns a dict: ``flat`` (indices of the experiments concerned: all, since the parameter is
    shared, when the test fires; else empty), ``fields`` (the parameters whose error bars are
    then withdrawn), ``warning`` (a sentence or None), ``lower_factor`` (the bound as a factor on
    the fitted Lambda, or None).
    """
    out = {"flat": [], "fields": [], "warning": None, "lower_factor": None}
    f, slope = lambda_field(cal.parameters, dlnlam_du)
    if f is None or not np.isfinite(loss) or not np.all(np.isfinite(Lambda)):
        return out  # (no Lambda to bound, e.g. the chord model's Lambda = infinity)
    if not unc.identifiable[cal.parameters.index(f)]:
        return out  # (a non-identifiable eta, e.g. with omega, has its own warning)
    j = cal.parameters.index(f)
    # u_j shift that raises Lambda by a factor e: -1 for eta and omega (Lambda ~ exp(-u_j)), +1 for C
    sign = math.copysign(1.0, slope) if abs(abs(slope) - 1.0) < 1e-3 else 1.0 / slope
    s2 = unc.residual_variance if unc.residual_variance > 0 else 1.0
    e_j = np.zeros(len(u))
    e_j[j] = 1.0  # u_j = ln eta (or ln omega): Lambda ~ exp(-u_j)

    def dchi2(v):
        ev = evaluate(np.asarray(v, np.float64), data)
        out_ = jax.device_get(ev)
        if np.any(np.asarray(out_["status"]) != 0):
            return np.inf
        r = np.asarray(out_["r"])
        return float(r @ r - 2.0 * loss) / s2

    flat = dchi2(u + sign * math.log(FLAT_FACTOR) * e_j)
    se_ln = math.sqrt(unc.covariance_u[j, j]) if np.isfinite(unc.covariance_u[j, j]) else math.inf
    if not (flat < DCHI2_FLAT or se_ln > MAX_LN_LAMBDA_SE):
        return out
    # linearised profile direction for a shift of u_j: the others follow -H_oo^-1 H_oj
    cov = unc.covariance_u
    direction = e_j.copy()
    if np.all(np.isfinite(cov)) and cov[j, j] > 0:
        direction = cov[:, j] / cov[j, j]
    lower = None
    for t in np.geomspace(0.02, math.log(1e4), 24):  # towards small Lambda (larger eta)
        if dchi2(u - sign * t * direction) >= DCHI2:
            lower = math.exp(-t)
            break
    names = ", ".join(e.name for e in cal.experiments)
    value = math.exp(u[j])
    if lower is not None:
        lams = ", ".join(f"Lambda[{e.name}] >= {lam * lower:.4g}" for e, lam in zip(cal.experiments, Lambda))
        rel = "<=" if sign < 0 else ">="
        bound = f"95 % bounds: {lams}, {f} {rel} {value * lower ** (1.0 / sign):.4g} {unit(f)}"
    else:
        bound = "no lower bound on Lambda either, within a factor 1e4 of the fit"
    out.update(
        flat=list(range(len(cal.experiments))),
        fields=[f],
        lower_factor=lower,
        warning=(
            f"Lambda is only bounded (from below), not measured: the profiles of {names} hardly tell the surface from the flat limit "
            f"Lambda -> infinity, where the surface tends to a straight chord at slope mu (raising Lambda {FLAT_FACTOR:g}-fold changes "
            f"chi^2 by only {flat:.3g}; the Gauss-Newton error of ln Lambda would be {se_ln:.2g}); {bound}; "
            f"the standard errors of {f} and Lambda are not reported"
        ),
    )
    return out
