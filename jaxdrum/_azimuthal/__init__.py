"""Azimuthal (cross-sectional) surface models: the seam (``base``) and the built-in models."""

from .base import AbstractAzimuthalModel, AbstractFluxLaw
from .chord import Chord
from .layer import FlowingLayer, Taberlet, layer_profile
from .public import azimuthal, differentiable_curve, solve_surface, surface_curve, surface_curve_at
from .rajchenbach import Rajchenbach, overturn_coefficient
from .zik import Zik

#: scene name -> model class (strings become objects only where a scene is read)
AZIMUTHAL_MODELS = {cls.name: cls for cls in (Zik, Rajchenbach, Chord, FlowingLayer, Taberlet)}

__all__ = [
    "AZIMUTHAL_MODELS",
    "AbstractAzimuthalModel",
    "AbstractFluxLaw",
    "Chord",
    "FlowingLayer",
    "Rajchenbach",
    "Taberlet",
    "Zik",
    "azimuthal",
    "differentiable_curve",
    "layer_profile",
    "overturn_coefficient",
    "solve_surface",
    "surface_curve",
    "surface_curve_at",
]
