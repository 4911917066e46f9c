"""Range checks on physical inputs, run in NumPy before any tracing or compiling."""

from __future__ import annotations

import math

import numpy as np

from ._errors import InputError
from ._params import INPUT_FIELDS, Inputs

MU_MAX = math.sqrt(3.0)

#: Scene key (table.key) of each input field, used in messages.
SCENE_KEY = {
    "radius": "drum.radius", "length": "drum.length",
    "particle_density": "material.particle_density", "solids_fraction": "material.solids_fraction",
    "particle_diameter": "material.particle_diameter", "layer_depth": "material.layer_depth",
    "repose_angle": "material.repose_angle", "granular_viscosity": "material.granular_viscosity",
    "friction": "material.friction", "speed": "operation.speed", "fill": "operation.fill",
    "gravity": "environment.gravity",
}

# (lower, lower_inclusive, upper, upper_inclusive, why)
_RANGES = {
    "radius": (0.0, False, math.inf, False, "m"),
    "length": (0.0, False, math.inf, False, "m"),
    "particle_density": (0.0, False, math.inf, False, "kg/m^3"),
    "solids_fraction": (0.0, False, 1.0, True, "-"),
    "particle_diameter": (0.0, False, math.inf, False, "m"),
    "layer_depth": (0.0, False, math.inf, False, "particle diameters"),
    "repose_angle": (0.0, True, 90.0, False, "degrees"),
    "granular_viscosity": (0.0, False, math.inf, False, "Pa s"),
    "friction": (0.0, True, MU_MAX, False, "-; at or above sqrt(3) the slope equation has three roots"),
    "fill": (0.0, False, 1.0, False, "-"),
    "gravity": (0.0, False, math.inf, False, "m/s^2"),
}


def _interval(lo, lo_inc, hi, hi_inc):
    left = "[" if lo_inc else "("
    right = "]" if hi_inc else ")"
    hi_s = "inf" if hi == math.inf else ("sqrt(3) = 1.7320508" if hi == MU_MAX else f"{hi:g}")
    return f"{left}{lo:g}, {hi_s}{right}"


def _fmt(name: str, value, index) -> str:
    where = SCENE_KEY.get(name, name)
    if index is not None:
        where += f"[{index}]"
    return f"{where} = {value!r}"


def check_value(name: str, value, index=None) -> None:
    """Raise ``InputError`` if ``value`` of input field ``name`` is out of its valid range."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise InputError(f"{_fmt(name, value, index)}: must be a number")
    v = float(value)
    if not math.isfinite(v):
        raise InputError(f"{_fmt(name, value, index)}: must be finite")
    if name == "speed":
        if v <= 0:
            raise InputError(f"{_fmt(name, value, index)} rad/s: must be > 0")
        return
    lo, lo_inc, hi, hi_inc, unit = _RANGES[name]
    ok = (v >= lo if lo_inc else v > lo) and (v <= hi if hi_inc else v < hi)
    if not ok:
        raise InputError(f"{_fmt(name, value, index)}: out of range, valid range is {_interval(lo, lo_inc, hi, hi_inc)} ({unit})")


def validate_inputs(inputs: Inputs | dict, index=None) -> None:
    """Check every field of ``inputs`` (scalars or 1-D arrays of cases) before any compile.

    Raises ``InputError`` naming the field, the value and the valid range. Speeds at or above the
    critical speed sqrt(g / R) are rejected: the charge centrifuges and the model does not apply.
    """
    values = inputs if isinstance(inputs, dict) else {f: getattr(inputs, f) for f in INPUT_FIELDS}
    arrays = {k: np.atleast_1d(np.asarray(v, dtype=object if not _numeric(v) else float)) for k, v in values.items()}
    n = max(a.shape[0] for a in arrays.values())
    for k, a in arrays.items():
        for i in range(a.shape[0]):
            check_value(k, a[i].item() if hasattr(a[i], "item") else a[i], None if n == 1 and index is None else (i if index is None else index))
    R = np.broadcast_to(np.asarray(arrays["radius"], float), (n,))
    g = np.broadcast_to(np.asarray(arrays["gravity"], float), (n,))
    w = np.broadcast_to(np.asarray(arrays["speed"], float), (n,))
    wc = np.sqrt(g / R)
    bad = np.nonzero(w >= wc)[0]
    if bad.size:
        i = int(bad[0])
        idx = None if n == 1 and index is None else (i if index is None else index)
        raise InputError(
            f"{_fmt('speed', float(w[i]), idx)} rad/s: at or above the critical speed sqrt(g/R) = {wc[i]:.6g} rad/s "
            f"(critical_speed_fraction {w[i] / wc[i]:.4g}); the charge centrifuges and the model does not apply, valid range is (0, {wc[i]:.6g})"
        )


def _numeric(v) -> bool:
    try:
        np.asarray(v, dtype=float)
        return not isinstance(v, (bool, str))
    except (TypeError, ValueError):
        return False
