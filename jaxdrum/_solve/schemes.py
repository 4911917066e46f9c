"""How one shot is integrated: ``Scheme`` (solver, steps or tolerances, shot geometry), the schemes
of the solve's stages and fallback tiers derived from ``SolverSettings``, and ``integrate``, one
diffrax solve of a segment over t in [0, 1]: fixed steps as a ``lax.scan`` of the diffrax solver's
``step`` (``fixed_steps``; no while loop, the trip count is known), adaptive steps and sampled
curves through ``diffeqsolve``.

The tiers: 0 the primary scheme (``n_steps`` fixed steps per branch, a third of them on the
arc-length segment), 1 the same solver with three times the steps, 2 the adaptive implicit
fallback (``Fallback.solver``, PID-controlled to ``Fallback.rtol``). The first Newton stage uses a
coarse scheme (a third of the steps), the error estimate a check scheme (a quarter fewer steps).
"""

from __future__ import annotations

import math

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .settings import Fallback, SolverSettings

#: How the fixed-step program is built (read at trace time; ``benchmarks/primary_program.py``
#: switches them one at a time to measure each against the while-loop program, and
#: benchmarks/results/primary_program.md has what each measured):
#: ``scan``: fixed steps as a ``lax.scan`` of the diffrax solver's ``step`` (else ``diffeqsolve``):
#: the same time per case, 2-4x shorter trace and compile, kept;
#: ``fixed_newton``: the root find as fixed-count scans masked per lane (``root.two_stage_fixed``,
#: ``root.FIXED_ITERATIONS``), else optimistix's converged while loops: 1.5-2.8x slower per case at
#: (4, 3) iterations, since the loops stop after 2-3 on the core range, so off;
#: ``fused_check``: with ``fixed_newton``, the error estimate's check integration in the same scan
#: as the final evaluation at the returned d (``fixed_steps_pair``): off with it.
PROGRAM = {"scan": True, "fixed_newton": False, "fused_check": False}


def _stepper(solver):
    """The solver whose ``step`` the scan calls: a Runge-Kutta solver's loop over its stages as a
    ``lax.while_loop`` (``scan_kind="lax"``), as ``diffrax.ForwardMode`` sets it for
    ``diffeqsolve`` (``diffrax/_adjoint.py``, ``ForwardMode.loop``: diffrax's default, a
    checkpointed loop, is a ``custom_vjp`` and cannot be differentiated in forward mode)."""
    if isinstance(solver, dfx.AbstractRungeKutta) and solver.scan_kind is None:
        return eqx.tree_at(lambda s: s.scan_kind, solver, "lax", is_leaf=lambda x: x is None)
    return solver


def fixed_steps(term, y0, args, solver, n_steps):
    """``n_steps`` steps of size 1 / n_steps over t in [0, 1] of the diffrax ``solver``, as a
    ``lax.scan`` of its ``step`` (no while loop: the trip count is known).

    The manual-stepping interface of diffrax (https://docs.kidger.site/diffrax/usage/manual-stepping,
    ``AbstractSolver.init``/``step`` at https://docs.kidger.site/diffrax/api/solvers/abstract_solvers):
    ``state = solver.init(term, t0, t1, y0, args)``, then ``y1, y_error, dense_info, state,
    result = solver.step(term, t0, t1, y0, args, state, made_jump=False)`` per step; an FSAL scheme
    (Tsit5, Dopri5/8) carries its last stage in ``state`` and evaluates the first stage on the
    first step only (``diffrax/_solver/runge_kutta.py``, ``AbstractRungeKutta.init``/``step``).
    The step times are t_i = i / n_steps (``diffeqsolve`` with ``ConstantStepSize`` accumulates
    t0 + dt0, so the two programs agree to rounding).

    Returns:
        The state at t = 1 and whether every step succeeded (an implicit scheme's stage solves).
    """
    solver = _stepper(solver)
    h = 1.0 / n_steps
    state = solver.init(term, 0.0, h, y0, args)

    def body(carry, i):
        y, state, ok = carry
        t0 = i * h
        t1 = jnp.where(i == n_steps - 1, 1.0, (i + 1) * h)
        y, _, _, state, result = solver.step(term, t0, t1, y, args, state, made_jump=False)
        return (y, state, ok & (result == dfx.RESULTS.successful)), None

    steps = jnp.arange(n_steps, dtype=jnp.result_type(float))
    (y, _, ok), _ = jax.lax.scan(body, (y0, state, jnp.array(True)), steps)
    return y, ok


def fixed_steps_pair(term, y0s, argss, solver, ns):
    """Two fixed-step integrations over t in [0, 1] of the same ``term`` and diffrax ``solver``
    in ONE ``lax.scan``: from ``y0s[j]`` with ``argss[j]`` in ``ns[j]`` steps. The scan runs
    q = gcd(ns) macro steps, each taking ns[j] / q steps of each (as ``fixed_steps``, same
    step times), so the two share one loop and XLA schedules their stages together.

    Returns:
        ((y_0, ok_0), (y_1, ok_1)): the states at t = 1 and whether every step succeeded.
    """
    solver = _stepper(solver)
    q = math.gcd(*ns)
    reps = [n // q for n in ns]
    states = [solver.init(term, 0.0, 1.0 / n, y, a) for y, a, n in zip(y0s, argss, ns)]

    def body(carry, j):
        out = []
        for (y, state, ok), args, n, rep in zip(carry, argss, ns, reps):
            h = 1.0 / n
            for r in range(rep):
                i = j * rep + r
                t1 = jnp.where(i == n - 1, 1.0, (i + 1) * h)
                y, _, _, state, result = solver.step(term, i * h, t1, y, args, state, made_jump=False)
                ok = ok & (result == dfx.RESULTS.successful)
            out.append((y, state, ok))
        return tuple(out), None

    init = tuple((y, st, jnp.array(True)) for y, st in zip(y0s, states))
    final, _ = jax.lax.scan(body, init, jnp.arange(q, dtype=jnp.result_type(float)))
    return tuple((y, ok) for y, _, ok in final)


def integrate(term, y0, args, solver, n_steps, rtol, atol, max_steps, saveat=None):
    """Integrate ``term`` from ``y0`` over t in [0, 1] with the diffrax ``solver`` (an object of
    ``SOLVERS``): ``n_steps`` fixed steps (a ``lax.scan`` of the solver's ``step``,
    ``fixed_steps``, where only the end state is wanted), or adaptive steps (``n_steps`` None) to
    ``rtol``/``atol`` with at most ``max_steps``; forward-mode adjoint, no exception on failure.

    Returns:
        The state at t = 1 (or at the times of ``saveat``) and whether diffrax succeeded.
    """
    if n_steps is not None and saveat is None and PROGRAM["scan"]:
        return fixed_steps(term, y0, args, solver, n_steps)
    if n_steps is None:
        controller, dt0, cap = dfx.PIDController(rtol=rtol, atol=atol), None, max_steps
    else:
        controller, dt0, cap = dfx.ConstantStepSize(), 1.0 / n_steps, n_steps
    sol = dfx.diffeqsolve(
        term,
        solver,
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


class Scheme(eqx.Module):
    """How one shot is integrated: the primary (fixed-step) or the fallback (adaptive) scheme."""

    law: object = eqx.field(static=True)  # the flux law (an AbstractFluxLaw)
    solver: object = eqx.field(static=True)  # a diffrax solver (an object of SOLVERS)
    n_arc: int | None = eqx.field(static=True)
    n_lambda: int | None = eqx.field(static=True)
    rtol: float = eqx.field(static=True)
    atol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    ell: float = eqx.field(static=True)
    arc_fraction: float = eqx.field(static=True)


def fixed(settings: SolverSettings, n: int | None, law) -> Scheme:
    """The primary scheme with n fixed steps per branch (one third on the arc-length segment)."""
    n_arc = None if n is None else max(1, n // 3)
    return Scheme(
        law,
        settings.primary.solver,
        n_arc,
        None if n is None else n - n_arc,
        settings.primary.rtol,
        settings.primary.atol,
        settings.max_steps,
        settings.ell,
        settings.arc_fraction,
    )


def primary(settings: SolverSettings, law) -> Scheme:
    """The primary scheme (tier 0) of ``settings`` for the flux law ``law``."""
    return fixed(settings, settings.primary.n_steps, law)


def coarse_scheme(settings: SolverSettings, law) -> Scheme | None:
    """Scheme of the first Newton stage (a third of the steps), None for adaptive solves."""
    return None if settings.primary.n_steps is None else fixed(settings, max(2, settings.primary.n_steps // 3), law)


def check_scheme(settings: SolverSettings, n: int | None, law) -> Scheme | None:
    """The scheme with n - max(1, n // 4) steps whose features, compared with those of n steps at
    the same d, estimate the error (None for adaptive solves)."""
    return None if n is None else fixed(settings, max(2, n - max(1, n // 4)), law)


def refined_steps(settings: SolverSettings) -> int | None:
    """Step count of the second tier: three times the primary one."""
    return None if settings.primary.n_steps is None else 3 * settings.primary.n_steps


def fallback_scheme(settings: SolverSettings, law, tighter: bool = False) -> Scheme:
    """The adaptive implicit scheme of tier 2; ``tighter``: at a tenth of its tolerances, the
    solve whose difference estimates tier 2's error (the end-point residual alone misses errors
    where a branch leaves the shell at a grazing angle, the very case tier 2 is for)."""
    tier2 = Fallback() if settings.fallback is None else settings.fallback
    rtol = tier2.rtol * (0.1 if tighter else 1.0)
    return Scheme(
        law,
        tier2.solver,
        None,
        None,
        rtol,
        rtol * 1e-2,
        settings.max_steps,
        settings.ell,
        settings.arc_fraction,
    )


def tier_schemes(settings: SolverSettings, law) -> list[Scheme]:
    """The scheme of each fallback tier (0 primary, 1 three times the steps, 2 adaptive implicit)."""
    n3 = refined_steps(settings)
    first = primary(settings, law)
    return [first, fixed(settings, n3, law) if n3 is not None else first, fallback_scheme(settings, law)]
