"""A differentiable sampled free surface, and the signed distance of points to it.

``surface_curve`` (in ``sample``) samples the cross-sectional surface for figures and stops the
gradient of the inflection distance ``d``. Fitting a measured cross-section needs the curve as a
differentiable function of the model's parameters: here ``differentiable_curve(d, Lambda, mu,
tier)`` samples the curve shot from ``d`` (the inflection distance of a surface solved by
``solve_surface``, whose ``custom_jvp`` gives d its implicit-function-theorem derivatives in
Lambda, mu and the fill) with the scheme of the fallback tier that solved it, and has its own
``custom_jvp``: the tangent is J (dt_d, dt_Lambda, dt_mu) with J = d(points)/d(d, Lambda, mu)
from one ``jacfwd`` of the sampling integration, a matrix product that JAX transposes, so
``jax.grad`` / ``jax.vjp`` work through it as through ``solve_surface``. Chaining the two gives
d(points)/d(Lambda, mu, fill) = J_d dd/dp + J_p.

Under ``vmap`` the tier differs per lane; tier 0 is sampled for every lane and tiers 1 and 2
(three times the steps; adaptive implicit) only inside loops that run when some lane needs them
(``tiers.gated``), so a batch without hard lanes never pays for them.

``curve_distance(points, curve)`` is the signed distance of points from the polyline through the
curve's samples: the distance to the nearest segment, positive on the left of the direction of
travel (toe -> shoulder: above the surface, outside the bed), negative inside the bed. Where the
nearest point of that segment lies inside it, the value is the cross product with the unit
tangent, smooth even on the curve; at an end point it is the Euclidean distance with that sign.
The polyline's own error (chord sag ~ kappa h^2 / 8 for curvature kappa and spacing h) is
measured against a dense curve in ``tests/fitting/test_fitting_azimuthal.py``.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .sample import sampled
from .schemes import primary, tier_schemes
from .settings import SolverSettings
from .tiers import gated


def _schemes(settings: SolverSettings, law):
    return tier_schemes(settings, law) if settings.fallback is not None else [primary(settings, law)]


def _by_tier(fn, tier, settings: SolverSettings, law, args):
    """fn(scheme, *args) with the scheme of ``tier`` (traced int): tier 0 always, tiers 1, 2 gated."""
    schemes = _schemes(settings, law)
    out = fn(schemes[0], *args)
    for k in range(1, len(schemes)):
        out = gated(tier == k, lambda c, k=k: (c[0], fn(schemes[k], *c[0])), (args, out))[1]
    return out


@functools.cache
def _curve_fn(n_points: int, settings: SolverSettings, law):
    def sample(scheme, d, Lam, mu, k):
        return sampled(d, Lam, mu, k, scheme, n_points)

    def jac(scheme, d, Lam, mu, k):
        q0 = jnp.concatenate([jnp.stack([d, Lam, mu]), k])
        return jax.jacfwd(lambda q: sampled(q[0], q[1], q[2], q[3:], scheme, n_points))(q0)

    @jax.custom_jvp
    def curve(d, Lam, mu, k, tier):
        return _by_tier(sample, tier, settings, law, (d, Lam, mu, k))

    @curve.defjvp
    def curve_jvp(primals, tangents):
        d, Lam, mu, k, tier = primals
        dd, dLam, dmu, dk, _ = tangents
        out = curve(d, Lam, mu, k, tier)
        J = _by_tier(jac, tier, settings, law, (d, Lam, mu, k))  # (n_points, 2, 3 + len(k))
        t = jnp.concatenate([jnp.stack([dd, dLam, dmu]), dk])
        return out, J @ t

    return curve


def differentiable_curve(
    d,
    Lambda,
    mu,
    tier,
    n_points: int,
    settings: SolverSettings,
    model,
    parameters=(),
):
    """The free surface shot from inflection distance ``d``, sampled from toe to shoulder.

    Args:
        d: signed inflection distance (units of R), ``solve_surface(...).inflection_distance``
            (keep its gradient: that is how the fill constraint enters the derivatives).
        Lambda: dimensionless Eq. [4] parameter (> 0); mu: friction (0 <= mu < sqrt(3)).
        tier: the fallback tier that solved the surface (``solve_surface(...).fallback``; a
            traced int is fine, e.g. under vmap).
        n_points: samples (static, odd: the inflection point and (n_points - 1) / 2 on each
            branch, the ends on the shell); spacing as ``surface_curve``'s (one third of each branch's
            points on the arc-length segment next to the inflection point, the rest in the
            variable rho + ell (theta_A - theta), which concentrates them where the tangent turns).
        settings: the solver settings the surface was solved with (static).
        model: the flux law (an ``AbstractFluxLaw``; required here, default ``Zik()`` in the public
            ``jaxdrum.differentiable_curve``), static.
        parameters: the law's extra parameters (``model.extra(inputs)``; empty for Zik's).

    Returns:
        (n_points, 2) points (x, y) in units of R, differentiable in d, Lambda, mu and the
        parameters (forward and reverse mode). Pure; composes with jit, vmap, grad.
    """
    if not (isinstance(n_points, int) and n_points >= 3 and n_points % 2 == 1):
        raise ValueError(
            f"n_points = {n_points!r} must be an odd integer >= 3 (the inflection point plus as many samples on each branch)"
        )
    law = model
    dtype = jnp.result_type(float)
    d = jnp.asarray(d, dtype)
    k = jnp.asarray(parameters, dtype).reshape(-1)
    tier = jnp.clip(jnp.asarray(tier, jnp.int32), 0, len(_schemes(settings, law)) - 1)
    return _curve_fn(int(n_points), settings, law)(d, jnp.asarray(Lambda, dtype), jnp.asarray(mu, dtype), k, tier)


def curve_distance(points, curve):
    """Signed distance of ``points`` (P, 2) from the polyline through ``curve`` (M, 2) (same units).

    Positive on the left of the curve's direction of travel (for a surface sampled toe ->
    shoulder: above the surface), negative on the right. Differentiable in both arguments almost
    everywhere (the nearest segment changes discretely; the distance itself is continuous).
    """
    points = jnp.asarray(points)
    curve = jnp.asarray(curve)
    a, b = curve[:-1], curve[1:]  # (S, 2)
    ab = b - a
    len2 = jnp.maximum(jnp.sum(ab * ab, axis=-1), 1e-300)  # (S,)
    ap = points[:, None, :] - a[None, :, :]  # (P, S, 2)
    t_raw = jnp.sum(ap * ab[None], axis=-1) / len2  # (P, S)
    t = jnp.clip(t_raw, 0.0, 1.0)
    gap = ap - t[..., None] * ab[None]
    dist2 = jnp.sum(gap * gap, axis=-1)
    k = jnp.argmin(jax.lax.stop_gradient(dist2), axis=1)  # nearest segment of each point
    take = lambda x: jnp.take_along_axis(x, k[:, None], axis=1)[:, 0]  # noqa: E731
    ab_k = ab[k]
    ap_k = jnp.take_along_axis(ap, k[:, None, None], axis=1)[:, 0]
    cross = ab_k[:, 0] * ap_k[:, 1] - ab_k[:, 1] * ap_k[:, 0]
    inside = (take(t_raw) > 0.0) & (take(t_raw) < 1.0)
    along = cross / jnp.sqrt(len2[k])
    euclid = jnp.sqrt(jnp.maximum(take(dist2), 1e-300))
    sign = jnp.where(cross >= 0.0, 1.0, -1.0)
    return jnp.where(inside, along, sign * euclid)
