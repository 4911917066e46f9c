"""The one table of units: every input field and scene key, every output (SI; UDUNITS spelling,
``"1"`` for dimensionless). Messages, netCDF attributes, figures and fit.json derive their units
from it; ``spelled`` gives the spelling each of them writes."""

from __future__ import annotations

#: Units of each field of ``Inputs`` (and of the scene key ``operation.critical_speed_fraction``).
INPUT_UNITS: dict[str, str] = {
    "radius": "m",
    "length": "m",
    "particle_density": "kg/m^3",
    "solids_fraction": "1",
    "particle_diameter": "m",
    "layer_depth": "particle diameters",
    "repose_angle": "degree",
    "granular_viscosity": "Pa s",
    "friction": "1",
    "speed": "rad/s",
    "fill": "1",
    "gravity": "m/s^2",
    "flux_coefficient": "m^2/s",
    "flux_exponent": "1",
    "wall_repose_angle": "degree",
    "wall_decay_length": "m",
    "end_wall_friction": "1",
    "rheology_coefficient": "1",
    "critical_speed_fraction": "1",
}

#: Units of each output (the last part of its dotted name: ``axial.V_disp`` -> ``V_disp``).
OUTPUT_UNITS: dict[str, str] = {
    "Lambda": "1",
    "omega": "rad/s",
    "froude": "1",
    "y_mid": "m",
    "x_mid": "m",
    "y_end": "m",
    "x_end": "m",
    "x_start": "m",
    "y_start": "m",
    "fill": "1",
    "fill_residual": "1",
    "inflection_distance": "m",
    "newton_steps": "1",
    "solver_tier": "1",
    "solver_error": "m",
    "V_disp": "m",
    "y_center": "m",
    "y_c": "m",
    "alpha_z": "1/m",
    # the layer group of a model with a flowing layer (jaxdrum._simulate.simulator.layer_group)
    "half_chord": "m",
    "h_max": "m",
    **{f"h_{k}": "m" for k in range(9)},
    **{f"u_{k}": "m/s" for k in range(9)},
}


def spelled(unit: str, dimensionless: str = "1", degree: str = "degree") -> str:
    """``unit`` as a given output writes it: its own spelling of dimensionless and of degrees
    (messages: ``""`` and ``"degrees"``; fit.json: ``"-"``; netCDF: ``"1"`` and ``"degree"``)."""
    return dimensionless if unit == "1" else degree if unit == "degree" else unit
