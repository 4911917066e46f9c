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
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._axial import AXIAL_MODELS
from .._azimuthal import AZIMUTHAL_MODELS
from .._errors import InputError, did_you_mean
from .._inputs.params import ALIASES, INPUT_FIELDS, Inputs, canonical_input, speed_from_fraction
from .._inputs.validate import RANGES, SCENE_KEY, Range, check_cases, check_value, number, out_of_range, show
from .._simulate.registry import PARAMETER_OWNER, Models, key_owner, models_from_names, require_selected
from .._simulate.simulator import EFFECTS, normalise_effects
from .._solve import FLAT_FIELDS, SOLVERS, SolverSettings, solver_named

_DEFAULTS = Inputs()

#: Scalar scene keys (table -> key -> input field); ``operation.critical_speed_fraction`` has no
#: field of its own: it sets ``speed`` = fraction * sqrt(g / R).
INPUT_KEYS: dict[str, dict[str, str]] = {
    "drum": {"radius": "radius", "length": "length"},
    "material": {
        "particle_density": "particle_density",
        "solids_fraction": "solids_fraction",
        "particle_diameter": "particle_diameter",
        "layer_depth": "layer_depth",
        "repose_angle": "repose_angle",
        "granular_viscosity": "granular_viscosity",
        "friction": "friction",
    },
    "operation": {"critical_speed_fraction": "critical_speed_fraction", "speed": "speed", "fill": "fill"},
    "environment": {"gravity": "gravity"},
    # the parameters of the surface models, one table per model ([model.<name>]); only the tables
    # of the models a scene selects are valid in it
    **{
        f"model.{name}": {f: f for f in cls.parameters}
        for registry in (AZIMUTHAL_MODELS, AXIAL_MODELS)
        for name, cls in registry.items()
        if cls.parameters
    },
}
MODEL_KEYS = ("azimuthal", "axial")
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
SWEEPABLE = tuple(f"{t}.{k}" for t, keys in INPUT_KEYS.items() for k in keys)
DEFAULT_CRITICAL_FRACTION = 0.6
SPEED_KEYS = ("operation.speed", "operation.critical_speed_fraction")
#: Largest number of cases a scene may describe (a grid sweep multiplies its list lengths).
MAX_CASES = 10_000_000

_FRACTION = Range(0.0, 1.0, why="at or above 1 the charge centrifuges and the model does not apply")
#: table of each scene key, to point a misplaced key to its table
_TABLE_OF = {k: t for t, keys in INPUT_KEYS.items() for k in keys}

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


def _unknown_key(table: str, key: str, options) -> InputError:
    where = f"{table}.{key}" if table else key
    if key in _TABLE_OF and _TABLE_OF[key] != table:
        hint = f"; {key} belongs in [{_TABLE_OF[key]}] ({_TABLE_OF[key]}.{key})"
    elif ALIASES.get(key) in _TABLE_OF and _TABLE_OF[ALIASES[key]] != table:
        full = ALIASES[key]
        hint = f" (did you mean {full!r}?); {full} belongs in [{_TABLE_OF[full]}]"
    else:
        hint = did_you_mean(key, options, ALIASES)
    return InputError(
        f"{where}: unknown key{hint}; valid keys{f' of [{table}]' if table else ''}: {', '.join(options)}"
    )


def _scalar(key: str, value) -> float:
    """A scene value that must be one number."""
    if isinstance(value, list):
        raise InputError(
            f"{key} = {show(value)}: must be a number, got a list; to vary it, list its values in [sweep] "
            f'as "{key}" = [...]'
        )
    return number(key, value)


def _check_key(key: str, value, label: str | None = None) -> None:
    """Range-check the value of a scene key (``table.key``)."""
    label = label or key
    if key == "operation.critical_speed_fraction":
        if not (math.isfinite(value) and _FRACTION.contains(value)):
            raise out_of_range(label, value, _FRACTION)
    else:
        table, name = key.rsplit(".", 1)
        check_value(INPUT_KEYS[table][name], value, label)


#: default cases per compiled call and local device (``Scene.chunk_cases``)
CHUNK_PER_DEVICE = 256


@dataclasses.dataclass(frozen=True)
class Scene:
    """A parsed, validated scene.

    Attributes:
        values: base value of each scene key, ``"table.key" -> float`` (SI units; exactly one of
            operation.speed (rad/s) and operation.critical_speed_fraction (-) is present; the
            parameters of the selected models only, ``model.<name>.<field>``).
        models: the surface models (``[model] azimuthal = ..., axial = ...``).
        effects: effect groups to simulate.
        sensitivities: input names to differentiate with respect to (empty: none).
        settings: numerical settings of the surface solve.
        axial_points: axial samples of the Chou-Lee fit.
        chunk_size: cases per chunk of a sweep (None: ``CHUNK_PER_DEVICE`` per local device, see
            ``chunk_cases``), split over the local devices; a chunk of more than 256 cases per
            device that is a multiple of 256 runs as programs of 256 lanes
            (``jaxdrum._execution.batch.PROGRAM_LANES``).
        keep_unsolved: keep the last iterate's features of the lanes whose solve did not succeed
            (``[simulate] keep_unsolved = true``, ``jaxdrum run --keep-unsolved``); by default they
            are NaN in ``Results`` and every output file (``jaxdrum._scene.run.withhold_unsolved``).
        sweep_mode: ``"grid"`` or ``"zip"``; sweep: ``"table.key" -> list of values``.
        cases: the case table the sweep was read from (``[sweep] cases = "cases.csv"``), if any:
            its path and the bytes read (written into the output directory as ``CASES_FILE``, so
            that the run's results.json reruns it).
        extra: raw tables a caller allowed (e.g. ``fit`` and ``experiment`` for calibration).
        source: the file it came from, if any.
    """

    values: dict[str, float]
    models: Models = Models()
    effects: tuple[str, ...] = EFFECTS
    sensitivities: tuple[str, ...] = ()
    settings: SolverSettings = SolverSettings()
    axial_points: int = 101
    chunk_size: int | None = None
    keep_unsolved: bool = False
    sweep_mode: str = "grid"
    sweep: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    cases: CaseTable | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    source: str | None = None

    # ------------------------------------------------------------------ cases
    @property
    def chunk_cases(self) -> int:
        """Cases per compiled call: ``chunk_size``, or by default ``CHUNK_PER_DEVICE`` (256) per
        local device, since ``jaxdrum.BatchedSimulator`` splits a chunk over the devices and a
        program of about 256 lanes costs least per case (measured on the 2-core machine, 10^4
        cases: 24-25 us per case at 256 or 512 lanes per device, 39-46 us at 128 or 64)."""
        if self.chunk_size is not None:
            return self.chunk_size
        import jax

        return CHUNK_PER_DEVICE * jax.local_device_count()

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

    def swept_values(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Per-case values of each swept key, ``"table.key" -> (N,)`` in case order (C order for a
        grid); only cases ``lo:hi`` if given (a grid's slice is built from its indices, not from the whole grid)."""
        if not self.sweep:
            return {}
        keys = list(self.sweep)
        hi = self.n_cases if hi is None else hi
        if self.sweep_mode == "zip":
            return {k: np.asarray(self.sweep[k], float)[lo:hi] for k in keys}
        idx = np.unravel_index(np.arange(lo, hi), self.grid_shape)
        return {k: np.asarray(self.sweep[k], float)[i] for k, i in zip(keys, idx)}

    def case_values(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Every scene key's value per case, ``"table.key" -> (N,)`` (the swept speed key replaces
        the base one); only cases ``lo:hi`` if given."""
        hi = self.n_cases if hi is None else hi
        swept = self.swept_values(lo, hi)
        per_case = {k: np.full(hi - lo, v, float) for k, v in self.values.items()}
        if any(k in swept for k in SPEED_KEYS):
            for k in SPEED_KEYS:
                per_case.pop(k, None)
        per_case.update(swept)
        return per_case

    def describe_case(self, i: int) -> str:
        """``"sweep case i (key = value, ...)"``: the swept values of case i, for messages."""
        values = ", ".join(f"{k} = {show(float(v[0]))}" for k, v in self.swept_values(i, i + 1).items())
        return f"sweep case {i} ({values})"

    def inputs(self, lo: int = 0, hi: int | None = None) -> Inputs:
        """The cases as one ``Inputs`` of float64 arrays of shape (N,), validated (``InputError``);
        only cases ``lo:hi`` (arrays of shape (hi - lo,)) if given."""
        hi = self.n_cases if hi is None else hi
        per_case = self.case_values(lo, hi)
        n = hi - lo
        fields = {f: np.full(n, getattr(_DEFAULTS, f), float) for f in INPUT_FIELDS}
        for key, arr in per_case.items():
            table, name = key.rsplit(".", 1)
            if name != "critical_speed_fraction":
                fields[INPUT_KEYS[table][name]] = arr
        if "operation.critical_speed_fraction" in per_case:
            frac = per_case["operation.critical_speed_fraction"]
            fields["speed"] = speed_from_fraction(frac, fields["radius"], fields["gravity"])
        if self.sweep:
            check_cases(fields, SCENE_KEY, lambda i: self.describe_case(lo + i))
        else:
            check_cases({f: a[0] for f, a in fields.items()}, SCENE_KEY)
        self.models.azimuthal.check(fields)
        self.models.axial.check(fields, self.models.azimuthal)
        return Inputs(**{f: np.asarray(fields[f], np.float64) for f in INPUT_FIELDS})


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


# ---------------------------------------------------------------------- [model]
def _parse_model(table: Mapping) -> tuple[Models, dict[str, dict]]:
    """``[model]``: the model names, and the parameter tables of the selected models
    (``"model.<name>" -> {field: value}``); a table of a model the scene does not select, or a key
    of another model's, is an error naming it."""
    for key, value in table.items():
        if key not in MODEL_KEYS and not isinstance(value, dict):
            raise _unknown_key(
                "model", key, MODEL_KEYS + tuple(t.split(".", 1)[1] for t in INPUT_KEYS if t.startswith("model."))
            )
    models = models_from_names(table.get("azimuthal", "zik"), table.get("axial", "parabola"))
    known = {n: cls for reg in (AZIMUTHAL_MODELS, AXIAL_MODELS) for n, cls in reg.items()}
    out: dict[str, dict] = {}
    for name, sub in table.items():
        if name in MODEL_KEYS:
            continue
        if name not in known:
            raise InputError(
                f"[model.{name}]: unknown model{did_you_mean(name, list(known))}; valid: {', '.join(known)}"
            )
        if name not in models.names:
            raise InputError(
                f"[model.{name}]: parameters of the {name} model, which this scene does not select "
                f"(model.azimuthal = {models.names[0]!r}, model.axial = {models.names[1]!r}); select it or remove the table"
            )
        params = known[name].parameters
        for key in sub:
            if key not in params:
                owner = next((n for n, c in known.items() if key in c.parameters), None)
                hint = f"; {key} is a parameter of the {owner} model ([model.{owner}])" if owner else ""
                if not params:
                    raise InputError(f"model.{name}.{key}: the {name} model has no parameters{hint}")
                raise (
                    _unknown_key(f"model.{name}", key, params)
                    if not hint
                    else InputError(
                        f"model.{name}.{key}: not a parameter of the {name} model{hint}; valid: {', '.join(params)}"
                    )
                )
        out[f"model.{name}"] = dict(sub)
    return models, out


# ---------------------------------------------------------------------- [sweep]
def _sweep_entries(table: Mapping) -> dict[str, Any]:
    """Flatten ``"operation.fill" = [...]`` and ``[sweep.operation] fill = [...]`` to ``table.key``."""
    entries: dict[str, Any] = {}
    for key, value in table.items():
        if key == "mode":
            continue
        if isinstance(value, dict) and key == "model":
            for name, sub in value.items():
                for k, v in sub.items() if isinstance(sub, dict) else [("", sub)]:
                    entries[f"model.{name}.{k}"] = v
        elif isinstance(value, dict) and key in INPUT_KEYS:
            for sub, v in value.items():
                entries[f"{key}.{sub}"] = v
        else:
            entries[key] = value
    return entries


def _not_sweepable(key: str, where: str) -> InputError:
    short = key.rsplit(".", 1)[-1]
    short = ALIASES.get(short, short)
    hint = (
        f" (did you mean {_TABLE_OF[short] + '.' + short!r}?)" if short in _TABLE_OF else did_you_mean(key, SWEEPABLE)
    )
    return InputError(f"{where}: not a sweepable key{hint}; valid keys: {', '.join(SWEEPABLE)}")


def _check_column(key: str, arr: np.ndarray, label, raw) -> None:
    """Range-check the (N,) float64 values ``arr`` of scene key ``key`` at once; the first bad
    one raises ``_check_key``'s message, with ``label(i)`` naming it and ``raw(i)`` its value as written."""
    if key == "operation.critical_speed_fraction":
        rng = _FRACTION
    else:
        table, name = key.rsplit(".", 1)
        rng = RANGES[INPUT_KEYS[table][name]]
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(arr) & rng.contains(arr))
    if bad.any():
        i = int(np.argmax(bad))
        _check_key(key, raw(i), label(i))


def _list_values(key: str, values: list) -> list[float]:
    """The numbers of a TOML sweep list, checked: type by type, then the ranges as one array (the
    same messages as one value at a time; measured 10^5 values: 0.05 s against 0.4 s)."""
    label = lambda i: f'sweep."{key}"[{i}]'
    try:
        arr = np.asarray(values, np.float64) if all(type(v) is float or type(v) is int for v in values) else None
    except OverflowError:  # an integer beyond float64: the loop below says which
        arr = None
    if arr is None:
        out = []
        for i, v in enumerate(values):
            out.append(number(label(i), v))
            _check_key(key, v, label(i))
        return out
    _check_column(key, arr, label, lambda i: values[i])
    return arr.tolist()


#: name of the case table in an output directory (results.json's scene refers to it)
CASES_FILE = "cases.csv"


@dataclasses.dataclass(frozen=True)
class CaseTable:
    """A case table as read: its path and its bytes (``[sweep] cases``)."""

    path: str
    data: bytes = dataclasses.field(repr=False)


def read_case_table(value, source: str | None = None) -> tuple[CaseTable, dict[str, list[float]]]:
    """``[sweep] cases = "cases.csv"``: a CSV file with one column per scene key (the dotted keys of
    the sweep lists, e.g. ``material.granular_viscosity``) and one row per case, read with pandas'
    C parser (measured, 4 x 10^5 numbers: 0.03 s, against 4.7 s for the same numbers as TOML lists).
    The path is relative to the scene file (``source``), else to the working directory. Every
    column is validated like a sweep list; any problem is one ``InputError`` line naming the file,
    the column and the row. Returns the table and ``"table.key" -> values`` in column order."""
    import csv
    import io

    what = f"sweep.cases = {show(value)}"
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{what}: must be the path of a CSV file (one column per scene key, one row per case)")
    path = Path(value)
    if not path.is_absolute() and source is not None:
        path = Path(source).parent / path
    if path.suffix.lower() != ".csv":
        raise InputError(f"{what}: a case table is a .csv file (one column per scene key, one row per case)")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"{what}: cannot read {path} ({err.strerror or err})") from None
    try:
        text_head = data.split(b"\n", 1)[0].decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"{what}: {path} is not a UTF-8 text file (byte {err.start})") from None
    names = [c.strip() for c in next(csv.reader([text_head]), [])]
    if not names or not any(names):
        raise InputError(f"{what}: {path} is empty; its first line names the columns (scene keys)")
    for j, name in enumerate(names):
        if name not in SWEEPABLE:
            raise _not_sweepable(name, f'{what}: column {j + 1} "{name}"')
        if names.index(name) != j:
            raise InputError(f'{what}: column "{name}" appears twice (columns {names.index(name) + 1} and {j + 1})')
    if all(k in names for k in SPEED_KEYS):
        raise InputError(
            f'{what}: give either a column "operation.speed" or "operation.critical_speed_fraction", not both'
        )
    import pandas as pd

    try:
        df = pd.read_csv(
            io.BytesIO(data),
            header=0,
            names=names,
            index_col=False,  # (else a row with a cell too many turns the first column into an index)
            encoding="utf-8-sig",
            skipinitialspace=True,
            keep_default_na=False,
            na_values=[],
            engine="c",
        )
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as err:  # (a row with too many cells: its line)
        raise InputError(f"{what}: {path}: {str(err).strip().splitlines()[0]}") from None
    if len(df) == 0:
        raise InputError(f"{what}: {path} has no rows (one row per case)")
    if len(df) > MAX_CASES:
        raise InputError(f"{what}: {len(df)} cases, more than the limit of {MAX_CASES}; split the table")
    where = lambda i, name: f'{what}, row {i + 1} (case {i}), column "{name}"'
    sweep: dict[str, list[float]] = {}
    for name in names:
        col = df[name]
        if col.dtype.kind in "iuf":
            arr = col.to_numpy(np.float64)
        else:  # text in the column: the first cell that is not a number
            conv = pd.to_numeric(col, errors="coerce").to_numpy(np.float64)
            i = int(np.argmax(np.isnan(conv))) if np.isnan(conv).any() else 0
            cell = col.iloc[i]
            got = "an empty cell" if isinstance(cell, str) and not cell.strip() else f"{_type_of(cell)} {show(cell)}"
            raise InputError(f"{where(i, name)}: must be a number, got {got}")
        if np.isnan(arr).any():
            i = int(np.argmax(np.isnan(arr)))
            raise InputError(f"{where(i, name)} = nan: must be a number, got NaN (every case needs a value)")
        _check_column(name, arr, lambda i, n=name: where(i, n), lambda i, a=arr: float(a[i]))
        sweep[name] = arr.tolist()
    return CaseTable(str(path), data), sweep


def _type_of(cell) -> str:
    if isinstance(cell, (bool, np.bool_)):
        return "a boolean"
    return "the text" if isinstance(cell, str) else type(cell).__name__


def _parse_sweep(table: Mapping, source: str | None = None) -> tuple[str, dict[str, list[float]], CaseTable | None]:
    mode = table.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise InputError(f'sweep.mode = {show(mode)}: must be "grid" or "zip"')
    sweep: dict[str, list[float]] = {}
    cases = None
    entries = _sweep_entries(table)
    if "cases" in entries:
        lists = [k for k in entries if k != "cases"]
        if lists:
            raise InputError(
                f"sweep: give the swept keys either as columns of sweep.cases or as lists, not both (lists: {', '.join(lists)})"
            )
        if "mode" in table and mode != "zip":
            raise InputError(f'sweep.mode = {show(mode)}: a case table (sweep.cases) is one case per row: mode "zip"')
        cases, sweep = read_case_table(entries["cases"], source)
        mode = "zip"
    for key, values in entries.items():
        if cases is not None:
            break
        if key not in SWEEPABLE:
            raise _not_sweepable(key, f'sweep."{key}"')
        if not isinstance(values, list) or not values:
            raise InputError(f'sweep."{key}" = {show(values)}: must be a non-empty list of numbers')
        sweep[key] = _list_values(key, values)
    if all(k in sweep for k in SPEED_KEYS):
        raise InputError('sweep: give either "operation.speed" or "operation.critical_speed_fraction", not both')
    if mode == "zip" and len({len(v) for v in sweep.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in sweep.items())
        raise InputError(f'sweep: mode "zip" needs lists of equal length, got {lens}')
    n = math.prod(len(v) for v in sweep.values()) if mode == "grid" else len(next(iter(sweep.values()), []))
    if n > MAX_CASES:
        raise InputError(f'sweep: {n} cases (mode "{mode}"), more than the limit of {MAX_CASES}; split the sweep')
    return mode, sweep, cases


# ---------------------------------------------------------------------- scene
def parse_scene(data: Mapping, *, source: str | None = None, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Validate a scene given as a dict (the parsed TOML). Raises ``InputError`` on any problem.

    ``extra_tables`` names further top-level tables a caller accepts (kept raw in ``Scene.extra``).
    """
    if not isinstance(data, Mapping):
        raise InputError(f"a scene must be a table of tables, got {type(data).__name__}")
    extra_tables = tuple(extra_tables) + ("dem",) * ("dem" not in extra_tables)  # [dem]: read by jaxdrum dem (_dem.py)
    extra_tables += ("compute",) * ("compute" not in extra_tables)  # [compute]: where batches run (_cluster.py)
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
                where = (
                    f"put it in [{_TABLE_OF[tname]}]" if tname in _TABLE_OF else f"valid tables: {', '.join(tables)}"
                )
                raise InputError(f"{tname} = {show(table)}: values belong in a table, not at the top level; {where}")
            raise InputError(
                f"[{tname}]: unknown table{did_you_mean(tname, tables)}; valid tables: {', '.join(tables)}"
            )
        if not isinstance(table, dict):
            raise InputError(f"{tname} = {show(table)}: must be a table [{tname}]")
        if tname == "model":
            kwargs["models"], model_tables = _parse_model(table)
            for sub, sub_table in model_tables.items():
                for key, value in sub_table.items():
                    name = f"{sub}.{key}"
                    given[name] = _scalar(name, value)
                    _check_key(name, value)
        elif tname == "simulate":
            kwargs.update(_parse_simulate(table))
        elif tname == "sweep":
            sweep_mode, sweep, cases = _parse_sweep(table, source)
        else:
            for key, value in table.items():
                if key not in INPUT_KEYS[tname]:
                    raise _unknown_key(tname, key, tuple(INPUT_KEYS[tname]))
                name = f"{tname}.{key}"
                given[name] = _scalar(name, value)
                _check_key(name, value)  # the value as written, for the message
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
                values[name] = float(getattr(_DEFAULTS, field))
    if "compute" in extra:
        from .._execution.cluster import parse_compute

        parse_compute(extra["compute"])
    scene = Scene(values=values, sweep_mode=sweep_mode, sweep=sweep, cases=cases, extra=extra, source=source, **kwargs)
    block = 1 << 16  # every case (speed below critical for each radius, ...), in blocks: memory stays flat
    for lo in range(0, scene.n_cases, block):
        scene.inputs(lo, min(lo + block, scene.n_cases))
    return scene


def read_toml(path: str | os.PathLike, what: str = "scene") -> dict:
    """Parse a TOML file; any problem (missing, unreadable, not UTF-8, invalid TOML) raises
    ``InputError`` with one line naming the file."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as err:
        raise InputError(f"{p}: cannot read {what} file ({err.strerror or err})") from None
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not a UTF-8 text file (byte {err.start})") from None
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"{p}: invalid TOML: {err}") from None
    except RecursionError:  # arrays or inline tables nested deeper than Python's recursion limit
        raise InputError(f"{p}: invalid {what} file: arrays or tables nested too deeply") from None
    except ValueError as err:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(f"{p}: invalid {what} file: {str(err).split(';')[0]}") from None


def read_json_scene(path: str | os.PathLike) -> dict:
    """The scene of a JSON file: a run's results.json (its resolved ``scene``) or a scene written
    as JSON; ``InputError`` with one line naming the file for anything else."""
    import json

    p = Path(path)
    try:
        data = json.loads(p.read_bytes().decode("utf-8"))
    except OSError as err:
        raise InputError(f"{p}: cannot read scene file ({err.strerror or err})") from None
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not a UTF-8 text file (byte {err.start})") from None
    except json.JSONDecodeError as err:
        raise InputError(f"{p}: invalid JSON: {err}") from None
    except RecursionError:
        raise InputError(f"{p}: invalid scene file: arrays or objects nested too deeply") from None
    except ValueError as err:  # an integer of more than sys.get_int_max_str_digits() digits
        raise InputError(f"{p}: invalid scene file: {str(err).split(';')[0]}") from None
    if isinstance(data, dict) and "scene" in data and "n_cases" in data:
        data = data["scene"]  # a results.json: rerun its resolved scene
    return data


def load_scene(path: str | os.PathLike | None = None, *, extra_tables: tuple[str, ...] = ()) -> Scene:
    """Read and validate a scene TOML file; ``None`` gives Table I. Raises ``InputError``
    (prefixed with the file name) for an unreadable file, invalid TOML or any bad value."""
    if path is None:
        return parse_scene({}, extra_tables=extra_tables)
    data = read_json_scene(path) if Path(path).suffix == ".json" else read_toml(path)
    try:
        return parse_scene(data, source=str(path), extra_tables=extra_tables)
    except InputError as err:
        raise InputError(f"{Path(path)}: {err}") from None


def resolved_scene(scene: Scene) -> dict:
    """The scene with every default filled in, as written at the top of results.json."""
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
