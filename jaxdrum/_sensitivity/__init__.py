"""Sobol sensitivity analysis: the SALib adapter (``sobol``), the ``[ranges]`` / ``[sobol]`` tables
(``options``), the drum as a model and the study (``driver``), the bar chart (``plot``) and the
files (``writer``)."""

from .driver import load_sensitivity_scene, scene_model, sensitivity_study
from .options import SobolOptions
from .plot import plot_sobol
from .sobol import SobolResult, sobol_indices
from .writer import write_sobol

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
