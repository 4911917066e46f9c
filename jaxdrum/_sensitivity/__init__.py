"""Sobol sensitivity analysis (``sobol``: the SALib adapter, options, driver, plot and writer)."""

from .sobol import (
    SobolOptions,
    SobolResult,
    load_sensitivity_scene,
    plot_sobol,
    scene_model,
    sensitivity_study,
    sobol_indices,
    write_sobol,
)

__all__ = [
    "SobolOptions",
    "SobolResult",
    "load_sensitivity_scene",
    "plot_sobol",
    "scene_model",
    "sensitivity_study",
    "sobol_indices",
    "write_sobol",
]
