"""The compiled least-squares objective: residuals of every experiment's profiles against the model.

The model is a pair of surface models (``jaxdrum.Models``; default Zik + Eq. [2]): the azimuthal model solves each
cross-section (``jaxdrum.azimuthal(..., model=)``, its lumped parameter ``lumped`` is the
feature Lambda, its ``curve_at`` samples the surface), the axial model gives the heights along
the axis: Eq. [2] from the features y_mid, y_end, R, L, any other through its ``profile``
(linearised in the parameters like the curves below, its derivatives by forward mode through
the solves).

An axial profile's residuals are the Eq. [2] heights minus the measured ones, over sigma. A
cross-section's (azimuthal profile's) residual of a point is its signed distance from the model's
free surface (positive above it, outside the bed), over sigma: the surface is sampled at
``CURVE_POINTS`` points by the azimuthal model's ``curve_at`` (for a flux law
``jaxdrum.differentiable_curve``, shot from the solved inflection distance d, so its
derivatives carry d's implicit-function-theorem derivatives from ``solve_surface``) and the
distance is to that polyline (``jaxdrum.curve_distance``). A layer profile's residual is the model's
layer quantity (``model_layer``: ``jaxdrum.layer_profile``'s h, u and 7/3 u at the measured
along-chord stations) minus the measured one, over sigma; its derivatives come by forward mode
through the layer's own solve. With ``CURVE_POINTS = 257`` the
polyline's error in the distance is 1.3e-7 to 8.5e-6 R for 0.02 <= Lambda <= 50 (against 4001
samples, for points within 0.02 R of the curve; 129 points: up to 3.3e-5 R, 513: up to 2.2e-6 R):
about 1 um in a 15 cm drum, small against the scatter of measured or DEM cross-sections. A
calibration without cross-sections samples no curve.

All experiments are evaluated together by ``jax.vmap`` over their ``Inputs`` inside one
``jax.jit``-compiled function, traced once per (fitted parameters, solver settings, number of
experiments, padded profile length). Profiles of different lengths are padded to a common length
(a multiple of 16, so that similar calibrations share the compiled code) with zero weight. The
data are arguments, not constants, so new data (another noise realisation, another calibration
of the same shape) reuse the compiled code.

One call returns the residual vector r (length E * N), its Jacobian J = dr/du (by reverse mode:
the shooting solve is differentiated once, by ``jax.vjp``, for the five features of each
experiment, then chained through the cheap Eq. [2]), the gradient of 0.5 |r|^2 (reverse mode,
what ``jax.grad`` computes), the features and their Jacobian (for standard errors of Lambda,
y_mid and y_end), and the solver status of each experiment.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum
from jaxdrum import Inputs, SolverSettings, speed_from_fraction

from .._problem.parameters import to_physical

#: Per-experiment features, in this order: y_mid (m), y_end (m), R (m), L (m), Lambda (-), the
#: inflection distance d (units of R), mu (-) and the solver tier (an integer, no derivative).
FEATURES = ("y_mid", "y_end", "radius", "length", "Lambda", "inflection_distance", "friction", "tier")
PAD = 16
#: Samples of the model curve for the cross-section residuals (odd; see the module docstring).
CURVE_POINTS = 257
#: The model's layer quantities a layer profile is compared with (``profiles.LAYER_FIELDS``): h (m) and
#: the depth-averaged u (m/s) from ``jaxdrum.layer_profile``, the surface velocity 7/3 u (m/s: the
#: surface value of the model's velocity profile u(zeta) ~ int_zeta^h z^(1/2) (h - z) dz, whose depth
#: average is 3/7 of it; jaxdrum/_azimuthal/layer.py step 3)
LAYER_QUANTITIES = ("h", "u_surface", "u_mean")
SURFACE_TO_MEAN = 7.0 / 3.0
#: Samples of the model's layer along the surface (odd), interpolated at the measured stations
LAYER_POINTS = 201


class ProblemData(NamedTuple):
    """The data of a calibration as float64 arrays (a pytree; E experiments, N padded points).

    Attributes:
        inputs: every input of each experiment at the starting guess, leaves of shape (E,).
        use_fraction: 1.0 where the experiment's speed is critical_speed_fraction * sqrt(g / R)
            (so it follows R and g if those are fitted), else 0.0; shape (E,).
        fraction: that critical-speed fraction (0 where unused); shape (E,).
        z: axial positions (m), shape (E, N); padding at L / 2.
        y: measured heights (m), shape (E, N); padding 0.
        sqrt_w: 1 / sigma (1/m), or 1 without sigma, and 0 on padding; shape (E, N).
        az_xy: cross-section points (x, y) (m, origin on the axis), shape (E, M, 2) (M = 0 when
            no experiment has a cross-section); padding on the axis.
        az_sqrt_w: their weights as ``sqrt_w``, shape (E, M).
        ly_xi: layer-profile stations' along-chord positions (m), shape (E, K) (K = 0 when no
            experiment has a layer profile); padding 0.
        ly_value: the measured layer values (m or m/s), shape (E, K); padding 0.
        ly_field: which model quantity each value is (``LAYER_QUANTITIES`` index; float), (E, K).
        ly_sqrt_w: 1 / sigma (0 on padding), shape (E, K).
    """

    inputs: Inputs
    use_fraction: jax.Array
    fraction: jax.Array
    z: jax.Array
    y: jax.Array
    sqrt_w: jax.Array
    az_xy: jax.Array
    az_sqrt_w: jax.Array
    ly_xi: jax.Array
    ly_value: jax.Array
    ly_field: jax.Array
    ly_sqrt_w: jax.Array


def padded_length(n: int) -> int:
    return max(PAD, -(-n // PAD) * PAD)


def _lengths(calibration) -> tuple[int, int, int]:
    """Padded lengths (N axial, M azimuthal, K layer; M = 0 without cross-sections, K = 0 without layers)."""
    exps = calibration.experiments
    N = padded_length(max((e.profile.n for e in exps if e.profile is not None), default=0))
    M = padded_length(max(e.azimuthal.n for e in exps if e.azimuthal is not None)) if calibration.has_azimuthal else 0
    has_layer = any(getattr(e, "layer", None) is not None for e in exps)
    K = padded_length(max(e.layer.n for e in exps if e.layer is not None)) if has_layer else 0
    return N, M, K


def pack(calibration) -> ProblemData:
    """The arrays of a ``Calibration`` (NumPy float64)."""
    exps = calibration.experiments
    E = len(exps)
    N, M, K = _lengths(calibration)
    z = np.zeros((E, N))
    y = np.zeros((E, N))
    sw = np.zeros((E, N))
    xy = np.zeros((E, M, 2))
    asw = np.zeros((E, M))
    lxi, lval, lfld, lsw = (np.zeros((E, K)) for _ in range(4))
    for i, e in enumerate(exps):
        z[i, :] = 0.5 * float(e.inputs.length)
        if e.profile is not None:
            n = e.profile.n
            z[i, :n] = e.profile.z
            y[i, :n] = e.profile.y
            sw[i, :n] = 1.0 if e.profile.sigma is None else 1.0 / e.profile.sigma
        if e.azimuthal is not None:
            m = e.azimuthal.n
            xy[i, :m, 0] = e.azimuthal.x
            xy[i, :m, 1] = e.azimuthal.y
            asw[i, :m] = 1.0 if e.azimuthal.sigma is None else 1.0 / e.azimuthal.sigma
        if e.layer is not None:
            k = e.layer.n
            lxi[i, :k] = e.layer.xi
            lval[i, :k] = e.layer.value
            lfld[i, :k] = [LAYER_QUANTITIES.index(e.layer.fields[j]) for j in e.layer.field]
            lsw[i, :k] = 1.0 / e.layer.sigma
    inputs = Inputs(**{f: np.array([float(getattr(e.inputs, f)) for e in exps]) for f in jaxdrum.INPUT_FIELDS})
    use = np.array([0.0 if e.critical_speed_fraction is None else 1.0 for e in exps])
    frac = np.array([0.0 if e.critical_speed_fraction is None else e.critical_speed_fraction for e in exps])
    return ProblemData(inputs, use, frac, z, y, sw, xy, asw, lxi, lval, lfld, lsw)


def mask(calibration) -> np.ndarray:
    """Boolean mask of the residual vector r (axial block (E, N), azimuthal block (E, M), then the
    layer block (E, K), flattened): which slots hold measured points."""
    N, M, K = _lengths(calibration)
    E = len(calibration.experiments)
    m = np.zeros((E, N), bool)
    a = np.zeros((E, M), bool)
    g = np.zeros((E, K), bool)
    for i, e in enumerate(calibration.experiments):
        if e.profile is not None:
            m[i, : e.profile.n] = True
        if e.azimuthal is not None:
            a[i, : e.azimuthal.n] = True
        if e.layer is not None:
            g[i, : e.layer.n] = True
    return np.concatenate([m.ravel(), a.ravel(), g.ravel()])


def experiment_inputs(fields: tuple[str, ...], u, data: ProblemData) -> Inputs:
    """Inputs of every experiment (leaves (E,)) at unconstrained parameters u (traceable)."""
    values = {f: to_physical(f, u[i]) for i, f in enumerate(fields)}
    E = data.use_fraction.shape[0]
    inp = data.inputs.replace(**{f: jnp.broadcast_to(v, (E,)) for f, v in values.items()})
    if "speed" not in fields:
        by_fraction = speed_from_fraction(data.fraction, inp.radius, inp.gravity)
        inp = inp.replace(speed=jnp.where(data.use_fraction > 0, by_fraction, inp.speed))
    return inp


#: The default pair (Zik + Eq. [2]).
DEFAULT_MODELS = jaxdrum.Models()


def _axial_from_features(models) -> bool:
    """True when the axial model is the default Eq. [2], whose heights follow from the features
    (y_mid, y_end, R, L) alone; any other axial model is evaluated through its own ``profile``."""
    return models.axial == DEFAULT_MODELS.axial


def _features(u, data: ProblemData, fields, settings, models=DEFAULT_MODELS):
    inp = experiment_inputs(fields, u, data)
    az = models.azimuthal

    def one(x):
        s = jaxdrum.azimuthal(x, settings, model=az)
        tier = jax.lax.stop_gradient(s.fallback.astype(x.radius.dtype))
        d = s.inflection_distance / x.radius
        return jnp.stack([s.y_mid, s.y_end, x.radius, x.length, az.lumped(x), d, x.friction, tier]), s.status

    return jax.vmap(one)(inp)


def axial_heights(u, data: ProblemData, fields, settings, models):
    """Heights (m above the drum bottom) of the axial model at every measured z, (E, N):
    ``models.axial.profile`` (for the default Eq. [2] the same numbers follow from the features).
    A section that fails to solve gives non-finite heights, which the optimiser rejects."""
    inp = experiment_inputs(fields, u, data)

    def one(x, z):
        s = jaxdrum.azimuthal(x, settings, model=models.azimuthal)
        y, _, _, status = models.axial.profile(z, x, models.azimuthal, settings, s)
        return jnp.where((s.status == 0) & (status == 0), y, jnp.nan)

    return jax.vmap(one)(inp, data.z)


def model_curves(feats, inputs: Inputs, settings: SolverSettings, models=DEFAULT_MODELS, n_points: int = CURVE_POINTS):
    """The model's free surface of each experiment, (E, n_points, 2) (m, origin on the axis),
    from the features (the inflection distance d, R and the tier) and the experiments' inputs
    (leaves (E,)): ``models.azimuthal.curve_at``, differentiable in both."""

    def one(f, x):
        tier = jnp.round(jax.lax.stop_gradient(f[7])).astype(jnp.int32)
        return f[2] * models.azimuthal.curve_at(f[5], x, tier, n_points, settings)

    return jax.vmap(one)(feats, inputs)


def azimuthal_distances(curves, data: ProblemData):
    """Signed distances (m) of the cross-section points from the model curves (E, n, 2) (m),
    (E, M); positive above the surface (outside the bed)."""
    return jax.vmap(jaxdrum.curve_distance)(data.az_xy, curves)


def model_layer(u, data: ProblemData, fields, settings, models):
    """The model's layer quantities at every measured layer station, (E, K): ``jaxdrum.layer_profile``
    of each experiment (``LAYER_POINTS`` samples toe to shoulder), its along-chord position
    xi = (P - the chord's midpoint) . (unit chord) (m, the chord joining the surface's ends on the
    shell, as ``jaxdrum.extract_flowing_layer`` measures it), each quantity (``LAYER_QUANTITIES``)
    interpolated linearly in xi at the measured stations (0 outside the surface, where h = 0).
    Differentiable in u through the solve; NaN where the layer's solve fails."""
    inp = experiment_inputs(fields, u, data)

    def one(x, xi, fld):
        lp = jaxdrum.layer_profile(x, settings, models.azimuthal, LAYER_POINTS)
        P = jnp.stack([lp["x"], lp["y"]], axis=-1)
        c = P[-1] - P[0]
        t = c / jnp.linalg.norm(c)
        xm = (P - 0.5 * (P[0] + P[-1])) @ t
        q = jnp.stack([lp["h"], SURFACE_TO_MEAN * lp["u"], lp["u"]])
        vals = jax.vmap(lambda fp: jnp.interp(xi, xm, fp, left=0.0, right=0.0))(q)  # (3, K)
        k = jnp.round(fld).astype(jnp.int32)
        pred = jnp.take_along_axis(vals, k[None, :], axis=0)[0]
        return jnp.where(lp["status"] == 0, pred, jnp.nan)

    return jax.vmap(one)(inp, data.ly_xi, data.ly_field)


def _residuals(feats, data: ProblemData, heights=None, curves=None, layer=None):
    """Weighted residuals: axial block (E*N) from ``heights`` (m; default: Eq. [2] of the
    features), then the cross-section block (E*M) from ``curves`` (m) where there are any, then
    the layer block (E*K) from ``layer`` (``model_layer``) where there are layer profiles."""
    if heights is None:
        y_mid, y_end, R, L = (feats[:, i : i + 1] for i in range(4))
        heights = jaxdrum.axial_profile(data.z, y_mid, y_end, R, L)
    parts = [(data.sqrt_w * (heights - data.y)).ravel()]
    if data.az_xy.shape[1] != 0:
        parts.append((data.az_sqrt_w * azimuthal_distances(curves, data)).ravel())
    if data.ly_xi.shape[1] != 0:
        parts.append((data.ly_sqrt_w * (layer - data.ly_value)).ravel())
    return parts[0] if len(parts) == 1 else jnp.concatenate(parts)


def _residual_fn(u0, feats0, data: ProblemData, fields, settings: SolverSettings, models):
    """(f, du) -> residuals, with everything that is not a cheap function of the features f
    linearised at (feats0, u0): the model curves (in f and in
    du = u - u0, through the experiments' inputs) and the heights of a non-default axial model
    (in du). Their values and first derivatives are exact there, and they are traced and computed
    once, not once for r, once for dr/dfeat and once for the gradient. Returns (fn, direct):
    ``direct`` is False when u enters only through the features (the default axial model without
    cross-sections)."""
    lin_h = lin_c = lin_l = None
    zero = jnp.zeros_like(u0)
    if not _axial_from_features(models):
        h0, lin_h = jax.linearize(lambda du: axial_heights(u0 + du, data, fields, settings, models), zero)
    if data.az_xy.shape[1] != 0:

        def curves(f, du):
            return model_curves(f, experiment_inputs(fields, u0 + du, data), settings, models)

        c0, lin_c = jax.linearize(curves, feats0, zero)
    if data.ly_xi.shape[1] != 0:
        l0, lin_l = jax.linearize(lambda du: model_layer(u0 + du, data, fields, settings, models), zero)
    if lin_h is None and lin_c is None and lin_l is None:
        return (lambda f, du: _residuals(f, data)), False

    def fn(f, du):
        heights = None if lin_h is None else h0 + lin_h(du)
        cur = None if lin_c is None else c0 + lin_c(f - feats0, du)
        lay = None if lin_l is None else l0 + lin_l(du)
        return _residuals(f, data, heights, cur, lay)

    return fn, True


def evaluate(u, data: ProblemData, fields, settings, models=DEFAULT_MODELS):
    """The objective at unconstrained parameters u (uncompiled; ``compiled_objective`` jits it,
    the ensembles vmap it): the dict ``compiled_objective`` documents."""
    feats, pullback, status = jax.vjp(lambda uu: _features(uu, data, fields, settings, models), u, has_aux=True)
    n_feat = feats.size
    (J_feat,) = jax.vmap(pullback)(jnp.eye(n_feat, dtype=feats.dtype).reshape((n_feat,) + feats.shape))
    residuals, direct = _residual_fn(u, feats, data, fields, settings, models)
    zero = jnp.zeros_like(u)
    r = residuals(feats, zero)
    dr_dfeat = jax.jacfwd(residuals)(feats, zero).reshape(r.size, n_feat)
    J = dr_dfeat @ J_feat
    half = lambda f, du: 0.5 * jnp.sum(residuals(f, du) ** 2)  # noqa: E731
    (grad,) = pullback(jax.grad(half)(feats, zero))
    if direct:  # u enters the curves / heights directly too (through the inputs)
        J = J + jax.jacfwd(residuals, argnums=1)(feats, zero)
        grad = grad + jax.grad(half, argnums=1)(feats, zero)
    return {"r": r, "J": J, "grad": grad, "features": feats, "J_features": J_feat, "status": status}


def _build_objective(fields: tuple[str, ...], settings: SolverSettings = SolverSettings(), models=DEFAULT_MODELS):
    return jax.jit(functools.partial(evaluate, fields=fields, settings=settings, models=models))


_objective_cache = functools.cache(_build_objective)


def compiled_objective(fields: tuple[str, ...], settings: SolverSettings = SolverSettings(), models=DEFAULT_MODELS):
    """``evaluate(u, data) -> dict`` for these fitted fields and surface models
    (``jaxdrum.Models``, default Zik + Eq. [2]): jit(vmap over experiments), cached (one
    compiled function per (fields, settings, models), however the arguments are passed;
    ``compiled_objective.__wrapped__`` builds an uncached one).

    Returns r (E*N + E*M + E*K,), J (E*N + E*M + E*K, p), grad (p,) of 0.5 |r|^2, features (E, 8)
    (``FEATURES``; Lambda is the azimuthal model's lumped parameter), J_features (E*8, p) and
    status (E,) (0: ok). u is unconstrained (see ``_problem.parameters``).
    """
    return _objective_cache(tuple(fields), settings, models)


compiled_objective.__wrapped__ = _build_objective


def compiled_loss(fields: tuple[str, ...], settings: SolverSettings = SolverSettings(), models=DEFAULT_MODELS):
    """``loss(U, data) -> (K,)``: 0.5 |r|^2 at K parameter vectors U (K, p), vmapped (for maps of
    the loss landscape, e.g. the eta-omega valley); NaN where a solve fails."""
    return _loss_cache(tuple(fields), settings, models)


@functools.cache
def _loss_cache(fields, settings, models):
    def loss(u, data):
        feats, status = _features(u, data, fields, settings, models)
        heights = None
        if not _axial_from_features(models):
            heights = axial_heights(u, data, fields, settings, models)
        curves = None
        if data.az_xy.shape[1] != 0:
            curves = model_curves(feats, experiment_inputs(fields, u, data), settings, models)
        layer = model_layer(u, data, fields, settings, models) if data.ly_xi.shape[1] != 0 else None
        r = _residuals(feats, data, heights, curves, layer)
        return jnp.where(jnp.all(status == 0), 0.5 * jnp.sum(r * r), jnp.nan)

    return jax.jit(jax.vmap(loss, in_axes=(0, None)))
