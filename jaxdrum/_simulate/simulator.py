"""The forward model: physical inputs -> azimuthal surface -> axial profile -> Chou-Lee fit,
computing only the effects asked for, with optional sensitivities (forward-mode Jacobians)."""

from __future__ import annotations

import functools
from collections.abc import Iterable, Sequence

import jax
import jax.numpy as jnp

from .._axial import fit_chou_lee
from .._azimuthal import azimuthal
from .._errors import did_you_mean
from .._inputs.params import Inputs, canonical_input, froude
from .._solve import STATUS_OK, SolverSettings
from .._trace import TRACE_COUNTS
from .registry import Models

EFFECTS = ("azimuthal", "axial", "chou_lee")
SENSITIVITY_OUTPUTS = ("y_mid", "y_end", "V_disp", "alpha_z")
#: the stations of the ``layer`` outputs (models with a flowing layer: ``flowing_layer``, ``taberlet``):
#: station k at xi = LAYER_STATIONS[k] * half_chord along the chord joining the surface's ends
#: (from its midpoint, positive towards the shoulder), from the toe side (k = 0) to the shoulder side
LAYER_STATIONS = (-0.8, -0.6, -0.4, -0.2, 0.0, 0.2, 0.4, 0.6, 0.8)
#: samples of the model's layer along the surface, interpolated at the stations (odd)
LAYER_SAMPLES = 201


def has_layer(model) -> bool:
    """True for an azimuthal model that predicts a flowing layer (it has ``profile``: ``jaxdrum.layer_profile``)."""
    return hasattr(model, "profile")


def layer_group(inputs: Inputs, surf, settings: SolverSettings, model) -> dict:
    """The ``layer`` outputs of a solved surface ``surf`` (metres) of a model with a flowing layer:
    half_chord (m, half the length of the chord joining the surface's ends on the shell), h_max
    (m, the thickest layer along the surface), and at each of ``LAYER_STATIONS`` the layer
    thickness h_k (m, normal to the surface) and depth-averaged velocity u_k (m/s, downslope), the
    model's profile (``model.profile``, as ``jaxdrum.layer_profile``) interpolated linearly along
    the chord."""
    TRACE_COUNTS["layer"] += 1
    lp = model.profile(surf.inflection_distance / inputs.radius, inputs, surf.fallback, LAYER_SAMPLES, settings)
    P = jnp.stack([lp["x"], lp["y"]], axis=-1)
    c = P[-1] - P[0]
    half = 0.5 * jnp.linalg.norm(c)
    xm = (P - 0.5 * (P[0] + P[-1])) @ (c / (2.0 * half))
    out = {"half_chord": half, "h_max": jnp.max(lp["h"])}
    for name, key in (("h", "h"), ("u", "u")):
        vals = jnp.interp(jnp.asarray(LAYER_STATIONS) * half, xm, lp[key])
        out.update({f"{name}_{k}": vals[k] for k in range(len(LAYER_STATIONS))})
    return out


def normalise_effects(effects: Iterable[str]) -> tuple[str, ...]:
    """Validated, ordered tuple of effect names."""
    effects = tuple(effects)
    for e in effects:
        if e not in EFFECTS:
            raise ValueError(
                f"simulate.effects: unknown effect {e!r}{did_you_mean(e, EFFECTS, cutoff=0.6)}; valid: {', '.join(EFFECTS)}"
            )
    if not effects:
        raise ValueError("simulate.effects: empty; valid: " + ", ".join(EFFECTS))
    return tuple(e for e in EFFECTS if e in effects)


def _axial_groups(inputs, surf, effects, settings, n_z, models: Models) -> tuple[dict, jax.Array]:
    """The axial and Chou-Lee groups from one call of the axial model, and its status."""
    TRACE_COUNTS["axial"] += 1
    chou = "chou_lee" in effects
    z = jnp.linspace(0.0, 1.0, n_z) * inputs.length if chou else jnp.zeros((0,), jnp.result_type(float))
    y, v_disp, y_center, status = models.axial.profile(z, inputs, models.azimuthal, settings, surf)
    out = {"axial": {"V_disp": v_disp, "y_center": y_center}}
    if chou:
        TRACE_COUNTS["chou_lee"] += 1
        y_c, alpha_z = fit_chou_lee(z, y, inputs.length)
        out["chou_lee"] = {"y_c": y_c, "alpha_z": alpha_z}
    return out, status


def _forward(inputs: Inputs, effects: tuple[str, ...], settings: SolverSettings, n_z: int, models: Models) -> dict:
    surf = azimuthal(inputs, settings, models.azimuthal)
    out = {"azimuthal": surf, "status": surf.status}
    if "axial" in effects or "chou_lee" in effects:
        groups, status = _axial_groups(inputs, surf, effects, settings, n_z, models)
        out.update(groups)
        # a lane whose own cross-section solved but an axial section did not reports the section's
        out["status"] = jnp.where(surf.status == STATUS_OK, status, surf.status)
    return out


def _scalar(out: dict, name: str):
    if name in ("y_mid", "y_end"):
        return getattr(out["azimuthal"], name)
    if name == "V_disp":
        return out["axial"]["V_disp"]
    return out["chou_lee"]["alpha_z"]


def sensitivity_outputs(effects: Sequence[str]) -> tuple[str, ...]:
    """Outputs whose sensitivities are reported for these effects."""
    effects = normalise_effects(effects)
    return tuple(
        o
        for o in SENSITIVITY_OUTPUTS
        if o in ("y_mid", "y_end")
        or (o == "V_disp" and "axial" in effects)
        or (o == "alpha_z" and "chou_lee" in effects)
    )


def simulate(
    inputs: Inputs,
    effects: Sequence[str] = EFFECTS,
    sensitivities: Sequence[str] = (),
    settings: SolverSettings = SolverSettings(),
    n_z: int = 101,
    models: Models = Models(),
) -> dict:
    """Run the model on one case (pure; jit/vmap it, or use ``compiled_simulator``).

    Args:
        inputs: physical inputs (SI units).
        effects: which groups to compute, a subset of ``("azimuthal", "axial", "chou_lee")``; the
            others are not traced. ``axial`` needs the azimuthal solve, ``chou_lee`` the axial profile.
        sensitivities: input names (fields or aliases such as ``eta``, ``mu``, ``omega``) to
            differentiate the outputs with respect to, by ``jax.jacfwd``; empty: none are traced.
        settings: numerical settings of the shooting solve.
        n_z: number of axial sample points of the Chou-Lee least-squares fit.
        models: the azimuthal and axial surface models (``jaxdrum.Models``; default Zik's Eq. [3]
            and the paper's Eq. [2]).

    Returns:
        dict with ``Lambda`` (-), ``omega`` (rad/s), ``froude`` (-), ``status`` (int), the
        requested groups: ``azimuthal`` {y_mid, x_mid, y_end, x_end, x_start, y_start (m), fill (-,
        re-evaluated on the returned curve), fill_residual (-, fill minus the requested fill),
        inflection_distance (m), newton_steps, solver_tier (fallback tier that solved the case: 0, 1 or 2), solver_error (m,
        the solve's error estimate)}, ``axial`` {V_disp, y_center (m)}, ``chou_lee`` {y_c (m), alpha_z (1/m)},
        for a model with a flowing layer (``flowing_layer``, ``taberlet``) with ``azimuthal`` also
        ``layer`` {half_chord, h_max (m), h_0 .. h_8 (m), u_0 .. u_8 (m/s): ``layer_group`` at
        ``LAYER_STATIONS``}, and if
        asked ``sensitivities`` {output: {input: d output / d input (SI)}} and ``elasticities``
        {output: {input: d ln output / d ln input (-)}}.
    """
    effects = normalise_effects(effects)
    out = _forward(inputs, effects, settings, n_z, models)
    surf = out["azimuthal"]
    result = {
        "Lambda": models.azimuthal.lumped(inputs),
        "omega": jnp.asarray(inputs.speed),
        "froude": froude(inputs),
        "status": out["status"],
    }
    if "azimuthal" in effects:
        result["azimuthal"] = {
            "y_mid": surf.y_mid,
            "x_mid": surf.x_mid,
            "y_end": surf.y_end,
            "x_end": surf.x_end,
            "x_start": surf.x_start,
            "y_start": surf.y_start,
            "fill": surf.fill,
            "fill_residual": surf.fill_residual,
            "inflection_distance": surf.inflection_distance,
            "newton_steps": surf.newton_steps,
            "solver_tier": surf.fallback,
            "solver_error": surf.error,
        }
        if has_layer(models.azimuthal):  # only for a model with a layer
            result["layer"] = layer_group(inputs, surf, settings, models.azimuthal)
    for group in ("axial", "chou_lee"):
        if group in effects:
            result[group] = out[group]
    if sensitivities:
        sens, status = _sensitivities(inputs, effects, tuple(sensitivities), settings, n_z, models)
        # a lane that solved but whose derivatives are not finite says so (derivative_non_finite)
        result["status"] = jnp.where(result["status"] == STATUS_OK, status, result["status"])
        result.update(sens)
    return result


def _sensitivities(inputs, effects, names, settings, n_z, models) -> dict:
    TRACE_COUNTS["sensitivities"] += 1
    fields = [canonical_input(n) for n in names]
    outputs = sensitivity_outputs(effects)

    def f(values):
        x = inputs.replace(**dict(zip(fields, values)))
        out = _forward(x, effects, settings, n_z, models)
        values = jnp.stack([_scalar(out, o) for o in outputs])
        return values, (values, out["status"])

    x0 = tuple(jnp.asarray(getattr(inputs, f), jnp.float64) for f in fields)
    # the status traced with the derivatives: derivative_non_finite where an ok lane's Jacobian is not
    jac, (y0, status) = jax.jacfwd(f, has_aux=True)(x0)  # jac: tuple over inputs of (n_outputs,)
    usable = status == STATUS_OK  # a lane without derivatives gets NaN, not the solver's zero tangent
    jac = tuple(jnp.where(usable, j, jnp.nan) for j in jac)
    sens = {o: {n: jac[j][i] for j, n in enumerate(names)} for i, o in enumerate(outputs)}
    elas = {o: {n: jac[j][i] * x0[j] / y0[i] for j, n in enumerate(names)} for i, o in enumerate(outputs)}
    return {"sensitivities": sens, "elasticities": elas}, status


@functools.cache
def compiled_simulator(
    effects: tuple[str, ...] = EFFECTS,
    sensitivities: tuple[str, ...] = (),
    settings: SolverSettings = SolverSettings(),
    n_z: int = 101,
    batched: bool = True,
    models: Models = Models(),
):
    """A jit-compiled (and, if ``batched``, vmapped) ``simulate`` for these static options.

    Cached, so each combination is traced once per process. Call it with ``Inputs`` of float64
    arrays (shape (N,) when batched) so that new values never retrace.
    """
    fn = functools.partial(
        simulate, effects=effects, sensitivities=sensitivities, settings=settings, n_z=n_z, models=models
    )
    return jax.jit(jax.vmap(fn) if batched else fn)
