"""Synthetic profiles: the forward model at known parameters, plus stated Gaussian noise.

These are for tests and examples only. They are not measurements and must never be presented as
such (no machine-readable Chou & Lee (2009) data exist publicly).
"""

from __future__ import annotations

import numpy as np

from jaxdrum import Inputs, SolverSettings

from .predict import model_heights


def synthetic_heights(
    inputs: list[Inputs],
    z: list[np.ndarray],
    noise: float,
    seed: int,
    settings: SolverSettings = SolverSettings(),
    models=None,
) -> list[np.ndarray]:
    """``model_heights`` plus independent Gaussian noise of standard deviation ``noise`` (m),
    from ``numpy.random.default_rng(seed)``."""
    rng = np.random.default_rng(seed)
    return [y + rng.normal(0.0, noise, y.shape) for y in model_heights(inputs, z, settings, models)]


def sample_cross_section(curve: np.ndarray, n_points: int, noise: float, seed: int, span=(0.04, 0.96)) -> np.ndarray:
    """``n_points`` points (m) equally spaced in arc length along a dense ``curve`` (m) between
    the fractions ``span`` of its length (away from the shell, so noise keeps them inside the
    drum), plus independent Gaussian noise of standard deviation ``noise`` (m) on x and on y
    (``numpy.random.default_rng(seed)``): the distance of a point from the curve then has
    standard deviation ``noise`` too. Returns (n_points, 2)."""
    seg = np.hypot(*np.diff(curve, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.linspace(span[0], span[1], n_points) * arc[-1]
    pts = np.stack([np.interp(s, arc, curve[:, 0]), np.interp(s, arc, curve[:, 1])], axis=1)
    rng = np.random.default_rng(seed)
    return pts + rng.normal(0.0, noise, pts.shape)
