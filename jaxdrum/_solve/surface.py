"""The azimuthal (cross-sectional) free surface: a jit-compiled shooting solve of Eq. [3].

Formulation (dimensionless, lengths in units of the drum radius R)
-----------------------------------------------------------------
The surface is shot from its inflection point, the point closest to the drum axis. Its only
shooting unknown is the signed distance ``d`` of that point from the axis (d > 0: above-left of
the axis, fill > 1/2); there the radius vector is normal to the surface, so the point and its
slope follow from ``d`` alone. Two branches, forward to the shoulder (``end``) and backward to the
toe (``start``), are integrated together in one diffrax solve each over two segments:

1. **arc length** sigma over a fixed fraction (``arc_fraction``) of the half chord
   sqrt(1 - d^2): smooth through the inflection point, where the curvature vanishes;
2. **lambda = rho + ell * (theta_A - theta)**, with rho = sqrt(r^2 - d^2) and theta the tangent
   angle. rho and theta are both monotone along a branch (the slope of Eq. [3] depends on the
   distance r to the axis only, and r grows away from the inflection point), and both reach a
   known value on the shell (rho = sqrt(1 - d^2), theta = atan(mu)), so the branch ends on the
   shell at a *known* lambda: no branch length is unknown, there are no events, and every lane
   of a vmapped batch takes the same steps. rho spreads the steps along a nearly straight surface
   (large Lambda, or the nearly vertical middle at small Lambda), ell * theta puts them where the
   tangent turns (the thin layer near the shell at small Lambda). The segment 1 / segment 2 split
   matters: lambda alone, from the inflection point, loses orders of accuracy there (rho is not
   a smooth function of the state where the curve is tangent to the circle r = |d|). A law with
   ``shell_grading`` (Rajchenbach's) integrates this segment in tau, lambda / lambda_B =
   1 - (1 - tau)^3 (1 + 2 tau), so that the steps close in on the shell, where c ~ (1 - tau)^3:
   its parameter derivatives have a c^(1/n) ln c singularity there.

The state of each branch is (x, y, s, A): position, slope s = dY/dx and Green's area integral
A = int (x dy - y dx). Carrying s as a state replaces the closed-form cubic root of Eq. [3]
(``_slope.slope_from_rhs``: an asinh and a sinh per evaluation) by a rational right-hand side,
ds/dsigma = -2 (P . T) / (Lambda (3 s^2 - 2 mu s + 1)), obtained by differentiating Eq. [3]
along the curve; Lambda (s - mu)(1 + s^2) - (1 - r^2) is an exact invariant of these equations,
so s stays on Eq. [3] to the integration error.

Root find and error estimate
----------------------------
The fill fraction alpha (bed area / pi) is met by a scalar root find on ``d`` from the
straight-chord guess, in two stages: optimistix Newton on a coarse scheme (a third of the steps)
to |step| < 3e-5, its derivative coming with the residual from one forward-mode pass (a
custom_jvp makes ``jax.linearize`` reuse it instead of re-running the ODE solve), then the chord
method on the full scheme with that coarse slope (accurate to the coarse discretisation error,
so each step gains about five digits). It stops once the step in ``d`` is below ``newton_atol``
(1e-7), and the curve shot from the final ``d`` is integrated once more: the returned features,
``fill`` and ``fill_residual`` (fill minus the target) are those of that curve, measured, not
extrapolated along the last step (on Table I the two differ by ~1e-15 R, the extra integration
costs about a quarter of the solve). A branch that diffrax does not finish (an adaptive segment
cut off at ``max_steps``) makes its lane ``integration_failed``, whatever its residuals. The error of a lane is estimated by re-evaluating its features
at the final ``d`` with a quarter fewer steps (including the shift of ``d`` the fill
discrepancy implies): that is the error of the coarser solve, so it bounds the returned one
(by (n / m)^5 ~ 4 for the default Tsit5 at n = 24, m = 18). The end-point
residual |r^2 - 1| (the exact curve ends on the shell) is not enough on its own: where a branch
leaves the shell at a grazing angle an error along the curve barely changes r.

Hard lanes (fallback tiers)
---------------------------
A lane whose error estimate exceeds ``tol`` (or that did not converge) is re-solved with three
times the steps (tier 1, same explicit scheme), and if that fails too, with an adaptive L-stable
implicit scheme (tier 2, ``fallback_solver``, Kvaerno5 PID-controlled to ``fallback_rtol``). Tier
2 (whose error estimate is twice the difference from a solve at a tenth of its tolerances, d-shift
included, run only for tier-2 lanes) is for small Lambda, where a surface can run along the shell inside a layer of thickness
~Lambda before it leaves it (it *hugs* the shell); that slow manifold attracts neighbouring
curves at a rate ~2/Lambda per unit length, so the problem is stiff there and an explicit scheme
with few steps is unstable. Each tier sits in a ``lax.while_loop`` that runs while some lane still
needs it: a batch without hard lanes never runs it, and under vmap a hard lane never changes the
results of the others (every output is selected per lane). A batch *with* a hard lane pays the
tier for all its lanes (vmap runs lanes in lockstep), so sweeps should group hard cases.

Derivatives
-----------
The solve is wrapped in a ``jax.custom_jvp`` built on the implicit function theorem: with G(d, p)
the features of the curve shot from ``d`` and F = G_fill - alpha, dd/dp = -F_p / F_d and
dG/dp = G_d dd/dp + G_p, all from one ``jacfwd`` of G at the solution (with the discretisation
the lane used). The tangent is a matrix product, so JAX transposes it and ``jax.grad`` works too.
Lanes that are invalid or did not converge get zero tangents (their status says why).
"""

from __future__ import annotations

import contextlib
import functools

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx

from .slope import slope_from_rhs

#: Runge-Kutta schemes of the fixed-step (or adaptive) primary solve.
SOLVERS = {
    "euler": dfx.Euler,
    "heun": dfx.Heun,
    "midpoint": dfx.Midpoint,
    "ralston": dfx.Ralston,
    "bosh3": dfx.Bosh3,
    "tsit5": dfx.Tsit5,
    "dopri5": dfx.Dopri5,
    "dopri8": dfx.Dopri8,
    "kvaerno3": dfx.Kvaerno3,
    "kvaerno5": dfx.Kvaerno5,
}
_IMPLICIT = ("kvaerno3", "kvaerno5")

#: Status codes of a solve (``AzimuthalSurface.status``).
STATUS_OK = 0
STATUS_NOT_CONVERGED = 1
STATUS_INVALID_INPUT = 2
STATUS_NON_FINITE = 3
STATUS_INACCURATE = 4
STATUS_INTEGRATION_FAILED = 5
STATUS_DERIVATIVE_NON_FINITE = 6
STATUS_NAMES = {
    STATUS_OK: "ok",
    STATUS_NOT_CONVERGED: "not_converged",
    STATUS_INVALID_INPUT: "invalid_input",
    STATUS_NON_FINITE: "non_finite",
    STATUS_INACCURATE: "inaccurate",
    STATUS_INTEGRATION_FAILED: "integration_failed",
    STATUS_DERIVATIVE_NON_FINITE: "derivative_non_finite",
}

_MU_MAX = float(np.sqrt(3.0))
_SIGN = np.array([1.0, -1.0])  # forward (to the shoulder), backward (to the toe)
# indices into the feature vector G
_FILL, _SHELL, _LEN = 6, slice(7, 9), slice(9, 11)


class SolverSettings(eqx.Module):
    """Numerical settings of the shooting solve (all static: each distinct value compiles once).

    Attributes:
        solver: diffrax scheme of the primary solve, one of ``euler, heun, midpoint, ralston,
            bosh3, tsit5, dopri5, dopri8`` (explicit) or ``kvaerno3, kvaerno5`` (implicit).
        n_steps: fixed steps per branch (ConstantStepSize), split one third on the arc-length
            segment, two thirds on the lambda segment (at least 2); ``None`` selects adaptive
            stepping (PID controller with ``rtol``, ``atol``).
        rtol, atol: tolerances of the adaptive primary solve (dimensionless).
        tol: largest accepted error estimate (units of R, see ``AzimuthalSurface.error``); a lane
            above it is re-solved by the fallback, and a fallback lane above it is ``inaccurate``.
        newton_rtol, newton_atol: optimistix Newton tolerances on ``d`` and on the fill residual;
            with newton_atol = 1e-7 the measured fill residual of the returned curve is below
            ~1e-11 (2.5e-12 worst over the stress grid).
        max_newton: iteration cap of each root-find stage; the implicit tier gets ``3 * max_newton``.
        fallback: re-solve lanes whose error estimate exceeds ``tol`` (or that did not converge):
            tier 1 with three times the steps, tier 2 with the adaptive implicit scheme.
        fallback_solver: diffrax scheme of tier 2 (``kvaerno5``: L-stable, for the stiff layer
            along the shell at small Lambda).
        fallback_rtol: PID tolerance of tier 2 (atol = fallback_rtol / 100).
        max_steps: step cap of each adaptive segment.
        ell: weight of the tangent angle in the lambda variable (units of R per radian).
        arc_fraction: length of the arc-length segment as a fraction of the half chord.
    """

    solver: str = eqx.field(static=True, default="tsit5")
    n_steps: int | None = eqx.field(static=True, default=24)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)
    tol: float = eqx.field(static=True, default=1e-8)
    newton_rtol: float = eqx.field(static=True, default=1e-9)
    newton_atol: float = eqx.field(static=True, default=1e-7)
    max_newton: int = eqx.field(static=True, default=8)
    fallback: bool = eqx.field(static=True, default=True)
    fallback_solver: str = eqx.field(static=True, default="kvaerno5")
    fallback_rtol: float = eqx.field(static=True, default=1e-11)
    max_steps: int = eqx.field(static=True, default=4096)
    ell: float = eqx.field(static=True, default=1.0)
    arc_fraction: float = eqx.field(static=True, default=0.4)

    def __check_init__(self):
        for name in ("solver", "fallback_solver"):
            if getattr(self, name) not in SOLVERS:
                raise ValueError(f"{name} = {getattr(self, name)!r} is not known: use one of {sorted(SOLVERS)}")
        if self.n_steps is not None and not (isinstance(self.n_steps, int) and self.n_steps >= 2):
            raise ValueError(f"n_steps = {self.n_steps!r} must be an integer >= 2 or None (adaptive)")
        for name in ("rtol", "atol", "tol", "newton_rtol", "newton_atol", "fallback_rtol"):
            if not (0.0 < getattr(self, name) < 1.0):
                raise ValueError(f"{name} = {getattr(self, name)!r} must be in (0, 1)")
        if self.max_newton < 1:
            raise ValueError(f"max_newton = {self.max_newton!r} must be >= 1")
        if self.max_steps < 1:
            raise ValueError(f"max_steps = {self.max_steps!r} must be >= 1")
        if self.ell < 0:
            raise ValueError(f"ell = {self.ell!r} must be >= 0")
        if not (0.0 < self.arc_fraction < 0.5):
            raise ValueError(f"arc_fraction = {self.arc_fraction!r} must be in (0, 0.5)")


class AzimuthalSurface(eqx.Module):
    """Features of the cross-sectional free surface (metres when returned by ``azimuthal_surface``).

    Attributes:
        x_mid, y_mid: inflection point, the point of the surface closest to the axis.
        x_end, y_end: shoulder, where the surface leaves the shell (upper right).
        x_start, y_start: toe, where the surface enters the shell (lower left).
        fill: fill fraction of the returned surface, re-evaluated by integrating the curve shot
            from the returned ``inflection_distance`` (dimensionless).
        fill_residual: ``fill`` minus the requested fill fraction (dimensionless): a measurement
            of the returned curve, not the root find's extrapolation.
        inflection_distance: signed distance of the inflection point from the axis.
        branch_lengths: generalised lengths (sigma_A + lambda_B) of the two branches.
        newton_steps: Newton iterations taken, fallback included (int).
        status: 0 ok, 1 not converged, 2 invalid input, 3 non-finite, 4 inaccurate (error
            estimate above ``tol`` even after the fallback), 5 integration failed (diffrax did not
            reach the end of a branch, e.g. cut off at ``max_steps``), 6 derivative non-finite
            (the lane solved, but its Jacobian is not finite: only set where derivatives are
            traced, its tangents are zero) (int; see ``STATUS_NAMES``).
        fallback: the tier that solved the lane (int): 0 the primary fixed-step solve, 1 the same
            scheme with three times the steps, 2 the adaptive implicit fallback.
        error: estimated error of the point coordinates (units of R; metres once scaled): the
            difference from a solve with a quarter fewer fixed steps (d-shift included), for
            tier-2 (adaptive) lanes twice the difference from a solve at a tenth of its
            tolerances, and at least the end-point residual max |r^2 - 1| plus the d-shift the
            fill residual implies; an adaptive primary solve (``n_steps=None``) has the last two only.
    """

    x_mid: jax.Array
    y_mid: jax.Array
    x_end: jax.Array
    y_end: jax.Array
    x_start: jax.Array
    y_start: jax.Array
    fill: jax.Array
    fill_residual: jax.Array
    inflection_distance: jax.Array
    branch_lengths: jax.Array
    newton_steps: jax.Array
    status: jax.Array
    fallback: jax.Array
    error: jax.Array

    def scaled(self, R) -> AzimuthalSurface:
        """Lengths multiplied by R (m); dimensionless fields unchanged."""
        return AzimuthalSurface(
            self.x_mid * R,
            self.y_mid * R,
            self.x_end * R,
            self.y_end * R,
            self.x_start * R,
            self.y_start * R,
            self.fill,
            self.fill_residual,
            self.inflection_distance * R,
            self.branch_lengths * R,
            self.newton_steps,
            self.status,
            self.fallback,
            self.error * R,
        )


# --------------------------------------------------------------------------- vector fields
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


def _graded_ts(ts):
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
    ~1e-16 R with its neighbours (measured with Kvaerno5 on the stress grid). Declaring the vector
    field "expensive" makes diffrax skip FSAL (one more evaluation per step), and lanes stay
    bit-identical whatever their neighbours. Fixed-step solves keep FSAL: their lanes step in sync.
    """

    def is_vf_expensive(self, t0, t1, y, args) -> bool:
        return True


_TERM_ARC = dfx.ODETerm(_field_arc)
_TERM_LAMBDA = dfx.ODETerm(_field_lambda)
_TERM_ARC_ISOLATED = LaneIsolatedTerm(_field_arc)
_TERM_LAMBDA_ISOLATED = LaneIsolatedTerm(_field_lambda)


def _solver(name: str):
    if name in _IMPLICIT:
        # Newton per stage; the tolerances are on the stage equations, not the solution: tighter
        # ones cannot be met in float64 where the layer is stiff, and every failure rejects a step
        return SOLVERS[name](root_finder=optx.Newton(rtol=1e-5, atol=1e-9))
    return SOLVERS[name]()


def integrate(term, y0, args, solver: str, n_steps, rtol, atol, max_steps, saveat=None):
    if n_steps is None:
        controller, dt0, cap = dfx.PIDController(rtol=rtol, atol=atol), None, max_steps
    else:
        controller, dt0, cap = dfx.ConstantStepSize(), 1.0 / n_steps, n_steps
    sol = dfx.diffeqsolve(
        term,
        _solver(solver),
        0.0,
        1.0,
        dt0,
        y0,
        args=args,
        stepsize_controller=controller,
        saveat=saveat if saveat is not None else dfx.SaveAt(t1=True),
        max_steps=cap,
        throw=False,
        adjoint=dfx.ForwardMode(),
    )
    return (sol.ys if saveat is not None else sol.ys[-1]), sol.result == dfx.RESULTS.successful


class _Scheme(eqx.Module):
    """How one shot is integrated: the primary (fixed-step) or the fallback (adaptive) scheme."""

    law: object = eqx.field(static=True)  # the flux law (an AbstractFluxLaw)
    solver: str = eqx.field(static=True)
    n_arc: int | None = eqx.field(static=True)
    n_lambda: int | None = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    ell: float = eqx.field(static=True)
    arc_fraction: float = eqx.field(static=True)


def _fixed(settings: SolverSettings, n: int | None, law) -> _Scheme:
    """The primary scheme with n fixed steps per branch (one third on the arc-length segment)."""
    n_arc = None if n is None else max(1, n // 3)
    return _Scheme(
        law,
        settings.solver,
        n_arc,
        None if n is None else n - n_arc,
        settings.rtol,
        settings.atol,
        settings.max_steps,
        settings.ell,
        settings.arc_fraction,
    )


def primary(settings: SolverSettings, law) -> _Scheme:
    return _fixed(settings, settings.n_steps, law)


def _coarse(settings: SolverSettings, law) -> _Scheme | None:
    """Scheme of the first Newton stage (a third of the steps), None for adaptive solves."""
    return None if settings.n_steps is None else _fixed(settings, max(2, settings.n_steps // 3), law)


def _check(settings: SolverSettings, n: int | None, law) -> _Scheme | None:
    """The scheme with n - max(1, n // 4) steps whose features, compared with those of n steps at
    the same d, estimate the error (None for adaptive solves)."""
    return None if n is None else _fixed(settings, max(2, n - max(1, n // 4)), law)


def _refined(settings: SolverSettings) -> int | None:
    """Step count of the second tier: three times the primary one."""
    return None if settings.n_steps is None else 3 * settings.n_steps


def _fallback(settings: SolverSettings, law, tighter: bool = False) -> _Scheme:
    """The adaptive implicit scheme of tier 2; ``tighter``: at a tenth of its tolerances, the
    solve whose difference estimates tier 2's error (the end-point residual alone misses errors
    where a branch leaves the shell at a grazing angle, the very case tier 2 is for)."""
    rtol = settings.fallback_rtol * (0.1 if tighter else 1.0)
    return _Scheme(
        law,
        settings.fallback_solver,
        None,
        None,
        rtol,
        rtol * 1e-2,
        settings.max_steps,
        settings.ell,
        settings.arc_fraction,
    )


def inflection_point(d, Lambda, mu, law=None, k=()):
    """Inflection point (x, y) and tangent angle for signed axis distance d (units of R); ``law``
    the flux law (default Zik's), ``k`` its extra parameters."""
    c = (1.0 - d * d) / Lambda
    # the slope depends on the distance to the axis only
    s0 = slope_from_rhs(c, mu) if law is None else law.slope(c, mu, jnp.asarray(k, jnp.result_type(float)))
    cos = 1.0 / jnp.sqrt(1.0 + s0 * s0)
    sin = s0 * cos
    return jnp.stack([-d * sin, d * cos]), jnp.arctan(s0)


def _shoot(d, Lam, mu, k, scheme: _Scheme, n_save=None):
    """Integrate both branches from the inflection point at distance d.

    Returns the end states (2, 4) (or, with ``n_save``, the sampled curve points of each segment),
    the inflection point, the two generalised branch lengths and whether diffrax succeeded. A law
    with ``own_branches`` integrates them itself (``law.shoot_branches``, same contract).
    """
    if scheme.law.own_branches:
        return scheme.law.shoot_branches(d, Lam, mu, k, scheme, n_save)
    s0 = scheme.law.slope((1.0 - d * d) / Lam, mu, k)
    c0 = 1.0 / jnp.sqrt(1.0 + s0 * s0)
    p0 = jnp.stack([-d * s0 * c0, d * c0])
    y0 = jnp.stack([jnp.stack([p0[0], p0[1], s0, jnp.zeros_like(s0)])] * 2)
    half = jnp.sqrt(jnp.maximum(1.0 - d * d, 0.0))
    sigma_A = scheme.arc_fraction * half
    save_a = save_b = None
    if n_save is not None:
        save_a = dfx.SaveAt(ts=jnp.linspace(0.0, 1.0, n_save[0]))
        save_b = dfx.SaveAt(ts=jnp.linspace(0.0, 1.0, n_save[1]))
        if scheme.law.shell_grading:  # the same points of the curve, at uniform lambda
            save_b = dfx.SaveAt(ts=jnp.asarray(_graded_ts(np.linspace(0.0, 1.0, n_save[1]))))
    adaptive = scheme.n_arc is None
    SA, ok_a = integrate(
        _TERM_ARC_ISOLATED if adaptive else _TERM_ARC,
        y0,
        (scheme.law, Lam, mu, k, sigma_A),
        scheme.solver,
        scheme.n_arc,
        scheme.rtol,
        scheme.atol,
        scheme.max_steps,
        save_a,
    )
    SA_end = SA if n_save is None else SA[-1]
    rho_A = jnp.sqrt(jnp.maximum(SA_end[:, 0] ** 2 + SA_end[:, 1] ** 2 - d * d, 0.0))
    lam_B = (half - rho_A) + scheme.ell * (jnp.arctan(SA_end[:, 2]) - jnp.arctan(mu))
    SB, ok_b = integrate(
        _TERM_LAMBDA_ISOLATED if adaptive else _TERM_LAMBDA,
        SA_end,
        (scheme.law, Lam, mu, k, d * d, lam_B, scheme.ell),
        scheme.solver,
        scheme.n_lambda,
        scheme.rtol,
        scheme.atol,
        scheme.max_steps,
        save_b,
    )
    if n_save is not None:
        return SA, SB
    return SB, p0, sigma_A + lam_B, ok_a & ok_b


def _angle_toe_to_shoulder(start, end):
    # counter-clockwise angle from toe to shoulder, in (0, 2 pi): pi + angle(-start -> end)
    cross = -start[0] * end[1] + start[1] * end[0]
    dot = -start[0] * end[0] - start[1] * end[1]
    return jnp.pi + jnp.arctan2(cross, dot)


def _features(d, Lam, mu, k, scheme: _Scheme):
    """G(d; Lambda, mu, k): (x_mid, y_mid, x_end, y_end, x_start, y_start, fill, r_end^2 - 1,
    r_start^2 - 1, length_end, length_start) of the curve shot from d, and diffrax's success;
    ``k`` the flux law's extra parameters (an array, empty for Zik's)."""
    E, p0, lengths, ok = _shoot(d, Lam, mu, k, scheme)
    end, start = E[0], E[1]
    # bed = circular arc toe -> shoulder (ccw) closed by the curve traversed shoulder -> toe
    fill = 0.5 * (_angle_toe_to_shoulder(start, end) - (end[3] - start[3])) / jnp.pi
    G = jnp.stack(
        [
            p0[0],
            p0[1],
            end[0],
            end[1],
            start[0],
            start[1],
            fill,
            end[0] ** 2 + end[1] ** 2 - 1.0,
            start[0] ** 2 + start[1] ** 2 - 1.0,
            lengths[0],
            lengths[1],
        ]
    )
    return G, ok


def _residual_fn(scheme: _Scheme):
    """fn(d, p) -> (fill(d) - alpha, (d, G, dG/dd)), with a JVP rule that evaluates G and its
    d-derivative in one forward-mode pass, so that ``jax.linearize`` (inside optimistix Newton)
    does not re-run the ODE solve to apply the linearisation."""

    @jax.custom_jvp
    def fn(d, p):
        G, _ = _features(d, p[0], p[1], p[3:], scheme)
        return G[_FILL] - p[2], (d, G, jnp.zeros_like(G))

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (d, p), (dd, _) = primals, tangents
        G, dG = jax.jvp(lambda x: _features(x, p[0], p[1], p[3:], scheme)[0], (d,), (jnp.ones_like(d),))
        out = (G[_FILL] - p[2], (d, G, dG))
        zero = jnp.zeros_like(G)
        return out, (dG[_FILL] * dd, (jnp.zeros_like(d), zero, zero))

    return fn


def _frozen_fn(scheme: _Scheme):
    """fn(d, (p, slope)) -> (fill(d) - alpha, (d, G)) whose derivative is the frozen ``slope``:
    Newton on it is the chord method, one primal solve per iteration."""

    @jax.custom_jvp
    def fn(d, args):
        p, _ = args
        G, _ = _features(d, p[0], p[1], p[3:], scheme)
        return G[_FILL] - p[2], (d, G)

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (d, args), (dd, _) = primals, tangents
        out = fn(d, args)
        return out, (args[1] * dd, (jnp.zeros_like(d), jnp.zeros_like(out[1][1])))

    return fn


def _bounds(d0):
    bound = 1.0 - 1e-12
    return dict(lower=jnp.asarray(-bound, d0.dtype), upper=jnp.asarray(bound, d0.dtype))


def _at(d, p, scheme: _Scheme):
    """The features of the curve shot from the returned d (one primal integration): what the lane
    returns is what was integrated, so its fill residual is measured, not extrapolated."""
    G, integrated = _features(d, p[0], p[1], p[3:], scheme)
    finite = jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    return G, integrated, finite


def _newton(p, d0, scheme: _Scheme, settings: SolverSettings, max_steps: int, atol=None, final=True):
    """Newton on d; returns (d, G, dG/dd, iterations, converged, integrated).

    With ``final`` G is re-evaluated at the returned d (``_at``) and ``converged`` is judged on
    that curve's fill residual; without it (the coarse first stage, of which only d and the slope
    are used) G is the last iterate's, extrapolated to d."""
    atol = settings.newton_atol if atol is None else atol
    sol = optx.root_find(
        _residual_fn(scheme),
        optx.Newton(settings.newton_rtol, atol),
        d0,
        args=p,
        has_aux=True,
        max_steps=max_steps,
        throw=False,
        options=_bounds(d0),
    )
    d = sol.value
    d_k, G_k, dG_k = sol.aux
    if final:
        G, integrated, finite = _at(d, p, scheme)
    else:
        G = G_k + dG_k * (d - d_k)
        integrated, finite = jnp.array(True), jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    converged = (sol.result == optx.RESULTS.successful) & finite & integrated & (jnp.abs(G[_FILL] - p[2]) <= 2 * atol)
    return d, G, dG_k, sol.stats["num_steps"], converged, integrated


def _two_stage(p, d0, settings: SolverSettings, law):
    """The primary fixed-step root find: Newton on the coarse scheme (a third of the steps) to
    |step| < 3e-5, then the chord method on the primary scheme with the coarse slope, which is
    accurate to the coarse discretisation error, so each chord step gains some five digits.
    Measured on 256 regular cases (n_steps = 9): two or three Newton steps with their
    forward-mode derivative (2.2x a primal solve each) become two cheap coarse Newton steps and
    two primal solves; the returned curve is then integrated once more at the final d (``_at``).
    Returns (d, G, dG/dd, iterations, converged, integrated)."""
    coarse = _coarse(settings, law)
    if coarse is None:
        return _newton(p, d0, primary(settings, law), settings, settings.max_newton)
    d_c, G_c, dG_c, n_c, conv_c, _ = _newton(p, d0, coarse, settings, settings.max_newton, atol=3e-5, final=False)
    slope_chord = 2.0 * jnp.sqrt(jnp.maximum(1.0 - d0 * d0, 1e-12)) / jnp.pi  # dfill/dd of a straight chord
    use = conv_c & jnp.isfinite(dG_c[_FILL]) & (dG_c[_FILL] > 0)
    start = jnp.where(use, d_c, d0)
    slope = jnp.where(use, dG_c[_FILL], slope_chord)
    sol = optx.root_find(
        _frozen_fn(primary(settings, law)),
        optx.Newton(settings.newton_rtol, settings.newton_atol),
        start,
        args=(p, slope),
        has_aux=True,
        max_steps=settings.max_newton,
        throw=False,
        options=_bounds(d0),
    )
    d = sol.value
    dG = jnp.where(use, dG_c, jnp.zeros_like(dG_c).at[_FILL].set(slope_chord))
    G, integrated, finite = _at(d, p, primary(settings, law))
    converged = (
        (sol.result == optx.RESULTS.successful)
        & finite
        & integrated
        & (jnp.abs(G[_FILL] - p[2]) <= 2 * settings.newton_atol)
    )
    return d, G, dG, n_c + sol.stats["num_steps"], converged, integrated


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


def _valid(p, law):
    """p = (Lambda, mu, alpha, *k) in the law's range (``law.valid``), alpha in (0, 1), all finite."""
    Lambda, mu, alpha = p[0], p[1], p[2]
    return law.valid(Lambda, mu, p[3:]) & (alpha > 0) & (alpha < 1) & jnp.all(jnp.isfinite(p))


def _safe(p, law):
    # invalid lanes are solved at a harmless stand-in so that nothing non-finite is computed
    stand_in = jnp.array([1.0, 0.5, 0.5, *law.stand_in], p.dtype)
    return jnp.where(_valid(p, law), p, stand_in)


def _fill_shift(p, G, dG):
    """The error of the points (units of R) that the remaining fill residual implies: the shift of
    d that would remove it (residual over dfill/dd) times the largest dpoint/dd."""
    slope = jnp.where(dG[_FILL] == 0, 1.0, dG[_FILL])
    return jnp.abs((G[_FILL] - p[2]) / slope) * jnp.max(jnp.abs(dG[:6]))


def _error_estimate(d, p, G, dG, check: _Scheme | None):
    """Estimated error (units of R) of the six point coordinates of a solve at d.

    ``check`` is the fixed-step scheme with a quarter fewer steps (tiers 0 and 1), or for the
    adaptive tier 2 the same scheme at a tenth of its tolerances (whose own error is then about
    a tenth of the returned one: twice the difference bounds the returned error); ``None`` (an
    adaptive primary solve) leaves the end-point residual and the fill shift.

    The end-point residual |r^2 - 1| alone misses errors along the curve where a branch leaves
    the shell at a grazing angle, and errors in the area (hence in d) of thin beds; the difference
    from a solve with a quarter fewer steps, including the shift of d it implies (the fill
    discrepancy over dfill/dd), bounds both (conservatively: it is the error of the coarser solve).
    The shift of d that the measured fill residual of the returned curve implies is added. A
    check integration that diffrax did not finish gives an infinite estimate.
    """
    res = jnp.max(jnp.abs(G[_SHELL])) + _fill_shift(p, G, dG)
    if check is None:
        return res
    Gc, ok = _features(d, p[0], p[1], p[3:], check)
    delta = Gc - G
    shift = delta[_FILL] / jnp.where(dG[_FILL] == 0, 1.0, dG[_FILL])
    # the adaptive check is the more accurate solve: its difference is (1 - ~1/10) of the returned
    # error, and adaptive errors follow the tolerance only roughly, hence the factor 2 (measured:
    # the plain difference fell 5 % short of the actual error at Lambda 1e-4, mu 0, fill 0.999)
    factor = 2.0 if check.n_arc is None else 1.0
    err = jnp.maximum(res, factor * jnp.max(jnp.abs(delta[:6] - dG[:6] * shift)) + _fill_shift(p, G, dG))
    smooth = check.law.smooth(p[1], p[3:])
    if check.n_arc is not None and smooth is not True:
        # a curve that is not smooth where it meets the shell converges below the scheme's order,
        # and the difference of two fixed-step solves no longer bounds the error: such lanes go
        # to the adaptive tier, whose step control resolves the end of the branch
        err = jnp.where(smooth, err, jnp.inf)
    return jnp.where(ok, err, jnp.inf)


def gated(need, fn, init):
    """``fn(init)`` where ``need``, else ``init``: a while loop that runs at most once, so that
    under vmap it runs only if some lane needs it (a ``lax.cond`` becomes a select under vmap and
    would run it for every batch). ``fn`` must compute from its argument only."""

    def body(carry):
        # the barrier keeps XLA from moving the work out of the loop (measured: without it a
        # gated diffrax solve ran for every batch, 27 ms for 8 lanes none of which needed it)
        return (jnp.zeros_like(carry[0]), fn(jax.lax.optimization_barrier(carry[1])))

    return jax.lax.while_loop(lambda c: c[0], body, (need, init))[1]


def _solve_primal(p, settings: SolverSettings, law):
    """One lane: returns d, the features G and info = (Newton iterations, status, tier, error,
    fill residual)."""
    valid = _valid(p, law)
    p = _safe(p, law)
    d0 = chord_distance(p[2])
    d, G, dG, n, conv, integ = _two_stage(p, d0, settings, law)
    err = _error_estimate(d, p, G, dG, _check(settings, settings.n_steps, law))
    tier = jnp.zeros((), jnp.int32)
    if settings.fallback and settings.n_steps is not None:
        n3 = _refined(settings)

        def refine(state):  # tier 1: three times the steps, same explicit scheme
            p, d0, d, G, n, conv, integ, err, tier = state
            start = jnp.where(conv, d, d0)  # a diverged iterate is no guess
            d2, G2, dG2, n2, conv2, integ2 = _newton(p, start, _fixed(settings, n3, law), settings, settings.max_newton)
            err2 = _error_estimate(d2, p, G2, dG2, _check(settings, n3, law))
            return p, d0, d2, G2, n + n2, conv2, integ2, err2, jnp.ones_like(tier)

        state = gated(valid & ~(conv & (err <= settings.tol)), refine, (p, d0, d, G, n, conv, integ, err, tier))
        _, _, d, G, n, conv, integ, err, tier = state
    if settings.fallback:

        def implicit(state):  # tier 2: adaptive L-stable implicit scheme (the stiff layer)
            p, d0, d, G, n, conv, integ, err, tier = state
            start = jnp.where(conv, d, d0)
            d2, G2, dG2, n2, conv2, integ2 = _newton(
                p, start, _fallback(settings, law), settings, 3 * settings.max_newton
            )
            err2 = _error_estimate(d2, p, G2, dG2, _fallback(settings, law, tighter=True))
            return p, d0, d2, G2, n + n2, conv2, integ2, err2, jnp.full_like(tier, 2)

        state = gated(valid & ~(conv & (err <= settings.tol)), implicit, (p, d0, d, G, n, conv, integ, err, tier))
        _, _, d, G, n, conv, integ, err, tier = state
    finite = jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    status = jnp.where(
        ~valid,
        STATUS_INVALID_INPUT,
        jnp.where(
            ~integ,
            STATUS_INTEGRATION_FAILED,
            jnp.where(
                ~finite,
                STATUS_NON_FINITE,
                jnp.where(~conv, STATUS_NOT_CONVERGED, jnp.where(err <= settings.tol, STATUS_OK, STATUS_INACCURATE)),
            ),
        ),
    )
    G = jnp.where(valid, G, jnp.full_like(G, jnp.nan))
    d = jnp.where(valid, d, jnp.nan)
    info = jnp.stack(
        [
            n.astype(p.dtype),
            status.astype(p.dtype),
            tier.astype(p.dtype),
            jnp.where(valid, err, jnp.nan),
            G[_FILL] - p[2],
        ]
    )
    return d, G, info


def _jacobian(d, p, settings: SolverSettings, tier, law):
    """dG/d(d, Lambda, mu, *k), shape (11, 3 + len(k)), with the scheme of the tier the lane was
    solved in."""

    def jac(scheme, d, p):
        if p.shape[0] == 3:  # no extra parameters (Zik's law): the program as it was before flux laws
            x = jnp.stack([d, p[0], p[1]])
            return jax.jacfwd(lambda x: _features(x[0], x[1], x[2], p[3:], scheme)[0])(x)
        x = jnp.concatenate([jnp.stack([d, p[0], p[1]]), p[3:]])
        return jax.jacfwd(lambda x: _features(x[0], x[1], x[2], x[3:], scheme)[0])(x)

    J = jac(primary(settings, law), d, p)
    if settings.fallback and settings.n_steps is not None:
        scheme = _fixed(settings, _refined(settings), law)
        J = gated(tier == 1, lambda c: (c[0], c[1], jac(scheme, c[0], c[1])), (d, p, J))[2]
    if settings.fallback:
        J = gated(tier == 2, lambda c: (c[0], c[1], jac(_fallback(settings, law), c[0], c[1])), (d, p, J))[2]
    return J


@contextlib.contextmanager
def _runtime_errors_as_nan():
    """Trace with equinox's runtime errors returning NaN instead of raising through a host callback.

    lineax differentiates a linear solve with ``throw=True`` unconditionally, so forward mode
    through the implicit (Kvaerno5) tier's stage solves puts an ``error_if`` (a Python host
    callback) in the program, and JAX does not write programs with host callbacks to the
    persistent compilation cache: measured, a warm ``jaxdrum run`` recompiled everything (32 s
    instead of seconds). Every failure is reported through ``status`` already (a NaN tangent of a
    failed stage solve makes the lane's Jacobian non-finite, and its tangent is then zeroed), so
    nothing is lost. equinox reads ``EQX_ON_ERROR`` at trace time; it is restored afterwards, and
    ``tests/test_solver_internals.py`` checks that the compiled programs hold no host callback.
    """
    import equinox._errors as eqx_errors

    old = eqx_errors.EQX_ON_ERROR
    eqx_errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        eqx_errors.EQX_ON_ERROR = old


@functools.cache
def _solver_for(settings: SolverSettings, law):
    @jax.custom_jvp
    def solve(p):
        with _runtime_errors_as_nan():
            return _solve_primal(p, settings, law)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        with _runtime_errors_as_nan():
            return _solve_jvp(primals, tangents)

    def _solve_jvp(primals, tangents):
        (p,), (dp,) = primals, tangents
        d, G, info = solve(p)
        ok = info[1] == STATUS_OK
        safe_p = _safe(p, law)
        J = _jacobian(jnp.where(ok, d, 0.0), safe_p, settings, jnp.round(info[2]).astype(jnp.int32), law)
        # an ok lane whose Jacobian is not finite (or whose dfill/dd vanishes) has no derivative:
        # its status says so (derivative_non_finite) and its tangent is zero, so that a loss
        # summed over lanes stays finite while a fit sees the lane failed
        usable = ok & jnp.all(jnp.isfinite(J)) & (J[_FILL, 0] != 0)
        J = jnp.where(usable, J, 0.0)
        info = info.at[1].set(jnp.where(ok & ~usable, float(STATUS_DERIVATIVE_NON_FINITE), info[1]))
        # columns of G_p: Lambda, mu, alpha (G does not depend on it), then the law's k
        zero = jnp.zeros((J.shape[0], 1), J.dtype)
        if p.shape[0] == 3:
            G_d, G_p = J[:, 0], jnp.concatenate([J[:, 1:], zero], axis=1)
            e_alpha = jnp.array([0.0, 0.0, 1.0], p.dtype)
        else:
            G_d, G_p = J[:, 0], jnp.concatenate([J[:, 1:3], zero, J[:, 3:]], axis=1)
            e_alpha = jnp.zeros(p.shape, p.dtype).at[2].set(1.0)
        F_p = G_p[_FILL] - e_alpha  # F = fill - alpha
        F_d = jnp.where(usable, G_d[_FILL], 1.0)
        dd_dp = -F_p / F_d  # implicit function theorem
        dG_dp = G_d[:, None] * dd_dp[None, :] + G_p
        return (d, G, info), (dd_dp @ dp, dG_dp @ dp, jnp.zeros_like(info))

    return solve


def _parameter_vector(Lambda, mu, fill, k):
    dtype = jnp.result_type(float)
    base = jnp.stack([jnp.asarray(Lambda, dtype), jnp.asarray(mu, dtype), jnp.asarray(fill, dtype)])
    k = jnp.asarray(k, dtype).reshape(-1)
    return base if k.shape[0] == 0 else jnp.concatenate([base, k])


def solve_surface(Lambda, mu, fill, settings: SolverSettings, model, parameters=()) -> AzimuthalSurface:
    """Solve the free surface of the flux law ``model``, F(s) = (1 - r^2) / Lambda, with the
    fill-fraction constraint, in units of the drum radius (the public ``jaxdrum.solve_surface``,
    ``jaxdrum._azimuthal._public``, is this with Zik's law the default model).

    Args:
        Lambda: dimensionless lumped parameter of the law (Eq. [4] for Zik's; > 0).
        mu: Mohr-Coulomb friction coefficient (dimensionless, 0 <= mu, and < sqrt(3) for Zik's law).
        fill: fill fraction alpha (dimensionless, 0 < alpha < 1).
        settings: numerical settings (static).
        model: the flux law, an ``AbstractFluxLaw`` (static; required).
        parameters: the law's extra parameters ``k`` (``model.extra(inputs)``; empty for Zik's),
            traced like Lambda and mu, so they are differentiated too.

    Returns:
        ``AzimuthalSurface`` with lengths in units of R. Out-of-range inputs do not raise (so the
        function can run under vmap): they return NaN features and ``status == 2``; validate up
        front with ``jaxdrum.validate_inputs`` for an error message.

    Pure, and composes with jit, vmap, grad, jacfwd and jacrev.
    """
    law = model
    p = _parameter_vector(Lambda, mu, fill, parameters)
    d, G, info = _solver_for(settings, law)(p)
    stop = jax.lax.stop_gradient
    return AzimuthalSurface(
        x_mid=G[0],
        y_mid=G[1],
        x_end=G[2],
        y_end=G[3],
        x_start=G[4],
        y_start=G[5],
        fill=G[_FILL],
        fill_residual=stop(info[4]),
        inflection_distance=d,
        branch_lengths=G[_LEN],
        newton_steps=stop(info[0]).astype(jnp.int32),
        status=stop(info[1]).astype(jnp.int32),
        fallback=stop(info[2]).astype(jnp.int32),
        error=stop(info[3]),
    )


def sampled(d, Lam, mu, k, scheme: _Scheme, n_points: int):
    """The curve shot from d, sampled from toe to shoulder: (n_points, 2), units of R."""
    half = n_points // 2 + 1
    n_a = max(2, half // 3)
    with _runtime_errors_as_nan():  # diffrax checks SaveAt(ts) with an error_if
        SA, SB = _shoot(d, Lam, mu, k, scheme, (n_a, half - n_a + 1))
    branch = jnp.concatenate([SA[:, :, :2], SB[1:, :, :2]], axis=0)  # (half, 2 branches, 2)
    return jnp.concatenate([branch[::-1, 1], branch[1:, 0]])[:n_points]


def tier_schemes(settings: SolverSettings, law) -> list[_Scheme]:
    """The scheme of each fallback tier (0 primary, 1 three times the steps, 2 adaptive implicit)."""
    n3 = _refined(settings)
    first = primary(settings, law)
    return [first, _fixed(settings, n3, law) if n3 is not None else first, _fallback(settings, law)]


def surface_curve_at(
    d,
    Lambda,
    mu,
    tier: int,
    n_points: int,
    settings: SolverSettings,
    model,
    parameters=(),
):
    """Sampled free surface from toe to shoulder, shape (n_points, 2), units of R, for a surface
    already solved: ``d`` its inflection distance (units of R), ``tier`` (static int) the fallback
    tier that solved it (``AzimuthalSurface.fallback``), ``model``/``parameters`` the flux law and
    its extra parameters (required here; default Zik's in ``jaxdrum.surface_curve_at``). Compiles only that tier's scheme, so a figure of a
    solved case costs one short fixed-step integration."""
    law = model
    d = jnp.asarray(d, jnp.result_type(float))
    k = jnp.asarray(parameters, d.dtype).reshape(-1)
    return sampled(
        d, jnp.asarray(Lambda, d.dtype), jnp.asarray(mu, d.dtype), k, tier_schemes(settings, law)[int(tier)], n_points
    )


def surface_curve(Lambda, mu, fill, n_points: int, settings: SolverSettings, model, parameters=()):
    """Sampled free surface from toe to shoulder, shape (n_points, 2), units of R (for plotting), of
    the flux law ``model`` (required here; default Zik's in ``jaxdrum.surface_curve``).

    Solves the surface first; only computed when asked for (the solve itself saves no dense
    output). Lanes the solve passed to a fallback tier are re-integrated with that tier's scheme.
    With a solved surface at hand, ``surface_curve_at`` is much cheaper to compile.
    """
    law = model
    surf = solve_surface(Lambda, mu, fill, settings, law, parameters)
    d = jax.lax.stop_gradient(surf.inflection_distance)
    Lam, mu = jnp.asarray(Lambda, d.dtype), jnp.asarray(mu, d.dtype)
    k = jnp.asarray(parameters, d.dtype).reshape(-1)
    schemes = tier_schemes(settings, law) if settings.fallback else [primary(settings, law)]
    branches = [functools.partial(sampled, d, Lam, mu, k, sch, n_points) for sch in schemes]
    return jax.lax.switch(jnp.clip(surf.fallback, 0, len(branches) - 1), branches)
