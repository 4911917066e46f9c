"""The error estimate of a lane and the fallback tiers that re-solve hard lanes (``solve_primal``).

The error of a lane is estimated by re-evaluating its features at the final ``d`` with a quarter
fewer steps (including the shift of ``d`` the fill discrepancy implies): that is the error of the
coarser solve, so it bounds the returned one (by (n / m)^5 ~ 4 for Tsit5 at n = 24, m = 18). The
end-point residual |r^2 - 1| (the exact curve ends on the shell) is not enough on its own: where a
branch leaves the shell at a grazing angle an error along the curve barely changes r.

A lane whose error estimate exceeds ``tol`` (or that did not converge) is re-solved with three
times the steps (tier 1, same explicit scheme), and if that fails too, with an adaptive L-stable
implicit scheme (tier 2, ``Fallback.solver``, PID-controlled to ``Fallback.rtol``; its error
estimate is twice the difference from a solve at a tenth of its tolerances, d-shift included).
Tier 2 is for small Lambda, where a surface can run along the shell inside a layer of thickness
~Lambda before it leaves it; that slow manifold attracts neighbouring curves at a rate
~2/Lambda per unit length, so the problem is stiff there and an explicit scheme with few steps is
unstable. Each tier sits in a ``lax.while_loop`` that runs while some lane still needs it
(``gated``): a batch without hard lanes never runs it, and under vmap a hard lane never changes
the results of the others (every output is selected per lane). A batch *with* a hard lane pays
the tier for all its lanes (vmap runs lanes in lockstep), so sweeps should group hard cases.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .root import chord_distance, lane_valid, newton, safe_parameters, two_stage, two_stage_fixed
from .schemes import PROGRAM, Scheme, check_scheme, fallback_scheme, fixed, refined_steps
from .settings import SolverSettings
from .shoot import FILL, SHELL, features
from .status import Status


def _fill_shift(p, G, dG):
    """The error of the points (units of R) that the remaining fill residual implies: the shift of
    d that would remove it (residual over dfill/dd) times the largest dpoint/dd."""
    slope = jnp.where(dG[FILL] == 0, 1.0, dG[FILL])
    return jnp.abs((G[FILL] - p[2]) / slope) * jnp.max(jnp.abs(dG[:6]))


def error_estimate(d, p, G, dG, check: Scheme | None, checked=None):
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
    check integration that diffrax did not finish gives an infinite estimate. ``checked``: the
    check scheme's (G, ok) at d where the root find integrated it already (``two_stage_fixed``
    with a fused check).
    """
    res = jnp.max(jnp.abs(G[SHELL])) + _fill_shift(p, G, dG)
    if check is None:
        return res
    Gc, ok = features(d, p[0], p[1], p[3:], check) if checked is None else checked
    delta = Gc - G
    shift = delta[FILL] / jnp.where(dG[FILL] == 0, 1.0, dG[FILL])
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


def solve_primal(p, settings: SolverSettings, law):
    """Solve one lane, ``p`` = (Lambda, mu, alpha, *k), through the tiers of ``settings`` for the
    flux law ``law``.

    Returns:
        d (units of R), the features G (11,) and info = (Newton iterations, status, tier, error
        estimate in units of R, fill residual), all float; an invalid lane has NaN d, G and error.
    """
    valid = lane_valid(p, law)
    p = safe_parameters(p, law)
    d0 = chord_distance(p[2])
    check = check_scheme(settings, settings.primary.n_steps, law)
    if check is not None and PROGRAM["fixed_newton"] and PROGRAM["fused_check"]:
        d, G, dG, n, conv, integ, checked = two_stage_fixed(p, d0, settings, law, check)
        err = error_estimate(d, p, G, dG, check, checked)
    else:
        d, G, dG, n, conv, integ = two_stage(p, d0, settings, law)
        err = error_estimate(d, p, G, dG, check)
    tier = jnp.zeros((), jnp.int32)
    if settings.fallback is not None and settings.primary.n_steps is not None:
        n3 = refined_steps(settings)

        def refine(state):  # tier 1: three times the steps, same explicit scheme
            p, d0, d, G, n, conv, integ, err, tier = state
            start = jnp.where(conv, d, d0)  # a diverged iterate is no guess
            d2, G2, dG2, n2, conv2, integ2 = newton(
                p, start, fixed(settings, n3, law), settings, settings.root.max_newton
            )
            err2 = error_estimate(d2, p, G2, dG2, check_scheme(settings, n3, law))
            return p, d0, d2, G2, n + n2, conv2, integ2, err2, jnp.ones_like(tier)

        state = gated(valid & ~(conv & (err <= settings.tol)), refine, (p, d0, d, G, n, conv, integ, err, tier))
        _, _, d, G, n, conv, integ, err, tier = state
    if settings.fallback is not None:

        def implicit(state):  # tier 2: adaptive L-stable implicit scheme (the stiff layer)
            p, d0, d, G, n, conv, integ, err, tier = state
            start = jnp.where(conv, d, d0)
            d2, G2, dG2, n2, conv2, integ2 = newton(
                p, start, fallback_scheme(settings, law), settings, 3 * settings.root.max_newton
            )
            err2 = error_estimate(d2, p, G2, dG2, fallback_scheme(settings, law, tighter=True))
            return p, d0, d2, G2, n + n2, conv2, integ2, err2, jnp.full_like(tier, 2)

        state = gated(valid & ~(conv & (err <= settings.tol)), implicit, (p, d0, d, G, n, conv, integ, err, tier))
        _, _, d, G, n, conv, integ, err, tier = state
    finite = jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    status = jnp.where(
        ~valid,
        int(Status.INVALID_INPUT),
        jnp.where(
            ~integ,
            int(Status.INTEGRATION_FAILED),
            jnp.where(
                ~finite,
                int(Status.NON_FINITE),
                jnp.where(
                    ~conv,
                    int(Status.NOT_CONVERGED),
                    jnp.where(err <= settings.tol, int(Status.OK), int(Status.INACCURATE)),
                ),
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
            G[FILL] - p[2],
        ]
    )
    return d, G, info
