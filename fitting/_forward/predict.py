"""The forward model at a calibration's points: axial heights, cross-sections and predictions.

``model_heights`` and ``model_cross_sections`` solve cases given as ``Inputs``; ``predict``
evaluates a calibration's axial model at its measured points through the fit's own compiled
objective. ``axial_profile_fn`` and ``curve_at`` are the compiled pieces the figures and bands
reuse.
"""

from __future__ import annotations

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum
from jaxdrum import Inputs, SolverSettings

from .._least_squares.objective import FEATURES, compiled_objective, pack
from .._problem.calibration import Calibration
from .._problem.parameters import canonical_parameter, to_unconstrained


def model_heights(
    inputs: list[Inputs], z: list[np.ndarray], settings: SolverSettings = SolverSettings(), models=None
) -> list[np.ndarray]:
    """Axial-model heights y(z) above the drum bottom (m) of each case (``Inputs`` of scalars, SI
    units) at its axial positions z (m), for the surface models ``models`` (``jaxdrum.Models``,
    default Zik + Eq. [2]): Eq. [2] from one vmapped compiled solve
    (``jaxdrum.compiled_simulator``), another axial model through its ``profile``."""
    models = jaxdrum.Models() if models is None else models
    if models.axial != jaxdrum.Models().axial:
        return [
            np.asarray(axial_profile_fn(models, settings)(x.as_arrays(), np.asarray(zi, float)))
            for x, zi in zip(inputs, z)
        ]
    az = _solved(inputs, settings, models, "model_heights")
    return [
        np.asarray(
            jaxdrum.axial_profile(
                np.asarray(zi, float), az["y_mid"][i], az["y_end"][i], float(x.radius), float(x.length)
            )
        )
        for i, (x, zi) in enumerate(zip(inputs, z))
    ]


@functools.cache
def axial_profile_fn(models, settings):
    """jit(x, z -> the heights of ``models.axial.profile(z, x, ...)``) (m above the drum bottom;
    NaN where a section fails to solve)."""

    def fn(x, z):
        s = jaxdrum.azimuthal(x, settings, model=models.azimuthal)
        y, _, _, status = models.axial.profile(z, x, models.azimuthal, settings, s)
        return jnp.where((s.status == 0) & (status == 0), y, jnp.nan)

    return jax.jit(fn)


def predict(calibration: Calibration, values: dict[str, float] | None = None) -> list[np.ndarray]:
    """Axial-model heights (m) at every experiment's measured z, at ``values`` of the fitted
    parameters (field names or aliases; default: the starting guesses), for the calibration's
    models, using the fit's own compiled objective (the residuals plus the data: exact for any
    axial model; None for an experiment without an axial profile)."""
    cal = calibration
    v = dict(zip(cal.parameters, cal.start))
    for k, x in (values or {}).items():
        v[canonical_parameter(k)] = float(x)
    u = np.array([to_unconstrained(f, v[f]) for f in cal.parameters])
    data = pack(cal)
    out = jax.device_get(compiled_objective(cal.parameters, cal.settings, cal.models)(u, data))
    if np.any(out["status"] != 0):
        raise ValueError("predict: the surface solve failed")
    feats = np.asarray(out["features"])
    i = {n: k for k, n in enumerate(FEATURES)}
    if cal.models.axial != jaxdrum.Models().axial:
        E, N = data.z.shape
        r = np.asarray(out["r"])[: E * N].reshape(E, N)
        return [
            None
            if e.profile is None
            else r[j, : e.profile.n] / data.sqrt_w[j, : e.profile.n] + data.y[j, : e.profile.n]
            for j, e in enumerate(cal.experiments)
        ]
    return [
        None
        if e.profile is None
        else np.asarray(
            jaxdrum.axial_profile(
                e.profile.z, feats[j, i["y_mid"]], feats[j, i["y_end"]], feats[j, i["radius"]], feats[j, i["length"]]
            )
        )
        for j, e in enumerate(cal.experiments)
    ]


def model_cross_sections(
    inputs: list[Inputs], settings: SolverSettings = SolverSettings(), n_dense: int = 4001, models=None
) -> list[np.ndarray]:
    """The model's free surface of each case (``Inputs`` of scalars, SI units), densely sampled
    from toe to shoulder: (n_dense, 2) points (x, y) in metres, origin on the drum axis, from one
    vmapped compiled solve and the azimuthal model's ``curve_at`` with the tier that solved each
    case (``models``: a ``jaxdrum.Models``, default Zik + Eq. [2])."""
    models = jaxdrum.Models() if models is None else models
    az = _solved(inputs, settings, models, "model_cross_sections")
    curves = []
    for i, x in enumerate(inputs):
        R = float(x.radius)
        # the inflection point is d (-sin theta, cos theta) with |theta| < pi / 2: d has the sign of y_mid
        d = math.copysign(math.hypot(float(az["x_mid"][i]), float(az["y_mid"][i])), float(az["y_mid"][i])) / R
        c = curve_at(models.azimuthal, n_dense, settings)(d, x.as_arrays(), int(az["solver_tier"][i]))
        curves.append(R * np.asarray(c))
    return curves


@functools.cache
def curve_at(model, n_points: int, settings: SolverSettings):
    """jit((d, inputs, tier) -> model.curve_at(d, inputs, tier, n_points, settings)): the sampled
    free surface (n_points, 2) in units of R of a solved case (d in units of R, tier an int)."""
    return jax.jit(lambda d, x, tier: model.curve_at(d, x, tier, n_points, settings))


def _solved(inputs, settings, models, who: str) -> dict:
    """The ``azimuthal`` outputs of the cases ``inputs`` (``Inputs`` of scalars) from one vmapped
    compiled solve; ``ValueError`` naming ``who`` and the failed cases if any did not solve."""
    batch = Inputs(**{f: np.array([float(getattr(x, f)) for x in inputs]) for f in jaxdrum.INPUT_FIELDS})
    sim = jaxdrum.compiled_simulator(("azimuthal",), (), settings, 101, True, models=models)
    out = jax.device_get(sim(batch))
    if np.any(out["status"] != 0):
        raise ValueError(f"{who}: the surface solve failed for cases {np.flatnonzero(out['status'] != 0).tolist()}")
    return out["azimuthal"]
