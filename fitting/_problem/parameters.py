"""Fitted parameters: which scene inputs may be fitted, and their unconstrained coordinates.

The optimiser works in an unconstrained vector u. Positive inputs (eta, omega, R, ...) are
fitted as ln(value); inputs with an open interval (lo, hi) as a scaled logistic,
value = lo + (hi - lo) sigmoid(u), so friction stays inside (0, sqrt(3)), where Eq. [3] has one
real slope, and fill inside (0, 1). Every map is smooth and invertible, so standard errors carry
over by the delta method.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum
from jaxdrum import InputError
from jaxdrum._internal import INPUT_UNITS, spelled

MU_MAX = math.sqrt(3.0)

#: Fittable input fields: field -> (lower, upper, unit); upper None means (lower, inf), fitted in log space.
#: The units are jaxdrum's (``jaxdrum._internal.INPUT_UNITS``), spelled as fit.json writes them.
_BOUNDS: dict[str, tuple[float, float | None]] = {
    "radius": (0.0, None),
    "length": (0.0, None),
    "particle_density": (0.0, None),
    "solids_fraction": (0.0, 1.0),
    "particle_diameter": (0.0, None),
    "layer_depth": (0.0, None),
    "repose_angle": (0.0, 90.0),
    "granular_viscosity": (0.0, None),
    "friction": (0.0, MU_MAX),
    "speed": (0.0, None),
    "fill": (0.0, 1.0),
    "gravity": (0.0, None),
    "flux_coefficient": (0.0, None),
    "flux_exponent": (0.0, 1.0),
    "wall_repose_angle": (0.0, 90.0),
    "wall_decay_length": (0.0, None),
    "end_wall_friction": (0.0, None),
    "rheology_coefficient": (0.0, None),
}
FITTABLE: dict[str, tuple[float, float | None, str]] = {
    f: (lo, hi, spelled(INPUT_UNITS[f], "-", "degrees")) for f, (lo, hi) in _BOUNDS.items()
}


def canonical_parameter(name: str, where: str = "fit.parameters") -> str:
    """Input field for a fitted-parameter name (field or alias such as ``eta``, ``mu``, ``omega``)."""
    if not isinstance(name, str):
        raise InputError(f'{where}: {name!r} is not a name; give input names such as "granular_viscosity"')
    if name == "critical_speed_fraction":
        raise InputError(
            f'{where}: "critical_speed_fraction" cannot be fitted (it is a setting of each experiment); fit "speed" (rad/s) instead'
        )
    try:
        field = jaxdrum.canonical_input(name)
    except ValueError as err:
        raise InputError(f"{where}: {err}") from None
    return field


def unit(field: str) -> str:
    return FITTABLE[field][2]


def to_unconstrained(field: str, value: float) -> float:
    """u for a physical value (SI units); raises InputError if the value is on or beyond a bound."""
    lo, hi, _ = FITTABLE[field]
    v = float(value)
    if hi is None:
        if not v > lo:
            raise InputError(
                f"starting guess {field} = {v!r}: must be > {lo:g} to be fitted (it is fitted as a logarithm)"
            )
        return math.log(v)
    if not lo < v < hi:
        hi_s = "sqrt(3)" if hi == MU_MAX else f"{hi:g}"
        raise InputError(f"starting guess {field} = {v!r}: must lie strictly inside ({lo:g}, {hi_s}) to be fitted")
    t = (v - lo) / (hi - lo)
    return math.log(t) - math.log1p(-t)


def to_physical(field: str, u):
    """Physical value (SI units) for unconstrained u (traceable)."""
    lo, hi, _ = FITTABLE[field]
    if hi is None:
        return jnp.exp(u)
    return lo + (hi - lo) * jax.nn.sigmoid(u)


def physical_numpy(fields: tuple[str, ...], u: np.ndarray) -> np.ndarray:
    """Physical values of all parameters for u (NumPy)."""
    out = np.empty(len(fields))
    for i, f in enumerate(fields):
        lo, hi, _ = FITTABLE[f]
        out[i] = math.exp(u[i]) if hi is None else lo + (hi - lo) / (1.0 + math.exp(-u[i]))
    return out


def dphysical_du(fields: tuple[str, ...], u: np.ndarray) -> np.ndarray:
    """d value / d u of each parameter (SI units per unit of u)."""
    out = np.empty(len(fields))
    for i, f in enumerate(fields):
        lo, hi, _ = FITTABLE[f]
        if hi is None:
            out[i] = math.exp(u[i])
        else:
            s = 1.0 / (1.0 + math.exp(-u[i]))
            out[i] = (hi - lo) * s * (1.0 - s)
    return out
