"""Scene keys and tables: which keys each table holds, which can be swept, and their validation.

A scene key is ``table.key`` (``drum.radius``, ``operation.fill``, ``model.<name>.<field>``); its
value is checked against ``jaxdrum._inputs.validate.RANGES`` in plain Python, before anything is
traced. Unknown keys get the closest valid name or the table they belong in, in one ``InputError``
line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from .._axial import AXIAL_MODELS
from .._azimuthal import AZIMUTHAL_MODELS
from .._errors import InputError, did_you_mean
from .._inputs.params import ALIASES, Inputs
from .._inputs.validate import RANGES, Range, check_value, number, out_of_range, show
from .._simulate.registry import Models, models_from_names

#: Table I of the paper: the value of every key a scene leaves out
DEFAULTS = Inputs()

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
#: keys of ``[model]`` naming a model (the other keys are parameter tables ``[model.<name>]``)
MODEL_KEYS = ("azimuthal", "axial")
#: every key a ``[sweep]`` list or a case-table column may vary, ``"table.key"``
SWEEPABLE = tuple(f"{t}.{k}" for t, keys in INPUT_KEYS.items() for k in keys)
#: ``operation.critical_speed_fraction`` (-) of a scene that gives no speed
DEFAULT_CRITICAL_FRACTION = 0.6
#: the two ways of giving the speed; a scene gives exactly one
SPEED_KEYS = ("operation.speed", "operation.critical_speed_fraction")
#: Largest number of cases a scene may describe (a grid sweep multiplies its list lengths).
MAX_CASES = 10_000_000

#: valid range of ``operation.critical_speed_fraction`` (-)
FRACTION = Range(0.0, 1.0, why="at or above 1 the charge centrifuges and the model does not apply")
#: table of each scene key, to point a misplaced key to its table
TABLE_OF = {k: t for t, keys in INPUT_KEYS.items() for k in keys}


def unknown_key(table: str, key: str, options) -> InputError:
    """The error for an unknown ``key`` of ``table`` (``""``: the top level).

    Args:
        table: the table the key was given in.
        key: the key as written.
        options: the valid keys of that table.

    Returns:
        An ``InputError`` (to raise) naming the closest valid key, or the table a scene key or
        input alias belongs in, and the valid keys.
    """
    where = f"{table}.{key}" if table else key
    if key in TABLE_OF and TABLE_OF[key] != table:
        hint = f"; {key} belongs in [{TABLE_OF[key]}] ({TABLE_OF[key]}.{key})"
    elif ALIASES.get(key) in TABLE_OF and TABLE_OF[ALIASES[key]] != table:
        full = ALIASES[key]
        hint = f" (did you mean {full!r}?); {full} belongs in [{TABLE_OF[full]}]"
    else:
        hint = did_you_mean(key, options, ALIASES)
    return InputError(
        f"{where}: unknown key{hint}; valid keys{f' of [{table}]' if table else ''}: {', '.join(options)}"
    )


def scalar(key: str, value) -> float:
    """The value of scene key ``key`` as a float.

    Raises:
        InputError: ``value`` is a list (pointing to ``[sweep]``), or not a number.
    """
    if isinstance(value, list):
        raise InputError(
            f"{key} = {show(value)}: must be a number, got a list; to vary it, list its values in [sweep] "
            f'as "{key}" = [...]'
        )
    return number(key, value)


def check_key(key: str, value, label: str | None = None) -> None:
    """Range-check the value of a scene key.

    Args:
        key: ``"table.key"``.
        value: its value (SI units).
        label: what the message calls it (default: ``key``).

    Raises:
        InputError: ``value`` is outside the key's range (``jaxdrum._inputs.validate.RANGES``).
    """
    label = label or key
    if key == "operation.critical_speed_fraction":
        if not (math.isfinite(value) and FRACTION.contains(value)):
            raise out_of_range(label, value, FRACTION)
    else:
        table, name = key.rsplit(".", 1)
        check_value(INPUT_KEYS[table][name], value, label)


def not_sweepable(key: str, where: str) -> InputError:
    """The error (to raise) for a key that is not in ``SWEEPABLE``, given at ``where``; it names
    the full key a short one means (``fill`` -> ``operation.fill``) or the closest valid one."""
    short = key.rsplit(".", 1)[-1]
    short = ALIASES.get(short, short)
    hint = f" (did you mean {TABLE_OF[short] + '.' + short!r}?)" if short in TABLE_OF else did_you_mean(key, SWEEPABLE)
    return InputError(f"{where}: not a sweepable key{hint}; valid keys: {', '.join(SWEEPABLE)}")


def check_column(key: str, arr: np.ndarray, label, raw) -> None:
    """Range-check many values of one scene key at once.

    Args:
        key: ``"table.key"``.
        arr: (N,) float64 values (SI units).
        label: ``label(i)`` names value i in the message.
        raw: ``raw(i)`` is value i as written.

    Raises:
        InputError: the first value out of range, with ``check_key``'s message.
    """
    if key == "operation.critical_speed_fraction":
        rng = FRACTION
    else:
        table, name = key.rsplit(".", 1)
        rng = RANGES[INPUT_KEYS[table][name]]
    with np.errstate(invalid="ignore"):
        bad = ~(np.isfinite(arr) & rng.contains(arr))
    if bad.any():
        i = int(np.argmax(bad))
        check_key(key, raw(i), label(i))


# ---------------------------------------------------------------------- [model]
def parse_model(table: Mapping) -> tuple[Models, dict[str, dict]]:
    """Validate the ``[model]`` table.

    Args:
        table: ``azimuthal = ...``, ``axial = ...`` and parameter tables ``<name> = {field = value}``.

    Returns:
        The selected ``Models`` and the parameter tables of the selected models,
        ``"model.<name>" -> {field: value}`` (values as written; ``check_key`` ranges them).

    Raises:
        InputError: an unknown key or model, a table of a model the scene does not select, or a
            key of another model's (naming that model).
    """
    for key, value in table.items():
        if key not in MODEL_KEYS and not isinstance(value, dict):
            raise unknown_key(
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
                    unknown_key(f"model.{name}", key, params)
                    if not hint
                    else InputError(
                        f"model.{name}.{key}: not a parameter of the {name} model{hint}; valid: {', '.join(params)}"
                    )
                )
        out[f"model.{name}"] = dict(sub)
    return models, out
