"""Composing the models into outputs: the model registry (``registry``: ``Models``,
``models_from_names``) and the forward model (``simulator``: ``simulate``, ``compiled_simulator``)."""

from .registry import Models, models_from_names
from .simulator import EFFECTS, SENSITIVITY_OUTPUTS, compiled_simulator, simulate

__all__ = [
    "EFFECTS",
    "Models",
    "SENSITIVITY_OUTPUTS",
    "compiled_simulator",
    "models_from_names",
    "simulate",
]
