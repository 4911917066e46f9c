"""The paper's axial model, Eq. [2]: a parabola from the shoulder height at the end walls to the
inflection-point height at the midpoint (``eq2``)."""

from __future__ import annotations

import jax.numpy as jnp

from .base import AbstractAxialModel
from .eq2 import V_disp, axial_profile


class Parabola(AbstractAxialModel):
    """Eq. [2]: y(z) = (y_mid + R) + (y_end - y_mid) / A (z - L/2)^2, A = 2 pi R L;
    V_disp = (y_end - y_mid) L / (8 pi R). The default."""

    name = "parabola"

    def profile(self, z, inputs, azimuthal, settings, surf):
        R, L = inputs.radius, inputs.length
        y = axial_profile(z, surf.y_mid, surf.y_end, R, L)
        return y, V_disp(surf.y_mid, surf.y_end, R, L), surf.y_mid + R, jnp.zeros((), jnp.int32)
