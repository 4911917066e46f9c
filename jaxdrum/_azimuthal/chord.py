"""The flat surface: a straight chord at slope mu, the Lambda -> infinity limit of every flux law.

As Lambda grows, c = (1 - r^2) / Lambda -> 0 and F(s) = c gives s -> mu everywhere (F(mu) = 0):
the surface is the chord at angle atan(mu) that cuts off the fill fraction alpha. With d its
signed distance from the axis (d > 0 above-left, fill > 1/2), the segment below it has area
(arccos(-d) + d sqrt(1 - d^2)) R^2 (``chord_distance`` solves it for d); the point closest to the
axis is d (-sin theta, cos theta) and the ends are that point +- sqrt(1 - d^2) (cos theta,
sin theta). Closed form, exact, and differentiable (d by optimistix's implicit-function adjoint):
the baseline that every richer model must beat (``jaxdrum fit``'s model comparison tests it as
the nested limit of Zik's and Rajchenbach's laws).
"""

from __future__ import annotations

import jax.numpy as jnp

from .._solve import AzimuthalSurface, chord_distance
from .base import AbstractAzimuthalModel


def _chord_fill(d):
    return (jnp.arccos(-d) + d * jnp.sqrt(1.0 - d * d)) / jnp.pi


class Chord(AbstractAzimuthalModel):
    """The straight chord at slope mu (no lumped parameter: ``Lambda`` is reported as inf)."""

    name = "chord"

    def lumped(self, inputs):
        return jnp.full(jnp.shape(inputs.friction), jnp.inf)

    def solve(self, lumped, inputs, settings):
        dtype = jnp.result_type(float)
        mu, alpha = jnp.asarray(inputs.friction, dtype), jnp.asarray(inputs.fill, dtype)
        valid = ~jnp.isnan(lumped) & (mu >= 0) & (alpha > 0) & (alpha < 1) & jnp.isfinite(mu) & jnp.isfinite(alpha)
        mu, alpha = jnp.where(valid, mu, 0.5), jnp.where(valid, alpha, 0.5)
        d = chord_distance(alpha)
        theta = jnp.arctan(mu)
        cos, sin = jnp.cos(theta), jnp.sin(theta)
        h = jnp.sqrt(1.0 - d * d)
        x_mid, y_mid = -d * sin, d * cos
        fill = _chord_fill(d)
        nan = jnp.where(valid, 0.0, jnp.nan)
        zero = jnp.zeros((), jnp.int32)
        return AzimuthalSurface(
            x_mid=x_mid + nan,
            y_mid=y_mid + nan,
            x_end=x_mid + h * cos + nan,
            y_end=y_mid + h * sin + nan,
            x_start=x_mid - h * cos + nan,
            y_start=y_mid - h * sin + nan,
            fill=fill + nan,
            fill_residual=fill - alpha + nan,
            inflection_distance=d + nan,
            branch_lengths=jnp.stack([h, h]) + nan,
            newton_steps=zero,
            status=jnp.where(valid, 0, 2).astype(jnp.int32),
            fallback=zero,
            # the point shift the fill residual implies (dfill/dd = 2 sqrt(1 - d^2) / pi)
            error=jnp.abs(fill - alpha) * jnp.pi / (2.0 * jnp.maximum(h, 1e-300)) + nan,
        )

    def curve_at(self, d, inputs, tier, n_points, settings):
        d = jnp.asarray(d, jnp.result_type(float))
        theta = jnp.arctan(jnp.asarray(inputs.friction, d.dtype))
        h = jnp.sqrt(1.0 - d * d)
        t = jnp.linspace(-1.0, 1.0, n_points) * h
        x = -d * jnp.sin(theta) + t * jnp.cos(theta)
        y = d * jnp.cos(theta) + t * jnp.sin(theta)
        return jnp.stack([x, y], axis=-1)

    def centre_height(self, surf, inputs, settings):
        return surf.inflection_distance / jnp.cos(jnp.arctan(inputs.friction))
