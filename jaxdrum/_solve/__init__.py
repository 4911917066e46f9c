"""The shooting solve of a flux law's free surface (``surface``: settings, statuses, result type,
fields, schemes, Newton stages, fallback tiers, custom JVP, sampling), the differentiable curve
(``curve``) and the slope of Zik's law (``slope``). The flux law is always an argument here: the
Zik default is the public solve's (``jaxdrum._azimuthal._public``)."""

from .curve import curve_distance
from .slope import slope_from_rhs, surface_slope
from .surface import STATUS_NAMES, AzimuthalSurface, SolverSettings, chord_distance

__all__ = [
    "AzimuthalSurface",
    "STATUS_NAMES",
    "SolverSettings",
    "chord_distance",
    "curve_distance",
    "slope_from_rhs",
    "surface_slope",
]
