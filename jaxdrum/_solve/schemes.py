"""How one shot is integrated: ``Scheme`` (solver, steps or tolerances, shot geometry), the schemes
of the solve's stages and fallback tiers derived from ``SolverSettings``, and ``integrate``, one
diffrax solve of a segment over t in [0, 1].

The tiers: 0 the primary scheme (``n_steps`` fixed steps per branch, a third of them on the
arc-length segment), 1 the same solver with three times the steps, 2 the adaptive implicit
fallback (``Fallback.solver``, PID-controlled to ``Fallback.rtol``). The first Newton stage uses a
coarse scheme (a third of the steps), the error estimate a check scheme (a quarter fewer steps).
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx

from .settings import Fallback, SolverSettings


def integrate(term, y0, args, solver, n_steps, rtol, atol, max_steps, saveat=None):
    """Integrate ``term`` from ``y0`` over t in [0, 1] with the diffrax ``solver`` (an object of
    ``SOLVERS``): ``n_steps`` fixed steps, or adaptive steps (``n_steps`` None) to ``rtol``/``atol``
    with at most ``max_steps``; forward-mode adjoint, no exception on failure.

    Returns:
        The state at t = 1 (or at the times of ``saveat``) and whether diffrax succeeded.
    """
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
