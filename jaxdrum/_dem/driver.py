"""The driver of ``jaxdrum dem``: one DEM drum on LAMMPS, written whole or not at all.

Particle count: N = fill * pi R^2 L * phi / (pi d^3 / 6) with the scene's phi to start with; the
DEM bed packs looser (0.51-0.57 measured in the committed drums against a continuum 0.6), so
pre-runs extract the fill a count gives and rescale it until the fill meets the target
(``_place_count``); the main run's bed solids fraction (``measure_packing``) goes into the
provenance and the ``scene.toml`` written for fitting (rho_b = phi rho_p in Eq. [4]).

The steps are modules: ``setup`` (the ``[dem]`` table), ``script`` (the LAMMPS input), ``runner``
(running it), ``measure`` (the fill, packing and surfaces of a dump), ``slip`` (the slip on the
shell) and ``provenance``. SI units throughout (m, s, kg, Pa, rad/s). Everything this writes is DEM
output, not measurement.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
from collections.abc import Mapping
from pathlib import Path

from .._errors import InputError
from .measure import measure_packing
from .provenance import DEM_SCENE, dem_provenance, scene_for_fitting
from .runner import run_lammps
from .script import DEM_DUMP, DEM_INPUT, lammps_input
from .setup import SHELL_COVERAGE, DemSetup, check_count, dem_setup, shell_count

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
        check_count(n_next, setup.fill, setup.radius, setup.length, setup.diameter, setup.dem["max_particles"])
        pre = dataclasses.replace(pre, n_particles=n_next)
    return dataclasses.replace(setup, n_particles=n_next), runs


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
    written.

    Args:
        scene: the ``jaxdrum.Scene`` of one drum (with an optional ``[dem]`` table).
        out_dir: the output directory (replaced whole at the end).
        progress: show a progress bar (False: never; None: tqdm's default).
        extract: called as ``extract(dump_path, scene, directory)`` after the run, or None.
        raw: the scene's tables where they are not the file's (a campaign case).

    Returns:
        The provenance written to provenance.json.

    Raises:
        InputError: a bad scene or ``[dem]`` table, or a pre-run whose bed has no surface.
        RuntimeError: LAMMPS failed or inserted fewer particles than asked.
    """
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
        n_shell = shell_count(setup)  # the fixed spheres of a rough shell, not dumped
        if state["atoms"] != setup.n_particles + n_shell:
            raise RuntimeError(f"LAMMPS inserted {state['atoms']} of {setup.n_particles} + {n_shell} particles")
        dump = tmp / DEM_DUMP
        with gzip.open(dump, "rb") as fh:  # LAMMPS writes it through gzip; check it is complete
            frames = sum(1 for line in fh if line.startswith(b"ITEM: TIMESTEP"))
        try:
            packing, _ = measure_packing(dump, scene)
        except InputError as err:
            packing = {"error": str(err)}
        try:
            # on a rough shell the first layer of the bed lies on the fixed spheres: a band of 2 d
            slip = dump_shell_slip(dump, setup.radius, setup.omega, setup.diameter, band=2.0 if n_shell else 1.0)
        except InputError as err:
            slip = {"error": str(err)}
        prov = dem_provenance(setup, n_scene, state, tmp / "log.lammps", frames, preruns, FILL_TOLERANCE, packing, slip)
        if n_shell:
            prov["shell_particles"] = {"fixed_spheres": n_shell, "coverage": SHELL_COVERAGE, "slip_band_diameters": 2.0}
        text = (
            None if "error" in packing else scene_for_fitting(scene, packing["solids_fraction"], packing["fill"], raw)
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
