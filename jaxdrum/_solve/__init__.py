"""The shooting solve of a flux law's free surface: settings (``settings``), statuses (``status``),
the result type (``result``), vector fields (``fields``), schemes (``schemes``), one shot
(``shoot``), the root find (``root``), the fallback tiers (``tiers``), derivatives (``adjoint``),
the core solve (``core``), sampling (``sample``), the differentiable curve (``curve``) and the
slope of Zik's law (``slope``). The flux law is always an argument here: the Zik default is the
public solve's (``jaxdrum._azimuthal.public``)."""

from .core import solve_surface
from .curve import curve_distance, differentiable_curve
from .result import AzimuthalSurface
from .root import chord_distance
from .sample import surface_curve, surface_curve_at
from .settings import FLAT_FIELDS, SOLVERS, Fallback, Primary, RootFind, SolverSettings, solver_named
from .slope import slope_from_rhs, surface_slope
from .status import STATUS_NAMES, STATUS_OK, Status

__all__ = [
    "AzimuthalSurface",
    "FLAT_FIELDS",
    "Fallback",
    "Primary",
    "RootFind",
    "SOLVERS",
    "STATUS_NAMES",
    "STATUS_OK",
    "SolverSettings",
    "Status",
    "solver_named",
    "chord_distance",
    "curve_distance",
    "differentiable_curve",
    "slope_from_rhs",
    "solve_surface",
    "surface_curve",
    "surface_curve_at",
    "surface_slope",
]
