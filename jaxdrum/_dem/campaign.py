"""DEM campaigns: the cases of a scene's ``[sweep]`` over DEM scene keys, each a ``run_dem`` task,
in this process or on the Dask backend (``jaxdrum._execution.cluster``), and ``campaign.json``."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._errors import InputError, did_you_mean
from .._inputs.validate import show
from .driver import run_dem
from .measure import extract_surfaces
from .setup import DEM_KEYS, dem_setup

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
