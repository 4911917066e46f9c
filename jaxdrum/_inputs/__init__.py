"""Physical inputs: the ``Inputs`` fields and aliases (``params``), their ranges and validation
(``validate``) and their units (``units``)."""

from .params import (
    ALIASES,
    GRAVITY,
    INPUT_FIELDS,
    REGIMES,
    Inputs,
    Lambda,
    basal_pressure,
    bulk_density,
    canonical_input,
    critical_speed,
    froude,
    regime,
    speed_from_fraction,
)
from .units import INPUT_UNITS, OUTPUT_UNITS, spelled
from .validate import SCENE_KEY, validate_inputs

__all__ = [
    "ALIASES",
    "GRAVITY",
    "INPUT_FIELDS",
    "INPUT_UNITS",
    "Inputs",
    "Lambda",
    "OUTPUT_UNITS",
    "REGIMES",
    "SCENE_KEY",
    "basal_pressure",
    "bulk_density",
    "canonical_input",
    "critical_speed",
    "froude",
    "regime",
    "speed_from_fraction",
    "spelled",
    "validate_inputs",
]
