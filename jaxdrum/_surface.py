"""The azimuthal (cross-sectional) free surface: a jit-compiled shooting solve of Eq. [3].

Formulation (dimensionless, lengths in units of the drum radius R)
-----------------------------------------------------------------
The surface is shot from its inflection point, the point closest to the drum axis. Its one
shooting unknown is the signed distance ``d`` of that point from the axis (d > 0: above-left of
the axis, fill > 1/2). There the radius vector is normal to the surface, so the point and its
tangent angle follow from ``d`` alone. From it two branches are integrated with diffrax, forward
to the shoulder (``end``) and backward to the toe (``start``), in a generalised arc length
xi, d sigma / d xi = 1 / sqrt(1 + (ell kappa)^2), rescaled to [0, 1] by each branch's length
S_+ and S_-. Generalised arc length puts steps where the tangent turns: a nearly vertical
middle (small Lambda) and a thin turning layer near the shell both stay resolved with a fixed
number of steps, and a flat surface (large Lambda) reduces to plain arc length.

The three unknowns u = (d, S_+, S_-) satisfy three conditions: both branches end on the shell
(x^2 + y^2 = 1) and the bed area (circular arc plus Green's line integral along the curve, an
extra ODE state) equals the fill fraction alpha. optimistix Newton solves this 3x3 system from
the straight-chord initial guess. No terminal events and a fixed step count mean every lane of a
vmapped batch takes the same steps.

Derivatives
-----------
The solve is wrapped in a ``jax.custom_jvp`` built on the implicit function theorem: with
H(u, p) = (F(u, p), G(u, p)), F the three conditions and G the features, the rule
materialises dH/du and dH/dp by forward mode through diffrax (``ForwardMode`` adjoint) at the
solution and returns du = -(F_u^-1 F_p) dp, dG = G_u du + G_p dp. Its tangent part is a
matrix product, so JAX transposes it and reverse mode (``jax.grad``) works too.
"""

from __future__ import annotations

import functools
from typing import Literal

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from ._slope import surface_slope, tangent_and_curvature

_SOLVERS = {
    "euler": dfx.Euler,
    "heun": dfx.Heun,
    "midpoint": dfx.Midpoint,
    "ralston": dfx.Ralston,
    "bosh3": dfx.Bosh3,
    "tsit5": dfx.Tsit5,
    "dopri5": dfx.Dopri5,
    "dopri8": dfx.Dopri8,
}

#: Status codes of a solve (``AzimuthalSurface.status``).
STATUS_OK = 0
STATUS_NOT_CONVERGED = 1
STATUS_INVALID_INPUT = 2
STATUS_NON_FINITE = 3
STATUS_NAMES = {
    STATUS_OK: "ok",
    STATUS_NOT_CONVERGED: "not_converged",
    STATUS_INVALID_INPUT: "invalid_input",
    STATUS_NON_FINITE: "non_finite",
}

_MU_MAX = float(np.sqrt(3.0))


class SolverSettings(eqx.Module):
    """Numerical settings of the shooting solve (all static: each distinct value compiles once).

    Attributes:
        solver: diffrax Runge-Kutta scheme, one of ``euler, heun, midpoint, ralston, bosh3,
            tsit5, dopri5, dopri8``.
        n_steps: fixed steps per branch (ConstantStepSize); ``None`` selects adaptive stepping.
        rtol, atol: tolerances of the PID controller when ``n_steps`` is None (dimensionless).
        newton_rtol, newton_atol: optimistix Newton tolerances on the shooting unknowns and the
            three conditions (dimensionless; the fill residual ends far below 1e-12).
        max_newton: Newton iteration cap; lanes that hit it report ``not_converged``.
        ell: length scale of the generalised arc length (units of R); 0 gives plain arc length.
    """

    solver: str = eqx.field(static=True, default="dopri8")
    n_steps: int | None = eqx.field(static=True, default=48)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    newton_rtol: float = eqx.field(static=True, default=1e-12)
    newton_atol: float = eqx.field(static=True, default=1e-13)
    max_newton: int = eqx.field(static=True, default=40)
    ell: float = eqx.field(static=True, default=1.0)

    def __check_init__(self):
        if self.solver not in _SOLVERS:
            raise ValueError(f"solver = {self.solver!r} is not known: use one of {sorted(_SOLVERS)}")
        if self.n_steps is not None and not (isinstance(self.n_steps, int) and self.n_steps >= 1):
            raise ValueError(f"n_steps = {self.n_steps!r} must be a positive integer or None (adaptive)")
        for name in ("rtol", "atol", "newton_rtol", "newton_atol"):
            if not (0.0 < getattr(self, name) < 1.0):
                raise ValueError(f"{name} = {getattr(self, name)!r} must be in (0, 1)")
        if self.max_newton < 1:
            raise ValueError(f"max_newton = {self.max_newton!r} must be >= 1")
        if self.ell < 0:
            raise ValueError(f"ell = {self.ell!r} must be >= 0")


class AzimuthalSurface(eqx.Module):
    """Features of the cross-sectional free surface (metres when returned by ``azimuthal_surface``).

    Attributes:
        x_mid, y_mid: inflection point, the point of the surface closest to the axis.
        x_end, y_end: shoulder, where the surface leaves the shell (upper right).
        x_start, y_start: toe, where the surface enters the shell (lower left).
        fill: fill fraction of the solved surface (dimensionless; equals the input to ~1e-14).
        inflection_distance: signed distance of the inflection point from the axis.
        branch_lengths: generalised arc lengths (S_+, S_-) of the two branches.
        newton_steps: Newton iterations taken (int).
        status: 0 ok, 1 not converged, 2 invalid input, 3 non-finite (int; see ``STATUS_NAMES``).
    """

    x_mid: jax.Array
    y_mid: jax.Array
    x_end: jax.Array
    y_end: jax.Array
    x_start: jax.Array
    y_start: jax.Array
    fill: jax.Array
    inflection_distance: jax.Array
    branch_lengths: jax.Array
    newton_steps: jax.Array
    status: jax.Array

    def scaled(self, R) -> "AzimuthalSurface":
        """Lengths multiplied by R (m); dimensionless fields unchanged."""
        return AzimuthalSurface(
            self.x_mid * R, self.y_mid * R, self.x_end * R, self.y_end * R,
            self.x_start * R, self.y_start * R, self.fill, self.inflection_distance * R,
            self.branch_lengths * R, self.newton_steps, self.status,
        )


# --------------------------------------------------------------------------- integration
def _vector_field(t, state, args):
    Lambda, mu, length, ell = args
    x, y, _ = state
    cos, sin, kappa = tangent_and_curvature(x, y, Lambda, mu)
    speed = length / jnp.sqrt(1.0 + (ell * kappa) ** 2)
    dx = speed * cos
    dy = speed * sin
    return jnp.stack([dx, dy, x * dy - y * dx])


_TERM = dfx.ODETerm(_vector_field)


def _integrate(p0, length, Lambda, mu, settings: SolverSettings, saveat=None):
    """Integrate one branch from p0 over xi in [0, 1]; returns (x, y, Green integral) at the end."""
    if settings.n_steps is None:
        controller = dfx.PIDController(rtol=settings.rtol, atol=settings.atol)
        dt0, max_steps = None, 16384
    else:
        controller = dfx.ConstantStepSize()
        dt0, max_steps = 1.0 / settings.n_steps, settings.n_steps
    y0 = jnp.concatenate([p0, jnp.zeros(1, p0.dtype)])
    sol = dfx.diffeqsolve(
        _TERM, _SOLVERS[settings.solver](), 0.0, 1.0, dt0, y0,
        args=(Lambda, mu, length, settings.ell),
        stepsize_controller=controller,
        saveat=saveat if saveat is not None else dfx.SaveAt(t1=True),
        max_steps=max_steps, throw=False, adjoint=dfx.ForwardMode(),
    )
    return sol.ys if saveat is not None else sol.ys[-1]


def inflection_point(d, Lambda, mu):
    """Inflection point (x, y) and tangent angle for signed axis distance d (units of R)."""
    s0 = surface_slope(0.0, d, Lambda, mu)  # the slope depends on the distance to the axis only
    cos = 1.0 / jnp.sqrt(1.0 + s0 * s0)
    sin = s0 * cos
    return jnp.stack([-d * sin, d * cos]), jnp.arctan(s0)


def _angle_toe_to_shoulder(start, end):
    # counter-clockwise angle from toe to shoulder, in (0, 2 pi): pi + angle(-start -> end)
    cross = -start[0] * end[1] + start[1] * end[0]
    dot = -start[0] * end[0] - start[1] * end[1]
    return jnp.pi + jnp.arctan2(cross, dot)


def _conditions_and_features(u, p, settings: SolverSettings):
    """H(u, p): the three shooting conditions, then (x_mid, y_mid, x_end, y_end, x_start, y_start, fill)."""
    Lambda, mu, alpha = p[0], p[1], p[2]
    d, s_plus, s_minus = u[0], u[1], u[2]
    p0, _ = inflection_point(d, Lambda, mu)
    end = _integrate(p0, s_plus, Lambda, mu, settings)
    start = _integrate(p0, -s_minus, Lambda, mu, settings)
    # bed = circular arc toe -> shoulder (ccw) closed by the curve traversed shoulder -> toe
    fill = 0.5 * (_angle_toe_to_shoulder(start, end) - (end[2] - start[2])) / jnp.pi
    conditions = jnp.stack([
        end[0] ** 2 + end[1] ** 2 - 1.0,
        start[0] ** 2 + start[1] ** 2 - 1.0,
        fill - alpha,
    ])
    features = jnp.stack([p0[0], p0[1], end[0], end[1], start[0], start[1], fill])
    return conditions, features


def chord_distance(alpha):
    """Signed distance from the axis (units of R) of a straight chord cutting off fill fraction alpha."""
    def residual(d, a):
        return (jnp.arccos(-d) + d * jnp.sqrt(1.0 - d * d)) / jnp.pi - a

    # a cubic-root first guess from the small-segment asymptote keeps Newton inside (-1, 1)
    a = jnp.clip(alpha, 1e-12, 1 - 1e-12)
    lo = -1.0 + (0.75 * jnp.pi * a) ** (2 / 3) / 2 ** (1 / 3)
    hi = 1.0 - (0.75 * jnp.pi * (1 - a)) ** (2 / 3) / 2 ** (1 / 3)
    guess = jnp.where(a < 0.15, lo, jnp.where(a > 0.85, hi, (a - 0.5) * jnp.pi / 2))
    sol = optx.root_find(residual, optx.Newton(1e-14, 1e-15), guess, a, max_steps=32, throw=False)
    return sol.value


def initial_guess(p, ell):
    """Straight-chord initial guess for u = (d, S_+, S_-): the chord of the right fill, with each
    branch length increased by the generalised arc length of its turn (ell * delta theta)."""
    Lambda, mu, alpha = p[0], p[1], p[2]
    d = chord_distance(alpha)
    _, theta0 = inflection_point(d, Lambda, mu)
    half = jnp.sqrt(jnp.clip(1.0 - d * d, 1e-30)) + ell * (theta0 - jnp.arctan(mu))
    return jnp.stack([d, half, half])


def _valid(p):
    Lambda, mu, alpha = p[0], p[1], p[2]
    return (Lambda > 0) & (mu >= 0) & (mu < _MU_MAX) & (alpha > 0) & (alpha < 1) & jnp.all(jnp.isfinite(p))


def _solve_primal(p, settings: SolverSettings):
    valid = _valid(p)
    # invalid lanes are solved at a harmless stand-in so that nothing non-finite is computed
    safe_p = jnp.where(valid, p, jnp.array([1.0, 0.5, 0.5], p.dtype))
    fn = lambda u, args: _conditions_and_features(u, args, settings)[0]
    sol = optx.root_find(
        fn, optx.Newton(settings.newton_rtol, settings.newton_atol), initial_guess(safe_p, settings.ell),
        args=safe_p, max_steps=settings.max_newton, throw=False,
    )
    u = sol.value
    conditions, features = _conditions_and_features(u, safe_p, settings)
    converged = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.abs(conditions) < 1e-10)
    finite = jnp.all(jnp.isfinite(features)) & jnp.all(jnp.isfinite(u))
    status = jnp.where(
        ~valid, STATUS_INVALID_INPUT,
        jnp.where(~finite, STATUS_NON_FINITE, jnp.where(converged, STATUS_OK, STATUS_NOT_CONVERGED)),
    )
    nan = jnp.full_like(features, jnp.nan)
    features = jnp.where(valid, features, nan)
    u = jnp.where(valid, u, jnp.full_like(u, jnp.nan))
    info = jnp.stack([sol.stats["num_steps"].astype(p.dtype), status.astype(p.dtype)])
    return u, features, info


@functools.lru_cache(maxsize=None)
def _solver_for(settings: SolverSettings):
    @jax.custom_jvp
    def solve(p):
        return _solve_primal(p, settings)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        (p,), (dp,) = primals, tangents
        u, features, info = solve(p)
        H = lambda uu, pp: jnp.concatenate(_conditions_and_features(uu, pp, settings))
        H_u, H_p = jax.jacfwd(H, argnums=(0, 1))(u, p)
        du_dp = -jnp.linalg.solve(H_u[:3], H_p[:3])  # implicit function theorem
        dG_dp = H_u[3:] @ du_dp + H_p[3:]
        return (u, features, info), (du_dp @ dp, dG_dp @ dp, jnp.zeros_like(info))

    return solve


def solve_surface(Lambda, mu, fill, settings: SolverSettings = SolverSettings()) -> AzimuthalSurface:
    """Solve Eq. [3] with the fill-fraction constraint, in units of the drum radius.

    Args:
        Lambda: dimensionless lumped parameter of Eq. [4] (> 0).
        mu: Mohr-Coulomb friction coefficient (dimensionless, 0 <= mu < sqrt(3)).
        fill: fill fraction alpha (dimensionless, 0 < alpha < 1).
        settings: numerical settings (static).

    Returns:
        ``AzimuthalSurface`` with lengths in units of R. Out-of-range inputs do not raise (so the
        function can run under vmap): they return NaN features and ``status == 2``; validate up
        front with ``jaxdrum.validate_inputs`` for an error message.

    Pure, and composes with jit, vmap, grad, jacfwd and jacrev.
    """
    dtype = jnp.result_type(float)
    p = jnp.stack([jnp.asarray(Lambda, dtype), jnp.asarray(mu, dtype), jnp.asarray(fill, dtype)])
    u, f, info = _solver_for(settings)(p)
    return AzimuthalSurface(
        x_mid=f[0], y_mid=f[1], x_end=f[2], y_end=f[3], x_start=f[4], y_start=f[5], fill=f[6],
        inflection_distance=u[0], branch_lengths=u[1:],
        newton_steps=jax.lax.stop_gradient(info[0]).astype(jnp.int32),
        status=jax.lax.stop_gradient(info[1]).astype(jnp.int32),
    )


def surface_curve(Lambda, mu, fill, n_points: int = 201, settings: SolverSettings = SolverSettings()):
    """Sampled free surface from toe to shoulder, shape (n_points, 2), units of R (for plotting).

    Only computed when asked for: the solve itself saves no dense output.
    """
    surf = solve_surface(Lambda, mu, fill, settings)
    p0, _ = inflection_point(surf.inflection_distance, Lambda, mu)
    half = n_points // 2 + 1
    ts = jnp.linspace(0.0, 1.0, half)
    fwd = _integrate(p0, surf.branch_lengths[0], Lambda, mu, settings, dfx.SaveAt(ts=ts))[:, :2]
    bwd = _integrate(p0, -surf.branch_lengths[1], Lambda, mu, settings, dfx.SaveAt(ts=ts))[:, :2]
    return jnp.concatenate([bwd[::-1], fwd[1:]])[:n_points]
