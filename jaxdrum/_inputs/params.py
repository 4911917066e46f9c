"""Physical inputs of a drum (a flat parameter pytree) and the quantities derived from them."""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

GRAVITY = 9.81  # m/s^2, Table I


def critical_speed(radius, gravity=GRAVITY):
    """Critical speed omega_c = sqrt(g / R) (rad/s), at which the charge centrifuges; radius R (m),
    gravity g (m/s^2).

    The one place jaxdrum and fitting compute it. Python floats and NumPy arrays give NumPy float64;
    JAX arrays, traced or not, give a JAX array (so it composes with jit, vmap and grad). Both
    are one division and one square root, each correctly rounded (IEEE 754), so the value is the
    same to the bit whichever kind of number goes in.
    """
    if isinstance(radius, jax.Array) or isinstance(gravity, jax.Array):
        return jnp.sqrt(gravity / radius)
    return np.sqrt(np.divide(gravity, radius, dtype=np.float64))


def speed_from_fraction(fraction, radius, gravity=GRAVITY):
    """Drum speed omega = fraction * sqrt(g / R) (rad/s) for a fraction of the critical speed
    (dimensionless); radius R (m), gravity g (m/s^2). Floats, NumPy or JAX arrays, as
    ``critical_speed``."""
    return fraction * critical_speed(radius, gravity)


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
        flux_coefficient: C (m^2/s) of Rajchenbach's flux law q = C (theta - theta_c)^n (the
            ``rajchenbach`` azimuthal model only). Default 0.15: Lambda_R = 2 C / (omega R^2) = 1.38
            at Table I.
        flux_exponent: n of Rajchenbach's law (dimensionless, (0, 1]). Default 1/2, Rajchenbach's.
        wall_repose_angle: theta_w, repose angle at the end walls (degrees; the ``end_wall`` axial
            model only). Default 30.
        wall_decay_length: xi, decay length of the end-wall excess angle (m; ``end_wall`` only).
            Default 0.05.
        end_wall_friction: mu_w, Coulomb friction of the grains on the end walls (dimensionless, > 0;
            the ``flowing_layer`` and ``taberlet`` azimuthal models only). Default 0.4.
        rheology_coefficient: chi of the linearised mu(I) rheology mu = mu0 + chi I (dimensionless,
            > 0; ``flowing_layer`` and ``taberlet`` only; their basal friction mu0 is ``friction``).
            Default 0.5.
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
    speed: jax.Array | float = float(speed_from_fraction(0.6, 0.238))
    fill: jax.Array | float = 0.4
    gravity: jax.Array | float = GRAVITY
    flux_coefficient: jax.Array | float = 0.15
    flux_exponent: jax.Array | float = 0.5
    wall_repose_angle: jax.Array | float = 30.0
    wall_decay_length: jax.Array | float = 0.05
    end_wall_friction: jax.Array | float = 0.4
    rheology_coefficient: jax.Array | float = 0.5

    def replace(self, **changes) -> Inputs:
        """A copy with some fields changed (same units as the fields)."""
        return dataclasses.replace(self, **changes)

    def as_arrays(self) -> Inputs:
        """All fields as float64 arrays (so that jit traces once for any values)."""
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), self)


INPUT_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Inputs))

#: Short names accepted wherever an input is named (sensitivities, fits).
ALIASES = {
    "R": "radius",
    "L": "length",
    "rho": "particle_density",
    "phi": "solids_fraction",
    "d": "particle_diameter",
    "h0": "layer_depth",
    "theta0": "repose_angle",
    "eta": "granular_viscosity",
    "mu": "friction",
    "omega": "speed",
    "alpha": "fill",
    "g": "gravity",
    "C": "flux_coefficient",
    "n": "flux_exponent",
    "theta_w": "wall_repose_angle",
    "xi": "wall_decay_length",
    "mu_w": "end_wall_friction",
    "chi": "rheology_coefficient",
}


def canonical_input(name: str) -> str:
    """Field name of ``Inputs`` for a field name or alias (``eta`` -> ``granular_viscosity``)."""
    if name in INPUT_FIELDS:
        return name
    if name in ALIASES:
        return ALIASES[name]
    from .._errors import did_you_mean

    hint = did_you_mean(name, list(INPUT_FIELDS) + list(ALIASES), cutoff=0.6)
    raise ValueError(
        f"unknown input {name!r}{hint}; valid inputs: {', '.join(INPUT_FIELDS)} or aliases {', '.join(ALIASES)}"
    )


def froude(inputs: Inputs):
    """Froude number Fr = omega^2 R / g (dimensionless). The paper prints omega^2 g / R, a typo."""
    return inputs.speed**2 * inputs.radius / inputs.gravity


def bulk_density(inputs: Inputs):
    """Bulk density rho_b = phi * rho (kg/m^3)."""
    return inputs.solids_fraction * inputs.particle_density


def basal_pressure(inputs: Inputs):
    """P0 = rho_b g h0 cos(theta0) (Pa), the lithostatic pressure at the base of the flowing layer."""
    h0 = inputs.layer_depth * inputs.particle_diameter
    # NumPy for NumPy inputs (the validity warnings, the figures: no eager XLA operation to
    # compile; cos and deg2rad give the same bits there), jnp for traced ones
    xp = jnp if isinstance(inputs.repose_angle, jax.Array) else np
    return bulk_density(inputs) * inputs.gravity * h0 * xp.cos(xp.deg2rad(inputs.repose_angle))


def Lambda(inputs: Inputs):
    """Eq. [4]: Lambda = 2 P0^3 / (3 eta omega rho_b^2 g^2 R^2) (dimensionless), with the bulk density.

    The paper's text calls rho the bulk density; using rho_b = phi rho, consistently with P0, gives
    Lambda = 0.1932 for Table I (the particle density would give 0.0650).
    """
    rho_b = bulk_density(inputs)
    P0 = basal_pressure(inputs)
    g = inputs.gravity
    return 2.0 * P0**3 / (3.0 * inputs.granular_viscosity * inputs.speed * rho_b**2 * g**2 * inputs.radius**2)


# ---------------------------------------------------------------------------------- regimes
#: Forms of transverse bed motion, in order of rising Froude number Fr = omega^2 R / g.
REGIMES = ("slumping", "rolling", "cascading", "cataracting", "centrifuging")
#: Fr boundaries between consecutive ``REGIMES`` (dimensionless; approximate, see ``regime``).
REGIME_BOUNDS = (5e-5, 1e-2, 0.5, 1.0)


def regime(fr) -> np.ndarray:
    """Regime name(s) for Froude number(s) ``fr`` = omega^2 R / g (dimensionless).

    Source: Mellmann (2001), Powder Technol. 118, 251-270, Table 1, gives overlapping Froude
    ranges, because the transitions also depend on the fill degree and on wall friction:
    slumping 1e-5 < Fr < 1e-3, rolling 1e-4 < Fr < 1e-2, cascading 1e-3 < Fr < 1e-1,
    cataracting 0.1 < Fr < 1, centrifuging Fr >= 1. One cut point per transition is therefore a
    choice. ``REGIME_BOUNDS`` places them so that the paper's own labels hold: 1 % of critical
    (Fr = 1e-4) is rolling, 40 % (Fr = 0.16) cascading and 85 % (Fr = 0.72) cataracting, as the
    paper (and tumbling-mill practice) calls them. So the cascading/cataracting cut, 0.5, lies
    well above Mellmann's 0.1; the rolling/cascading cut, 1e-2, is the top of his rolling range;
    the slumping/rolling cut, 5e-5, lies below his rolling range. Only the centrifuging bound
    (Fr = 1, centripetal acceleration equal to gravity at the wall) is exact. Non-finite or
    negative Fr gives ``"undefined"``.
    """
    fr = np.asarray(fr, float)
    idx = np.searchsorted(np.asarray(REGIME_BOUNDS), np.nan_to_num(fr, nan=-1.0), side="right")
    names = np.asarray(REGIMES, dtype=object)[np.minimum(idx, len(REGIMES) - 1)]
    return np.where(np.isfinite(fr) & (fr >= 0), names, "undefined").astype(object)


# ------------------------------------------------------------------------- validity warnings
#: Thresholds of the validity warnings (dimensionless); chosen here, see ``WARNINGS``.
THIN_LAYER_RATIO = 0.1  # flowing-layer depth h0 / (bed depth or free-surface half-length)
STEEP_ANGLE_DEG = 80.0  # surface inclination at the inflection point (degrees)
MIN_DRUM_PARTICLES = 30.0  # drum diameter 2R / particle diameter d

#: What each validity warning means, its criterion and its basis. Codes appear in results.
WARNINGS = {
    "slumping": (
        f"Fr < {REGIME_BOUNDS[0]:g} (slumping): the bed moves in intermittent avalanches, not a steady "
        "flowing layer (Rajchenbach 1990; Mellmann 2001), and Eq. [3] describes a steady layer"
    ),
    "cataracting": (
        f"Fr >= {REGIME_BOUNDS[2]:g} (cataracting): particles leave the surface at the shoulder and fly "
        "(Mellmann 2001); Eq. [3] describes only a surface-bound layer, not the cataract"
    ),
    "centrifuging": "Fr >= 1 (centrifuging): the charge rides the shell; the model does not apply",
    "thin_bed": (
        f"thin bed: flowing-layer depth h0 above {THIN_LAYER_RATIO:g} x the bed depth under the middle of "
        "the surface, so the layer is not thin against the rigidly rotating bed that Eq. [3]'s flux "
        "balance assumes (ratio chosen here, a heuristic)"
    ),
    "full_bed": (
        f"full bed: flowing-layer depth h0 above {THIN_LAYER_RATIO:g} x the half-length of the free "
        "surface, so the layer is not thin against its own length and the turning zones at the shell "
        "dominate (ratio chosen here, a heuristic)"
    ),
    "steep_surface": (
        f"steep surface: inclination at the inflection point above {STEEP_ANGLE_DEG:g} degrees (small Lambda); "
        "steady dense flows on inclines exist only a few degrees above the angle of repose "
        "(Pouliquen 1999; GDR MiDi 2004), while Eq. [3]'s rheology tau = mu sigma + eta gamma_dot admits "
        "a steady layer on any slope (threshold chosen here, a heuristic)"
    ),
    "coarse_particles": (
        f"coarse particles: drum diameter below {MIN_DRUM_PARTICLES:g} particle diameters, too few for a "
        "continuum flowing layer (threshold chosen here, a heuristic)"
    ),
}


def _chord_distance_np(alpha: np.ndarray) -> np.ndarray:
    """Signed distance from the axis (units of R) of the straight chord cutting off fill alpha (bisection)."""
    alpha = np.asarray(alpha, float)
    lo, hi = np.full_like(alpha, -1.0), np.full_like(alpha, 1.0)
    for _ in range(60):
        d = 0.5 * (lo + hi)
        above = (np.arccos(-d) + d * np.sqrt(1.0 - d * d)) / np.pi > alpha
        hi, lo = np.where(above, d, hi), np.where(above, lo, d)
    return 0.5 * (lo + hi)


def _slope_from_rhs_np(c: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """``jaxdrum._solve.slope.slope_from_rhs`` in NumPy (dimensionless): the real root s of
    (s - mu)(1 + s^2) = c by the hyperbolic Cardano formula, without an eager XLA operation
    (NumPy's sinh and arcsinh may differ from XLA's in the last bit)."""
    p = 1.0 - mu * mu / 3.0
    q = -2.0 * mu**3 / 27.0 - 2.0 * mu / 3.0 - c
    t = -2.0 * np.sqrt(p / 3.0) * np.sinh(np.arcsinh(1.5 * q / p * np.sqrt(3.0 / p)) / 3.0)
    return t + mu / 3.0


def validity_warnings(inputs: Inputs) -> list[tuple[str, ...]]:
    """Where the Zik surface model is outside its range of validity, per case (NumPy, eager).

    Args:
        inputs: ``Inputs`` with scalar or (N,) fields (SI units), already validated.

    Returns:
        One tuple of warning codes (keys of ``WARNINGS``) per case, empty where none applies.

    Criteria (h0 = layer_depth x particle_diameter, d_c the signed distance from the axis of the
    straight chord that cuts off the fill fraction, a flat-surface estimate of the geometry):

    - ``slumping``: Fr < ``REGIME_BOUNDS[0]``; ``cataracting``: ``REGIME_BOUNDS[2]`` <= Fr < 1;
      ``centrifuging``: Fr >= 1 (see ``regime`` for the bounds and their source, Mellmann 2001).
    - ``thin_bed``: fill < 1/2 and h0 > ``THIN_LAYER_RATIO`` x R (1 + d_c), the bed depth under
      the chord's middle. ``full_bed``: fill > 1/2 and h0 > ``THIN_LAYER_RATIO`` x R sqrt(1 - d_c^2),
      the chord's half-length. Both test the thin-layer assumption of the flux balance behind
      Eq. [3]; the ratio is a heuristic chosen here, not taken from the literature.
    - ``steep_surface``: the slope of Eq. [3] at the chord's middle, (s - mu)(1 + s^2) =
      (1 - d_c^2) / Lambda, is steeper than ``STEEP_ANGLE_DEG``. Dense granular flows are steady
      only in a narrow band of inclinations above repose (Pouliquen 1999, Phys. Fluids 11, 542;
      GDR MiDi 2004, Eur. Phys. J. E 14, 341); the model's rheology has no such limit. The
      threshold is a heuristic chosen here; the paper's own cases (Lambda >= 0.14) stay below it.
      Large Lambda (a flat surface at the repose slope) is what the rolling regime looks like and
      is not flagged: the low-speed breakdown is intermittent avalanching, flagged by ``slumping``.
    - ``coarse_particles``: 2R / d < ``MIN_DRUM_PARTICLES`` (a heuristic chosen here).
    """
    a = {f: np.atleast_1d(np.asarray(getattr(inputs, f), float)) for f in INPUT_FIELDS}
    n = max(v.shape[0] for v in a.values())
    a = {f: np.broadcast_to(v, (n,)) for f, v in a.items()}
    x = Inputs(**a)
    with np.errstate(all="ignore"):
        fr = np.asarray(froude(x))
        lam = np.asarray(Lambda(x))
        h0 = a["layer_depth"] * a["particle_diameter"]
        R, alpha = a["radius"], a["fill"]
        d_c = _chord_distance_np(np.clip(alpha, 0.0, 1.0))
        s_mid = _slope_from_rhs_np((1.0 - d_c**2) / lam, a["friction"])
        flags = {
            "slumping": fr < REGIME_BOUNDS[0],
            "cataracting": (fr >= REGIME_BOUNDS[2]) & (fr < 1.0),
            "centrifuging": fr >= 1.0,
            "thin_bed": (alpha < 0.5) & (h0 > THIN_LAYER_RATIO * R * (1.0 + d_c)),
            "full_bed": (alpha > 0.5) & (h0 > THIN_LAYER_RATIO * R * np.sqrt(np.clip(1.0 - d_c**2, 0.0, None))),
            "steep_surface": np.degrees(np.arctan(s_mid)) > STEEP_ANGLE_DEG,
            "coarse_particles": 2.0 * R < MIN_DRUM_PARTICLES * a["particle_diameter"],
        }
    # one bit per code, then one tuple per distinct combination (a few), not a loop over cases
    codes = list(flags)
    bits = sum(np.asarray(flags[c], np.int64) << j for j, c in enumerate(codes))
    uniq, inverse = np.unique(np.broadcast_to(bits, (n,)), return_inverse=True)
    combos = [tuple(c for j, c in enumerate(codes) if int(u) >> j & 1) for u in uniq.tolist()]
    return [combos[i] for i in inverse.ravel().tolist()]
