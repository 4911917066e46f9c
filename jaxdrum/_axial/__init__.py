"""Axial surface models: Eq. [2] and the Chou-Lee fit (``eq2``), the seam (``base``), models."""

from .base import AbstractAxialModel
from .end_wall import EndWall, wall_weight
from .eq2 import V_disp, axial_profile, azimuthal_area, chou_lee, fit_chou_lee
from .parabola import Parabola

#: scene name -> model class
AXIAL_MODELS = {cls.name: cls for cls in (Parabola, EndWall)}

__all__ = [
    "AXIAL_MODELS",
    "AbstractAxialModel",
    "EndWall",
    "Parabola",
    "V_disp",
    "axial_profile",
    "azimuthal_area",
    "chou_lee",
    "fit_chou_lee",
    "wall_weight",
]
