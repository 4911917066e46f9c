"""The Ishigami function (Ishigami & Homma 1990) as a ``jaxdrum.sobol_indices`` model, and its exact
Sobol indices: a known answer for the sensitivity tests, independent of the drum model."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from jaxdrum._sensitivity.sobol import Model

#: Published indices of the Ishigami function with a = 7, b = 0.1, inputs uniform on [-pi, pi]
#: (Ishigami & Homma 1990; as tabulated e.g. by Saltelli et al. 2010), to 4 digits.
ISHIGAMI_INDICES = {
    "S1": np.array([0.3139, 0.4424, 0.0]),
    "ST": np.array([0.5576, 0.4424, 0.2437]),
}


def ishigami_indices(a: float = 7.0, b: float = 0.1) -> dict[str, np.ndarray]:
    """Exact first-order (S1) and total (ST) indices of the Ishigami function (dimensionless)."""
    pi = np.pi
    v1 = 0.5 * (1 + b * pi**4 / 5) ** 2
    v2 = a**2 / 8
    v13 = b**2 * pi**8 * (1 / 18 - 1 / 50)
    var = v1 + v2 + v13
    return {"S1": np.array([v1, v2, 0.0]) / var, "ST": np.array([v1 + v13, v2, v13]) / var}


def ishigami_model(a: float = 7.0, b: float = 0.1, chunk_size: int = 4096) -> Model:
    """The Ishigami function y = sin x1 + a sin^2 x2 + b x3^4 sin x1 as a ``Model`` (inputs
    ``x1, x2, x3``, output ``y``), jit-compiled and vmapped, evaluated in padded chunks like the
    drum model."""
    import jax
    import jax.numpy as jnp

    @jax.jit
    @jax.vmap
    def f(x):
        return jnp.sin(x[0]) + a * jnp.sin(x[1]) ** 2 + b * x[2] ** 4 * jnp.sin(x[0])

    def model(samples: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        X = np.stack([np.asarray(samples[k], np.float64) for k in ("x1", "x2", "x3")], axis=1)
        n = X.shape[0]
        chunk = max(1, min(chunk_size, n))
        out = []
        for lo in range(0, n, chunk):
            block = X[lo : lo + chunk]
            pad = chunk - block.shape[0]
            if pad:
                block = np.concatenate([block, np.repeat(block[:1], pad, axis=0)])
            out.append(np.asarray(f(block))[: chunk - pad])
        return {"y": np.concatenate(out)}

    return model
