"""The residual bootstrap of a calibration (``[fit] bootstrap = B``): B refits on resampled residuals.

The residual bootstrap of Davison & Hinkley 1997, *Bootstrap Methods and their Application*,
Algorithm 6.1 with the leverage-modified, centred residuals of their Eq. 6.9 and 6.10: the
standardised residuals e_i = (data - model) / sigma of each profile at the fit, divided by
sqrt(1 - h_ii) (h the diagonal of the hat matrix J (J^T J)^+ J^T on the determined directions)
and centred, are resampled with replacement within that profile, and added to the fitted model:
an axial point gets y* = y_model + sigma e*, a cross-section point is moved along the normal of
the fitted surface to the signed distance sigma e* (the normal is the gradient of
``jaxdrum.curve_distance``). Each refit starts from the fitted parameters; the refits run as
batched fits (``dispatch.fit_lanes``). The percentile intervals of the refitted parameters and
Lambdas stand beside the Gauss-Newton standard errors: they do not assume the loss is quadratic in
the parameters. They resample the actual residuals, not the stated sigmas, so they need no Birge
scaling: the same data with every sigma divided by 3 give the same resampled heights, and their
spread compares with the scaled standard errors when chi^2 / dof > 1.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum

from .._least_squares.objective import FEATURES, experiment_inputs, mask, model_curves, pack
from .._least_squares.optimiser import RCOND, scaled_normal_equations
from .._problem.parameters import physical_numpy
from .dispatch import fit_lanes, lanes_of

_F = {name: i for i, name in enumerate(FEATURES)}


def _leverages(J: np.ndarray) -> np.ndarray:
    """diag of J (J^T J)^+ J^T on the determined directions (column-scaled, as ``_least_squares.optimiser``)."""
    d, w, V, _ = scaled_normal_equations(J, np.zeros(J.shape[0]))
    keep = w > RCOND * max(w[-1], 1e-300)
    A = (J / d) @ V[:, keep]
    return np.sum(A * A / w[keep], axis=1)


@functools.cache
def _normals_program():
    """Unit normals (up to normalisation) of the polylines at the points: the gradient of each
    point's signed distance (``jaxdrum.curve_distance``) with respect to the point, per experiment."""
    grad = jax.grad(lambda points, curve: jnp.sum(jaxdrum.curve_distance(points, curve)))
    return jax.jit(jax.vmap(grad))


@functools.cache
def _curves_program(fields, settings, models):
    def curves(feats, u, data):
        return model_curves(feats, experiment_inputs(fields, u, data), settings, models)

    return jax.jit(curves)


def bootstrap_data(cal, u: np.ndarray, out: dict, B: int, seed: int):
    """B resampled data sets (a ``ProblemData`` with a leading lane axis B) about the fit at u
    (``out``: the objective there): see the module docstring."""
    data = pack(cal)
    E, N = data.y.shape
    M = data.az_xy.shape[1]
    r = np.asarray(out["r"])
    m = mask(cal)
    lev = np.zeros(r.size)
    lev[m] = _leverages(np.asarray(out["J"])[m])
    r_ax = r[: E * N].reshape(E, N)
    h_ax = lev[: E * N].reshape(E, N)
    lanes = lanes_of(data, B)
    y, xy = lanes.y, lanes.az_xy
    rng = np.random.default_rng(seed)
    y_model = data.y + np.where(data.sqrt_w > 0, r_ax / np.where(data.sqrt_w > 0, data.sqrt_w, 1.0), 0.0)
    if M:
        r_az = r[E * N :].reshape(E, M)
        h_az = lev[E * N :].reshape(E, M)
        program = _curves_program(cal.parameters, cal.settings, cal.models)
        curves = np.asarray(program(jnp.asarray(out["features"]), jnp.asarray(u), data))
        normals = np.array(_normals_program()(jnp.asarray(data.az_xy), jnp.asarray(curves)))
        normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-300)
    for i, e in enumerate(cal.experiments):
        if e.profile is not None:
            n = e.profile.n
            pool = -r_ax[i, :n] / np.sqrt(np.maximum(1.0 - h_ax[i, :n], 1e-3))
            pool = pool - pool.mean()
            draws = pool[rng.integers(0, n, size=(B, n))]
            y[:, i, :n] = y_model[i, :n] + draws / data.sqrt_w[i, :n]
        if e.azimuthal is not None:
            n = e.azimuthal.n
            dist = r_az[i, :n] / data.az_sqrt_w[i, :n]  # signed distance (m) of the data from the fit
            pool = r_az[i, :n] / np.sqrt(np.maximum(1.0 - h_az[i, :n], 1e-3))
            pool = pool - pool.mean()
            draws = pool[rng.integers(0, n, size=(B, n))] / data.az_sqrt_w[i, :n]
            xy[:, i, :n, :] = data.az_xy[i, :n, :] + normals[i, :n, :] * (draws - dist)[..., None]
    return lanes._replace(y=y, az_xy=xy)


def percentiles(values: np.ndarray) -> dict:
    """Summary of an ensemble of values (one per fit): median, standard deviation and the 68 %
    and 95 % percentile intervals (order statistics, ``method="inverted_cdf"``, so an infinite
    value, Lambda of a refit that went flat, counts as the largest rather than being dropped;
    the standard deviation is then None). NaNs are left out; ``n`` is how many values were used."""
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    empty = {"median": None, "std": None, "p2.5": None, "p16": None, "p84": None, "p97.5": None}
    if v.size < 2:
        return {**empty, "n": int(v.size), "n_infinite": int(np.isinf(v).sum())}
    q = np.percentile(v, [2.5, 16, 50, 84, 97.5], method="inverted_cdf")

    def num(x):
        return float(x) if np.isfinite(x) else None

    finite = bool(np.all(np.isfinite(v)))
    return {
        "median": num(q[2]),
        "std": float(np.std(v, ddof=1)) if finite else None,
        "p2.5": num(q[0]),
        "p16": num(q[1]),
        "p84": num(q[3]),
        "p97.5": num(q[4]),
        "n": int(v.size),
        "n_infinite": int(np.isinf(v).sum()),
    }


def _withheld(why: str) -> dict:
    return {"median": None, "std": None, "p2.5": None, "p16": None, "p84": None, "p97.5": None, "withheld": why}


def bootstrap(
    cal, u: np.ndarray, out: dict, cluster=None, progress=None, identifiable=None, lambda_bounded: bool = False
) -> tuple[dict, list[str]]:
    """``[fit] bootstrap``: ``cal.bootstrap`` refits on resampled residuals about the fit at u
    (``out``: the objective there) as batched fits. Returns fit.json's ``bootstrap`` entry and
    warnings.

    The intervals use every refit that solves, converged or not (one that runs towards a bound of
    a parameter's range is evidence too; how many did is reported). A parameter that is not
    ``identifiable`` (the fit's diagnosis, (p,) bool) gets no interval: every refit starts at the
    fit and moves only along the directions the data determine, so its spread along a flat
    direction would be zero, not the truth; likewise the Lambdas when ``lambda_bounded``."""
    B = cal.bootstrap
    data = bootstrap_data(cal, u, out, B, cal.seed)
    lanes = fit_lanes(cal, np.repeat(np.asarray(u, np.float64)[None], B, axis=0), data, cluster, progress)
    return bootstrap_report(cal, lanes, identifiable, lambda_bounded)


def bootstrap_report(cal, lanes: dict, identifiable=None, lambda_bounded: bool = False) -> tuple[dict, list[str]]:
    """fit.json's ``bootstrap`` entry and the warnings, from the refits ``lanes`` (``fit_lanes``)."""
    B = len(lanes["u"])
    ok = lanes["ok"]
    converged = ok & lanes["converged"]
    ident = np.ones(len(cal.parameters), bool) if identifiable is None else np.asarray(identifiable, bool)
    vals = np.array([physical_numpy(cal.parameters, uk) for uk in lanes["u"]])
    lam = lanes["features"][:, :, _F["Lambda"]]
    warnings = []
    if converged.sum() < 0.9 * B:
        warnings.append(
            f"bootstrap: {int(converged.sum())} of {B} refits converged, {int((ok & ~converged).sum())} stopped "
            f"unconverged (a parameter running to a bound of its range, or the iteration limit) and "
            f"{int((~ok).sum())} failed to solve; the intervals use the {int(ok.sum())} that solve"
        )
    hidden = [f for f, i in zip(cal.parameters, ident) if not i]
    if hidden:
        warnings.append(
            f"bootstrap: no interval for {', '.join(hidden)}: not identifiable from these data (the refits start at "
            "the fit and move only along the directions the data determine)"
        )
    no_id = "not identifiable from these data"
    report = {
        "n": B,
        "converged": int(converged.sum()),
        "stopped_unconverged": int((ok & ~converged).sum()),
        "failed": int((~ok).sum()),
        "seed": cal.seed,
        "method": "residual bootstrap: leverage-modified, centred residuals resampled within each profile "
        "(Davison & Hinkley 1997, Algorithm 6.1); refits from the fitted parameters",
        "parameters": {
            f: percentiles(vals[ok, j]) if ident[j] else _withheld(no_id) for j, f in enumerate(cal.parameters)
        },
        "Lambda": {
            e.name: _withheld("Lambda is only bounded by these data") if lambda_bounded else percentiles(lam[ok, i])
            for i, e in enumerate(cal.experiments)
        },
    }
    return report, warnings
