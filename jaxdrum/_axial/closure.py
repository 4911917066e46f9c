"""The semi-empirical closure of the long-drum DEM campaign (issue 20 item 5): what a mill engineer
needs from the bed, as functions of the operating point, without solving a cross-section.

The paper ends by asking for "a semi-empirical formula that can be readily used to guide comminution
transport optimization". This is one, fitted to DEM output (fitting/data/dem/long: LAMMPS
simulations of soft 3 mm spheres with particle friction 0.4, restitution 0.6, a rough shell of
fixed spheres, dt = 0.2 Rayleigh times; not measurements) by fitting/data/dem/long_analysis.py, which writes the coefficients into
closure.json beside this module; notebooks/axial_validation.ipynb shows the data, the fit and its
leave-one-case-out errors.

Inputs (dimensionless): s = omega / omega_c = sqrt(Fr) (Fr = omega^2 R / g, omega_c = sqrt(g / R)),
the fill f, L/R, d/R and the end-wall friction mu_w. Outputs at mid-length: V_disp / R (the axial
profile's end-to-middle rise, from the Chou & Lee fit of the DEM's profile), the shoulder
(x_end, y_end) and toe (x_start, y_start) of the cross-section in units of R (axis at the origin,
gravity along -y, the bed rising at x > 0), and the dynamic angle of repose (degrees).

Form: every output q is linear in the regressors (1, s, f, R/L, d/R, mu_w),

    q = c_0 + c_s s + c_f f + c_L R/L + c_d d/R + c_mu mu_w,

because the campaign is one factor at a time about a base drum: each coefficient is the slope along
one factor (two cases off the base for s, f and L/R, one for d/R and mu_w), and a linear form is the
most the data identify; R/L rather than L/R because the end walls' share of a drum of length L goes
like (decay length) / L and vanishes for an infinitely long drum; s rather than Fr because the
dynamic angle of a rolling bed rises about linearly with the surface flux, which is proportional to
omega. Outside the campaign's range the form has no support, so ``check_range`` refuses it. A
coefficient whose input no finished case varies is fixed at 0, and that input's range is the one
value the cases share; closure.json's ``support`` says how many cases support each coefficient
(the constant: every case; another: the cases off the base in its input).

Differentiable and vmappable in its inputs (``semi_empirical``: plain jax.numpy).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from .._errors import InputError
from .._inputs.params import critical_speed

_FILE = Path(__file__).with_name("closure.json")

#: the closure's inputs, in the order of ``semi_empirical``'s arguments
CLOSURE_INPUTS = ("speed_fraction", "fill", "length_ratio", "diameter_ratio", "end_wall_friction")
#: what each input is, for messages
_MEANING = {
    "speed_fraction": "omega / omega_c = sqrt(Fr)",
    "fill": "fill",
    "length_ratio": "L / R",
    "diameter_ratio": "d / R",
    "end_wall_friction": "end-wall friction mu_w",
}
#: its outputs (units: R, R, R, R, R, degrees)
CLOSURE_OUTPUTS = ("v_disp", "x_end", "y_end", "x_start", "y_start", "angle")


def closure_data() -> dict:
    """The fitted coefficients, their errors, leave-one-case-out RMS errors and the validity range
    (closure.json)."""
    return json.loads(_FILE.read_text())


_DATA = closure_data()
_COEF = {q: np.asarray(_DATA["outputs"][q]["coef"], dtype=np.float64) for q in CLOSURE_OUTPUTS}


def validity_range() -> dict[str, tuple[float, float]]:
    """Input -> (lowest, highest) value in the campaign (the closure's range of validity)."""
    return {k: (float(v[0]), float(v[1])) for k, v in _DATA["range"].items()}


def check_range(values: dict, slack: float = 0.02) -> None:
    """Refuse inputs outside the campaign's range (widened by ``slack`` of its width each side, the
    precision the campaign's inputs are known to).

    Args:
        values: input name (``CLOSURE_INPUTS``) -> a number or array of numbers.
        slack: fraction of each range's width accepted beyond its ends.

    Raises:
        InputError: one line naming the input, its value and the valid range.
    """
    for k, (lo, hi) in validity_range().items():
        v = np.atleast_1d(np.asarray(values[k], dtype=np.float64))
        w = max(slack * (hi - lo), 1e-6 * max(abs(lo), abs(hi)))  # (an input no case varied: its value only)
        bad = np.flatnonzero(~((v >= lo - w) & (v <= hi + w)))
        if bad.size:
            raise InputError(
                f"{k} ({_MEANING[k]}) = {v[bad[0]]:.6g}: outside the semi-empirical closure's range "
                f"[{lo:.4g}, {hi:.4g}] (the DEM campaign it was fitted to)"
            )


def semi_empirical(speed_fraction, fill, length_ratio, diameter_ratio, end_wall_friction) -> dict:
    """The closure's outputs (``CLOSURE_OUTPUTS``) at the given inputs; no range check (``check_range``).

    Args:
        speed_fraction: omega / omega_c = sqrt(Fr) (-).
        fill: fraction of the drum's volume the bed fills (-).
        length_ratio: L / R (-).
        diameter_ratio: d / R (-).
        end_wall_friction: grain-end-wall Coulomb friction mu_w (-).

    Returns:
        ``{"v_disp", "x_end", "y_end", "x_start", "y_start"}`` in units of R and ``"angle"`` in
        degrees, arrays of the inputs' broadcast shape.
    """
    s, f, lr, dr, mu = (
        jnp.asarray(a, dtype=jnp.float64)
        for a in (speed_fraction, fill, length_ratio, diameter_ratio, end_wall_friction)
    )
    reg = (jnp.ones_like(s * f * lr * dr * mu), s, f, 1.0 / lr, dr, mu)
    return {q: sum(float(c) * r for c, r in zip(_COEF[q], reg)) for q in CLOSURE_OUTPUTS}


def closure_inputs(radius, length, speed, fill, particle_diameter, end_wall_friction, gravity=9.81) -> dict:
    """The closure's inputs from a drum (SI units: R, L, d in m, omega in rad/s, g in m/s^2).

    Args:
        radius: R (m).
        length: L (m).
        speed: omega (rad/s).
        fill: fill fraction (-).
        particle_diameter: d (m).
        end_wall_friction: mu_w (-).
        gravity: g (m/s^2).

    Returns:
        Input name (``CLOSURE_INPUTS``) -> value.
    """
    R = jnp.asarray(radius, dtype=jnp.float64)
    return {
        "speed_fraction": speed / critical_speed(R, jnp.asarray(gravity, dtype=jnp.float64)),
        "fill": jnp.asarray(fill, dtype=jnp.float64),
        "length_ratio": length / R,
        "diameter_ratio": particle_diameter / R,
        "end_wall_friction": jnp.asarray(end_wall_friction, dtype=jnp.float64),
    }


def predict(radius, length, speed, fill, particle_diameter, end_wall_friction, gravity=9.81) -> dict:
    """The closure for a drum, range-checked, in SI units.

    Args:
        radius: R (m).
        length: L (m).
        speed: omega (rad/s).
        fill: fill fraction (-).
        particle_diameter: d (m).
        end_wall_friction: mu_w (-).
        gravity: g (m/s^2).

    Returns:
        ``{"v_disp", "x_end", "y_end", "x_start", "y_start"}`` (m), ``"angle"`` (degrees), each with
        ``"<name>_loo"``, the closure's leave-one-case-out RMS error in the same unit.

    Raises:
        InputError: an input outside the closure's range (``check_range``).
    """
    x = closure_inputs(radius, length, speed, fill, particle_diameter, end_wall_friction, gravity)
    check_range(x)
    out = semi_empirical(*(x[k] for k in CLOSURE_INPUTS))
    R = np.asarray(radius, dtype=np.float64)
    res = {}
    for q in CLOSURE_OUTPUTS:
        k = 1.0 if q == "angle" else R
        res[q] = np.asarray(out[q]) * k
        res[f"{q}_loo"] = _DATA["outputs"][q]["loo_rms"] * k
    return res


def describe() -> str:
    """The closure's coefficients and errors, one output a line (for ``jaxdrum predict --coefficients``)."""
    terms = _DATA["terms"]
    lines = [
        f"semi-empirical closure: {_DATA['label']}",
        f"terms: {', '.join(terms)}; cases per term: {_DATA['support']}",
    ]
    for q in CLOSURE_OUTPUTS:
        o = _DATA["outputs"][q]
        body = " ".join(f"{t}: {c:+.4g} +- {e:.2g}" for t, c, e in zip(terms, o["coef"], o["err"]))
        unit = _DATA["units"][q]
        lines.append(f"{q} ({unit}): {body}; chi2/dof = {o['chi2']:.3g}/{o['dof']}; LOO RMS {o['loo_rms']:.3g} {unit}")
    return "\n".join(lines)


__all__ = [
    "CLOSURE_INPUTS",
    "CLOSURE_OUTPUTS",
    "check_range",
    "closure_data",
    "closure_inputs",
    "describe",
    "predict",
    "semi_empirical",
    "validity_range",
]
