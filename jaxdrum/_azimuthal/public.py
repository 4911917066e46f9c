"""The public solve: the shooting solve of ``jaxdrum._solve`` with Zik's law the default model, and
``azimuthal``, the one place physical inputs become a surface (in metres).

The model default lives here only: the solve below takes its flux law as an argument, so it needs
no model family (and the model family, which the solve serves, imports the solve, not the reverse).
"""

import jax.numpy as jnp

from .. import _solve
from .._inputs.params import Inputs
from .._inputs.validate import inputs_in_range
from .._solve import AzimuthalSurface, SolverSettings
from .._trace import TRACE_COUNTS
from .base import AbstractAzimuthalModel
from .zik import Zik


def _zik_if_none(model):
    return Zik() if model is None else model


def solve_surface(
    Lambda, mu, fill, settings: SolverSettings = SolverSettings(), model=None, parameters=()
) -> AzimuthalSurface:
    """Solve the free surface of a flux law F(s) = (1 - r^2) / Lambda (Zik's Eq. [3] by default)
    with the fill-fraction constraint, in units of the drum radius.

    Args:
        Lambda: dimensionless lumped parameter of the law (Eq. [4] for Zik's; > 0).
        mu: Mohr-Coulomb friction coefficient (dimensionless, 0 <= mu, and < sqrt(3) for Zik's law).
        fill: fill fraction alpha (dimensionless, 0 < alpha < 1).
        settings: numerical settings (static).
        model: the flux law, an ``AbstractFluxLaw`` (static; default ``Zik()``).
        parameters: the law's extra parameters ``k`` (``model.extra(inputs)``; empty for Zik's),
            traced like Lambda and mu, so they are differentiated too.

    Returns:
        ``AzimuthalSurface`` with lengths in units of R. Out-of-range inputs do not raise (so the
        function can run under vmap): they return NaN features and ``status == 2``; validate up
        front with ``jaxdrum.validate_inputs`` for an error message.

    Pure, and composes with jit, vmap, grad, jacfwd and jacrev.
    """
    return _solve.solve_surface(Lambda, mu, fill, settings, _zik_if_none(model), parameters)


def surface_curve_at(
    d,
    Lambda,
    mu,
    tier: int = 0,
    n_points: int = 201,
    settings: SolverSettings = SolverSettings(),
    model=None,
    parameters=(),
):
    """Sampled free surface from toe to shoulder, shape (n_points, 2), units of R, for a surface
    already solved: ``d`` its inflection distance (units of R), ``tier`` (static int) the fallback
    tier that solved it (``AzimuthalSurface.fallback``), ``model``/``parameters`` the flux law and
    its extra parameters (default Zik's). Compiles only that tier's scheme, so a figure of a
    solved case costs one short fixed-step integration."""
    return _solve.surface_curve_at(d, Lambda, mu, tier, n_points, settings, _zik_if_none(model), parameters)


def surface_curve(
    Lambda, mu, fill, n_points: int = 201, settings: SolverSettings = SolverSettings(), model=None, parameters=()
):
    """Sampled free surface from toe to shoulder, shape (n_points, 2), units of R (for plotting).

    Solves the surface first; only computed when asked for (the solve itself saves no dense
    output). Lanes the solve passed to a fallback tier are re-integrated with that tier's scheme.
    With a solved surface at hand, ``surface_curve_at`` is much cheaper to compile.
    """
    return _solve.surface_curve(Lambda, mu, fill, n_points, settings, _zik_if_none(model), parameters)


def differentiable_curve(
    d,
    Lambda,
    mu,
    tier,
    n_points: int = 257,
    settings: SolverSettings = SolverSettings(),
    model=None,
    parameters=(),
):
    """The free surface shot from inflection distance ``d``, sampled from toe to shoulder.

    Args:
        d: signed inflection distance (units of R), ``solve_surface(...).inflection_distance``
            (keep its gradient: that is how the fill constraint enters the derivatives).
        Lambda: dimensionless Eq. [4] parameter (> 0); mu: friction (0 <= mu < sqrt(3)).
        tier: the fallback tier that solved the surface (``solve_surface(...).fallback``; a
            traced int is fine, e.g. under vmap).
        n_points: samples (static, odd: the inflection point and (n_points - 1) / 2 on each
            branch, the ends on the shell); spacing as ``surface_curve``'s (one third of each branch's
            points on the arc-length segment next to the inflection point, the rest in the
            variable rho + ell (theta_A - theta), which concentrates them where the tangent turns).
        settings: the solver settings the surface was solved with (static).
        model: the flux law (an ``AbstractFluxLaw``; default ``Zik()``), static.
        parameters: the law's extra parameters (``model.extra(inputs)``; empty for Zik's).

    Returns:
        (n_points, 2) points (x, y) in units of R, differentiable in d, Lambda, mu and the
        parameters (forward and reverse mode). Pure; composes with jit, vmap, grad.
    """
    return _solve.differentiable_curve(d, Lambda, mu, tier, n_points, settings, _zik_if_none(model), parameters)


def azimuthal(
    inputs: Inputs, settings: SolverSettings = SolverSettings(), model: AbstractAzimuthalModel = Zik()
) -> AzimuthalSurface:
    """The cross-sectional free surface of ``inputs`` in metres (origin on the drum axis), by the
    azimuthal ``model`` (default Zik's Eq. [3])."""
    TRACE_COUNTS["azimuthal"] += 1
    # out-of-range physical inputs (R <= 0, speed at or above critical, ...): NaN Lambda, so the
    # lane reports status invalid_input with NaN features instead of a plausible wrong answer
    lam = jnp.where(inputs_in_range(inputs), model.lumped(inputs), jnp.nan)
    return model.solve(lam, inputs, settings).scaled(inputs.radius)
