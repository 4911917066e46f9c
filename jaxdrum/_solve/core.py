"""The core solve: the free surface of a flux law given explicitly (``solve_surface``); the public
``jaxdrum.solve_surface`` (``jaxdrum._azimuthal.public``) is this with Zik's law the default."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .adjoint import solver_for
from .result import AzimuthalSurface
from .settings import SolverSettings
from .shoot import FILL, LEN


def _parameter_vector(Lambda, mu, fill, k):
    dtype = jnp.result_type(float)
    base = jnp.stack([jnp.asarray(Lambda, dtype), jnp.asarray(mu, dtype), jnp.asarray(fill, dtype)])
    k = jnp.asarray(k, dtype).reshape(-1)
    return base if k.shape[0] == 0 else jnp.concatenate([base, k])


def solve_surface(Lambda, mu, fill, settings: SolverSettings, model, parameters=()) -> AzimuthalSurface:
    """Solve the free surface of the flux law ``model``, F(s) = (1 - r^2) / Lambda, with the
    fill-fraction constraint, in units of the drum radius (the public ``jaxdrum.solve_surface``,
    ``jaxdrum._azimuthal.public``, is this with Zik's law the default model).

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
    d, G, info = solver_for(settings, law)(p)
    stop = jax.lax.stop_gradient
    return AzimuthalSurface(
        x_mid=G[0],
        y_mid=G[1],
        x_end=G[2],
        y_end=G[3],
        x_start=G[4],
        y_start=G[5],
        fill=G[FILL],
        fill_residual=stop(info[4]),
        inflection_distance=d,
        branch_lengths=G[LEN],
        newton_steps=stop(info[0]).astype(jnp.int32),
        status=stop(info[1]).astype(jnp.int32),
        fallback=stop(info[2]).astype(jnp.int32),
        error=stop(info[3]),
    )
