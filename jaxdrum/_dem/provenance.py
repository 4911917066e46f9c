"""What a DEM run writes about itself: its provenance (``provenance.json``) and the scene for
fitting (``scene.toml``: the scene with the DEM bed's measured solids fraction and fill)."""

from __future__ import annotations

import json
import os
import re
from collections.abc import Mapping
from pathlib import Path

from .._inputs.params import critical_speed
from .script import DEM_DUMP
from .setup import DemSetup


def dem_provenance(
    setup: DemSetup,
    n_scene: int,
    state: dict,
    log: Path,
    frames: int,
    preruns: list[dict],
    fill_tolerance: float,
    packing: dict,
    slip: dict,
) -> dict:
    """The provenance of a DEM run (``provenance.json`` less the entries ``run_dem`` adds: the
    scene for fitting and the extraction).

    Args:
        setup: the run, with the particle count the pre-runs placed.
        n_scene: the particle count at the scene's solids fraction.
        state: ``run_lammps``'s result (version, wall time).
        log: the run's ``log.lammps``.
        frames: the frames in the dump.
        preruns: the pre-runs' measurements (empty without pre-runs).
        fill_tolerance: the pre-runs place the count until the fill is within this of the target.
        packing: ``measure_packing``'s summary, or ``{"error": message}``.
        slip: ``dump_shell_slip``'s summary, or ``{"error": message}``.

    Returns:
        The provenance (SI units; every entry a JSON value).
    """
    from importlib import metadata

    settle_r, avg_r = setup.revolutions
    psteps = setup.n_particles * setup.total_steps
    return {
        "label": "DEM output (LAMMPS simulation), not a measurement",
        "generator": "jaxdrum dem",
        "scene": setup.source,
        "lammps_version": lammps_version_text(log),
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
            f"{fill_tolerance}"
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


def lammps_version_text(log: Path) -> str:
    """The LAMMPS version a ``log.lammps`` names ("unknown" where it names none or is missing)."""
    if log.exists():
        m = re.search(r"LAMMPS \((.*?)\)", log.read_text(errors="replace"))
        if m:
            return m.group(1)
    return "unknown"


def _pkg_version(metadata, name: str) -> str | None:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return None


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


def scene_for_fitting(scene, phi: float, fill: float, raw: Mapping | None = None) -> str | None:
    """The text of ``scene.toml``: the scene file (or the case's tables ``raw`` of a campaign) with
    the DEM bed's measured solids fraction ``phi`` and ``fill`` (rounded to 4 digits).

    Args:
        scene: the ``jaxdrum.Scene`` that was run.
        phi: the bed's measured solids fraction (-).
        fill: the measured fill (-).
        raw: the case's tables where they are not the file's.

    Returns:
        The TOML text, or None for a scene without a file.
    """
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
