"""Sampled free surfaces for figures: the curve shot from a solved inflection distance, from toe to
shoulder, with the scheme of the tier that solved it (``surface_curve``, ``surface_curve_at``)."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from .adjoint import runtime_errors_as_nan
from .core import solve_surface
from .schemes import Scheme, primary, tier_schemes
from .settings import SolverSettings
from .shoot import shoot


def sampled(d, Lam, mu, k, scheme: Scheme, n_points: int):
    """The curve shot from d, sampled from toe to shoulder: (n_points, 2), units of R."""
    half = n_points // 2 + 1
    n_a = max(2, half // 3)
    with runtime_errors_as_nan():  # diffrax checks SaveAt(ts) with an error_if
        SA, SB = shoot(d, Lam, mu, k, scheme, (n_a, half - n_a + 1))
    branch = jnp.concatenate([SA[:, :, :2], SB[1:, :, :2]], axis=0)  # (half, 2 branches, 2)
    return jnp.concatenate([branch[::-1, 1], branch[1:, 0]])[:n_points]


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
    schemes = tier_schemes(settings, law) if settings.fallback is not None else [primary(settings, law)]
    branches = [functools.partial(sampled, d, Lam, mu, k, sch, n_points) for sch in schemes]
    return jax.lax.switch(jnp.clip(surf.fallback, 0, len(branches) - 1), branches)
