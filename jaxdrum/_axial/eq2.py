"""The axial surface profile: Eq. [2] of the paper and the Chou & Lee (2009) Eq. [1] fit."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def azimuthal_area(radius, length):
    """A = 2 pi R L (m^2), the azimuthal surface area of the drum.

    The paper prints A = 2 omega R L; that is a typo (2 omega R L is not an area, and with it the
    displacement falls with speed, against the paper's own Figure 4).
    """
    return 2.0 * jnp.pi * radius * length


def axial_profile(z, y_mid, y_end, radius, length):
    """Eq. [2]: height y(z) (m) of the axial surface above the drum bottom at axial position z (m).

    y(z) = (y_mid + R) + (y_end - y_mid) / A (z - L/2)^2, A = 2 pi R L; y_mid, y_end in m from the axis.
    """
    return (y_mid + radius) + (y_end - y_mid) / azimuthal_area(radius, length) * (z - length / 2) ** 2


def V_disp(y_mid, y_end, radius, length):
    """Maximum vertical displacement of the axial surface (m): (y_end - y_mid) L / (8 pi R)."""
    return (y_end - y_mid) * (length / 2) ** 2 / azimuthal_area(radius, length)


def chou_lee(z, y_c, alpha_z, length):
    """Eq. [1], Chou & Lee (2009): y(z) = y_c + alpha_z / 2 (z - L/2)^2 (m; alpha_z in 1/m)."""
    return y_c + 0.5 * alpha_z * (z - length / 2) ** 2


def fit_chou_lee(z, y, length, weights=None):
    """Least-squares fit of Eq. [1] to heights y (m) at axial positions z (m) (Figure 3).

    Returns (y_c in m, alpha_z in 1/m). Linear in the two unknowns, so the normal equations are
    solved exactly; differentiable in z, y and length.
    """
    # NumPy for NumPy inputs (the figure of ``jaxdrum run``: no eager XLA operation to compile)
    xp = jnp if any(isinstance(v, jax.Array) for v in (z, y, length, weights)) else np
    w = xp.ones_like(y) if weights is None else weights
    basis = xp.stack([xp.ones_like(z), 0.5 * (z - length / 2) ** 2], axis=-1) * xp.sqrt(w)[:, None]
    coef = xp.linalg.solve(basis.T @ basis, basis.T @ (y * xp.sqrt(w)))
    return coef[0], coef[1]
