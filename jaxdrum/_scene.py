"""Scenes: TOML files that describe one drum, a sweep of drums, and what to simulate.

Every table and key is optional; missing values are Table I of the paper. Parsing and validation
happen in plain Python before anything is traced, and every error is one line naming the key.
"""

from __future__ import annotations

import dataclasses
import difflib
import itertools
import math
import os
import tomllib
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError
from ._model import EFFECTS, normalise_effects
from ._params import GRAVITY, INPUT_FIELDS, Inputs, canonical_input
from ._surface import SolverSettings, _SOLVERS
from ._validate import SCENE_KEY, check_value, validate_inputs

_DEFAULTS = Inputs()

#: Scalar scene keys (table -> key -> input field); `critical_speed_fraction` is special.
INPUT_KEYS: dict[str, dict[str, str]] = {
    "drum": {"radius": "radius", "length": "length"},
    "material": {
        "particle_density": "particle_density", "solids_fraction": "solids_fraction",
        "particle_diameter": "particle_diameter", "layer_depth": "layer_depth",
        "repose_angle": "repose_angle", "granular_viscosity": "granular_viscosity", "friction": "friction",
    },
    "operation": {"critical_speed_fraction": "critical_speed_fraction", "speed": "speed", "fill": "fill"},
    "environment": {"gravity": "gravity"},
}
SIMULATE_KEYS = ("effects", "sensitivities", "accuracy", "solver", "n_steps", "rtol", "axial_points", "chunk_size")
SWEEPABLE = tuple(f"{t}.{k}" for t, keys in INPUT_KEYS.items() for k in keys)
DEFAULT_CRITICAL_FRACTION = 0.6

#: Accuracy presets of ``[simulate] accuracy`` (see benchmarks/results for the measurements).
ACCURACY = {
    "fast": SolverSettings(solver="dopri8", n_steps=8),
    "default": SolverSettings(),
    "high": SolverSettings(solver="dopri8", n_steps=96),
}


def _suggest(name: str, options) -> str:
    close = difflib.get_close_matches(name, list(options), n=1, cutoff=0.5)
    return f" (did you mean {close[0]!r}?)" if close else ""


def _unknown(where: str, key: str, options) -> InputError:
    return InputError(f"{where}{key}: unknown key{_suggest(key, options)}; valid keys: {', '.join(options)}")


def _number(key: str, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise InputError(f"{key} = {value!r}: must be a number, got {type(value).__name__}")
    return float(value)


@dataclasses.dataclass(frozen=True)
class Scene:
    """A parsed, validated scene.

    Attributes:
        values: base value of each scene key, ``"table.key" -> float`` (SI units; exactly one of
            operation.speed (rad/s) and operation.critical_speed_fraction (-) is present).
        effects: effect groups to simulate.
        sensitivities: input names to differentiate with respect to (empty: none).
        settings: numerical settings of the surface solve.
        axial_points: axial samples of the Chou-Lee fit.
        chunk_size: cases per compiled vmapped call in a sweep.
        sweep_mode: ``"grid"`` or ``"zip"``; sweep: ``"table.key" -> list of values``.
        extra: raw tables a caller allowed (e.g. ``fit`` and ``experiment`` for calibration).
        source: the file it came from, if any.
    """

    values: dict[str, float]
    effects: tuple[str, ...] = EFFECTS
    sensitivities: tuple[str, ...] = ()
    settings: SolverSettings = SolverSettings()
    axial_points: int = 101
    chunk_size: int = 1024
    sweep_mode: str = "grid"
    sweep: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    source: str | None = None

    # ------------------------------------------------------------------ cases
    @property
    def n_cases(self) -> int:
        if not self.sweep:
            return 1
        lengths = [len(v) for v in self.sweep.values()]
        return math.prod(lengths) if self.sweep_mode == "grid" else lengths[0]

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Shape of a grid sweep (one axis per swept key, in scene order); (n,) for zip; () for one case."""
        if not self.sweep:
            return ()
        if self.sweep_mode == "grid":
            return tuple(len(v) for v in self.sweep.values())
        return (self.n_cases,)

    def swept_values(self) -> dict[str, np.ndarray]:
        """Per-case values of each swept key, ``"table.key" -> (N,)`` in case order (C order for a grid)."""
        if not self.sweep:
            return {}
        keys = list(self.sweep)
        if self.sweep_mode == "zip":
            return {k: np.asarray(self.sweep[k], float) for k in keys}
        combos = np.array(list(itertools.product(*[self.sweep[k] for k in keys])), float)
        return {k: combos[:, i] for i, k in enumerate(keys)}

    def case_values(self) -> dict[str, np.ndarray]:
        """Every scene key's value per case, ``"table.key" -> (N,)``."""
        n = self.n_cases
        per_case = {k: np.full(n, v, float) for k, v in self.values.items()}
        for k, v in self.swept_values().items():
            if k in ("operation.speed", "operation.critical_speed_fraction"):
                per_case.pop("operation.speed", None)
                per_case.pop("operation.critical_speed_fraction", None)
            per_case[k] = v
        return per_case

    def inputs(self) -> Inputs:
        """The cases as one ``Inputs`` of float64 arrays of shape (N,), validated."""
        per_case = self.case_values()
        fields = {}
        for key, arr in per_case.items():
            table, name = key.split(".")
            if name != "critical_speed_fraction":
                fields[INPUT_KEYS[table][name]] = arr
        n = self.n_cases
        for f in INPUT_FIELDS:
            if f not in fields and f != "speed":
                fields[f] = np.full(n, getattr(_DEFAULTS, f), float)
        if "operation.critical_speed_fraction" in per_case:
            frac = per_case["operation.critical_speed_fraction"]
            fields["speed"] = frac * np.sqrt(fields["gravity"] / fields["radius"])
        validate_inputs(fields, index=None if n == 1 else None)
        return Inputs(**{f: np.asarray(fields[f], np.float64) for f in INPUT_FIELDS})


def _parse_simulate(table: dict, where: str = "simulate.") -> dict:
    out: dict[str, Any] = {}
    for key, value in table.items():
        if key not in SIMULATE_KEYS:
            raise _unknown(where, key, SIMULATE_KEYS)
    if "effects" in table:
        eff = table["effects"]
        if isinstance(eff, str):
            eff = [eff]
        if not isinstance(eff, list) or not all(isinstance(e, str) for e in eff):
            raise InputError(f"simulate.effects = {eff!r}: must be a list of names from {', '.join(EFFECTS)}")
        try:
            out["effects"] = normalise_effects(eff)
        except ValueError as err:
            raise InputError(str(err)) from None
    if "sensitivities" in table:
        sens = table["sensitivities"]
        if sens == "all":
            sens = [f for f in INPUT_FIELDS]
        if isinstance(sens, str) or not isinstance(sens, list) or not all(isinstance(s, str) for s in sens):
            raise InputError(f"simulate.sensitivities = {sens!r}: must be \"all\" or a list of input names (e.g. [\"eta\", \"mu\", \"omega\"])")
        for s in sens:
            try:
                canonical_input(s)
            except ValueError as err:
                raise InputError(f"simulate.sensitivities: {err}") from None
        if len({canonical_input(s) for s in sens}) != len(sens):
            raise InputError(f"simulate.sensitivities = {sens!r}: names the same input twice")
        out["sensitivities"] = tuple(sens)
    settings = ACCURACY["default"]
    if "accuracy" in table:
        acc = table["accuracy"]
        if acc not in ACCURACY:
            raise InputError(f"simulate.accuracy = {acc!r}: must be one of {', '.join(ACCURACY)}{_suggest(str(acc), ACCURACY)}")
        settings = ACCURACY[acc]
    changes = {}
    if "solver" in table:
        if table["solver"] not in _SOLVERS:
            raise InputError(f"simulate.solver = {table['solver']!r}: must be one of {', '.join(_SOLVERS)}{_suggest(str(table['solver']), _SOLVERS)}")
        changes["solver"] = table["solver"]
    if "n_steps" in table:
        n = table["n_steps"]
        if n == "adaptive":
            n = None
        elif isinstance(n, bool) or not isinstance(n, int) or not (1 <= n <= 100000):
            raise InputError(f"simulate.n_steps = {n!r}: must be an integer in [1, 100000] or \"adaptive\"")
        changes["n_steps"] = n
    if "rtol" in table:
        r = _number("simulate.rtol", table["rtol"])
        if not (1e-14 <= r < 1):
            raise InputError(f"simulate.rtol = {r!r}: out of range, valid range is [1e-14, 1)")
        changes["rtol"] = r
        changes["atol"] = r * 1e-2
        changes.setdefault("n_steps", None)
    if changes:
        settings = dataclasses.replace(settings, **changes)
    out["settings"] = settings
    for key, lo, hi in (("axial_points", 3, 100000), ("chunk_size", 1, 1 << 20)):
        if key in table:
            v = table[key]
            if isinstance(v, bool) or not isinstance(v, int) or not (lo <= v <= hi):
                raise InputError(f"simulate.{key} = {v!r}: must be an integer in [{lo}, {hi}]")
            out[key] = v
    return out


def _parse_sweep(table: dict) -> tuple[str, dict[str, list[float]]]:
    mode = table.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise InputError(f"sweep.mode = {mode!r}: must be \"grid\" or \"zip\"")
    sweep = {}
    for key, values in table.items():
        if key == "mode":
            continue
        if key not in SWEEPABLE:
            raise InputError(f"sweep.{key}: not a sweepable key{_suggest(key, SWEEPABLE)}; valid keys: {', '.join(SWEEPABLE)}")
        if not isinstance(values, list) or not values:
            raise InputError(f"sweep.\"{key}\" = {values!r}: must be a non-empty list of numbers")
        sweep[key] = [_number(f"sweep.\"{key}\"[{i}]", v) for i, v in enumerate(values)]
    speeds = [k for k in sweep if k in ("operation.speed", "operation.critical_speed_fraction")]
    if len(speeds) > 1:
        raise InputError("sweep: give either \"operation.speed\" or \"operation.critical_speed_fraction\", not both")
    if mode == "zip" and len({len(v) for v in sweep.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in sweep.items())
        raise InputError(f"sweep: mode \"zip\" needs lists of equal length, got {lens}")
    return mode, sweep


def parse_scene(data: dict, *, source: str | None = None, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Validate a scene given as a dict (the parsed TOML). Raises ``InputError`` on any problem."""
    tables = tuple(INPUT_KEYS) + ("simulate", "sweep") + tuple(extra_tables)
    values: dict[str, float] = {}
    extra: dict[str, Any] = {}
    kwargs: dict[str, Any] = {}
    sweep_mode, sweep = "grid", {}
    for tname, table in data.items():
        if tname not in tables:
            raise InputError(f"[{tname}]: unknown table{_suggest(tname, tables)}; valid tables: {', '.join(tables)}")
        if tname in extra_tables:
            extra[tname] = table
            continue
        if not isinstance(table, dict):
            raise InputError(f"{tname} = {table!r}: must be a table [{tname}]")
        if tname == "simulate":
            kwargs.update(_parse_simulate(table))
        elif tname == "sweep":
            sweep_mode, sweep = _parse_sweep(table)
        else:
            for key, value in table.items():
                if key not in INPUT_KEYS[tname]:
                    raise _unknown(f"{tname}.", key, INPUT_KEYS[tname])
                values[f"{tname}.{key}"] = _number(f"{tname}.{key}", value)
    if "operation.speed" in values and "operation.critical_speed_fraction" in values:
        raise InputError(
            "operation: give exactly one of speed (rad/s) and critical_speed_fraction, not both "
            f"(got speed = {values['operation.speed']!r}, critical_speed_fraction = {values['operation.critical_speed_fraction']!r})"
        )
    if "operation.speed" not in values and "operation.critical_speed_fraction" not in values:
        values["operation.critical_speed_fraction"] = DEFAULT_CRITICAL_FRACTION
    for table, keys in INPUT_KEYS.items():
        for key, field in keys.items():
            name = f"{table}.{key}"
            if name not in values and field in INPUT_FIELDS and field != "speed":
                values[name] = float(getattr(_DEFAULTS, field))
    for name, v in values.items():
        if name == "operation.critical_speed_fraction":
            if not (0 < v < 1):
                raise InputError(
                    f"operation.critical_speed_fraction = {v!r}: out of range, valid range is (0, 1); at or above 1 the charge centrifuges and the model does not apply"
                )
        else:
            check_value(INPUT_KEYS[name.split(".")[0]][name.split(".")[1]], v)
    for key, vals in sweep.items():
        for i, v in enumerate(vals):
            if key == "operation.critical_speed_fraction":
                if not (0 < v < 1):
                    raise InputError(f"sweep.\"{key}\"[{i}] = {v!r}: out of range, valid range is (0, 1); at or above 1 the charge centrifuges")
            else:
                try:
                    check_value(INPUT_KEYS[key.split(".")[0]][key.split(".")[1]], v)
                except InputError as err:
                    raise InputError(f"sweep.{err}") from None
    scene = Scene(values=values, sweep_mode=sweep_mode, sweep=sweep, extra=extra, source=source, **kwargs)
    try:
        scene.inputs()  # validates every case (speed below critical, ...)
    except InputError as err:
        raise InputError(f"{'sweep: ' if sweep else ''}{err}") from None
    return scene


def load_scene(path: str | os.PathLike | None = None, *, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Read and validate a scene TOML file; ``None`` gives Table I. Raises ``InputError``."""
    if path is None:
        return parse_scene({})
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as err:
        raise InputError(f"{p}: cannot read scene file ({err.strerror or err})") from None
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise InputError(f"{p}: not a UTF-8 text file") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{p}: invalid TOML: {err}") from None
    try:
        return parse_scene(data, source=str(p), extra_tables=extra_tables)
    except InputError as err:
        raise InputError(f"{p}: {err}") from None


def resolved_scene(scene: Scene) -> dict:
    """The scene with every default filled in, as written at the top of results.json."""
    out: dict[str, Any] = {}
    for key, v in scene.values.items():
        t, k = key.split(".")
        out.setdefault(t, {})[k] = v
    s = scene.settings
    out["simulate"] = {
        "effects": list(scene.effects), "sensitivities": list(scene.sensitivities),
        "solver": s.solver, "n_steps": "adaptive" if s.n_steps is None else s.n_steps,
        "axial_points": scene.axial_points, "chunk_size": scene.chunk_size,
    }
    if s.n_steps is None:
        out["simulate"]["rtol"] = s.rtol
    if scene.sweep:
        out["sweep"] = {"mode": scene.sweep_mode, **scene.sweep}
    return out
