"""Uncertainty bands: the Laplace (Gaussian) approximation of the fit, pushed through the model."""

from __future__ import annotations

import jax
import numpy as np

import jaxdrum
from jaxdrum import Inputs, speed_from_fraction

from .._problem.parameters import physical_numpy
from .predict import axial_profile_fn


def parameter_draws(result, n: int, seed: int = 0) -> np.ndarray:
    """(n, p) parameter values (SI units) drawn from the Laplace approximation, Gaussian in the
    unconstrained coordinates (so positive parameters stay positive). Directions the data do not
    determine are held at the fitted values (their covariance is not defined)."""
    cov = np.nan_to_num(result.uncertainty.covariance_u)
    cov = 0.5 * (cov + cov.T)
    w, V = np.linalg.eigh(cov)
    rng = np.random.default_rng(seed)
    u = result.u + (rng.standard_normal((n, w.size)) * np.sqrt(np.clip(w, 0, None))) @ V.T
    return np.array([physical_numpy(result.parameters, ui) for ui in u])


def profile_band(result, i: int, z, n_draws: int = 200, seed: int = 0, level: float = 0.95):
    """Pointwise band of the fitted axial profile (Eq. [2], or the calibration's axial model) of experiment i (0-based) at axial positions z (m).

    Returns (lower, median, upper) heights above the drum bottom (m), the central ``level``
    quantiles over ``n_draws`` parameter draws (``parameter_draws``), solved in one vmapped batch.
    """
    z = np.asarray(z, np.float64)
    draws = parameter_draws(result, n_draws, seed)
    cal = result.calibration
    e = cal.experiments[i]
    base = {f: np.full(n_draws, float(getattr(e.inputs, f))) for f in jaxdrum.INPUT_FIELDS}
    for j, f in enumerate(result.parameters):
        base[f] = draws[:, j]
    if e.critical_speed_fraction is not None and "speed" not in result.parameters:
        base["speed"] = speed_from_fraction(e.critical_speed_fraction, base["radius"], base["gravity"])
    sim = jaxdrum.compiled_simulator(("azimuthal",), (), cal.settings, 101, True, models=cal.models)
    out = jaxdrum.run_batched(sim, Inputs(**base), chunk_size=n_draws)
    ok = out["status"] == 0
    az = out["azimuthal"]
    if cal.models.axial != jaxdrum.Models().axial:  # the axial model's own profile, vmapped over the draws
        fn = axial_profile_fn(cal.models, cal.settings)
        y = np.asarray(jax.vmap(fn, in_axes=(0, None))(Inputs(**{f: v[ok] for f, v in base.items()}), z))
        y = y[np.all(np.isfinite(y), axis=1)]
    else:
        y = np.asarray(
            jaxdrum.axial_profile(
                z[None, :],
                az["y_mid"][ok, None],
                az["y_end"][ok, None],
                base["radius"][ok, None],
                base["length"][ok, None],
            )
        )
    q = (1 - level) / 2
    lo, med, hi = np.quantile(y, [q, 0.5, 1 - q], axis=0)
    return lo, med, hi
