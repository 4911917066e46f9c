"""The vector fields of the shooting solve (dimensionless, lengths in units of the drum radius R).

The surface is shot from its inflection point, the point closest to the drum axis, forward to the
shoulder and backward to the toe; both branches are integrated together, each over two segments:

1. **arc length** sigma over a fixed fraction (``arc_fraction``) of the half chord
   sqrt(1 - d^2): smooth through the inflection point, where the curvature vanishes;
2. **lambda = rho + ell * (theta_A - theta)**, with rho = sqrt(r^2 - d^2) and theta the tangent
   angle. rho and theta are both monotone along a branch (the slope of Eq. [3] depends on the
   distance r to the axis only, and r grows away from the inflection point), and both reach a
   known value on the shell (rho = sqrt(1 - d^2), theta = atan(mu)), so the branch ends on the
   shell at a *known* lambda: no branch length is unknown, there are no events, and every lane
   of a vmapped batch takes the same steps. rho spreads the steps along a nearly straight surface,
   ell * theta puts them where the tangent turns (the thin layer near the shell at small Lambda).
   lambda alone, from the inflection point, would lose orders of accuracy there (rho is not a
   smooth function of the state where the curve is tangent to the circle r = |d|). A law with
   ``shell_grading`` (Rajchenbach's) integrates this segment in tau, lambda / lambda_B =
   1 - (1 - tau)^3 (1 + 2 tau), so that the steps close in on the shell, where c ~ (1 - tau)^3:
   its parameter derivatives have a c^(1/n) ln c singularity there.

The state of each branch is (x, y, s, A): position, slope s = dY/dx and Green's area integral
A = int (x dy - y dx). Carrying s as a state replaces the closed-form root of the law
(``slope.slope_from_rhs`` for Zik's) by a rational right-hand side, ds/dsigma = -2 (P . T) /
(Lambda F'(s)), obtained by differentiating F(s) = (1 - r^2) / Lambda along the curve; the law is
an exact invariant of these equations, so s stays on it to the integration error.
"""

from __future__ import annotations

import diffrax as dfx
import jax.numpy as jnp
import numpy as np

_SIGN = np.array([1.0, -1.0])  # forward (to the shoulder), backward (to the toe)


def _rates(S, law, Lam, mu, k):
    """Direction of travel, radial speed P.T and ds/dsigma of both branches, S of shape (2, 4).

    Differentiating the flux law F(s) = (1 - r^2) / Lambda along the curve gives
    F'(s) ds/dsigma = -2 (P . T) / Lambda; ``law.dflux`` is F'(s) (> 0: F is increasing), given
    the slope s and c = (1 - r^2) / Lambda at the point (Zik's is 3 s^2 - 2 mu s + 1)."""
    x, y, s = S[:, 0], S[:, 1], S[:, 2]
    c2 = 1.0 / (1.0 + s * s)
    c = jnp.sqrt(c2)
    cos, sin = _SIGN * c, _SIGN * (s * c)
    pt = x * cos + y * sin  # > 0: r grows along both branches
    if law.rate_from_c:  # the law gives ds/dc = 1 / F'(s) as a function of c (smooth where F' is not)
        rate = law.slope_rate((1.0 - x * x - y * y) / Lam, mu, k)
        ds = -2.0 * pt * rate / Lam
        dtheta = 2.0 * pt * c2 * rate / Lam  # |d theta / d sigma|
    else:
        q = law.dflux(s, (1.0 - x * x - y * y) / Lam, mu, k)
        ds = -2.0 * pt / (Lam * q)
        dtheta = 2.0 * pt * c2 / (Lam * q)
    return x, y, cos, sin, pt, c2, dtheta, ds


def _stack(x, y, cos, sin, ds, speed):
    dx, dy = cos * speed, sin * speed
    return jnp.stack([dx, dy, ds * speed, x * dy - y * dx], axis=1)


def _field_arc(t, S, args):
    """Segment 1: d/dt over t in [0, 1], sigma = t * sigma_A."""
    law, Lam, mu, k, sigma_A = args
    x, y, cos, sin, pt, c2, dtheta, ds = _rates(S, law, Lam, mu, k)
    return _stack(x, y, cos, sin, ds, sigma_A)


def _field_lambda(t, S, args):
    """Segment 2: d/dt over t in [0, 1], lambda = t * lambda_B; d lambda/d sigma = P.T/rho + ell |kappa|."""
    law, Lam, mu, k, d2, lam_B, ell = args
    x, y, cos, sin, pt, c2, dtheta, ds = _rates(S, law, Lam, mu, k)
    rho = jnp.sqrt(jnp.maximum(x * x + y * y - d2, 1e-300))
    dlam = pt / rho + ell * dtheta
    speed = lam_B / dlam
    if law.shell_grading:  # t is the graded variable tau: lambda / lambda_B = 1 - u^3 (3 - 2u), u = 1 - tau
        u = 1.0 - t
        speed = speed * (u * u * (9.0 - 8.0 * u))
    return _stack(x, y, cos, sin, ds, speed)


def graded_ts(ts):
    """The graded variable tau (``AbstractFluxLaw.shell_grading``) at which lambda / lambda_B = ts
    (numpy, static): Newton on 1 - ts = u^3 (3 - 2u), u = 1 - tau."""
    v = 1.0 - np.asarray(ts, float)
    u = np.clip(v, 0.0, 1.0) ** (1.0 / 3.0)
    for _ in range(60):
        f = u**3 * (3.0 - 2.0 * u) - v
        u = np.clip(u - f / np.maximum(9.0 * u * u - 8.0 * u**3, 1e-300), 0.0, 1.0)
    return 1.0 - u


class LaneIsolatedTerm(dfx.ODETerm):
    """An ODETerm that switches off diffrax's first-same-as-last (FSAL) reuse, for adaptive solves.

    Under vmap diffrax re-evaluates the first stage of *every* lane while *any* lane is still on
    its first step (``unvmap_any(first_step | made_jump)`` in ``AbstractRungeKutta.step``); with
    adaptive steps a lane whose first step was rejected is out of step with the others, and the
    re-evaluated stage differs from the reused one in the last bits, so a lane's result moved by
    ~1e-16 R with its neighbours (Kvaerno5 on the stress grid). Declaring the vector
    field "expensive" makes diffrax skip FSAL (one more evaluation per step), and lanes stay
    bit-identical whatever their neighbours. Fixed-step solves keep FSAL: their lanes step in sync.
    """

    def is_vf_expensive(self, t0, t1, y, args) -> bool:
        return True


TERM_ARC = dfx.ODETerm(_field_arc)


TERM_LAMBDA = dfx.ODETerm(_field_lambda)


TERM_ARC_ISOLATED = LaneIsolatedTerm(_field_arc)


TERM_LAMBDA_ISOLATED = LaneIsolatedTerm(_field_lambda)
