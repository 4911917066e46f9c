"""Validation of physical inputs: type and range checks, before anything is traced or compiled.

One table, ``RANGES``, holds the valid range of every field of ``Inputs`` (SI units). Two
functions share it, so that they cannot disagree:

- ``validate_inputs`` (NumPy, eager) raises ``InputError`` with a one-line message naming the
  field, the offending value and the valid range. Scenes and the CLI call it before compiling.
- ``inputs_in_range`` (jax.numpy, traceable) returns a boolean per case, for code that runs under
  jit/vmap without validation (a batched sweep): an out-of-range lane is then reported in its own
  status instead of raising, and does not disturb the others.

Besides the per-field ranges there is one cross-field condition: the speed must stay below the
critical speed omega_c = sqrt(g / R) (rad/s); at and above it the charge centrifuges and the
free-surface model does not apply.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._errors import InputError, did_you_mean
from .params import ALIASES, INPUT_FIELDS, Inputs, critical_speed
from .units import INPUT_UNITS, spelled

MU_MAX = math.sqrt(3.0)


@dataclasses.dataclass(frozen=True)
class Range:
    """An interval of valid values, with the unit and the reason shown in messages."""

    lo: float
    hi: float = math.inf
    lo_closed: bool = False
    hi_closed: bool = False
    unit: str = ""
    why: str = ""

    def contains(self, v):
        """Elementwise membership (NumPy or JAX arrays; NaN is never inside)."""
        above = v >= self.lo if self.lo_closed else v > self.lo
        below = v <= self.hi if self.hi_closed else v < self.hi
        return above & below

    def __str__(self) -> str:
        hi = "inf" if self.hi == math.inf else ("sqrt(3) = 1.7320508" if self.hi == MU_MAX else f"{self.hi:g}")
        text = f"{'[' if self.lo_closed else '('}{self.lo:g}, {hi}{']' if self.hi_closed else ')'}"
        return f"{text} {self.unit}" if self.unit else text


#: Valid range of each field of ``Inputs``. The speed has a second, cross-field bound: omega < sqrt(g/R).
_RANGES: dict[str, Range] = {
    "radius": Range(0.0),
    "length": Range(0.0),
    "particle_density": Range(0.0),
    "solids_fraction": Range(0.0, 1.0, hi_closed=True),
    "particle_diameter": Range(0.0),
    "layer_depth": Range(0.0),
    "repose_angle": Range(0.0, 90.0, lo_closed=True, why="at 90 degrees the basal pressure vanishes"),
    "granular_viscosity": Range(0.0),
    "friction": Range(
        0.0,
        MU_MAX,
        lo_closed=True,
        why="at or above sqrt(3) the slope equation (s - mu)(1 + s^2) = c has three real roots, so the surface is not unique",
    ),
    "speed": Range(0.0),
    "fill": Range(0.0, 1.0),
    "gravity": Range(0.0),
    "flux_coefficient": Range(0.0),
    "flux_exponent": Range(
        0.0, 1.0, hi_closed=True, why="above 1 the slope is not differentiable where the surface meets the shell"
    ),
    "wall_repose_angle": Range(0.0, 90.0, lo_closed=True),
    "wall_decay_length": Range(0.0),
    "end_wall_friction": Range(0.0),
    "rheology_coefficient": Range(0.0),
}
RANGES: dict[str, Range] = {
    f: dataclasses.replace(r, unit=spelled(INPUT_UNITS[f], "", "degrees")) for f, r in _RANGES.items()
}
assert set(RANGES) == set(INPUT_FIELDS)

#: Scene key (``table.key``) of each input field, used in messages about scenes.
SCENE_KEY = {
    "radius": "drum.radius",
    "length": "drum.length",
    "particle_density": "material.particle_density",
    "solids_fraction": "material.solids_fraction",
    "particle_diameter": "material.particle_diameter",
    "layer_depth": "material.layer_depth",
    "repose_angle": "material.repose_angle",
    "granular_viscosity": "material.granular_viscosity",
    "friction": "material.friction",
    "speed": "operation.speed",
    "fill": "operation.fill",
    "gravity": "environment.gravity",
    "flux_coefficient": "model.rajchenbach.flux_coefficient",
    "flux_exponent": "model.rajchenbach.flux_exponent",
    "wall_repose_angle": "model.end_wall.wall_repose_angle",
    "wall_decay_length": "model.end_wall.wall_decay_length",
    "end_wall_friction": "model.flowing_layer.end_wall_friction",
    "rheology_coefficient": "model.flowing_layer.rheology_coefficient",
}

_CENTRIFUGES = "the charge centrifuges and the model does not apply"


def show(value) -> str:
    """A value as written in messages: floats in their shortest exact form, others by repr."""
    if isinstance(value, (bool, np.bool_)):
        return repr(bool(value))
    if isinstance(value, (int, np.integer)):
        value = int(value)
        if value.bit_length() > 256:  # (over 77 digits; str() of one over 4300 digits raises ValueError)
            return f"{'-' * (value < 0)}(an integer of {value.bit_length()} bits)"
        return str(value)
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(value) -> str:
    if isinstance(value, np.ndarray):
        kind = {"U": "strings", "S": "bytes", "b": "booleans", "c": "complex numbers", "O": "objects"}
        return f"an array of {kind.get(value.dtype.kind, value.dtype)}"
    return {
        "str": "a string",
        "list": "a list",
        "dict": "a table",
        "bool": "a boolean",
        "tuple": "a tuple",
        "NoneType": "nothing",
    }.get(type(value).__name__, type(value).__name__)


def out_of_range(label: str, value, rng: Range) -> InputError:
    """The error for ``label = value`` outside ``rng``."""
    unit = f" {rng.unit}" if rng.unit else ""
    v = number(label, value)
    if not math.isfinite(v):
        problem = "must be a finite number"
    elif rng.lo == 0.0 and rng.hi == math.inf and not rng.lo_closed:
        problem = "must be > 0"
    else:
        problem = "out of range"
    why = f"; {rng.why}" if rng.why else ""
    return InputError(f"{label} = {show(value)}{unit}: {problem}, valid range is {rng}{why}")


def above_critical(label: str, speed: float, radius: float, gravity: float) -> InputError:
    """The error for a speed at or above the critical speed sqrt(g / R) (rad/s)."""
    wc = float(critical_speed(radius, gravity))
    return InputError(
        f"{label} = {show(speed)} rad/s: at or above the critical speed sqrt(g/R) = {wc:.6g} rad/s "
        f"(critical_speed_fraction {speed / wc:.4g}); {_CENTRIFUGES}, valid range is (0, {wc:.6g}) rad/s"
    )


def number(label: str, value) -> float:
    """``value`` as a float if it is a real number (not a bool, string, list, ...), else ``InputError``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        hint = ""
        if isinstance(value, str):
            try:
                float(value)
                hint = " (write the number without quotes)"
            except ValueError:
                pass
        raise InputError(f"{label} = {show(value)}: must be a number, got {_type_name(value)}{hint}")
    try:
        return float(value)
    except OverflowError:  # an integer beyond the float64 range: out of range as an infinite float is
        return math.inf if value > 0 else -math.inf


def check_value(name: str, value, label: str | None = None) -> float:
    """Check one scalar value of input field ``name``; return it as a float or raise ``InputError``.

    ``label`` names it in the message (default: the field name). The cross-field speed bound is
    not checked here (see ``validate_inputs``).
    """
    label = label or name
    v = number(label, value)
    if not (math.isfinite(v) and bool(RANGES[name].contains(v))):
        raise out_of_range(label, value, RANGES[name])
    return v


def _as_array(label: str, value) -> np.ndarray:
    if isinstance(value, jax.core.Tracer):
        raise TypeError(f"validate_inputs needs concrete values, got a traced {label}: call it outside jit/vmap/grad")
    if isinstance(value, (bool, np.bool_, str, bytes, dict, type(None))):
        number(label, value)  # raises with the type in the message
    try:
        a = np.asarray(value)
    except (TypeError, ValueError):
        raise InputError(
            f"{label} = {show(value)}: must be a number or a 1-D array of numbers, got {_type_name(value)}"
        ) from None
    if a.dtype == object:
        for i, v in enumerate(a.reshape(-1)):
            number(f"{label}[{i}]" if a.ndim else label, v)
        a = a.astype(float)
    elif a.dtype.kind not in "iuf":
        raise InputError(f"{label} = {show(value)}: must be a number or a 1-D array of numbers, got {_type_name(a)}")
    if a.ndim > 1:
        raise InputError(f"{label}: must be a number or a 1-D array of cases, got an array of shape {a.shape}")
    if a.size == 0:
        raise InputError(f"{label}: an empty array, no cases")
    return a.astype(np.float64)


def _fields(inputs: Inputs | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(inputs, Inputs):
        return {f: getattr(inputs, f) for f in INPUT_FIELDS}
    if not isinstance(inputs, Mapping):
        raise TypeError(f"validate_inputs takes an Inputs or a dict of its fields, got {type(inputs).__name__}")
    for k in inputs:
        if k not in INPUT_FIELDS:
            raise InputError(
                f"{k}: unknown input{did_you_mean(str(k), INPUT_FIELDS, ALIASES)}; valid inputs: {', '.join(INPUT_FIELDS)}"
            )
    defaults = Inputs()
    return {f: inputs[f] if f in inputs else getattr(defaults, f) for f in INPUT_FIELDS}


def check_cases(
    values: Mapping[str, Any],
    labels: Mapping[str, str] | None = None,
    describe_case: Callable[[int], str] | None = None,
) -> int:
    """Validate every case of ``values`` (input field -> scalar or (N,) array; every field present).

    ``labels`` names the fields in messages (default: the field names); ``describe_case(i)``, if
    given, prefixes the message about case i (default: an index ``[i]`` after the name when there
    are several cases). Returns the number of cases N. Raises ``InputError`` for the first problem.
    """
    labels = labels or {}
    arrays = {f: _as_array(labels.get(f, f), values[f]) for f in INPUT_FIELDS}
    sizes = {f: a.shape[0] for f, a in arrays.items() if a.ndim == 1 and a.shape[0] != 1}
    if len(set(sizes.values())) > 1:
        shapes = ", ".join(f"{labels.get(f, f)}: {n}" for f, n in sizes.items())
        raise InputError(f"inputs have different numbers of cases ({shapes}); give scalars or arrays of one length")
    n = next(iter(sizes.values()), 1)
    batched = any(a.ndim == 1 for a in arrays.values())
    arrays = {f: np.broadcast_to(a.reshape(-1), (n,)) for f, a in arrays.items()}

    def where(f: str, i: int) -> str:
        label = labels.get(f, f)
        if describe_case is not None:
            return f"{describe_case(i)}: {label}"
        if np.ndim(values[f]) == 1:
            return f"{label}[{i}]"
        return f"{label} (case {i})" if batched else label

    for f in INPUT_FIELDS:
        a = arrays[f]
        bad = ~(np.isfinite(a) & RANGES[f].contains(a))
        if bad.any():
            i = int(np.argmax(bad))
            raise out_of_range(where(f, i), a[i].item(), RANGES[f])
    w, R, g = arrays["speed"], arrays["radius"], arrays["gravity"]
    bad = w >= critical_speed(R, g)
    if bad.any():
        i = int(np.argmax(bad))
        raise above_critical(where("speed", i), float(w[i]), float(R[i]), float(g[i]))
    return n


def validate_inputs(inputs: Inputs | Mapping[str, Any]) -> None:
    """Check every field of ``inputs`` before anything is compiled; raise ``InputError`` if one is bad.

    Args:
        inputs: an ``Inputs`` (fields scalars or 1-D arrays of cases) or a dict of some of its
            fields (the others take their Table I defaults).

    Raises:
        InputError: one line naming the field (with ``[i]``, the case index, for arrays), the value
            and the valid range: fill outside (0, 1), friction outside [0, sqrt(3)), solids
            fraction outside (0, 1], a non-positive radius, length, density, diameter, layer
            depth, viscosity, speed or gravity, a repose angle outside [0, 90) degrees, a
            non-finite or non-numeric value, arrays of different lengths, or a speed at or above
            the critical speed sqrt(g / R) (the charge centrifuges; the model does not apply).
        TypeError: for traced values (call it outside jit) or an argument of the wrong kind.
    """
    check_cases(_fields(inputs))


def inputs_in_range(inputs: Inputs):
    """Traceable: True where every field of ``inputs`` is finite and in ``RANGES`` and the speed is
    below critical (bool array of the fields' broadcast shape). Composes with jit and vmap; use it
    to flag lanes of an unvalidated batch rather than raising."""
    ok = jnp.asarray(True)
    for f in INPUT_FIELDS:
        v = jnp.asarray(getattr(inputs, f))
        ok = ok & jnp.isfinite(v) & RANGES[f].contains(v)
    return ok & (inputs.speed < critical_speed(inputs.radius, inputs.gravity))
