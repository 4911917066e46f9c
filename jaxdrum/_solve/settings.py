"""Numerical settings of the shooting solve, built from objects (as diffrax and optimistix do).

``SolverSettings(primary=Primary(...), root=RootFind(...), fallback=Fallback(...))``: the primary
scheme, the root find on the inflection distance and the fallback tiers are small hashable
``equinox.Module`` objects with static fields, each validated on construction. The ODE schemes are
diffrax solver objects from ``SOLVERS`` (a name -> object table: names become objects only where a
scene file is read). The flat keyword form of earlier versions, ``SolverSettings(solver="tsit5",
n_steps=24, rtol=..., fallback=False, ...)``, builds the same objects, and the flat names read back
(``settings.solver`` is the scheme's name, ``settings.n_steps`` the primary step count, ...);
``flat()`` is the table results.json writes.
"""

from __future__ import annotations

import diffrax as dfx
import equinox as eqx
import optimistix as optx

from .._errors import InputError

# Newton per implicit stage; the tolerances are on the stage equations, not the solution: tighter
# ones cannot be met in float64 where the layer is stiff, and every failure rejects a step
_STAGE_NEWTON = optx.Newton(rtol=1e-5, atol=1e-9)

#: The Runge-Kutta schemes a solve may use, by the name scene files give them.
SOLVERS = {
    "euler": dfx.Euler(),
    "heun": dfx.Heun(),
    "midpoint": dfx.Midpoint(),
    "ralston": dfx.Ralston(),
    "bosh3": dfx.Bosh3(),
    "tsit5": dfx.Tsit5(),
    "dopri5": dfx.Dopri5(),
    "dopri8": dfx.Dopri8(),
    "kvaerno3": dfx.Kvaerno3(root_finder=_STAGE_NEWTON),
    "kvaerno5": dfx.Kvaerno5(root_finder=_STAGE_NEWTON),
}

#: The flat setting names (scene files' ``[simulate.settings]`` keys, results.json's order).
FLAT_FIELDS = (
    "solver",
    "n_steps",
    "rtol",
    "atol",
    "tol",
    "newton_rtol",
    "newton_atol",
    "max_newton",
    "fallback",
    "fallback_solver",
    "fallback_rtol",
    "max_steps",
    "ell",
    "arc_fraction",
)


def solver_named(name: str, field: str = "solver"):
    """The diffrax scheme called ``name`` in ``SOLVERS``.

    Raises:
        InputError: ``name`` is not a key of ``SOLVERS`` (the message names ``field``).
    """
    if not isinstance(name, str) or name not in SOLVERS:
        raise InputError(f"{field} = {name!r} is not known: use one of {sorted(SOLVERS)}")
    return SOLVERS[name]


def solver_name(solver) -> str:
    """The ``SOLVERS`` name of a diffrax scheme object (one of its values)."""
    for name, known in SOLVERS.items():
        if known == solver:
            return name
    raise InputError(f"solver = {solver!r} is not known: use one of the schemes of SOLVERS, {sorted(SOLVERS)}")


def _check_solver(field: str, solver) -> None:
    if isinstance(solver, str) or not any(solver == known for known in SOLVERS.values()):
        raise InputError(f"{field} = {solver!r} is not known: use one of {sorted(SOLVERS)} (the objects of SOLVERS)")


def _check_unit(field: str, value) -> None:
    if not (0.0 < value < 1.0):
        raise InputError(f"{field} = {value!r} must be in (0, 1)")


class Primary(eqx.Module):
    """The primary scheme: the diffrax solver and its steps.

    Attributes:
        solver: diffrax scheme, one of the objects of ``SOLVERS`` (explicit ``euler``, ``heun``,
            ``midpoint``, ``ralston``, ``bosh3``, ``tsit5``, ``dopri5``, ``dopri8``, or implicit
            ``kvaerno3``, ``kvaerno5``).
        n_steps: fixed steps per branch (an integer >= 2), one third on the arc-length segment and
            two thirds on the lambda segment; ``None`` selects adaptive steps (PID controller).
        rtol: relative tolerance of adaptive steps (dimensionless, in (0, 1)).
        atol: absolute tolerance of adaptive steps (units of R, in (0, 1)).

    Raises:
        InputError: a field out of its range.
    """

    solver: object = eqx.field(static=True, default=SOLVERS["tsit5"])
    n_steps: int | None = eqx.field(static=True, default=24)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-12)

    def __check_init__(self):
        _check_solver("solver", self.solver)
        n = self.n_steps
        if n is not None and not (isinstance(n, int) and n >= 2):
            raise InputError(f"n_steps = {n!r} must be an integer >= 2 or None (adaptive)")
        _check_unit("rtol", self.rtol)
        _check_unit("atol", self.atol)


class RootFind(eqx.Module):
    """The Newton root find on the inflection distance ``d`` that meets the fill fraction.

    Attributes:
        rtol: relative tolerance on the step in ``d`` (dimensionless, in (0, 1)).
        atol: absolute tolerance on the step in ``d`` and the fill residual (in (0, 1)).
        max_newton: iteration cap of each root-find stage (>= 1); the implicit tier gets three
            times as many.

    Raises:
        InputError: a field out of its range.
    """

    rtol: float = eqx.field(static=True, default=1e-9)
    atol: float = eqx.field(static=True, default=1e-7)
    max_newton: int = eqx.field(static=True, default=8)

    def __check_init__(self):
        _check_unit("newton_rtol", self.rtol)
        _check_unit("newton_atol", self.atol)
        if self.max_newton < 1:
            raise InputError(f"max_newton = {self.max_newton!r} must be >= 1")


class Fallback(eqx.Module):
    """The fallback tiers of lanes whose error estimate exceeds ``SolverSettings.tol`` (or that did
    not converge): tier 1 the primary scheme with three times the steps (fixed steps only), tier 2
    the adaptive scheme below.

    Attributes:
        solver: diffrax scheme of tier 2, one of the objects of ``SOLVERS`` (default
            ``kvaerno5``: L-stable, for the stiff layer along the shell at small Lambda).
        rtol: PID relative tolerance of tier 2 (in (0, 1); its atol is rtol / 100).

    Raises:
        InputError: a field out of its range.
    """

    solver: object = eqx.field(static=True, default=SOLVERS["kvaerno5"])
    rtol: float = eqx.field(static=True, default=1e-11)

    def __check_init__(self):
        _check_solver("fallback_solver", self.solver)
        _check_unit("fallback_rtol", self.rtol)


_UNSET = object()


class SolverSettings(eqx.Module):
    """Numerical settings of the shooting solve (all static: each distinct value compiles once).

    Built from objects, ``SolverSettings(primary=Primary(...), root=RootFind(...),
    fallback=Fallback(...))``, or from the flat keywords (``SolverSettings(solver="tsit5",
    n_steps=12, tol=1e-6)``), which override the fields of the objects given (so
    ``dataclasses.replace(settings, n_steps=None)`` works). The flat names read back as properties.

    Args:
        primary: the primary scheme (default ``Primary()``: Tsit5, 24 fixed steps).
        root: the root find (default ``RootFind()``).
        fallback: the fallback tiers, ``Fallback()`` (the default, also given by ``True``) or
            ``None`` (also ``False``): no fallback.
        tol: largest accepted error estimate (units of R, in (0, 1), see
            ``AzimuthalSurface.error``); a lane above it goes to the fallback, and a fallback lane
            above it is ``inaccurate``.
        max_steps: step cap of each adaptive segment (>= 1).
        ell: weight of the tangent angle in the lambda variable (units of R per radian, >= 0).
        arc_fraction: length of the arc-length segment as a fraction of the half chord (in (0, 0.5)).
        solver: flat form of ``primary.solver``, a ``SOLVERS`` name or object.
        n_steps: flat form of ``primary.n_steps``.
        rtol: flat form of ``primary.rtol``.
        atol: flat form of ``primary.atol``.
        newton_rtol: flat form of ``root.rtol``.
        newton_atol: flat form of ``root.atol``.
        max_newton: flat form of ``root.max_newton``.
        fallback_solver: flat form of ``fallback.solver``, a ``SOLVERS`` name or object (checked,
            and unused without a fallback).
        fallback_rtol: flat form of ``fallback.rtol`` (checked, and unused without a fallback).

    Raises:
        InputError: a setting out of its range (the message names it, its value and the range).
    """

    primary: Primary = eqx.field(static=True)
    root: RootFind = eqx.field(static=True)
    fallback: Fallback | None = eqx.field(static=True)
    tol: float = eqx.field(static=True)
    max_steps: int = eqx.field(static=True)
    ell: float = eqx.field(static=True)
    arc_fraction: float = eqx.field(static=True)

    def __init__(
        self,
        primary: Primary | None = None,
        root: RootFind | None = None,
        fallback: Fallback | bool | None = True,
        tol: float = 1e-8,
        max_steps: int = 4096,
        ell: float = 1.0,
        arc_fraction: float = 0.4,
        *,
        solver=None,
        n_steps=_UNSET,
        rtol=None,
        atol=None,
        newton_rtol=None,
        newton_atol=None,
        max_newton=None,
        fallback_solver=None,
        fallback_rtol=None,
    ):
        def given(**kw):
            return {k: v for k, v in kw.items() if v is not None and v is not _UNSET}

        if isinstance(solver, str):
            solver = solver_named(solver)
        if isinstance(fallback_solver, str):
            fallback_solver = solver_named(fallback_solver, "fallback_solver")
        primary = Primary() if primary is None else primary
        changes = given(solver=solver, rtol=rtol, atol=atol)
        if n_steps is not _UNSET:
            changes["n_steps"] = n_steps
        if changes:
            primary = Primary(**{**_fields(primary), **changes})
        root = RootFind() if root is None else root
        changes = given(rtol=newton_rtol, atol=newton_atol, max_newton=max_newton)
        if changes:
            root = RootFind(**{**_fields(root), **changes})
        changes = given(solver=fallback_solver, rtol=fallback_rtol)
        if fallback is True:
            fallback = Fallback()
        elif fallback is False:
            fallback = None
        elif fallback is not None and not isinstance(fallback, Fallback):
            raise InputError(f"fallback = {fallback!r} must be true, false, a Fallback or None")
        if changes:
            checked = Fallback(**{**_fields(Fallback() if fallback is None else fallback), **changes})
            fallback = None if fallback is None else checked
        self.primary, self.root, self.fallback = primary, root, fallback
        self.tol, self.max_steps, self.ell, self.arc_fraction = tol, max_steps, ell, arc_fraction

    def __check_init__(self):
        for name, cls in (("primary", Primary), ("root", RootFind)):
            if not isinstance(getattr(self, name), cls):
                raise InputError(f"{name} = {getattr(self, name)!r} must be a {cls.__name__}")
        _check_unit("tol", self.tol)
        if self.max_steps < 1:
            raise InputError(f"max_steps = {self.max_steps!r} must be >= 1")
        if self.ell < 0:
            raise InputError(f"ell = {self.ell!r} must be >= 0")
        if not (0.0 < self.arc_fraction < 0.5):
            raise InputError(f"arc_fraction = {self.arc_fraction!r} must be in (0, 0.5)")

    # the flat names, read back
    @property
    def solver(self) -> str:
        """Name of the primary scheme (a ``SOLVERS`` key)."""
        return solver_name(self.primary.solver)

    @property
    def n_steps(self) -> int | None:
        """Fixed steps per branch of the primary scheme (None: adaptive)."""
        return self.primary.n_steps

    @property
    def rtol(self) -> float:
        """Relative tolerance of an adaptive primary scheme."""
        return self.primary.rtol

    @property
    def atol(self) -> float:
        """Absolute tolerance of an adaptive primary scheme (units of R)."""
        return self.primary.atol

    @property
    def newton_rtol(self) -> float:
        """Relative tolerance of the root find."""
        return self.root.rtol

    @property
    def newton_atol(self) -> float:
        """Absolute tolerance of the root find."""
        return self.root.atol

    @property
    def max_newton(self) -> int:
        """Iteration cap of each root-find stage."""
        return self.root.max_newton

    @property
    def fallback_solver(self) -> str:
        """Name of tier 2's scheme (the default's without a fallback)."""
        return solver_name((self.fallback or Fallback()).solver)

    @property
    def fallback_rtol(self) -> float:
        """Tolerance of tier 2 (the default's without a fallback)."""
        return (self.fallback or Fallback()).rtol

    def flat(self) -> dict:
        """The settings under their flat names (``FLAT_FIELDS``), as scene files and results.json
        give them: scheme names as strings, ``fallback`` a bool, ``n_steps`` None when adaptive."""
        return {k: (self.fallback is not None if k == "fallback" else getattr(self, k)) for k in FLAT_FIELDS}


def _fields(module) -> dict:
    return {k: getattr(module, k) for k in module.__dataclass_fields__}
