"""The LAMMPS input script of a DEM drum (``lammps_input``).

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
  three, each testing every atom every step (the one closed region is the cheaper:
  benchmarks/results/dem_speed.md). Cheaper walls that do not keep the physics:
  ``fix wall/gran ... zcylinder`` with ``shear x v`` (a rotating cylinder in the LAMMPS docs) adds
  each contact's tangential velocity to a wall velocity set once before the loop over atoms
  (``FixWallGran::post_force``: ``vwall[0] +=``), so every contact after the first sees the sum of
  the earlier ones; ``wiggle`` oscillates a wall, and ``fix wall/gran ... zplane`` cannot turn
  about its normal, so the end walls would not rotate with the drum.

The particles are inserted at random without overlap in the drum and left to fall while the drum
turns (part of the settling revolutions).

Rough shell (``shell_particles = 1``): a smooth shell with Coulomb friction lets the grains touching
it roll, and the bed of a long drum, far from the end walls that otherwise drive it, slips (measured:
the bed at mid-length moving at 0.50-0.52 of the shell's speed with shell friction 1.0, R = 13 d,
L = 40 d; fitting/data/dem/long_smooth). ``shell_count`` fixed spheres of diameter d (type 2, ids
after the bed's) are placed at random without overlap with their centres on r = R - d/2 (40 % of
that cylinder's area), then moved rigidly with the drum (``fix move rotate``); they are not
integrated, feel no gravity and no wall, do not interact with each other (``neigh_modify exclude``)
and are not dumped. The bed is inserted inside r = R - 1.52 d, clear of them. SI units throughout (m, s, kg, Pa, rad/s).
"""

from __future__ import annotations

import os
from collections.abc import Mapping

from .._inputs.params import critical_speed
from .setup import DemSetup, shell_count

DEM_DUMP = "dump.drum.gz"
DEM_INPUT = "in.drum"


def _f(x: float) -> str:
    return repr(float(x))


def _wall_lines(R: float, L: float, dem: Mapping, wall, group: str = "all") -> list[str]:
    """The rotating walls: one closed cylinder region where the end walls have the shell's
    friction (the cheapest wall that keeps the physics), else the shell and two end planes."""
    rot = "units box rotate v_theta 0 0 0 0 0 1"
    if dem["end_wall_friction"] == dem["wall_friction"]:
        return [
            f"region drum cylinder z 0.0 0.0 {_f(R)} 0.0 {_f(L)} side in {rot}",
            f"fix wdrum {group} wall/gran/region {wall(dem['wall_friction'])} region drum",
        ]
    return [
        f"region shell cylinder z 0.0 0.0 {_f(R)} 0.0 {_f(L)} side in open 1 open 2 {rot}",
        f"region end0 plane 0 0 0 0 0 1 side in {rot}",
        f"region end1 plane 0 0 {_f(L)} 0 0 -1 side in {rot}",
        f"fix wshell {group} wall/gran/region {wall(dem['wall_friction'])} region shell",
        f"fix wend0 {group} wall/gran/region {wall(dem['end_wall_friction'])} region end0",
        f"fix wend1 {group} wall/gran/region {wall(dem['end_wall_friction'])} region end1",
    ]


def _insert_lines(s: DemSetup, r: float) -> list[str]:
    """Insert the bed (type 1, ids 1..N) and, for a rough shell, the fixed spheres on it (type 2)."""
    R, L, d, dem = s.radius, s.length, s.diameter, s.dem
    n_shell = shell_count(s)
    r_bed = R - 1.02 * r - (d if n_shell else 0.0)
    lines = [
        f"region inside cylinder z 0.0 0.0 {_f(r_bed)} {_f(1.02 * r)} {_f(L - 1.02 * r)} side in units box",
        f"create_atoms 1 random {s.n_particles} {int(dem['seed'])} inside overlap {_f(1.01 * d)} maxtry 10000 units box",
    ]
    if n_shell:
        lines += [
            f"region band0 cylinder z 0.0 0.0 {_f(R - r + 0.01 * d)} {_f(r)} {_f(L - r)} side in units box",
            f"region band1 cylinder z 0.0 0.0 {_f(R - r - 0.01 * d)} {_f(r)} {_f(L - r)} side out units box",
            "region band intersect 2 band0 band1",
            f"create_atoms 2 random {n_shell} {int(dem['seed']) + 1} band overlap {_f(1.0 * d)} maxtry 100000 units box",
            "group bed type 1",
            "group shell type 2",
        ]
    return [*lines, f"set group all diameter {_f(d)} density {_f(s.density)}"]


def lammps_input(s: DemSetup, dump: str = DEM_DUMP) -> str:
    """The LAMMPS input script of a DEM run.

    Args:
        s: the run (``dem_setup``).
        dump: the dump file it writes in the averaged window (gzip; ``id x y z radius vx vy vz``).

    Returns:
        The script's text (SI units), one command a line.
    """
    R, L, d, dem = s.radius, s.length, s.diameter, s.dem
    r = 0.5 * d
    pad = 0.5 * d
    contact = f"hertz/material {_f(dem['youngs_modulus'])} {_f(dem['restitution'])} {_f(dem['poisson_ratio'])}"

    def wall(mu):
        return f"granular {contact} tangential mindlin NULL 1.0 {_f(mu)} damping coeff_restitution"

    sub = int(dem["dump_subsample"])
    n_shell = shell_count(s)
    bed = "bed" if n_shell else "all"
    group = bed if sub == 1 else "dumped"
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
        f"create_box {2 if n_shell else 1} box",
        *_insert_lines(s, r),
        "pair_style granular",
        f"pair_coeff * * {contact} tangential mindlin NULL 1.0 {_f(dem['friction'])} damping coeff_restitution",
        f"neighbor {_f(0.25 * d)} bin",
        "neigh_modify delay 0 every 1 check yes" + (" exclude type 2 2" if n_shell else ""),
        f"variable theta equal {_f(s.omega)}*time",
        *_wall_lines(R, L, dem, wall, bed),
        *([f"fix spin shell move rotate 0.0 0.0 0.0 0.0 0.0 1.0 {_f(s.period)}"] if n_shell else []),
        f"fix grav {bed} gravity {_f(s.gravity)} vector 0 -1 0",
        f"fix integrate {bed} nve/sphere",
        f"timestep {_f(s.time_step)}",
        f"compute ke {bed} ke",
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
