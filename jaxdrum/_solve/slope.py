"""The slope of the Zik et al. (1994) free surface, Eq. [3], as a closed-form function of position.

Eq. [3] (dimensionless, lengths in units of R):  Lambda (s - mu)(1 + s^2) = 1 - x^2 - y^2,
with s = dY/dx. For 0 <= mu < sqrt(3) the left side is strictly increasing in s, so the cubic
s^3 - mu s^2 + s - (mu + c) = 0, c = (1 - x^2 - y^2) / Lambda, has exactly one real root. We take
it from the hyperbolic form of Cardano's formula for a depressed cubic t^3 + p t + q = 0 with
p > 0, t = -2 sqrt(p/3) sinh(asinh(3q/(2p) sqrt(3/p)) / 3), s = t + mu/3. It is smooth,
branch-free and exact in float64 for every c (including c < 0 outside the drum, where Newton
iterates may wander), so it composes with jit, vmap, jvp and grad. The measured alternative,
a bracketed root find per right-hand-side evaluation, costs 5-10x more (see benchmarks/).
"""

from __future__ import annotations

import jax.numpy as jnp


def slope_from_rhs(c, mu):
    """Real root s of (s - mu)(1 + s^2) = c (dimensionless). Requires 0 <= mu < sqrt(3)."""
    p = 1.0 - mu * mu / 3.0
    q = -2.0 * mu**3 / 27.0 - 2.0 * mu / 3.0 - c
    t = -2.0 * jnp.sqrt(p / 3.0) * jnp.sinh(jnp.arcsinh(1.5 * q / p * jnp.sqrt(3.0 / p)) / 3.0)
    return t + mu / 3.0


def surface_slope(x, y, Lambda, mu):
    """Slope dY/dx of the free surface through the point (x, y) (units of R), Eq. [3]."""
    return slope_from_rhs((1.0 - x * x - y * y) / Lambda, mu)


def tangent_and_curvature(x, y, Lambda, mu):
    """Unit tangent (cos theta, sin theta) and signed curvature d theta / d sigma (1/R) at (x, y).

    Differentiating Eq. [3] along arc length sigma gives
    kappa = -2 (P . T) cos^4(theta) / (Lambda (3 sin^2 - 2 mu sin cos + cos^2)),
    whose denominator is a positive-definite quadratic form for mu < sqrt(3).
    """
    s = surface_slope(x, y, Lambda, mu)
    cos = 1.0 / jnp.sqrt(1.0 + s * s)
    sin = s * cos
    radial = x * cos + y * sin
    form = 3.0 * sin * sin - 2.0 * mu * sin * cos + cos * cos
    kappa = -2.0 * radial * cos**4 / (Lambda * form)
    return cos, sin, kappa
