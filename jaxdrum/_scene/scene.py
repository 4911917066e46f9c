"""Scenes: TOML files that describe one drum, a sweep of drums, and what to simulate.

Every table and key is optional; missing values are Table I of the paper. Parsing and validation
happen in plain Python before anything is traced or compiled, and every error is one
``InputError`` line naming the key, the value and what is valid:

- unknown tables and keys get the closest valid name (``[operaton]`` -> ``operation``,
  ``material.mu`` -> ``friction``) or the table a key belongs in (``drum.fill`` -> ``[operation]``);
- values must be numbers (not strings, booleans, lists or tables; a list belongs in ``[sweep]``);
- every value, base or swept, is range-checked (``jaxdrum._inputs.validate.RANGES``), and so is every
  case of a sweep (the speed must stay below critical for every swept radius);
- exactly one of ``operation.speed`` (rad/s) and ``operation.critical_speed_fraction`` (-) may be
  given, in the base tables and the sweep together; a swept key may not also be given a base value.

This module holds the ``[simulate]`` table (the solver settings a scene names), ``parse_scene`` /
``load_scene`` and ``resolved_scene``; the keys of the other tables are in ``keys``, the sweep in
``sweep``, case tables in ``cases``, file reading in ``reading`` and the ``Scene`` type in ``parsed``.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from .._errors import InputError, did_you_mean
from .._inputs.params import INPUT_FIELDS, canonical_input
from .._inputs.validate import number, show
from .._simulate.registry import PARAMETER_OWNER, Models, key_owner, require_selected
from .._simulate.simulator import EFFECTS, normalise_effects
from .._solve import FLAT_FIELDS, SOLVERS, SolverSettings, solver_named
from .cases import CASES_FILE
from .keys import (
    DEFAULT_CRITICAL_FRACTION,
    DEFAULTS,
    INPUT_KEYS,
    SPEED_KEYS,
    SWEEPABLE,  # noqa: F401  (jaxdrum._dem.driver imports it from here)
    TABLE_OF,
    check_key,
    parse_model,
    scalar,
)
from .keys import unknown_key as _unknown_key
from .parsed import Scene
from .reading import read_json_scene, read_toml
from .sweep import parse_sweep

#: keys of ``[simulate]``
SIMULATE_KEYS = (
    "effects",
    "sensitivities",
    "accuracy",
    "solver",
    "n_steps",
    "rtol",
    "settings",
    "axial_points",
    "chunk_size",
    "keep_unsolved",
)
#: keys of ``[simulate.settings]``: every field of ``SolverSettings`` (results.json writes them all,
#: so that a run's resolved scene reruns with exactly its settings)
SETTINGS_KEYS = FLAT_FIELDS

#: Accuracy presets of ``[simulate] accuracy`` and ``jaxdrum run --accuracy``, chosen from the
#: work-precision diagram (benchmarks/results/work_precision.md; errors in units of R, worst over
#: speeds 1-85 % of critical, fills 0.1-0.8, mu 0.05-0.9):
#:   fast: Tsit5, 12 fixed steps, error estimate accepted up to 1e-6 R (measured 1.7e-8 R in y_mid and y_end);
#:   default: Tsit5, 24 fixed steps, tolerance 1e-8 R (measured 3.5e-10 R; V_disp 2.8e-11 R);
#:   high: Dopri8, 18 fixed steps, tolerance 1e-10 R, adaptive fallback at rtol 1e-12.
ACCURACY = {
    "fast": SolverSettings(solver="tsit5", n_steps=12, tol=1e-6),
    "default": SolverSettings(),
    "high": SolverSettings(solver="dopri8", n_steps=18, tol=1e-10, fallback_rtol=1e-12),
}


# ---------------------------------------------------------------------- [simulate]
def _choice(key: str, value, options) -> str:
    if not isinstance(value, str) or value not in options:
        hint = did_you_mean(value, options) if isinstance(value, str) else ""
        raise InputError(f"{key} = {show(value)}: must be one of {', '.join(map(str, options))}{hint}")
    return value


def _integer(key: str, value, lo: int, hi: int, extra: str = "") -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not (lo <= value <= hi):
        raise InputError(f"{key} = {show(value)}: must be an integer in [{lo}, {hi}]{extra}")
    return value


def _names(key: str, value, options_text: str) -> list[str]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise InputError(f"{key} = {show(value)}: must be a non-empty list of names from {options_text}")
    return value


def _parse_simulate(table: Mapping) -> dict:
    out: dict[str, Any] = {}
    for key in table:
        if key not in SIMULATE_KEYS:
            raise _unknown_key("simulate", key, SIMULATE_KEYS)
    if "effects" in table:
        effects = _names("simulate.effects", table["effects"], ", ".join(EFFECTS))
        try:
            out["effects"] = normalise_effects(effects)
        except ValueError as err:
            raise InputError(str(err)) from None
    if "sensitivities" in table:
        sens = table["sensitivities"]
        sens = (
            list(INPUT_FIELDS)
            if sens == "all"
            else _names("simulate.sensitivities", sens, '"all" or input names (e.g. ["eta", "mu", "omega"])')
        )
        fields = []
        for s in sens:
            try:
                fields.append(canonical_input(s))
            except ValueError as err:
                raise InputError(f"simulate.sensitivities: {err}") from None
        if len(set(fields)) != len(fields):
            raise InputError(f"simulate.sensitivities = {show(sens)}: names the same input twice")
        out["sensitivities"] = tuple(sens)
    settings = (
        ACCURACY[_choice("simulate.accuracy", table["accuracy"], ACCURACY)]
        if "accuracy" in table
        else ACCURACY["default"]
    )
    changes: dict[str, Any] = {}
    if "solver" in table:
        changes["solver"] = solver_named(_choice("simulate.solver", table["solver"], tuple(SOLVERS)))
    if "n_steps" in table:
        n = table["n_steps"]
        changes["n_steps"] = None if n == "adaptive" else _integer("simulate.n_steps", n, 2, 100000, ' or "adaptive"')
    if "rtol" in table:
        r = number("simulate.rtol", table["rtol"])
        if not (1e-14 <= r < 1):
            raise InputError(f"simulate.rtol = {show(r)}: out of range, valid range is [1e-14, 1)")
        if changes.get("n_steps", None) is not None:
            raise InputError(
                f"simulate.rtol = {show(r)}: applies to adaptive steps only, but simulate.n_steps = {changes['n_steps']}; "
                'give n_steps = "adaptive" or leave rtol out'
            )
        changes.update(rtol=r, atol=r * 1e-2, n_steps=None)
    settings = dataclasses.replace(settings, **changes) if changes else settings
    if "settings" in table:
        settings = _parse_settings(table["settings"], settings)
    out["settings"] = settings
    if "axial_points" in table:
        out["axial_points"] = _integer("simulate.axial_points", table["axial_points"], 3, 100000)
        if "chou_lee" not in out.get("effects", EFFECTS):
            raise InputError(
                f"simulate.axial_points = {out['axial_points']}: only the chou_lee effect uses it, and simulate.effects "
                'leaves chou_lee out; remove it or add "chou_lee" to the effects'
            )
    if "chunk_size" in table:
        out["chunk_size"] = _integer("simulate.chunk_size", table["chunk_size"], 1, 1 << 20)
    if "keep_unsolved" in table:
        if not isinstance(table["keep_unsolved"], bool):
            raise InputError(
                f"simulate.keep_unsolved = {show(table['keep_unsolved'])}: must be true (keep the last iterates of "
                "unsolved lanes) or false (their features NaN, the default)"
            )
        out["keep_unsolved"] = table["keep_unsolved"]
    return out


def _parse_settings(table, base: SolverSettings) -> SolverSettings:
    """``[simulate.settings]``: any fields of ``SolverSettings``, applied over the preset and the
    solver / n_steps / rtol keys (results.json writes every field here)."""
    if not isinstance(table, dict):
        raise InputError(f"simulate.settings = {show(table)}: must be a table of SolverSettings fields")
    changes: dict[str, Any] = {}
    for key, value in table.items():
        label = f"simulate.settings.{key}"
        if key not in SETTINGS_KEYS:
            raise _unknown_key("simulate.settings", key, SETTINGS_KEYS)
        default = SolverSettings().flat()[key]
        if key in ("solver", "fallback_solver"):
            changes[key] = solver_named(_choice(label, value, tuple(SOLVERS)), key)
        elif key == "n_steps":
            changes[key] = None if value == "adaptive" else _integer(label, value, 2, 100000, ' or "adaptive"')
        elif isinstance(default, bool):
            if not isinstance(value, bool):
                raise InputError(f"{label} = {show(value)}: must be true or false")
            changes[key] = value
        elif isinstance(default, int):
            changes[key] = _integer(label, value, 1, 1 << 20)
        else:
            changes[key] = number(label, value)
    try:
        return dataclasses.replace(base, **changes)
    except ValueError as err:
        raise InputError(f"simulate.settings: {err}") from None


# ---------------------------------------------------------------------- scene
def parse_scene(data: Mapping, *, source: str | None = None, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Validate a scene given as a dict (the parsed TOML).

    Args:
        data: table name -> table (``drum``, ``material``, ``operation``, ``environment``,
            ``model``, ``simulate``, ``sweep``; ``dem`` and ``compute`` are kept raw).
        source: the file it came from, if any (a case table's path is relative to it).
        extra_tables: further top-level tables the caller accepts, kept raw in ``Scene.extra``.

    Returns:
        The ``Scene``, every default filled in and every case validated.

    Raises:
        InputError: one line naming the key, the value and what is valid, for any problem.
    """
    if not isinstance(data, Mapping):
        raise InputError(f"a scene must be a table of tables, got {type(data).__name__}")
    extra_tables = tuple(extra_tables) + ("dem",) * (
        "dem" not in extra_tables
    )  # [dem]: read by jaxdrum dem (jaxdrum._dem)
    extra_tables += ("compute",) * (
        "compute" not in extra_tables
    )  # [compute]: where batches run (jaxdrum._execution.compute)
    tables = (
        tuple(t for t in INPUT_KEYS if not t.startswith("model."))
        + ("model", "simulate", "sweep")
        + tuple(extra_tables)
    )
    given: dict[str, float] = {}
    extra: dict[str, Any] = {}
    kwargs: dict[str, Any] = {}
    sweep_mode, sweep, cases = "grid", {}, None
    for tname, table in data.items():
        if tname in extra_tables:
            extra[tname] = table
            continue
        if tname not in tables:
            if not isinstance(table, dict):
                where = f"put it in [{TABLE_OF[tname]}]" if tname in TABLE_OF else f"valid tables: {', '.join(tables)}"
                raise InputError(f"{tname} = {show(table)}: values belong in a table, not at the top level; {where}")
            raise InputError(
                f"[{tname}]: unknown table{did_you_mean(tname, tables)}; valid tables: {', '.join(tables)}"
            )
        if not isinstance(table, dict):
            raise InputError(f"{tname} = {show(table)}: must be a table [{tname}]")
        if tname == "model":
            kwargs["models"], model_tables = parse_model(table)
            for sub, sub_table in model_tables.items():
                for key, value in sub_table.items():
                    name = f"{sub}.{key}"
                    given[name] = scalar(name, value)
                    check_key(name, value)
        elif tname == "simulate":
            kwargs.update(_parse_simulate(table))
        elif tname == "sweep":
            sweep_mode, sweep, cases = parse_sweep(table, source)
        else:
            for key, value in table.items():
                if key not in INPUT_KEYS[tname]:
                    raise _unknown_key(tname, key, tuple(INPUT_KEYS[tname]))
                name = f"{tname}.{key}"
                given[name] = scalar(name, value)
                check_key(name, value)  # the value as written, for the message
    speeds = [k for k in SPEED_KEYS if k in given or k in sweep]
    if len(speeds) > 1:
        got = ", ".join(f"{k} = {show(given[k])}" if k in given else f"{k} swept" for k in speeds)
        raise InputError(
            f"operation: give exactly one of speed (rad/s) and critical_speed_fraction, not both (got {got})"
        )
    models = kwargs.get("models", Models())
    selected = {f"model.{n}" for n in models.names}
    if "sensitivities" in kwargs:
        sim = data.get("simulate", {})
        if sim.get("sensitivities") == "all":  # every input the selected models read
            kwargs["sensitivities"] = tuple(
                f for f in INPUT_FIELDS if f not in PARAMETER_OWNER or set(PARAMETER_OWNER[f]) & set(models.names)
            )
        for s in kwargs["sensitivities"]:
            require_selected(f"simulate.sensitivities: {s!r}", PARAMETER_OWNER.get(canonical_input(s)), models)
    for key in sweep:
        require_selected(f'sweep."{key}"', key_owner(key), models)
        if key in given:
            raise InputError(f"{key} = {show(given[key])} is also swept in [sweep]; give one or the other")
    values = dict(given)
    if not speeds:
        values["operation.critical_speed_fraction"] = DEFAULT_CRITICAL_FRACTION
    for table, keys in INPUT_KEYS.items():
        if table.startswith("model.") and table not in selected:
            continue
        for key, field in keys.items():
            name = f"{table}.{key}"
            if name not in values and name not in SPEED_KEYS:
                values[name] = float(getattr(DEFAULTS, field))
    if "compute" in extra:
        from .._execution.compute import parse_compute

        parse_compute(extra["compute"])
    scene = Scene(values=values, sweep_mode=sweep_mode, sweep=sweep, cases=cases, extra=extra, source=source, **kwargs)
    block = 1 << 16  # every case (speed below critical for each radius, ...), in blocks: memory stays flat
    for lo in range(0, scene.n_cases, block):
        scene.inputs(lo, min(lo + block, scene.n_cases))
    return scene


def load_scene(path: str | os.PathLike | None = None, *, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Read and validate a scene file.

    Args:
        path: a TOML scene, or a JSON one (a scene written as JSON, or a run's results.json, whose
            resolved scene it reruns); ``None`` gives Table I.
        extra_tables: further top-level tables the caller accepts (``parse_scene``).

    Returns:
        The ``Scene``.

    Raises:
        InputError: one line prefixed with the file name, for an unreadable file, invalid TOML or
            JSON, or any bad value.
    """
    if path is None:
        return parse_scene({}, extra_tables=extra_tables)
    data = read_json_scene(path) if Path(path).suffix == ".json" else read_toml(path)
    try:
        return parse_scene(data, source=str(path), extra_tables=extra_tables)
    except InputError as err:
        raise InputError(f"{Path(path)}: {err}") from None


def resolved_scene(scene: Scene) -> dict:
    """The scene with every default filled in, as written at the top of results.json: a dict that
    ``parse_scene`` reads back into the same scene (every solver setting included)."""
    out: dict[str, Any] = {}
    if scene.models != Models():
        out["model"] = {"azimuthal": scene.models.names[0], "axial": scene.models.names[1]}
    for key, v in scene.values.items():
        if key in scene.sweep:  # (its default, kept in ``values``, is not a base value the user gave)
            continue
        *tables, k = key.split(".")
        d = out
        for t in tables:
            d = d.setdefault(t, {})
        d[k] = v
    s = scene.settings
    out["simulate"] = {"effects": list(scene.effects)}
    if scene.sensitivities:  # (an empty list is not a valid scene value: none is the default)
        out["simulate"]["sensitivities"] = list(scene.sensitivities)
    preset = [name for name, p in ACCURACY.items() if p == s]
    if preset:
        out["simulate"]["accuracy"] = preset[0]
    # every solver setting (the preset's and any changed), so that the scene reruns exactly
    fields = s.flat()
    fields["n_steps"] = "adaptive" if s.n_steps is None else s.n_steps
    out["simulate"].update(solver=s.solver, n_steps=fields["n_steps"], settings=fields)
    if "chou_lee" in scene.effects:  # (the only effect that uses it)
        out["simulate"]["axial_points"] = scene.axial_points
    if scene.chunk_size is not None:
        out["simulate"]["chunk_size"] = scene.chunk_size
    if scene.keep_unsolved:
        out["simulate"]["keep_unsolved"] = True
    if scene.cases is not None:  # (written beside results.json by write_results)
        out["sweep"] = {"mode": "zip", "cases": CASES_FILE}
    elif scene.sweep:
        out["sweep"] = {"mode": scene.sweep_mode, **scene.sweep}
    return out
