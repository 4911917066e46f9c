"""Zik et al. (1994)'s surface, the paper's Eq. [3]: Lambda (s - mu)(1 + s^2) = 1 - r^2 / R^2.

Zik, Levine, Lipson, Shtrikman & Stavans (1994), "Rotationally induced segregation of granular
materials", Phys. Rev. Lett. 73, 644. The flux through the flowing layer of a Bingham-like
granular fluid (viscosity eta, Mohr-Coulomb friction mu) is proportional to (s - mu)(1 + s^2), and
Lambda = 2 P0^3 / (3 eta omega rho_b^2 g^2 R^2) (Eq. [4], ``jaxdrum.Lambda``; bulk density
rho_b). F is increasing for mu < sqrt(3): the slope is then unique, and it comes in closed form
(``jaxdrum._solve.slope.slope_from_rhs``, Cardano's hyperbolic form). The default model.
"""

from __future__ import annotations

import numpy as np

from .._inputs.params import Lambda
from .._solve.slope import slope_from_rhs
from .base import AbstractFluxLaw

_MU_MAX = float(np.sqrt(3.0))


class Zik(AbstractFluxLaw):
    """Zik's law F(s) = (s - mu)(1 + s^2), Lambda from Eq. [4]; needs 0 <= mu < sqrt(3)."""

    name = "zik"

    def lumped(self, inputs):
        return Lambda(inputs)

    def flux(self, s, mu, k):
        return (s - mu) * (1.0 + s * s)

    def slope(self, c, mu, k):
        return slope_from_rhs(c, mu)

    def dflux(self, s, c, mu, k):
        return 3.0 * s * s - 2.0 * mu * s + 1.0  # > 0 for mu < sqrt(3)

    def valid(self, Lambda, mu, k):
        return (Lambda > 0) & (mu >= 0) & (mu < _MU_MAX)
