"""An exponential end-wall law in the form the paper describes for Dury et al. (1998).

Dury et al. (1998) found by DEM simulation that the end walls change the dynamic angle of repose
near them; the paper says they fitted the axial variation of the repose angle "to an exponential
function involving the bed repose angle at the axial midpoint and axial boundary wall, xi, and
drum length L", and sets its Eq. [2] against it. Neither their function nor their constants were
available to us (the project's search found no copy of the 1998 text), so this is one exponential
function of exactly those ingredients, symmetric about the midpoint and equal to theta_w at both
walls: "an end-wall law in Dury's form", not Dury's result:

    theta(z) = theta_m + (theta_w - theta_m) cosh((z - L/2) / xi) / cosh(L / (2 xi)),

theta_m = atan(mu) (the scene's friction), theta_w = ``wall_repose_angle`` (degrees) at the end
walls, xi = ``wall_decay_length`` (m). Each cross-section is solved with the azimuthal model at
mu(z) = tan theta(z) and the scene's fill, and the axial profile is the height of that section's
surface at the drum's centre line x = 0, above the drum bottom: y(z) = R + y_section(x = 0).
V_disp = y(0) - y(L/2) (negative where steeper sections lie lower on the centre line).

Cost: the height is a smooth function of w = cosh((z - L/2)/xi) / cosh(L/(2 xi)) in [0, 1], so
``n_sections`` cross-sections are solved at Chebyshev-Lobatto nodes in w (vmapped, one batch) and
y(z) is their barycentric interpolant (Berrut & Trefethen 2004), whatever the number of z points.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._azimuthal.public import azimuthal as solve_azimuthal  # the one place inputs become a surface
from .._errors import InputError
from .base import AbstractAxialModel


def wall_weight(z, length, xi):
    """w(z) = cosh((z - L/2)/xi) / cosh(L/(2 xi)) in (0, 1], evaluated without overflow."""
    a = jnp.abs(z - length / 2) / xi
    b = length / (2 * xi)
    return jnp.exp(a - b) * (1.0 + jnp.exp(-2.0 * a)) / (1.0 + jnp.exp(-2.0 * b))


def _barycentric(w, nodes, weights, values):
    diff = w[..., None] - nodes
    exact = diff == 0
    safe = jnp.where(exact, 1.0, diff)
    terms = weights / safe
    interp = jnp.sum(terms * values, -1) / jnp.sum(terms, -1)
    hit = jnp.sum(jnp.where(exact, values, 0.0), -1)
    return jnp.where(jnp.any(exact, -1), hit, interp)


class EndWall(AbstractAxialModel):
    """theta(z) = theta_m + (theta_w - theta_m) cosh((z - L/2)/xi) / cosh(L/(2 xi)); the profile is
    the centre-line height of the cross-sections solved at mu(z) = tan theta(z).

    Attributes:
        n_sections: cross-sections solved per case (Chebyshev-Lobatto nodes in w), static.
    """

    name = "end_wall"
    parameters = ("wall_repose_angle", "wall_decay_length")
    n_sections: int = eqx.field(static=True, default=9)

    def profile(self, z, inputs, azimuthal, settings, surf):
        m = self.n_sections
        j = np.arange(m)
        nodes = jnp.asarray(0.5 * (1.0 + np.cos(np.pi * j / (m - 1))))
        weights = jnp.asarray((-1.0) ** j * np.where((j == 0) | (j == m - 1), 0.5, 1.0))
        theta_m = jnp.arctan(inputs.friction)
        theta_w = jnp.deg2rad(inputs.wall_repose_angle)
        mus = jnp.tan(theta_m + (theta_w - theta_m) * nodes)
        R = inputs.radius

        def section(mu):
            x = inputs.replace(friction=mu)
            s = solve_azimuthal(x, settings, azimuthal)
            h = azimuthal.centre_height(s.scaled(1.0 / R), x, settings) * R + R
            return h, s.status

        heights, status = jax.vmap(section)(mus)
        L, xi = inputs.length, inputs.wall_decay_length
        ends = jnp.stack([jnp.zeros_like(L), L / 2])
        w = wall_weight(jnp.concatenate([jnp.reshape(z, (-1,)), ends]), L, xi)
        y = _barycentric(w, nodes, weights, heights)
        y_z, y0, yc = y[:-2].reshape(jnp.shape(z)), y[-2], y[-1]
        return y_z, y0 - yc, yc, jnp.max(status).astype(jnp.int32)  # the largest code of its sections, 0 if all ok

    def check(self, values, azimuthal):
        theta_w = np.asarray(values["wall_repose_angle"], float)
        bad = np.flatnonzero(~(theta_w < 60.0))
        if bad.size:
            raise InputError(
                f"model.end_wall.wall_repose_angle = {theta_w.flat[bad[0]]:.6g} degrees: must be below 60 degrees, so that "
                "the friction of every section, tan theta(z), stays in the friction range [0, sqrt(3))"
            )
        # the sections near the walls are solved at the wall's friction: the azimuthal model's own
        # cross-field checks (Rajchenbach's overturning) must hold there too
        wall = np.maximum(np.tan(np.deg2rad(theta_w)), np.asarray(values["friction"], float))
        try:
            azimuthal.check({**values, "friction": wall})
        except InputError as err:
            raise InputError(
                f"{err} (at the end walls, where the end_wall model's friction is tan(wall_repose_angle))"
            ) from None
