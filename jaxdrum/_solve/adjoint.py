"""Derivatives of the solve: a ``jax.custom_jvp`` built on the implicit function theorem, and the
equinox patch that keeps host callbacks out of the traced programs.

With G(d, p) the features of the curve shot from ``d`` and F = G_fill - alpha, dd/dp = -F_p / F_d
and dG/dp = G_d dd/dp + G_p, all from one ``jacfwd`` of G at the solution (with the scheme of the
tier the lane used). The tangent is a matrix product, so JAX transposes it and ``jax.grad`` works
too. Lanes that are invalid or did not converge get zero tangents (their status says why); an ok
lane whose Jacobian is not finite gets zero tangents and the status ``derivative_non_finite``.
"""

from __future__ import annotations

import contextlib
import functools

import jax
import jax.numpy as jnp

from .root import safe_parameters
from .schemes import fallback_scheme, fixed, primary, refined_steps
from .settings import SolverSettings
from .shoot import FILL, features
from .status import Status
from .tiers import gated, solve_primal


def _jacobian(d, p, settings: SolverSettings, tier, law):
    """dG/d(d, Lambda, mu, *k), shape (11, 3 + len(k)), with the scheme of the tier the lane was
    solved in."""

    def jac(scheme, d, p):
        if p.shape[0] == 3:  # no extra parameters (Zik's law): the program as it was before flux laws
            x = jnp.stack([d, p[0], p[1]])
            return jax.jacfwd(lambda x: features(x[0], x[1], x[2], p[3:], scheme)[0])(x)
        x = jnp.concatenate([jnp.stack([d, p[0], p[1]]), p[3:]])
        return jax.jacfwd(lambda x: features(x[0], x[1], x[2], x[3:], scheme)[0])(x)

    J = jac(primary(settings, law), d, p)
    if settings.fallback is not None and settings.primary.n_steps is not None:
        scheme = fixed(settings, refined_steps(settings), law)
        J = gated(tier == 1, lambda c: (c[0], c[1], jac(scheme, c[0], c[1])), (d, p, J))[2]
    if settings.fallback is not None:
        J = gated(tier == 2, lambda c: (c[0], c[1], jac(fallback_scheme(settings, law), c[0], c[1])), (d, p, J))[2]
    return J


@contextlib.contextmanager
def runtime_errors_as_nan():
    """Trace with equinox's runtime errors returning NaN instead of raising through a host callback.

    lineax differentiates a linear solve with ``throw=True`` unconditionally, so forward mode
    through the implicit (Kvaerno5) tier's stage solves puts an ``error_if`` (a Python host
    callback) in the program, and JAX does not write programs with host callbacks to the
    persistent compilation cache. Every failure is reported through ``status`` already (a NaN tangent of a
    failed stage solve makes the lane's Jacobian non-finite, and its tangent is then zeroed), so
    nothing is lost. equinox reads ``EQX_ON_ERROR`` at trace time; it is restored afterwards, and
    ``tests/solve/test_solver_internals.py`` checks that the compiled programs hold no host callback.
    """
    import equinox._errors as eqx_errors

    old = eqx_errors.EQX_ON_ERROR
    eqx_errors.EQX_ON_ERROR = "nan"
    try:
        yield
    finally:
        eqx_errors.EQX_ON_ERROR = old


@functools.cache
def solver_for(settings: SolverSettings, law):
    @jax.custom_jvp
    def solve(p):
        with runtime_errors_as_nan():
            return solve_primal(p, settings, law)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        with runtime_errors_as_nan():
            return _solve_jvp(primals, tangents)

    def _solve_jvp(primals, tangents):
        (p,), (dp,) = primals, tangents
        d, G, info = solve(p)
        ok = info[1] == int(Status.OK)
        safe_p = safe_parameters(p, law)
        J = _jacobian(jnp.where(ok, d, 0.0), safe_p, settings, jnp.round(info[2]).astype(jnp.int32), law)
        # an ok lane whose Jacobian is not finite (or whose dfill/dd vanishes) has no derivative:
        # its status says so (derivative_non_finite) and its tangent is zero, so that a loss
        # summed over lanes stays finite while a fit sees the lane failed
        usable = ok & jnp.all(jnp.isfinite(J)) & (J[FILL, 0] != 0)
        J = jnp.where(usable, J, 0.0)
        info = info.at[1].set(jnp.where(ok & ~usable, float(Status.DERIVATIVE_NON_FINITE), info[1]))
        # columns of G_p: Lambda, mu, alpha (G does not depend on it), then the law's k
        zero = jnp.zeros((J.shape[0], 1), J.dtype)
        if p.shape[0] == 3:
            G_d, G_p = J[:, 0], jnp.concatenate([J[:, 1:], zero], axis=1)
            e_alpha = jnp.array([0.0, 0.0, 1.0], p.dtype)
        else:
            G_d, G_p = J[:, 0], jnp.concatenate([J[:, 1:3], zero, J[:, 3:]], axis=1)
            e_alpha = jnp.zeros(p.shape, p.dtype).at[2].set(1.0)
        F_p = G_p[FILL] - e_alpha  # F = fill - alpha
        F_d = jnp.where(usable, G_d[FILL], 1.0)
        dd_dp = -F_p / F_d  # implicit function theorem
        dG_dp = G_d[:, None] * dd_dp[None, :] + G_p
        return (d, G, info), (dd_dp @ dp, dG_dp @ dp, jnp.zeros_like(info))

    return solve
