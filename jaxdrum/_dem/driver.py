"""A DEM drum on LAMMPS: the ``[dem]`` table, the LAMMPS input writer and the driver of ``jaxdrum dem``.

One scene file describes the continuum model and the DEM run of the same drum: R and L come from
``[drum]``, the particle diameter d, density rho_p and bulk solids fraction phi from
``[material]``, the fill and speed from ``[operation]``, gravity from ``[environment]``; the
contact parameters and run lengths from ``[dem]`` (``DEM_KEYS``: defaults, ranges, units).

Model (LAMMPS ``pair_style granular``, Hertz contact with material parameters):
- normal force ``hertz/material E e nu``: F_n = (4/3) E* sqrt(R*) delta^(3/2) with
  1/E* = 2 (1 - nu^2) / E for identical spheres (and the same E, nu for the walls), viscous
  damping set from the restitution coefficient e (``damping coeff_restitution``);
- tangential ``mindlin`` with the stiffness from E, nu and Coulomb friction mu (particle-particle
  ``friction``, cylindrical shell ``wall_friction``, end walls ``end_wall_friction``: the end-wall
  friction is what makes the axial profile curve);
- walls: all rotate rigidly about the z axis at omega (``rotate v_theta``, theta = omega t,
  counter-clockwise seen from +z, so the bed rises on the x > 0 side, the jaxdrum convention);
  gravity along -y. Where the end walls have the shell's friction, one closed
  ``region cylinder ... side in`` (shell and both caps) is one ``fix wall/gran/region``; otherwise
  the shell (``region cylinder ... open 1 open 2``) and the two end walls (``region plane``) are
  three, each testing every atom every step. What the walls cost (LAMMPS 22 Jul 2025, one rank,
  ``benchmarks/dem_speed.py``): the three region walls were 44 % of the loop ("Modify") in the
  settled bed of the committed fill35_crit30 input, and 46 % on the 1,920 spheres of
  fill20_crit30 against 31 % for the one closed region on the same bed (1.33x the particle-steps
  per second; 0.47 against 0.24 us per particle-step in Modify; benchmarks/results/dem_speed.md). Cheaper walls that were rejected
  because they do not keep the physics: ``fix wall/gran ... zcylinder`` with ``shear x v`` (a
  rotating cylinder in the LAMMPS docs) adds each contact's tangential velocity to a wall
  velocity set once before the loop over atoms (``FixWallGran::post_force``: ``vwall[0] +=``),
  so every contact after the first sees the sum of the earlier ones; ``wiggle`` oscillates a
  wall, and ``fix wall/gran ... zplane`` cannot turn about its normal, so the end walls would not
  rotate with the drum.

Particle count: N = fill * pi R^2 L * phi / (pi d^3 / 6) with the scene's phi to start with; the
DEM bed packs looser (0.51-0.57 measured in the committed drums against a continuum 0.6), so
pre-runs extract the fill a count gives and rescale it until the fill meets the target
(``_place_count``); the main run's bed solids fraction (``measure_packing``) goes into the
provenance and the ``scene.toml`` written for fitting (rho_b = phi rho_p in Eq. [4]). The particles
are inserted at random without overlap in the drum and left to fall while the drum turns (part of
the settling revolutions).

Time step: the Rayleigh time of a Hertz contact (Li, Xu & Thornton 2005, Powder Technol. 160, 219;
Thornton 2015, "Granular Dynamics, Contact Mechanics and Particle System Simulations", ch. 9),
t_R = pi r sqrt(rho_p / G) / (0.1631 nu + 0.8766), G = E / (2 (1 + nu)), r = d / 2, times
``time_step_fraction`` (default 0.15; common practice is 0.1-0.3 t_R), then shortened so that a
revolution is a whole number of frames of whole steps.

SI units throughout (m, s, kg, Pa, rad/s). Everything this writes is DEM output, not measurement.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import os
import re
import subprocess
import threading
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._errors import InputError, did_you_mean
from .._inputs.params import critical_speed
from .._inputs.validate import Range, show

DEM_DUMP = "dump.drum.gz"
DEM_INPUT = "in.drum"


@dataclasses.dataclass(frozen=True)
class _Key:
    default: Any
    range: Range
    integer: bool = False
    doc: str = ""


#: The ``[dem]`` keys: default, valid range (SI units) and meaning. ``time_step`` has no default
#: value: it is ``time_step_fraction`` times the Rayleigh time unless given.
DEM_KEYS: dict[str, _Key] = {
    "friction": _Key(
        0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-particle Coulomb friction (-)"
    ),
    "wall_friction": _Key(0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-shell friction (-)"),
    "end_wall_friction": _Key(
        0.4, Range(0.0, 10.0, lo_closed=True, hi_closed=True), doc="particle-end-wall friction (-)"
    ),
    "restitution": _Key(0.6, Range(0.0, 1.0, hi_closed=True), doc="normal coefficient of restitution (-)"),
    "youngs_modulus": _Key(
        1.0e6, Range(1.0e3, 1.0e12, hi_closed=True, unit="Pa"), doc="Young's modulus E of particles and walls (Pa)"
    ),
    "poisson_ratio": _Key(0.3, Range(0.0, 0.5, lo_closed=True), doc="Poisson ratio nu (-)"),
    "time_step": _Key(
        None,
        Range(0.0, 1.0e-2, hi_closed=True, unit="s"),
        doc="time step (s); default time_step_fraction * Rayleigh time",
    ),
    "time_step_fraction": _Key(
        0.15, Range(0.0, 0.5, hi_closed=True), doc="time step as a fraction of the Rayleigh time (-)"
    ),
    "settle_revolutions": _Key(
        2.0,
        Range(0.0, 1000.0, lo_closed=True, hi_closed=True, unit="revolutions"),
        doc="revolutions run before averaging (filling and spin-up)",
    ),
    "average_revolutions": _Key(
        3.0, Range(0.0, 1000.0, hi_closed=True, unit="revolutions"), doc="revolutions over which frames are written"
    ),
    "frames_per_revolution": _Key(
        8,
        Range(1, 10000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="output interval: particle frames per revolution in the averaged window",
    ),
    "dump_subsample": _Key(
        1,
        Range(1, 1000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="write every k-th particle (by id) to the dump",
    ),
    "seed": _Key(
        12345,
        Range(1, 900_000_000, lo_closed=True, hi_closed=True),
        integer=True,
        doc="random seed of the particle insertion",
    ),
    "ranks": _Key(
        None,
        Range(1, 256, lo_closed=True, hi_closed=True),
        integer=True,
        doc="MPI ranks (1: LAMMPS library in this process; more: mpirun lmp, the domain split along the "
        "drum's longest dimension); default the cores this process may use",
    ),
    "fill_prerun_revolutions": _Key(
        0.5,
        Range(0.0, 100.0, lo_closed=True, hi_closed=True, unit="revolutions"),
        doc="averaged revolutions of the pre-run that measures the bed's packing and places the particle "
        "count for the fill (after settle_revolutions); 0: count with material.solids_fraction, no pre-run",
    ),
    "max_particles": _Key(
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
    """Validate a ``[dem]`` table; unknown keys get the closest valid name. Returns every key with defaults."""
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


def particle_count(fill: float, radius: float, length: float, diameter: float, solids_fraction: float) -> int:
    """N = fill pi R^2 L phi / (pi d^3 / 6): the spheres of diameter d that fill a fraction ``fill`` of
    the drum (R, L in m) at solids fraction phi."""
    return int(round(fill * math.pi * radius**2 * length * solids_fraction / (math.pi * diameter**3 / 6.0)))


def _check_count(n, fill, R, L, d, max_particles):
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
    """Resolve a ``jaxdrum.Scene`` (with an optional ``[dem]`` table in ``scene.extra``) into a ``DemSetup``.

    Raises ``InputError`` for a bad ``[dem]`` table, a sweep, or a drum that needs too many particles.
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
    _check_count(n, fill, R, L, d, dem["max_particles"])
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


def _f(x: float) -> str:
    return repr(float(x))


def _wall_lines(R: float, L: float, dem: Mapping, wall) -> list[str]:
    """The rotating walls: one closed cylinder region where the end walls have the shell's
    friction (the cheapest wall that keeps the physics), else the shell and two end planes."""
    rot = "units box rotate v_theta 0 0 0 0 0 1"
    if dem["end_wall_friction"] == dem["wall_friction"]:
        return [
            f"region drum cylinder z 0.0 0.0 {_f(R)} 0.0 {_f(L)} side in {rot}",
            f"fix wdrum all wall/gran/region {wall(dem['wall_friction'])} region drum",
        ]
    return [
        f"region shell cylinder z 0.0 0.0 {_f(R)} 0.0 {_f(L)} side in open 1 open 2 {rot}",
        f"region end0 plane 0 0 0 0 0 1 side in {rot}",
        f"region end1 plane 0 0 {_f(L)} 0 0 -1 side in {rot}",
        f"fix wshell all wall/gran/region {wall(dem['wall_friction'])} region shell",
        f"fix wend0 all wall/gran/region {wall(dem['end_wall_friction'])} region end0",
        f"fix wend1 all wall/gran/region {wall(dem['end_wall_friction'])} region end1",
    ]


def lammps_input(s: DemSetup, dump: str = DEM_DUMP) -> str:
    """The LAMMPS input script of a ``DemSetup`` (SI units); it writes ``dump`` (gzip) in the averaged window."""
    R, L, d, dem = s.radius, s.length, s.diameter, s.dem
    r = 0.5 * d
    pad = 0.5 * d
    contact = f"hertz/material {_f(dem['youngs_modulus'])} {_f(dem['restitution'])} {_f(dem['poisson_ratio'])}"

    def wall(mu):
        return f"granular {contact} tangential mindlin NULL 1.0 {_f(mu)} damping coeff_restitution"

    sub = int(dem["dump_subsample"])
    group = "all" if sub == 1 else "dumped"
    settle_r, avg_r = s.revolutions
    lines = [
        "# jaxdrum dem: rotating drum (DEM output, not a measurement)",
        f"# scene: {os.path.basename(s.source) if s.source else '(none)'}",
        f"# R = {R} m, L = {L} m, d = {d} m, rho_p = {s.density} kg/m^3, fill = {s.fill}, phi = {s.solids_fraction}",
        f"# omega = {s.omega!r} rad/s ({s.omega / critical_speed(R, s.gravity):.4g} of critical), counter-clockwise seen from +z: bed rises at x > 0",
        f"# N = {s.n_particles}, dt = {s.time_step!r} s ({s.time_step / s.rayleigh_time:.4g} Rayleigh times), "
        f"{s.steps_per_frame} steps per frame, {s.frames_per_revolution} frames per revolution",
        f"# settle {settle_r:g} revolutions ({s.settle_steps} steps), average {avg_r:g} revolutions ({s.average_steps} steps)",
        "units si",
        "atom_style sphere",
        "atom_modify map array",
        "boundary f f f",
        "newton off",
        "comm_modify vel yes",
        # the domain is split along the drum's longest dimension (the axis of a long drum)
        "processors 1 1 *" if L >= 2.0 * R else "processors * 1 1",
        f"region box block {_f(-R - pad)} {_f(R + pad)} {_f(-R - pad)} {_f(R + pad)} {_f(-pad)} {_f(L + pad)} units box",
        "create_box 1 box",
        f"region inside cylinder z 0.0 0.0 {_f(R - 1.02 * r)} {_f(1.02 * r)} {_f(L - 1.02 * r)} side in units box",
        f"create_atoms 1 random {s.n_particles} {int(dem['seed'])} inside overlap {_f(1.01 * d)} maxtry 10000 units box",
        f"set group all diameter {_f(d)} density {_f(s.density)}",
        "pair_style granular",
        f"pair_coeff * * {contact} tangential mindlin NULL 1.0 {_f(dem['friction'])} damping coeff_restitution",
        f"neighbor {_f(0.25 * d)} bin",
        "neigh_modify delay 0 every 1 check yes",
        f"variable theta equal {_f(s.omega)}*time",
        *_wall_lines(R, L, dem, wall),
        f"fix grav all gravity {_f(s.gravity)} vector 0 -1 0",
        "fix integrate all nve/sphere",
        f"timestep {_f(s.time_step)}",
        "compute ke all ke",
        "thermo_style custom step time atoms c_ke",
        f"thermo {s.steps_per_frame}",
        "thermo_modify lost error norm no flush yes",
        f"run {s.settle_steps}",
    ]
    if sub > 1:
        lines.append(f"group dumped id 1:{s.n_particles}:{sub}")
    lines += [
        f"dump frames {group} custom {s.steps_per_frame} {dump} id x y z radius vx vy vz",
        'dump_modify frames sort id format line "%d %.6g %.6g %.6g %.6g %.6g %.6g %.6g"',
        f"run {s.average_steps}",
    ]
    return "\n".join(lines) + "\n"


def _progress_bar(setup: DemSetup, enabled: bool | None):
    from tqdm.auto import tqdm

    total = sum(setup.revolutions)
    return tqdm(
        total=round(total, 3),
        unit="rev",
        desc="jaxdrum dem",
        disable=(enabled is False),
        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} rev [{elapsed}<{remaining}{postfix}]",
    )


_THERMO = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]+\s+\d+\s+")


def _last_step_in_log(log: Path) -> int | None:
    try:
        with open(log, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            tail = fh.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    for line in reversed(tail):
        m = _THERMO.match(line)
        if m:
            return int(m.group(1))
    return None


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (Linux /proc; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for q in Path("/proc").glob("[0-9]*"):
        try:
            ppid = int((q / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(q.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), ()):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _stop_process_group(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """Stop an ``mpirun`` job: SIGTERM to mpirun's process group and to every process below it
    (hydra puts each proxy and rank in a session of its own, and the wheel's ``lmp`` is a
    wrapper around the real executable), SIGKILL to what is left after ``grace`` s; return once
    none of them is left."""
    import signal

    procs = _descendants(proc.pid)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for target in (proc.pid, *procs):
            try:
                os.kill(target, sig)
            except (ProcessLookupError, PermissionError):
                pass
        t_end = time.monotonic() + grace
        while time.monotonic() < t_end:
            proc.poll()  # reap mpirun itself
            procs = {q for q in procs | _descendants(proc.pid) if _alive(q)}
            if proc.returncode is not None and not procs:
                return
            time.sleep(0.05)
    proc.wait()


def _absolute_dump(text: str, workdir: Path) -> str:
    """in.drum with its dump file named by absolute path (the library run never changes directory)."""
    out = []
    for line in text.splitlines():
        w = line.split()
        if len(w) > 5 and w[0] == "dump" and w[3] == "custom":
            w[5] = '"' + str(workdir / w[5]) + '"'
            line = " ".join(w)
        out.append(line)
    return "\n".join(out) + "\n"


def run_lammps(setup: DemSetup, workdir: Path, progress: bool | None = None) -> dict:
    """Run ``in.drum`` in ``workdir`` (library in this process for one rank, ``mpirun lmp`` for more),
    showing a tqdm bar over simulated revolutions. Returns timing and version information.

    The library run creates the LAMMPS instance in the thread that runs it (OpenMP state is per
    thread; ``load_lammps`` sets OMP_NUM_THREADS=1 first) and names the dump by absolute path, so
    the calling process's working directory is never changed. An interrupt (KeyboardInterrupt,
    SIGTERM turned into one by ``jaxdrum dem``) stops LAMMPS before it propagates: the library
    run through ``lammps_force_timeout`` (the current and every later ``run`` end at once), the
    ``mpirun`` job by SIGTERM (then SIGKILL) to its own process group, so that no rank outlives
    the caller and the output directory can be removed."""
    from .lammps import load_lammps, mpirun_command

    ranks = int(setup.dem["ranks"])
    workdir = Path(workdir).resolve()
    infile, log = workdir / DEM_INPUT, workdir / "log.lammps"
    state: dict[str, Any] = {}
    bar = _progress_bar(setup, progress)
    steps_per_rev = setup.frames_per_revolution * setup.steps_per_frame
    t0 = time.perf_counter()
    if ranks == 1:
        lammps = load_lammps()
        text = _absolute_dump(infile.read_text(), workdir)
        ready = threading.Event()

        def work():
            try:
                lmp = lammps.lammps(cmdargs=["-log", str(log), "-screen", "none", "-nocite"])
                state["lmp"] = lmp
                state["version"] = lmp.version()
                ready.set()
                if not state.get("stop"):
                    lmp.commands_string(text)
                state["atoms"] = lmp.get_natoms()
                lmp.close()
            except Exception as err:  # noqa: BLE001 (reported in the main thread)
                state["error"] = err
            finally:
                ready.set()

        thread = threading.Thread(target=work, daemon=True, name="jaxdrum-lammps")
        thread.start()
        try:
            ready.wait()
            while thread.is_alive():
                thread.join(0.5)
                lmp = state.get("lmp")
                if lmp is not None and thread.is_alive():
                    step = lmp.extract_global("ntimestep") or 0
                    bar.n = round(min(step / steps_per_rev, bar.total), 3)
                    bar.refresh()
        except BaseException:  # interrupted: stop the run, let the thread finish, then re-raise
            state["stop"] = True
            lmp = state.get("lmp")
            if lmp is not None:
                lmp.force_timeout()
            thread.join(30.0)
            bar.close()
            raise
    else:
        cmd, env = mpirun_command(ranks)
        proc = subprocess.Popen(
            cmd + ["-in", DEM_INPUT, "-log", "log.lammps", "-screen", "none", "-nocite"],
            cwd=workdir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # its own process group: stopped as a whole, not by the terminal's Ctrl-C
        )
        try:
            while proc.poll() is None:
                time.sleep(0.5)
                step = _last_step_in_log(log)
                if step is not None:
                    bar.n = round(min(step / steps_per_rev, bar.total), 3)
                    bar.refresh()
        finally:
            if proc.poll() is None:  # interrupted: stop the MPI job before the directory is removed
                _stop_process_group(proc)
                bar.close()
        out = proc.stdout.read() if proc.stdout else ""
        if proc.returncode != 0:
            state["error"] = RuntimeError(f"mpirun lmp exited with status {proc.returncode}: {out.strip()[-500:]}")
        m = re.search(r"LAMMPS \((.*?)\)", log.read_text(errors="replace")) if log.exists() else None
        state["version"] = m.group(1) if m else "unknown"
        state["atoms"] = setup.n_particles
    wall = time.perf_counter() - t0
    bar.n = bar.total
    bar.close()
    if "error" in state:
        msg = str(state["error"]).strip().splitlines()
        tail = ""
        if log.exists():
            errs = [ln for ln in log.read_text(errors="replace").splitlines() if "ERROR" in ln]
            tail = errs[-1] if errs else ""
        raise RuntimeError(f"LAMMPS failed: {tail or (msg[-1] if msg else 'unknown error')}")
    state["wall_time_s"] = wall
    state.pop("lmp", None)
    return state


def _lammps_version_text(log: Path) -> str:
    if log.exists():
        m = re.search(r"LAMMPS \((.*?)\)", log.read_text(errors="replace"))
        if m:
            return m.group(1)
    return "unknown"


def measure_packing(dump: Path, scene, central_fraction: float = 0.5) -> tuple[dict, Any]:
    """The fill and the bed's solids fraction of a DEM dump, as the extraction sees the bed.

    The fill is the extraction's (``extract_free_surface``: area below the time-averaged free surface
    of the central part |z - L/2| <= central_fraction L/2, over pi R^2). The bed's solids fraction is
    the volume of the spheres whose centres lie in that central part (mean over frames) over the
    volume of the bed there, fill pi R^2 central_fraction L: the phi at which a continuum bed of the
    same mass fills the same fraction of the drum, hence the phi of rho_b = phi rho_p in Eq. [4]
    for that bed. Returns (summary, FreeSurface)."""
    from .._particles.extract import extract_free_surface
    from .._particles.readers import read_particle_data

    data = read_particle_data(dump, kind="lammps")
    surf = extract_free_surface(data, scene, origin=DEM_ORIGIN, central_fraction=central_fraction)
    R, L = surf.radius, surf.length
    a = float(np.mean(data.radius)) if data.radius is not None else 0.5 * surf.particle_diameter
    z = data.positions[:, 2]
    central = np.abs(z - 0.5 * L) <= 0.5 * central_fraction * L
    per_frame = np.bincount(data.frame[central], minlength=data.n_frames)
    n_c = float(per_frame.mean())
    phi = n_c * (4.0 / 3.0) * math.pi * a**3 / (surf.fill * math.pi * R * R * central_fraction * L)
    summary = {
        "fill": float(surf.fill),
        "solids_fraction": float(phi),
        "central_particles_per_frame": n_c,
        "central_fraction": central_fraction,
        "frames": int(data.n_frames),
    }
    return summary, surf


#: the fill of the run that places the count must meet the target within this (the pre-run is repeated else)
FILL_TOLERANCE = 0.005
_PRERUNS = 3


def _place_count(setup: DemSetup, scene, directory: Path, progress) -> tuple[DemSetup, list[dict]]:
    """Pre-runs of ``setup`` (settling, then ``fill_prerun_revolutions`` averaged) that measure the
    fill the count gives and rescale the count, N <- N fill_target / fill_measured (the fill of a
    bed at a given packing is proportional to N), until the measured fill meets the target within
    FILL_TOLERANCE (at most _PRERUNS runs). Each rescaled count uses every run so far, N = fill_target
    sum N_k / sum fill_k, since single runs of a small drum scatter by a few per cent in packing."""
    fpr = setup.frames_per_revolution
    pre = dataclasses.replace(setup, average_frames=max(1, int(round(setup.dem["fill_prerun_revolutions"] * fpr))))
    runs = []
    for k in range(_PRERUNS):
        d = directory / f"prerun{k + 1}"
        d.mkdir(parents=True)
        (d / DEM_INPUT).write_text(lammps_input(pre))
        run_lammps(pre, d, progress)
        try:
            meas, _ = measure_packing(d / DEM_DUMP, scene)
        except InputError as err:
            raise InputError(f"pre-run {k + 1} ({pre.n_particles} particles): {err}") from None
        (d / DEM_DUMP).unlink()  # in.drum and log.lammps stay; the measurement is in the provenance
        runs.append({"directory": d.name, "particles": pre.n_particles, **meas})
        # the fill is proportional to N at a given packing; the runs' packings scatter (a few grains
        # across the bed), so the count comes from all runs so far: N = fill_target sum N_k / sum fill_k
        n_next = int(round(setup.fill * sum(r["particles"] for r in runs) / sum(r["fill"] for r in runs)))
        runs[-1]["next_particles"] = n_next
        if abs(meas["fill"] - setup.fill) <= FILL_TOLERANCE:
            n_next = pre.n_particles  # this count meets the target: keep it
            runs[-1]["next_particles"] = n_next
            break
        _check_count(n_next, setup.fill, setup.radius, setup.length, setup.diameter, setup.dem["max_particles"])
        pre = dataclasses.replace(pre, n_particles=n_next)
    return dataclasses.replace(setup, n_particles=n_next), runs


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def _toml(tables: Mapping, prefix: str = "") -> str:
    """A TOML text of nested tables of scalars and lists (arrays of tables as [[name]])."""
    out, sub = [], []
    for k, v in tables.items():
        if isinstance(v, Mapping):
            sub.append((k, v))
        elif isinstance(v, list) and v and all(isinstance(x, Mapping) for x in v):
            sub.append((k, v))
        else:
            out.append(f"{k} = {_toml_value(v)}")
    text = "\n".join(out) + ("\n" if out else "")
    for k, v in sub:
        name = f"{prefix}{k}"
        if isinstance(v, list):
            for item in v:
                text += f"\n[[{name}]]\n" + _toml(item, name + ".")
        else:
            text += f"\n[{name}]\n" + _toml(v, name + ".")
    return text


DEM_SCENE = "scene.toml"


def _scene_for_fitting(scene, phi: float, fill: float, raw: Mapping | None = None) -> str | None:
    """The scene file (or the case's tables ``raw`` of a campaign) with the DEM's measured bed solids
    fraction and fill (None for a scene without a file)."""
    if not scene.source:
        return None
    from .._scene.scene import read_toml

    raw = read_toml(scene.source) if raw is None else json.loads(json.dumps(raw))
    raw.setdefault("material", {})["solids_fraction"] = round(phi, 4)
    raw.setdefault("operation", {})["fill"] = round(fill, 4)
    head = (
        f"# written by jaxdrum dem from {os.path.basename(scene.source)}: material.solids_fraction and operation.fill\n"
        "# are the DEM bed's, measured from dump.drum.gz (provenance.json: bed_solids_fraction, fill);\n"
        "# rho_b = solids_fraction * particle_density in Eq. [4]. DEM output, not a measurement.\n"
    )
    return head + _toml(raw)


def run_dem(scene, out_dir, *, progress: bool | None = None, extract=None, raw: Mapping | None = None) -> dict:
    """Run the DEM drum of ``scene`` and write ``out_dir`` whole or not at all.

    With ``dem.fill_prerun_revolutions`` > 0 (default), pre-runs (``prerun1/`` ...: their
    ``in.drum`` and ``log.lammps``) first place the particle count so that the extracted fill meets
    ``operation.fill`` (``_place_count``). Writes ``in.drum`` (the LAMMPS input used),
    ``log.lammps``, ``dump.drum.gz`` (LAMMPS custom dump ``id x y z radius vx vy vz`` of the averaged
    window, gzip), ``scene.toml`` (the scene with the measured bed solids fraction and fill, for
    fitting) and ``provenance.json`` (with the measured fill, the bed solids fraction and the slip
    of the particles on the shell, ``jaxdrum._dem.slip``); then calls ``extract(dump_path, scene,
    tmpdir)`` (if given, e.g. ``extract_surfaces``) to add the extracted surfaces; an ``InputError``
    there is recorded in provenance.json ("extraction": {"error": ...}) and the DEM output is still
    written. ``raw``: the scene's tables where they are not the file's (a campaign case). Returns
    the provenance.
    """
    from importlib import metadata

    from .._outputs.results import atomic_output_dir
    from .slip import dump_shell_slip

    setup = dem_setup(scene)
    n_scene = setup.n_particles
    with atomic_output_dir(out_dir) as tmp:
        preruns = []
        if setup.dem["fill_prerun_revolutions"] > 0:
            setup, preruns = _place_count(setup, scene, tmp, progress)
        (tmp / DEM_INPUT).write_text(lammps_input(setup))
        state = run_lammps(setup, tmp, progress)
        if state["atoms"] != setup.n_particles:
            raise RuntimeError(f"LAMMPS inserted {state['atoms']} of {setup.n_particles} particles")
        dump = tmp / DEM_DUMP
        with gzip.open(dump, "rb") as fh:  # LAMMPS writes it through gzip; check it is complete
            frames = sum(1 for line in fh if line.startswith(b"ITEM: TIMESTEP"))
        try:
            packing, _ = measure_packing(dump, scene)
        except InputError as err:
            packing = {"error": str(err)}
        try:
            slip = dump_shell_slip(dump, setup.radius, setup.omega, setup.diameter)
        except InputError as err:
            slip = {"error": str(err)}
        settle_r, avg_r = setup.revolutions
        psteps = setup.n_particles * setup.total_steps
        prov = {
            "label": "DEM output (LAMMPS simulation), not a measurement",
            "generator": "jaxdrum dem",
            "scene": setup.source,
            "lammps_version": _lammps_version_text(tmp / "log.lammps"),
            "lammps_version_id": state.get("version"),
            "lammps_package": _pkg_version(metadata, "lammps"),
            "mpich_package": _pkg_version(metadata, "mpich"),
            "mpi_ranks": int(setup.dem["ranks"]),
            "particles": setup.n_particles,
            "dumped_particles_per_frame": len(range(0, setup.n_particles, int(setup.dem["dump_subsample"]))),
            "frames": frames,
            "time_step_s": setup.time_step,
            "rayleigh_time_s": setup.rayleigh_time,
            "steps": setup.total_steps,
            "steps_per_frame": setup.steps_per_frame,
            "revolutions": {"settle": settle_r, "average": avg_r, "total": settle_r + avg_r},
            "wall_time_s": state["wall_time_s"],
            "particle_steps_per_s": psteps / state["wall_time_s"],
            "drum": {"radius_m": setup.radius, "length_m": setup.length},
            "particles_spec": {
                "diameter_m": setup.diameter,
                "density_kg_m3": setup.density,
                "solids_fraction_scene": setup.solids_fraction,
                "particles_at_scene_solids_fraction": n_scene,
            },
            "particle_count": {
                "method": "pre-runs: N <- N fill_target / fill_measured until the fill meets the target within "
                f"{FILL_TOLERANCE}"
                if preruns
                else "N = fill pi R^2 L phi / (pi d^3 / 6) with material.solids_fraction (no pre-run)",
                "preruns": preruns,
            },
            "fill": {"target": setup.fill, "measured": packing.get("fill"), "tolerance": 0.01},
            "bed_solids_fraction": {
                "value": packing.get("solids_fraction"),
                "method": "volume of the spheres centred in |z - L/2| <= L/4 (mean over frames) / (measured fill "
                "pi R^2 L/2); rho_b = value * particle density in scene.toml",
                **({"error": packing["error"]} if "error" in packing else {}),
            },
            "shell_slip": slip,
            "operation": {
                "fill_target": setup.fill,
                "omega_rad_s": setup.omega,
                "critical_speed_fraction": float(setup.omega / critical_speed(setup.radius, setup.gravity)),
                "rotation": "counter-clockwise seen from +z (omega along +z): bed rises on the x > 0 side",
            },
            "dem": {k: v for k, v in setup.dem.items()},
            "coordinates": "axis = z from end wall z = 0 to z = L, axis at x = y = 0, gravity along -y, metres",
            "dump": {"file": DEM_DUMP, "format": "LAMMPS custom dump: id x y z radius vx vy vz (gzip; m, m/s)"},
        }
        text = (
            None if "error" in packing else _scene_for_fitting(scene, packing["solids_fraction"], packing["fill"], raw)
        )
        if text is not None:
            (tmp / DEM_SCENE).write_text(text)
            prov["scene_for_fitting"] = DEM_SCENE
        if extract is not None:  # a failed extraction leaves the DEM output whole and says why
            try:
                prov["extraction"] = extract(dump, scene, tmp)
            except InputError as err:
                prov["extraction"] = {"error": str(err)}
        with open(tmp / "provenance.json", "w") as fh:
            json.dump(prov, fh, indent=2)
    return prov


DEM_ORIGIN = "DEM output (LAMMPS simulation), not a measurement"


def extract_surfaces(dump: Path, scene, directory: Path, figures: bool = True) -> dict:
    """Extract the free surfaces of a DEM dump with the extraction API (``read_particle_data``,
    ``extract_free_surface``, ``write_free_surface``) into ``directory``; returns a summary (m, degrees)."""
    from .._particles.extract import extract_free_surface
    from .._particles.readers import read_particle_data
    from .._particles.surface_output import write_free_surface_files

    data = read_particle_data(dump, kind="lammps")
    surf = extract_free_surface(data, scene, origin=DEM_ORIGIN)
    files = write_free_surface_files(surf, directory, figures=figures)  # the caller stages `directory`
    return {
        "files": files,
        "y_mid_m": surf.y_mid,
        "y_end_m": surf.y_end,
        "repose_angle_deg": surf.repose_angle,
        "fill": surf.fill,
        "n_frames": surf.n_frames,
    }


def _pkg_version(metadata, name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


# --------------------------------------------------------------------------- campaigns
#: scene keys a DEM campaign may sweep besides the ``dem.<key>`` of ``DEM_KEYS``
CAMPAIGN_SCENE_TABLES = ("drum", "material", "operation", "environment")
CAMPAIGN_FILE = "campaign.json"


def _campaign_entries(table: Mapping, where: str = "sweep") -> dict[str, Any]:
    """``"table.key" = [...]`` and ``[sweep.table] key = [...]`` flattened to ``table.key``."""
    out: dict[str, Any] = {}
    for k, v in table.items():
        if k == "mode":
            continue
        if isinstance(v, Mapping):
            for kk, vv in v.items():
                out[f"{k}.{kk}"] = vv
        else:
            out[k] = v
    return out


def campaign_cases(raw: Mapping, source: str | None = None) -> list[tuple[str, dict, dict]]:
    """The cases of a campaign scene: its ``[sweep]`` (``mode = "grid"``, the default, or ``"zip"``)
    over DEM scene keys (``drum.radius``, ``drum.length``, ``material.particle_diameter``,
    ``operation.fill``, ``operation.critical_speed_fraction``, ..., and any ``dem.<key>``, e.g.
    ``dem.end_wall_friction``). Returns ``[(name, swept values, the case's tables)]`` with names
    ``case000``, ``case001``, ... in C order of the grid; each case is validated as a scene and a
    ``DemSetup`` here (``InputError`` naming the case), before anything runs."""
    import copy
    import itertools

    from .._scene.scene import SWEEPABLE, parse_scene

    sweep = raw.get("sweep")
    if not isinstance(sweep, Mapping) or not sweep:
        raise InputError("[sweep]: a campaign needs a [sweep] table of lists")
    mode = sweep.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise InputError(f'sweep.mode = {show(mode)}: must be "grid" or "zip"')
    entries = _campaign_entries(sweep)
    valid = [k for k in SWEEPABLE if k.split(".")[0] in CAMPAIGN_SCENE_TABLES] + [f"dem.{k}" for k in DEM_KEYS]
    for key, values in entries.items():
        if key not in valid:
            raise InputError(
                f'sweep."{key}": not a key of a DEM campaign{did_you_mean(key, valid)}; valid keys: {", ".join(valid)}'
            )
        if not isinstance(values, list) or not values:
            raise InputError(f'sweep."{key}" = {show(values)}: must be a non-empty list')
    keys = list(entries)
    if mode == "zip":
        lengths = {len(entries[k]) for k in keys}
        if len(lengths) > 1:
            raise InputError(
                f'sweep: mode "zip" needs lists of equal length, got {", ".join(f"{k}: {len(entries[k])}" for k in keys)}'
            )
        combos = list(zip(*(entries[k] for k in keys)))
    else:
        combos = list(itertools.product(*(entries[k] for k in keys)))
    base = {k: v for k, v in raw.items() if k not in ("sweep", "compute")}
    cases = []
    width = max(3, len(str(len(combos) - 1)))
    for i, combo in enumerate(combos):
        case = copy.deepcopy(base)
        swept = dict(zip(keys, combo))
        for key, v in swept.items():
            table, name = key.split(".", 1)
            tab = case.setdefault(table, {})
            if key in ("operation.speed", "operation.critical_speed_fraction"):
                tab.pop("speed", None)
                tab.pop("critical_speed_fraction", None)
            tab[name] = v
        name = f"case{i:0{width}d}"
        try:
            dem_setup(parse_scene(case, source=source))
        except InputError as err:
            desc = ", ".join(f"{k} = {show(v)}" for k, v in swept.items())
            raise InputError(f"campaign {name} ({desc}): {err}") from None
        cases.append((name, swept, case))
    return cases


def _campaign_task(case: dict, source: str | None, out_dir: str, extract: bool, figures: bool) -> dict:
    """One campaign case on a worker: ``run_dem`` into ``out_dir`` (written whole; a re-run after a
    lost worker replaces a partial attempt's staging directory, never a finished case)."""
    from functools import partial

    from .._scene.scene import parse_scene

    scene = parse_scene(case, source=source)
    ex = partial(extract_surfaces, figures=figures) if extract else None
    prov = run_dem(scene, out_dir, progress=False, extract=ex, raw=case)
    return {
        k: prov.get(k) for k in ("particles", "frames", "steps", "wall_time_s", "particle_steps_per_s", "mpi_ranks")
    }


def run_campaign(
    raw: Mapping,
    out_dir,
    *,
    source: str | None = None,
    compute=None,
    resume: bool = False,
    extract: bool = True,
    figures: bool = True,
    progress: bool | None = None,
    cluster=None,
) -> dict:
    """Run every case of a campaign scene (``campaign_cases``) into ``out_dir/<case>/``.

    Each case is one task: in this process one after the other, or on the Dask backend
    (``compute``: ``jaxdrum._execution.cluster.Compute`` with ``workers`` or ``scheduler``; ``Cluster.map_tasks``:
    a task whose worker is lost is run again elsewhere, one that raised is retried twice). Each
    case's directory is written whole by ``run_dem`` (staged beside it and renamed at the end);
    ``resume`` skips the cases whose directory holds a provenance.json. On a local cluster of N
    workers a case without ``dem.ranks`` gets cores // N ranks (the workers share the cores);
    on a scheduler, each worker's cores. ``campaign.json`` (cases, swept values, status, the
    summary of each run) is written at the end, replaced whole, and the staging directories a killed
    attempt left (``.<case>.tmp-*``) are removed. ``cluster``: a connected ``jaxdrum.Cluster`` to
    use instead of ``compute``. Returns the content of campaign.json."""
    import shutil

    from .._execution.cluster import Compute, connect

    compute = compute or Compute()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    cases = campaign_cases(raw, source)
    workers = compute.workers if cluster is None else cluster.workers
    if workers is not None:
        from .lammps import default_ranks

        for _, _, case in cases:
            case.setdefault("dem", {}).setdefault("ranks", max(1, default_ranks() // workers))
    status: dict[str, dict] = {}
    todo = []
    for i, (name, _, _) in enumerate(cases):
        if resume and (out / name / "provenance.json").is_file():
            status[name] = {"status": "skipped (finished before, --resume)"}
        else:
            todo.append(i)
    args = {i: (cases[i][2], source, str(out / cases[i][0]), extract, figures) for i in todo}
    if cluster is None and compute.in_process:
        for i in todo:
            status[cases[i][0]] = {"status": "run", **_campaign_task(*args[i])}
    else:
        import contextlib

        ctx = contextlib.nullcontext(cluster) if cluster is not None else connect(compute, quiet=progress is False)
        with ctx as cl:
            tasks = ((i, args[i]) for i in todo)
            for i, res in cl.map_tasks(_campaign_task, tasks, len(todo), progress, "DEM cases", name="dem-case"):
                status[cases[i][0]] = {"status": "run", **res}
    for name, _, _ in cases:  # what an attempt on a killed worker left
        for stale in out.glob(f".{name}.tmp-*"):
            shutil.rmtree(stale, ignore_errors=True)
    summary = {
        "label": "DEM output (LAMMPS simulations), not measurements",
        "generator": "jaxdrum dem (campaign)",
        "scene": source,
        "mode": raw["sweep"].get("mode", "grid"),
        "cases": [{"name": n, "swept": sw, **status.get(n, {})} for n, sw, _ in cases],
    }
    tmp = out / f".{CAMPAIGN_FILE}.tmp"
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, out / CAMPAIGN_FILE)
    return summary
