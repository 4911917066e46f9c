"""Rajchenbach (1990)'s continuous-flow law: the flux grows as the square root of the excess angle.

Rajchenbach (1990), as the paper cites it for the continuous-flow regime of a rotating drum: the
flux through the flowing layer q = C (theta - theta_c)^(1/2), theta the surface angle and theta_c
the critical angle. This law is the one issue 11 quotes; the 1990 text itself was not available
to us (the project's search found no copy and no secondary text quoting its equation), hence the
exponent is a parameter. With the flux the solid-body rotation of the bed feeds into the layer
at distance r from the axis, omega (R^2 - r^2) / 2 per unit length (Zik et al. 1994), a *local*
law (an assumption of this model, not necessarily Rajchenbach's) gives

    (atan s - atan mu)^n = (1 - r^2 / R^2) / Lambda_R,   Lambda_R = 2 C / (omega R^2),

with s = dY/dx, theta_c = atan(mu) and the exponent n = ``flux_exponent`` (Rajchenbach's 1/2 by
default; a parameter so that a fit can test it). C = ``flux_coefficient`` (m^2/s) is the model's
material parameter; Lambda_R does not depend on eta.

The inverse is closed-form, s = tan(atan mu + c^(1/n)). The slope angle is largest at the
inflection point, where c <= 1 / Lambda_R; the law holds only while that angle stays below 90
degrees, (1 / Lambda_R)^(1/n) < pi/2 - atan(mu): where it would overturn (small Lambda_R),
validation says so (a scene is refused; an unvalidated lane is ``invalid_input``). The shooting
solve takes ds/dc = c^(1/n - 1) / (n cos^2 theta) as a function of c (``rate_from_c``), because
1 / F'(s) as a function of s is not Lipschitz at the shell (s = mu) for n < 1, while ds/dc is
smooth in the position (for n = 1/2, ds/dc = 2 c / cos^2 theta). n is restricted to (0, 1]:
above 1 the slope is not differentiable where the surface meets the shell. Where 1/n is not an
integer the curve's higher derivatives are singular at the shell (s - mu ~ c^(1/n)): fixed steps
converge below their order there and their error estimate is no bound, so such lanes are solved
by the adaptive tier (``smooth``).

Derivatives with respect to n: the n-derivative of the rate, -c^(1/n - 1) ln(c) / n^3 + ..., has a
logarithmic singularity at the shell (c ~ distance to the shell). Steps uniform in the lambda
variable integrate it only to second order in the step, and the adaptive steps, controlled on the
solution and not on its tangent, take large steps there where 1/n is an integer: d y_end / d n
was 3.3e-4 relative off the SciPy reference's derivative at Table I (n = 1/2) with the default
settings, 1.8e-5 with adaptive steps, while the central differences (whose lanes at
n = 1/2 (1 +- 1e-4) run on the adaptive tier) were right to 2e-8. The law therefore sets
``shell_grading``: the lambda segment is integrated in tau, lambda / lambda_B = 1 - (1 - tau)^3
(1 + 2 tau), so that c vanishes as (1 - tau)^3 and the singular term as (1 - tau)^5 ln(1 - tau)
per unit tau. Measured against the reference (``tests/test_models.py``): d (y_mid, y_end, V_disp)
/ d n within 1e-8 relative at n = 1/2 and 0.8 with the default settings (5e-8 with adaptive steps
at rtol 1e-10).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .base import AbstractFluxLaw

_TINY = 1e-300


def _rpow(c, a):
    """c^a for c >= 0, continued to c < 0 (the Runge-Kutta stages of the last step look just past
    the shell) by the real part of the principal power, |c|^a cos(pi a): the analytic
    continuation wherever a is an integer (c^2 and c for Rajchenbach's n = 1/2), continuous else."""
    m = jnp.exp(a * jnp.log(jnp.maximum(jnp.abs(c), _TINY)))
    return jnp.where(c >= 0, m, m * jnp.cos(jnp.pi * a))


def overturn_coefficient(speed, radius, friction, exponent):
    """Smallest flux coefficient C (m^2/s) at which the surface does not overturn: omega R^2 /
    (2 (pi/2 - atan mu)^n); speed omega (rad/s), radius R (m)."""
    return speed * radius**2 / (2.0 * (np.pi / 2 - np.arctan(friction)) ** exponent)


class Rajchenbach(AbstractFluxLaw):
    """Rajchenbach's law F(s) = (atan s - atan mu)^n, Lambda_R = 2 C / (omega R^2)."""

    name = "rajchenbach"
    parameters = ("flux_coefficient", "flux_exponent")
    stand_in = (0.5,)

    def lumped(self, inputs):
        return 2.0 * inputs.flux_coefficient / (inputs.speed * inputs.radius**2)

    def extra(self, inputs):
        return jnp.reshape(jnp.asarray(inputs.flux_exponent, jnp.result_type(float)), (1,))

    def flux(self, s, mu, k):
        return jnp.maximum(jnp.arctan(s) - jnp.arctan(mu), 0.0) ** k[0]

    rate_from_c = True
    shell_grading = True

    def slope(self, c, mu, k):
        return jnp.tan(jnp.arctan(mu) + _rpow(c, 1.0 / k[0]))

    def slope_rate(self, c, mu, k):
        n = k[0]
        return _rpow(c, 1.0 / n - 1.0) / (n * jnp.cos(jnp.arctan(mu) + _rpow(c, 1.0 / n)) ** 2)

    def smooth(self, mu, k):
        # s - mu grows as c^(1/n) from the shell: smooth where 1/n is an integer (n = 1/2, 1, 1/3 ...)
        m = 1.0 / k[0]
        return jnp.abs(m - jnp.round(m)) <= 1e-9 * m

    def valid(self, Lambda, mu, k):
        n = k[0]
        safe = jnp.where(Lambda > 0, Lambda, 1.0)
        return (Lambda > 0) & (mu >= 0) & (n > 0) & (n <= 1) & ((1.0 / safe) ** (1.0 / n) < jnp.pi / 2 - jnp.arctan(mu))

    def check(self, values):
        C = np.asarray(values["flux_coefficient"], float)
        need = overturn_coefficient(
            np.asarray(values["speed"], float),
            np.asarray(values["radius"], float),
            np.asarray(values["friction"], float),
            np.asarray(values["flux_exponent"], float),
        )
        C, need = np.broadcast_arrays(C, need)
        bad = np.flatnonzero(~(C > need))
        if bad.size:
            i = bad[0]
            where = "" if C.size == 1 else f" (case {i})"
            raise InputError(
                f"model.rajchenbach.flux_coefficient = {C.flat[i]:.6g} m^2/s{where}: the surface would overturn "
                f"(slope angle 90 degrees at the inflection point); it must exceed omega R^2 / (2 (pi/2 - atan mu)^n) "
                f"= {need.flat[i]:.6g} m^2/s for this speed, radius, friction and exponent"
            )
