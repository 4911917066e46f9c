"""The ``[dem]`` table of a scene and the ``DemSetup`` it resolves to (SI units).

One scene file describes the continuum model and the DEM run of the same drum: R and L come from
``[drum]``, the particle diameter d, density rho_p and bulk solids fraction phi from
``[material]``, the fill and speed from ``[operation]``, gravity from ``[environment]``; the
contact parameters and run lengths from ``[dem]`` (``DEM_KEYS``: defaults, ranges, units).

Particle count: N = fill * pi R^2 L * phi / (pi d^3 / 6) with the scene's phi to start with (the
pre-runs of ``jaxdrum._dem.driver`` then place it for the fill).

Time step: the Rayleigh time of a Hertz contact (Li, Xu & Thornton 2005, Powder Technol. 160, 219;
Thornton 2015, "Granular Dynamics, Contact Mechanics and Particle System Simulations", ch. 9),
t_R = pi r sqrt(rho_p / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)), r = d / 2, times
``time_step_fraction`` (default 0.15; common practice is 0.1-0.3 t_R), then shortened so that a
revolution is a whole number of frames of whole steps.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any

from .._errors import InputError, did_you_mean
from .._inputs.validate import Range, show


@dataclasses.dataclass(frozen=True)
class DemKey:
    """One ``[dem]`` key: its default (None: resolved by ``dem_setup``), valid range (SI units),
    whether it is an integer, and its meaning."""

    default: Any
    range: Range
    integer: bool = False
    doc: str = ""


#: The ``[dem]`` keys: default, valid range (SI units) and meaning. ``time_step`` has no default
#: value: it is ``time_step_fraction`` times the Rayleigh time unless given.
DEM_KEYS: dict[str, DemKey] = {
    "friction": DemKey(
        0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-particle Coulomb friction (-)"
    ),
    "wall_friction": DemKey(0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-shell friction (-)"),
    "end_wall_friction": DemKey(
        0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-end-wall friction (-)"
    ),
    "shell_particles": DemKey(
        0,
        Range(0, 1, lo_closed=True, hi_closed=True),
        integer=True,
        doc="1: a rough shell, fixed spheres of diameter d placed at random on the shell (40 % of its area) "
        "turning with it (a smooth shell lets a long drum's bed slip); 0: the smooth shell alone",
    ),
    "restitution": DemKey(0.6, Range(0.0, 1.0, hi_closed=True), doc="normal coefficient of restitution (-)"),
    "youngs_modulus": DemKey(
        1.0e6, Range(1.0e3, 1.0e12, hi_closed=True, unit="Pa"), doc="Young's modulus E of particles and walls (Pa)"
    ),
    "poisson_ratio": DemKey(0.3, Range(0.0, 0.5, lo_closed=True), doc="Poisson ratio nu (-)"),
    "time_step": DemKey(
        None,
        Range(0.0, 1.0e-2, hi_closed=True, unit="s"),
        doc="time step (s); default time_step_fraction * Rayleigh time",
    ),
    "time_step_fraction": DemKey(
        0.15, Range(0.0, 0.5, hi_closed=True), doc="time step as a fraction of the Rayleigh time (-)"
    ),
    "settle_revolutions": DemKey(
        2.0,
        Range(0.0, 1000.0, lo_closed=True, hi_closed=True, unit="revolutions"),
        doc="revolutions run before averaging (filling and spin-up)",
    ),
    "average_revolutions": DemKey(
        3.0, Range(0.0, 1000.0, hi_closed=True, unit="revolutions"), doc="revolutions over which frames are written"
    ),
    "frames_per_revolution": DemKey(
        8,
        Range(1, 10000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="output interval: particle frames per revolution in the averaged window",
    ),
    "dump_subsample": DemKey(
        1,
        Range(1, 1000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="write every k-th particle (by id) to the dump",
    ),
    "seed": DemKey(
        12345,
        Range(1, 900_000_000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="random seed of the particle insertion",
    ),
    "ranks": DemKey(
        None,
        Range(1, 256, lo_closed=True, hi_closed=True),
        integer=True,
        doc="MPI ranks (1: LAMMPS library in this process; more: mpirun lmp, the domain split along the "
        "drum's longest dimension); default the cores this process may use",
    ),
    "fill_prerun_revolutions": DemKey(
        0.5,
        Range(0.0, 100.0, lo_closed=True, hi_closed=True, unit="revolutions"),
        doc="averaged revolutions of the pre-run that measures the bed's packing and places the particle "
        "count for the fill (after settle_revolutions); 0: count with material.solids_fraction, no pre-run",
    ),
    "max_particles": DemKey(
        200_000,
        Range(1, 10_000_000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="refuse a scene that needs more particles than this",
    ),
}


@dataclasses.dataclass(frozen=True)
class DemSetup:
    """Everything a DEM run needs, resolved from a scene (SI units)."""

    radius: float  # m
    length: float  # m
    diameter: float  # m
    density: float  # kg/m^3
    solids_fraction: float
    fill: float
    omega: float  # rad/s, about +z
    gravity: float  # m/s^2
    n_particles: int
    dem: dict[str, Any]  # the [dem] values with defaults filled in (time_step resolved)
    rayleigh_time: float  # s
    steps_per_frame: int
    frames_per_revolution: int
    settle_frames: int
    average_frames: int
    source: str | None = None

    @property
    def time_step(self) -> float:
        return self.dem["time_step"]

    @property
    def period(self) -> float:
        return 2.0 * math.pi / self.omega

    @property
    def settle_steps(self) -> int:
        return self.settle_frames * self.steps_per_frame

    @property
    def average_steps(self) -> int:
        return self.average_frames * self.steps_per_frame

    @property
    def total_steps(self) -> int:
        return self.settle_steps + self.average_steps

    @property
    def revolutions(self) -> tuple[float, float]:
        """(settling, averaged) revolutions actually run."""
        return self.settle_frames / self.frames_per_revolution, self.average_frames / self.frames_per_revolution


def rayleigh_time(diameter: float, density: float, youngs_modulus: float, poisson_ratio: float) -> float:
    """Rayleigh time t_R = pi r sqrt(rho / G) / (0.1631 nu + 0.8766) (s) of a Hertz sphere, G = E / (2 (1 + nu))."""
    G = youngs_modulus / (2.0 * (1.0 + poisson_ratio))
    return math.pi * 0.5 * diameter * math.sqrt(density / G) / (0.1631 * poisson_ratio + 0.8766)


def parse_dem_table(table: Mapping | None, where: str = "dem") -> dict[str, Any]:
    """Validate a ``[dem]`` table.

    Args:
        table: the ``[dem]`` table (None: empty).
        where: its name in messages.

    Returns:
        Every key of ``DEM_KEYS``, the table's values and the defaults for the rest.

    Raises:
        InputError: not a table, an unknown key (with the closest valid name), a value of the wrong
            type or out of its range.
    """
    if table is None:
        table = {}
    if not isinstance(table, Mapping):
        raise InputError(f"{where} = {show(table)}: must be a table [dem]")
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key not in DEM_KEYS:
            raise InputError(
                f"{where}.{key}: unknown key{did_you_mean(key, DEM_KEYS)}; valid keys of [dem]: {', '.join(DEM_KEYS)}"
            )
        spec = DEM_KEYS[key]
        if (
            isinstance(value, bool)
            or not isinstance(value, (int, float))
            or (spec.integer and not isinstance(value, int))
        ):
            kind = "an integer" if spec.integer else "a number"
            raise InputError(f"{where}.{key} = {show(value)}: must be {kind} in {spec.range}")
        if not (math.isfinite(value) and spec.range.contains(value)):
            raise InputError(f"{where}.{key} = {show(value)}: out of range, valid range is {spec.range}")
        out[key] = value
    for key, spec in DEM_KEYS.items():
        out.setdefault(key, spec.default)
    return out


#: fraction of the shell's area the fixed spheres of a rough shell cover (``shell_particles = 1``):
#: random sequential adsorption jams at about 0.547 for discs, so 0.40 inserts without failures
SHELL_COVERAGE = 0.40


def shell_count(s) -> int:
    """The fixed spheres of a rough shell (0 for a smooth one): SHELL_COVERAGE of the area
    2 pi (R - d/2) (L - d) of the cylinder their centres lie on, over pi d^2 / 4 each."""
    if not s.dem.get("shell_particles", 0):
        return 0
    R, L, d = s.radius, s.length, s.diameter
    return int(round(SHELL_COVERAGE * 2.0 * math.pi * (R - 0.5 * d) * (L - d) / (math.pi * d * d / 4.0)))


def particle_count(fill: float, radius: float, length: float, diameter: float, solids_fraction: float) -> int:
    """N = fill pi R^2 L phi / (pi d^3 / 6): the spheres of diameter d that fill a fraction ``fill`` of
    the drum (R, L in m) at solids fraction phi."""
    return int(round(fill * math.pi * radius**2 * length * solids_fraction / (math.pi * diameter**3 / 6.0)))


def check_count(n: int, fill: float, R: float, L: float, d: float, max_particles: int) -> None:
    """Refuse a particle count ``n`` below 10 or above ``max_particles`` (``InputError`` naming the
    fill, the drum R, L (m) and the particle diameter d (m), or ``dem.max_particles``)."""
    if n < 10:
        raise InputError(
            f"operation.fill = {show(fill)}: gives {n} particles in this drum (R = {show(R)} m, L = {show(L)} m, "
            f"d = {show(d)} m); need at least 10"
        )
    if n > max_particles:
        raise InputError(
            f"the drum needs {n} particles, more than dem.max_particles = {max_particles}; "
            "use larger particles, a smaller drum or raise dem.max_particles"
        )


def dem_setup(scene, where: str = "dem") -> DemSetup:
    """Resolve a scene into what its DEM run needs.

    Args:
        scene: a ``jaxdrum.Scene`` of one drum, with an optional ``[dem]`` table in ``scene.extra``.
        where: the table's name in messages.

    Returns:
        The ``DemSetup``: the time step shortened so that a revolution is a whole number of frames of
        whole steps, ``dem.ranks`` resolved to the cores this process may use where not given.

    Raises:
        InputError: a ``[sweep]``, a bad ``[dem]`` table, a drum with R <= 2 d or L <= d, or a
            particle count below 10 or above ``dem.max_particles``.
    """
    if scene.sweep:
        raise InputError(
            f"[sweep]: jaxdrum dem runs one drum; remove the [sweep] table (swept: {', '.join(scene.sweep)})"
        )
    dem = parse_dem_table(scene.extra.get("dem"), where)
    v = scene.values
    inputs = scene.inputs()
    R, L = v["drum.radius"], v["drum.length"]
    d, rho, phi = v["material.particle_diameter"], v["material.particle_density"], v["material.solids_fraction"]
    fill, g = v["operation.fill"], v["environment.gravity"]
    omega = float(inputs.speed[0])
    if not (R > 2 * d and L > d):
        raise InputError(
            f"drum.radius = {show(R)} m, drum.length = {show(L)} m: the DEM needs R > 2 d and L > d "
            f"(material.particle_diameter = {show(d)} m)"
        )
    n = particle_count(fill, R, L, d, phi)
    check_count(n, fill, R, L, d, dem["max_particles"])
    t_r = rayleigh_time(d, rho, dem["youngs_modulus"], dem["poisson_ratio"])
    dt0 = dem["time_step"] if dem["time_step"] is not None else dem["time_step_fraction"] * t_r
    fpr = int(dem["frames_per_revolution"])
    period = 2.0 * math.pi / omega
    steps_per_frame = max(1, math.ceil(period / (fpr * dt0)))
    dem["time_step"] = period / (fpr * steps_per_frame)  # a revolution is fpr frames of whole steps
    if dem["ranks"] is None:
        from .lammps import default_ranks

        dem["ranks"] = default_ranks()
    settle_frames = int(round(dem["settle_revolutions"] * fpr))
    average_frames = max(1, int(round(dem["average_revolutions"] * fpr)))
    return DemSetup(
        R,
        L,
        d,
        rho,
        phi,
        fill,
        omega,
        g,
        n,
        dem,
        t_r,
        steps_per_frame,
        fpr,
        settle_frames,
        average_frames,
        source=scene.source,
    )
