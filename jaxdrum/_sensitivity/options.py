"""The ``[ranges]`` and ``[sobol]`` tables of a sensitivity scene, and the outputs a study can
analyse (``OUTPUTS``); every problem is one ``InputError`` line naming the key."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from .._errors import InputError, closest, did_you_mean
from .._inputs.units import OUTPUT_UNITS, spelled

#: effect group of each output a study can analyse (None: every run has it)
_GROUPS = {
    "y_mid": "azimuthal",
    "y_end": "azimuthal",
    "x_mid": "azimuthal",
    "x_end": "azimuthal",
    "x_start": "azimuthal",
    "y_start": "azimuthal",
    "V_disp": "axial",
    "y_center": "axial",
    "y_c": "chou_lee",
    "alpha_z": "chou_lee",
    "Lambda": None,
}
#: Output name -> (effect group, units). Dotted names ``group.name`` are accepted too.
OUTPUTS = {name: (group, spelled(OUTPUT_UNITS[name], "-")) for name, group in _GROUPS.items()}


def output_name(name: str) -> str:
    """Short output name for a short or dotted name (``axial.V_disp`` -> ``V_disp``).

    Raises:
        ValueError: not a name of ``OUTPUTS`` (naming the closest one).
    """
    short = name.split(".", 1)[1] if "." in name else name
    group = name.split(".", 1)[0] if "." in name else None
    if short in OUTPUTS and (group is None or OUTPUTS[short][0] == group):
        return short
    raise ValueError(
        f"unknown output {name!r}{did_you_mean(name, OUTPUTS, cutoff=0.6)}; valid outputs: {', '.join(OUTPUTS)}"
    )


#: keys of ``[sobol]``
SOBOL_KEYS = ("samples", "outputs", "second_order", "resamples", "conf_level", "seed")


@dataclasses.dataclass(frozen=True)
class SobolOptions:
    """The ``[sobol]`` table: samples (base N, a power of 2), outputs, second_order, resamples
    (bootstrap), conf_level, seed."""

    samples: int = 1024
    outputs: tuple[str, ...] | None = None
    second_order: bool = False
    resamples: int = 100
    conf_level: float = 0.95
    seed: int = 0


def parse_ranges(table) -> dict[str, tuple[float, float]]:
    """Validate a ``[ranges]`` table.

    Args:
        table: scene key (or input alias such as ``eta``) -> [lower, upper] (SI units).

    Returns:
        Scene key -> (lower, upper).

    Raises:
        InputError: one line: not a non-empty table, an unknown key or one given twice, not two
            numbers, lower not below upper, a bound out of the key's range, both speed keys.
    """
    from .._inputs.params import canonical_input
    from .._inputs.validate import SCENE_KEY, check_value, number
    from .._scene.keys import INPUT_KEYS, SWEEPABLE

    if not isinstance(table, dict) or not table:
        raise InputError(
            '[ranges]: must be a non-empty table of "table.key" = [lower, upper], e.g. "material.granular_viscosity" = [0.003, 0.009]'
        )
    out: dict[str, tuple[float, float]] = {}
    for key, value in table.items():
        if key in SWEEPABLE:
            skey = key
        else:
            try:
                skey = SCENE_KEY[canonical_input(key)]
            except ValueError:
                by_name = {k.rsplit(".", 1)[1]: k for k in SWEEPABLE}
                close = closest(key, SWEEPABLE, cutoff=0.6) or by_name.get(
                    closest(key.rsplit(".", 1)[-1], by_name, cutoff=0.6)
                )
                hint = f" (did you mean {close!r}?)" if close else ""
                raise InputError(
                    f'ranges."{key}": not an input{hint}; valid keys: {", ".join(SWEEPABLE)} or aliases such as eta, mu'
                ) from None
        if skey in out:
            raise InputError(f'ranges."{key}": {skey} is given twice')
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise InputError(f'ranges."{key}" = {value!r}: must be [lower, upper], two numbers')
        lo, hi = (number(f'ranges."{key}"[{i}]', v) for i, v in enumerate(value))
        if not lo < hi:
            raise InputError(f'ranges."{key}" = {value!r}: lower must be below upper')
        table_name, name = skey.rsplit(".", 1)
        for i, v in enumerate((lo, hi)):
            label = f'ranges."{key}"[{i}]'
            if name == "critical_speed_fraction":
                if not 0 < v < 1:
                    raise InputError(
                        f"{label} = {v!r}: out of range, valid range is (0, 1); at or above 1 the charge centrifuges"
                    )
            else:
                check_value(INPUT_KEYS[table_name][name], v, label)
        out[skey] = (lo, hi)
    if "operation.speed" in out and "operation.critical_speed_fraction" in out:
        raise InputError('ranges: give either "operation.speed" or "operation.critical_speed_fraction", not both')
    return out


def parse_sobol(table) -> SobolOptions:
    """Validate a ``[sobol]`` table (``None``: the defaults).

    Returns:
        The ``SobolOptions``.

    Raises:
        InputError: one line naming the key: unknown, or a value outside what is valid.
    """
    if table is None:
        return SobolOptions()
    if not isinstance(table, dict):
        raise InputError(f"sobol = {table!r}: must be a table [sobol]")
    kw: dict[str, Any] = {}
    for key, v in table.items():
        if key not in SOBOL_KEYS:
            raise InputError(
                f"sobol.{key}: unknown key{did_you_mean(key, SOBOL_KEYS)}; valid keys: {', '.join(SOBOL_KEYS)}"
            )
        if key == "samples":
            if isinstance(v, bool) or not isinstance(v, int) or not (2 <= v <= 1 << 20) or v & (v - 1):
                near = (
                    1 << max(1, round(np.log2(v)))
                    if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                    else 1024
                )
                raise InputError(
                    f"sobol.samples = {v!r}: must be a power of 2 in [2, 1048576] (SALib's base sample count N; e.g. {near})"
                )
        elif key == "outputs":
            if isinstance(v, str):
                v = [v]
            if not isinstance(v, list) or not v or not all(isinstance(o, str) for o in v):
                raise InputError(f"sobol.outputs = {v!r}: must be a list of output names from {', '.join(OUTPUTS)}")
            try:
                v = tuple(output_name(o) for o in v)
            except ValueError as err:
                raise InputError(f"sobol.outputs: {err}") from None
            if len(set(v)) != len(v):
                raise InputError(f"sobol.outputs = {list(v)!r}: names the same output twice")
        elif key == "second_order":
            if not isinstance(v, bool):
                raise InputError(f"sobol.second_order = {v!r}: must be true or false")
        elif key in ("resamples", "seed"):
            lo, hi = (10, 100000) if key == "resamples" else (0, 2**32 - 1)
            if isinstance(v, bool) or not isinstance(v, int) or not (lo <= v <= hi):
                raise InputError(f"sobol.{key} = {v!r}: must be an integer in [{lo}, {hi}]")
        elif key == "conf_level":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1):
                raise InputError(f"sobol.conf_level = {v!r}: must be a number in (0, 1)")
            v = float(v)
        kw[key] = v
    return SobolOptions(**kw)
