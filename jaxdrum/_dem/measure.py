"""What the extraction sees of a DEM dump: its fill and bed solids fraction (``measure_packing``)
and its free surfaces written as ``jaxdrum surface`` writes them (``extract_surfaces``)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

DEM_ORIGIN = "DEM output (LAMMPS simulation), not a measurement"


def measure_packing(dump: Path, scene, central_fraction: float = 0.5) -> tuple[dict, Any]:
    """The fill and the bed's solids fraction of a DEM dump, as the extraction sees the bed.

    The fill is the extraction's (``extract_free_surface``: area below the time-averaged free surface
    of the central part |z - L/2| <= central_fraction L/2, over pi R^2). The bed's solids fraction is
    the volume of the spheres whose centres lie in that central part (mean over frames) over the
    volume of the bed there, fill pi R^2 central_fraction L: the phi at which a continuum bed of the
    same mass fills the same fraction of the drum, hence the phi of rho_b = phi rho_p in Eq. [4]
    for that bed.

    Args:
        dump: a LAMMPS dump of the drum (text or gzip).
        scene: the ``jaxdrum.Scene`` of the drum.
        central_fraction: the central part of the length measured, in (0, 1].

    Returns:
        ({"fill", "solids_fraction", "central_particles_per_frame", "central_fraction", "frames"},
        the ``FreeSurface``).

    Raises:
        InputError: the dump cannot be read or has no free surface.
    """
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


def extract_surfaces(dump: Path, scene, directory: Path, figures: bool = True) -> dict:
    """Extract the free surfaces of a DEM dump with the extraction API (``read_particle_data``,
    ``extract_free_surface``, ``write_free_surface``) into ``directory``; a dump with velocities
    also gives the flowing layer (``extract_flowing_layer``, layer_profile.csv).

    Args:
        dump: a LAMMPS dump of the drum (text or gzip).
        scene: the ``jaxdrum.Scene`` of the drum.
        directory: where the files go (the caller stages it; written directly).
        figures: write the figures too.

    Returns:
        ``{"files", "y_mid_m", "y_end_m", "repose_angle_deg", "fill", "n_frames"}`` (m, degrees).

    Raises:
        InputError: the dump cannot be read or has no free surface.
    """
    from .._particles.extract import extract_free_surface
    from .._particles.layer import dump_has_velocities, extract_flowing_layer
    from .._particles.readers import read_particle_data
    from .._particles.surface_output import write_free_surface_files

    data = read_particle_data(dump, kind="lammps")
    surf = extract_free_surface(data, scene, origin=DEM_ORIGIN)
    layer = extract_flowing_layer(dump, scene, surf) if dump_has_velocities(dump) else None
    files = write_free_surface_files(surf, directory, figures=figures, layer=layer)  # the caller stages `directory`
    return {
        "files": files,
        "y_mid_m": surf.y_mid,
        "y_end_m": surf.y_end,
        "repose_angle_deg": surf.repose_angle,
        "fill": surf.fill,
        "n_frames": surf.n_frames,
    }
