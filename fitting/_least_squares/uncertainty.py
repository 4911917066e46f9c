"""Standard errors and identifiability from the curvature of the least-squares objective.

Gauss-Newton / Laplace covariance: with residuals r (weighted by 1 / sigma when the profiles carry
sigma) and J = dr/d theta at the minimum, Cov(theta) = s^2 (J^T J)^-1, where s^2 = |r|^2 / (n - p),
the residual variance, without sigma, and with sigma s^2 = c-hat = max(1, chi^2 / dof), chi^2 =
|r|^2, dof = n - p. The last is the Birge ratio convention (R. T. Birge, Phys. Rev. 40, 207 (1932);
Bevington & Robinson, *Data Reduction and Error Analysis*, 3rd ed., Sect. 8.1; the Particle Data
Group's scale factor S = sqrt(chi^2 / (N - 1)), applied when S > 1, Review of Particle Physics,
Introduction, Sect. 5.2): when the stated sigmas understate the scatter about the model (or the
model misfits), chi^2 / dof > 1 and the standard errors are scaled up by sqrt(chi^2 / dof), so that
they do not shrink as the stated sigmas are made smaller; when chi^2 / dof <= 1 the stated sigmas
are taken as they are (never scaled down). The unscaled standard errors (s^2 = 1) are kept beside
the scaled ones (``stderr_unscaled``), with the factor (``scale``) and the goodness of fit:
p = P(chi^2_dof >= chi^2) (``p_value``; ``scipy.stats.chi2.sf``), the model rejected at p < 0.01
(``REJECT_P``).

Identifiability is judged in log-parameter space, where "a factor 2 in eta" and "a factor 2 in
omega" weigh the same: the columns of J d theta / d ln theta are scaled to unit length and the
eigenvalues of the resulting J^T J (a correlation-like matrix with unit diagonal) examined. An
eigenvalue below ``RCOND`` times the largest is a direction along which the loss is flat to
numerical precision: the parameters with weight in it are not identifiable from these data, their
standard errors are reported as None (the covariance is the pseudo-inverse on the determined
directions, so the others keep theirs) and a warning names the combination. Eta and omega, for
instance, enter the model only through Lambda ~ 1 / (eta omega): from profiles at one speed only
their product is determined. Near-perfect correlation (|rho| > 0.99) gets a weaker warning.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._problem.parameters import FITTABLE, MU_MAX, dphysical_du, physical_numpy
from .optimiser import RCOND

CORRELATION_WARN = 0.99
#: goodness-of-fit p-value below which the fitted model counts as rejected by the data
REJECT_P = 0.01
NULL_WEIGHT = 0.1

_SHORT = {
    "granular_viscosity": "eta",
    "friction": "mu",
    "speed": "omega",
    "layer_depth": "h0",
    "particle_density": "rho",
    "solids_fraction": "phi",
    "repose_angle": "theta0",
    "fill": "alpha",
    "radius": "R",
    "length": "L",
    "particle_diameter": "d",
    "gravity": "g",
    "flux_coefficient": "C",
    "flux_exponent": "n",
    "wall_repose_angle": "theta_w",
    "wall_decay_length": "xi",
    "end_wall_friction": "mu_w",
    "rheology_coefficient": "chi",
}


@dataclasses.dataclass
class Uncertainty:
    """Covariances at the fitted point.

    Attributes:
        stderr: standard error of each parameter (SI units), scaled by ``scale``; NaN where not
            identifiable.
        stderr_unscaled: the same with the stated sigmas taken as they are (s^2 = 1 with sigma;
            equal to ``stderr`` without sigma).
        scale: sqrt(c-hat), the factor applied to the standard errors (Birge ratio, >= 1; 1
            without sigma, where s^2 is estimated from the residuals).
        covariance: (p, p) covariance of the parameters (SI units), scaled; NaN rows where not
            identifiable.
        covariance_u: (p, p) covariance of the unconstrained coordinates (pseudo-inverse), scaled.
        correlation: (p, p) correlation matrix (NaN where not identifiable).
        identifiable: (p,) bool.
        condition_number: of the column-scaled J^T J in log space (inf if singular).
        eigenvalues: its eigenvalues, ascending; null_directions: the flat directions in
            d ln(theta) (columns).
        residual_variance: s^2 (c-hat = max(1, chi^2 / dof) with sigma; m^2 without): the variance
            factor of the covariance, and the unit of Delta chi^2 in the identifiability and
            multi-start thresholds.
        dof: n - p.
        chi2: |r|^2 with sigma; None without.
        p_value: P(chi^2_dof >= chi^2) with sigma (goodness of fit); None without sigma or dof.
        warnings: plain-language messages.
    """

    stderr: np.ndarray
    covariance: np.ndarray
    covariance_u: np.ndarray
    correlation: np.ndarray
    identifiable: np.ndarray
    condition_number: float
    eigenvalues: np.ndarray
    null_directions: np.ndarray  # in the column-scaled log space
    residual_variance: float
    dof: int
    warnings: list[str]
    stderr_unscaled: np.ndarray | None = None
    scale: float = 1.0
    chi2: float | None = None
    p_value: float | None = None

    @property
    def rejected(self) -> bool:
        """True when the goodness-of-fit test rejects the model (p < ``REJECT_P``)."""
        return self.p_value is not None and self.p_value < REJECT_P


def birge(chi2: float, dof: int) -> float:
    """c-hat = max(1, chi^2 / dof) (1 without degrees of freedom): the variance factor of a
    weighted fit (module docstring)."""
    return max(1.0, float(chi2) / dof) if dof > 0 else 1.0


def chi2_pvalue(chi2: float, dof: int) -> float | None:
    """Goodness-of-fit p-value P(chi^2_dof >= chi2) (None for dof <= 0)."""
    from scipy import stats

    return float(stats.chi2.sf(float(chi2), dof)) if dof > 0 else None


def _combination(fields, v) -> str:
    """'eta * omega' style name of the product that stays fixed along the flat direction v (in
    d ln theta, zero for the parameters not involved)."""
    idx = [i for i in range(len(v)) if v[i] != 0]
    names = [_SHORT.get(fields[i], fields[i]) for i in idx]
    if len(idx) != 2:
        return "a combination of " + ", ".join(names)
    a, b = v[idx[0]], v[idx[1]]
    # constant along v: ln x_a * (1) + ln x_b * k with 1 * a + k * b = 0
    k = -a / b
    power = "" if abs(abs(k) - 1) < 0.02 else f"^{abs(k):.3g}"
    return f"{names[0]} {'*' if k > 0 else '/'} {names[1]}{power}"


#: |u| beyond which a parameter is taken to sit on a bound of its range (sigmoid(25) = 1 - 1.4e-11;
#: exp(-25) = 1.4e-11 of the unit)
U_BOUND = 25.0


def _at_bound(fields: tuple[str, ...], u: np.ndarray) -> np.ndarray:
    """Per parameter, "" or which bound its unconstrained coordinate u has run to ("lower bound 0", ...)."""
    out = np.full(len(fields), "", dtype=object)
    for i, f in enumerate(fields):
        lo, hi, _ = FITTABLE[f]
        if u[i] < -U_BOUND:
            out[i] = f"lower bound {lo:g}"
        elif u[i] > U_BOUND:
            out[i] = (
                "upper bound infinity"
                if hi is None
                else f"upper bound {'sqrt(3)' if hi == MU_MAX else format(hi, 'g')}"
            )
    return out


def laplace(
    fields: tuple[str, ...], u: np.ndarray, J: np.ndarray, r: np.ndarray, weighted: bool, n_points: int
) -> Uncertainty:
    """Gauss-Newton covariance and identifiability diagnostics (see the module docstring).

    Args:
        fields: fitted input fields; u: their unconstrained values at the minimum.
        J: dr/du at the minimum, rows only for measured points or zero rows for padding.
        r: residuals (weighted by 1 / sigma when ``weighted``).
        weighted: True when r is in units of sigma (then s^2 = max(1, chi^2 / dof)).
        n_points: number of measured points.
    """
    p = len(fields)
    theta = physical_numpy(fields, u)
    k = dphysical_du(fields, u) / theta  # d ln theta / d u
    J_log = J / k  # dr / d ln theta
    dof = n_points - p
    chi2 = float(r @ r)
    s2 = birge(chi2, dof) if weighted else chi2 / max(dof, 1)
    H = J_log.T @ J_log
    d = np.sqrt(np.diag(H))
    no_effect = ~(d > 1e-12 * max(d.max(), 1e-300))
    d = np.where(no_effect, 1.0, d)
    Hs = H / np.outer(d, d)
    Hs[no_effect, :] = 0.0
    Hs[:, no_effect] = 0.0
    w, V = np.linalg.eigh(Hs)
    keep = w > RCOND * max(w[-1], 1e-300)
    cond = math.inf if not keep.all() else float(w[-1] / w[0])
    null = V[:, ~keep]
    identifiable = np.ones(p, bool)
    for j in range(null.shape[1]):
        identifiable &= np.abs(null[:, j]) <= NULL_WEIGHT
    identifiable &= ~no_effect
    at_bound = _at_bound(fields, u)
    identifiable &= at_bound == ""
    pinv = (V[:, keep] / w[keep]) @ V[:, keep].T
    cov_log = s2 * pinv / np.outer(d, d)
    cov_log[~identifiable, :] = np.nan
    cov_log[:, ~identifiable] = np.nan
    cov = cov_log * np.outer(theta, theta)
    cov_u = s2 * pinv / np.outer(d, d) / np.outer(k, k)
    stderr = np.sqrt(np.diag(cov))
    scale = math.sqrt(s2) if weighted else 1.0
    stderr_unscaled = stderr / scale
    sd = np.sqrt(np.diag(cov_log))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov_log / np.outer(sd, sd)
    warnings: list[str] = []
    for i in np.flatnonzero(no_effect | (at_bound != "")):
        if at_bound[i]:
            warnings.append(
                f"{fields[i]} ran to its {at_bound[i]}: the best fit lies at the edge of the model's range, so the model "
                f"does not describe these data with {fields[i]} inside it; its standard error is not reported"
            )
        else:
            warnings.append(
                f"{fields[i]} is not identifiable: the profiles do not depend on it at all; its standard error is not reported"
            )
    for j in range(null.shape[1]):
        v = null[:, j]
        involved = [fields[i] for i in range(p) if abs(v[i]) > NULL_WEIGHT and not no_effect[i]]
        if not involved:
            continue
        v_log = v / d  # the flat direction in d ln(theta), unscaled
        combo = _combination(fields, v_log / np.max(np.abs(v_log)) * (np.abs(v) > NULL_WEIGHT))
        why = ""
        if {"granular_viscosity", "speed"} <= set(involved):
            why = (
                " (eta and omega enter the model only through Lambda ~ 1 / (eta omega): fix the speed, or fit eta"
                " from profiles at known speeds)"
            )
        warnings.append(
            f"not identifiable: {', '.join(involved)} cannot be separated by these data; the loss is flat along a valley "
            f"where {combo} is constant{why}; their standard errors are not reported"
        )
    for i in range(p):
        for j in range(i + 1, p):
            if identifiable[i] and identifiable[j] and abs(corr[i, j]) > CORRELATION_WARN:
                warnings.append(
                    f"{fields[i]} and {fields[j]} are nearly degenerate (correlation {corr[i, j]:+.4f}): the data constrain mainly a "
                    "combination of them; add profiles at other speeds or fills to separate them"
                )
    return Uncertainty(
        stderr,
        cov,
        cov_u,
        corr,
        identifiable,
        cond,
        w,
        null,
        s2,
        dof,
        warnings,
        stderr_unscaled=stderr_unscaled,
        scale=scale,
        chi2=chi2 if weighted else None,
        p_value=chi2_pvalue(chi2, dof) if weighted else None,
    )


def propagate(J_out: np.ndarray, covariance_u: np.ndarray) -> np.ndarray:
    """Standard errors of derived outputs with Jacobian J_out = d out / d u: sqrt(diag(J C J^T))."""
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", J_out, covariance_u, J_out), 0.0))
