"""The interface of the inverse layer (``fitting/``) to jaxdrum's internals.

``fitting`` imports jaxdrum's public API (``jaxdrum.__all__``) and, for the few pieces that are
shared plumbing rather than user-facing functions, this module and no other private one. Every
name here is kept stable for ``fitting``; a user should not need any of them.

- ``INPUT_KEYS``, ``SCENE_KEY``: the scene-file tables' keys and the map from ``Inputs`` field to
  scene key (``"granular_viscosity"`` -> ``"material.granular_viscosity"``), so that a calibration
  file's ``[drum]`` / ``[material]`` tables read exactly as a scene's do.
- ``read_toml``: a TOML file as a dict, its errors as one-line ``InputError``.
- ``did_you_mean``, ``closest``: the one "did you mean" hint of every message.
- ``atomic_output_dir``, ``save_figures``: output directories written whole or not at all.
- ``INPUT_UNITS``, ``OUTPUT_UNITS``, ``spelled``: the one table of units (``jaxdrum/_inputs/units.py``).
- ``extract_surfaces``: DEM particle snapshots to free-surface profiles (the DEM data scripts).
- ``Compute``, ``parse_compute``, ``connect``: the ``[compute]`` table and ``--scheduler`` /
  ``--workers`` (a connected ``jaxdrum.Cluster``, whose ``map_tasks`` runs ``fitting``'s
  ensembles), as ``jaxdrum run`` reads them; ``cache_dir_for_workers``, ``worker_setup``: the
  compilation cache a task names, set up (with ``$JAXDRUM_DEVICES``) on the worker.
- ``lane_program``: a function of lane-batched arrays, exported once and ``shard_map``-ped over
  the local devices (the driver's programs and ``fitting``'s ensembles).
- ``add_cluster_arguments``: the command lines' ``--scheduler`` / ``--workers`` / ``--devices``
  (``jaxdrum``'s ``main`` sets the devices up before any command runs).
"""

from __future__ import annotations

from ._dem import extract_surfaces
from ._errors import closest, did_you_mean
from ._execution import (
    Compute,
    add_cluster_arguments,
    cache_dir_for_workers,
    connect,
    lane_program,
    parse_compute,
    worker_setup,
)
from ._inputs import INPUT_UNITS, OUTPUT_UNITS, SCENE_KEY, spelled
from ._outputs import atomic_output_dir, save_figures
from ._scene import INPUT_KEYS, read_toml

__all__ = [
    "Compute",
    "INPUT_KEYS",
    "INPUT_UNITS",
    "OUTPUT_UNITS",
    "SCENE_KEY",
    "add_cluster_arguments",
    "atomic_output_dir",
    "cache_dir_for_workers",
    "closest",
    "connect",
    "did_you_mean",
    "extract_surfaces",
    "lane_program",
    "parse_compute",
    "read_toml",
    "save_figures",
    "spelled",
    "worker_setup",
]
