"""Physical inputs of a drum (a flat parameter pytree) and the quantities derived from them."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

GRAVITY = 9.81  # m/s^2, Table I


class Inputs(eqx.Module):
    """Every continuous input of the model, SI units. Defaults: Table I of the paper.

    Attributes:
        radius: drum radius R (m). Table I: 0.238.
        length: drum length L (m). Table I: 2 R = 0.476.
        particle_density: particle (solid) density rho (kg/m^3). Table I: 2500 (printed "g/m^3",
            a typo for kg/m^3).
        solids_fraction: average solids fraction phi (dimensionless, (0, 1]). Table I: 0.58.
        particle_diameter: d (m). Table I: 0.003.
        layer_depth: depth h0 of the flowing layer, in particle diameters. Table I: 1.3.
        repose_angle: theta0 at depth h0 (degrees). Table I: 40.
        granular_viscosity: eta (Pa s). Table I: 0.006.
        friction: Mohr-Coulomb coefficient mu (dimensionless, [0, sqrt(3))). Table I: 0.4.
        speed: drum angular speed omega (rad/s). Table I: 60 % of critical, 0.6 sqrt(g/R).
        fill: fill fraction alpha (dimensionless, (0, 1)). Table I: 0.4.
        gravity: g (m/s^2). Table I: 9.81.
    """

    radius: jax.Array | float = 0.238
    length: jax.Array | float = 0.476
    particle_density: jax.Array | float = 2500.0
    solids_fraction: jax.Array | float = 0.58
    particle_diameter: jax.Array | float = 0.003
    layer_depth: jax.Array | float = 1.3
    repose_angle: jax.Array | float = 40.0
    granular_viscosity: jax.Array | float = 0.006
    friction: jax.Array | float = 0.4
    speed: jax.Array | float = 0.6 * float(np.sqrt(GRAVITY / 0.238))
    fill: jax.Array | float = 0.4
    gravity: jax.Array | float = GRAVITY

    def replace(self, **changes) -> "Inputs":
        """A copy with some fields changed (same units as the fields)."""
        return dataclasses.replace(self, **changes)

    def as_arrays(self) -> "Inputs":
        """All fields as float64 arrays (so that jit traces once for any values)."""
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), self)


INPUT_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Inputs))

#: Short names accepted wherever an input is named (sensitivities, fits).
ALIASES = {
    "R": "radius", "L": "length", "rho": "particle_density", "phi": "solids_fraction",
    "d": "particle_diameter", "h0": "layer_depth", "theta0": "repose_angle",
    "eta": "granular_viscosity", "mu": "friction", "omega": "speed", "alpha": "fill", "g": "gravity",
}
SHORT_NAMES = {v: k for k, v in ALIASES.items()}


def canonical_input(name: str) -> str:
    """Field name of ``Inputs`` for a field name or alias (``eta`` -> ``granular_viscosity``)."""
    if name in INPUT_FIELDS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    import difflib

    options = list(INPUT_FIELDS) + list(ALIASES)
    close = difflib.get_close_matches(name, options, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise ValueError(f"unknown input {name!r}{hint}; valid inputs: {', '.join(INPUT_FIELDS)} or aliases {', '.join(ALIASES)}")


def critical_speed(radius, gravity=GRAVITY):
    """Critical speed omega_c = sqrt(g / R) (rad/s), at which the charge centrifuges."""
    return jnp.sqrt(gravity / radius)


def froude(inputs: Inputs):
    """Froude number Fr = omega^2 R / g (dimensionless). The paper prints omega^2 g / R, a typo."""
    return inputs.speed**2 * inputs.radius / inputs.gravity


def bulk_density(inputs: Inputs):
    """Bulk density rho_b = phi * rho (kg/m^3)."""
    return inputs.solids_fraction * inputs.particle_density


def basal_pressure(inputs: Inputs):
    """P0 = rho_b g h0 cos(theta0) (Pa), the lithostatic pressure at the base of the flowing layer."""
    h0 = inputs.layer_depth * inputs.particle_diameter
    return bulk_density(inputs) * inputs.gravity * h0 * jnp.cos(jnp.deg2rad(inputs.repose_angle))


def Lambda(inputs: Inputs):
    """Eq. [4]: Lambda = 2 P0^3 / (3 eta omega rho_b^2 g^2 R^2) (dimensionless), with the bulk density.

    The paper's text calls rho the bulk density; using rho_b = phi rho, consistently with P0, gives
    Lambda = 0.1932 for Table I (the particle density would give 0.0650).
    """
    rho_b = bulk_density(inputs)
    P0 = basal_pressure(inputs)
    g = inputs.gravity
    return 2.0 * P0**3 / (3.0 * inputs.granular_viscosity * inputs.speed * rho_b**2 * g**2 * inputs.radius**2)


# Froude-number regimes (after Mellmann 2001; approximate boundaries, placed so that the paper's
# 1 %, 40 % and 85 % of critical are rolling, cascading and cataracting as it says).
REGIMES = ("slumping", "rolling", "cascading", "cataracting", "centrifuging")
REGIME_BOUNDS = (5e-5, 1e-2, 0.5, 1.0)  # Fr boundaries between consecutive regimes (approximate)


def regime(fr) -> np.ndarray:
    """Regime name(s) for Froude number(s) ``fr`` (dimensionless), by ``REGIME_BOUNDS``."""
    idx = np.searchsorted(np.asarray(REGIME_BOUNDS), np.asarray(fr, float), side="right")
    return np.asarray(REGIMES, dtype=object)[idx]
