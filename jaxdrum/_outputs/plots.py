"""Figures: the azimuthal surface in the drum (Figure 2 of the paper), the axial profile with
the fitted Chou-Lee curve (Figure 3), and outputs against swept inputs."""

from __future__ import annotations

import functools

import matplotlib

matplotlib.use("Agg")
import jax
import matplotlib.pyplot as plt
import numpy as np

from .._axial import V_disp as _V_disp
from .._axial import axial_profile, chou_lee, fit_chou_lee
from .._azimuthal import AbstractFluxLaw, Zik, surface_curve_at
from .._inputs.params import Inputs
from .._inputs.units import INPUT_UNITS, spelled
from .._solve import SolverSettings


@functools.cache
def _curve_program(tier: int, n_points: int, settings, model, n_k: int):
    """The compiled ``surface_curve_at`` of one tier, from the store of compiled and exported
    programs (``jaxdrum._execution.exported``) where a warm process finds it, so a figure neither
    traces diffrax nor lowers its program."""
    from .._execution.exported import load_or_compile, load_or_export, named

    def curve(a):
        return surface_curve_at(a["d"], a["Lambda"], a["mu"], tier, n_points, settings, model, a["k"])

    scalar = jax.ShapeDtypeStruct((), np.float64)
    spec = {"d": scalar, "Lambda": scalar, "mu": scalar, "k": jax.ShapeDtypeStruct((n_k,), np.float64)}
    key = ("surface_curve_at", tier, n_points, settings, model, n_k)
    return load_or_compile(
        lambda name: jax.jit(named(load_or_export(curve, spec, *key), name)), spec, key, jax.devices()[:1]
    )


def _curve_at(d, lam, mu, tier, n_points, settings, model, k):
    k = np.asarray(k, np.float64).reshape(-1)
    program = _curve_program(int(tier), int(n_points), settings, model, k.shape[0])
    f = lambda v: np.asarray(v, np.float64)  # noqa: E731
    return program({"d": f(d), "Lambda": f(lam), "mu": f(mu), "k": k})


def _solve(inputs, settings, model):
    from .._azimuthal import azimuthal

    s = jax.jit(azimuthal, static_argnames=("settings", "model"))(inputs, settings=settings, model=model)
    return {"x_mid": float(s.x_mid), "y_mid": float(s.y_mid), "solver_tier": int(s.fallback)}


def _points(model, d, inputs, tier, settings, n_points=401):
    """The solved surface (units of R): a flux law re-integrated with only its tier's scheme."""
    if isinstance(model, AbstractFluxLaw):
        lam = model.lumped(inputs)
        return _curve_at(d, lam, inputs.friction, tier, n_points, settings, model, model.extra(inputs))
    return model.curve_at(d, inputs, tier, n_points, settings)


def plot_azimuthal(
    inputs: Inputs, settings: SolverSettings = SolverSettings(), ax=None, label=None, solved=None, model=Zik()
):
    """Draw the drum, the bed and the free surface (cm), marking y_mid (inflection) and y_end (shoulder).

    ``solved``: optionally the case's ``azimuthal`` outputs (x_mid, y_mid in m, solver_tier), as
    ``simulate`` returns them; the curve is then re-integrated from the solved inflection point
    (one short compile) instead of solving the surface again. ``model``: the azimuthal model.
    """
    ax = ax or plt.subplots(figsize=(5.2, 5))[1]
    R = float(inputs.radius)
    if not (
        solved is not None
        and all(k in solved for k in ("x_mid", "y_mid", "solver_tier"))
        and np.isfinite(solved["y_mid"])
    ):
        solved = _solve(inputs, settings, model)
    d = float(np.sign(solved["y_mid"]) * np.hypot(solved["x_mid"], solved["y_mid"]) / R)
    tier = int(solved["solver_tier"]) if settings.fallback is not None else 0
    pts = np.asarray(_points(model, d, inputs, tier, settings)) * R * 100
    phi = np.linspace(0, 2 * np.pi, 400)
    ax.plot(R * 100 * np.cos(phi), R * 100 * np.sin(phi), color="0.3", lw=1.5)
    a0 = np.arctan2(pts[-1, 1], pts[-1, 0]) % (2 * np.pi)
    a1 = np.arctan2(pts[0, 1], pts[0, 0]) % (2 * np.pi)
    arc = np.linspace(a1, a0 + (2 * np.pi if a0 < a1 else 0), 200)
    bed = np.concatenate([pts, np.c_[R * 100 * np.cos(arc[::-1]), R * 100 * np.sin(arc[::-1])]])
    ax.fill(bed[:, 0], bed[:, 1], color="tan", alpha=0.6, label="bed")
    default_label = "free surface, Eq. [3]" if model == Zik() else f"free surface, {model.name} model"
    ax.plot(pts[:, 0], pts[:, 1], color="crimson", lw=2, label=label or default_label)
    i_mid = np.argmin(np.hypot(pts[:, 0], pts[:, 1]))
    ax.plot(*pts[i_mid], "o", color="navy")
    ax.annotate(
        f"$y_{{mid}}$ = {pts[i_mid, 1]:.2f} cm", pts[i_mid], xytext=(8, -14), textcoords="offset points", color="navy"
    )
    ax.plot(*pts[-1], "s", color="darkgreen")
    ax.annotate(
        f"$y_{{end}}$ = {pts[-1, 1]:.2f} cm", pts[-1], xytext=(-70, 10), textcoords="offset points", color="darkgreen"
    )
    ax.axhline(0, color="0.8", lw=0.5)
    ax.axvline(0, color="0.8", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    lam = float(model.lumped(inputs))
    lam_text = f"$\\Lambda$ = {lam:.4g}" if np.isfinite(lam) else "flat chord"
    ax.set_title(f"Azimuthal free surface ({model.name}), {lam_text}, fill {float(inputs.fill):.2f}")
    ax.legend(loc="lower right", fontsize=8)
    return ax


def plot_axial(inputs: Inputs, y_mid: float, y_end: float, ax=None, n_z: int = 101, profile=None, label=None):
    """The axial profile (Eq. [2] from y_mid, y_end in m, or ``profile``: heights (m) at n_z points
    over [0, L] from another axial model) beside the least-squares Eq. [1] (Chou & Lee) fit, with
    V_disp marked (cm)."""
    ax = ax or plt.subplots(figsize=(6, 4))[1]
    R, L = float(inputs.radius), float(inputs.length)
    z = np.linspace(0, L, n_z)
    if profile is None:
        y = np.asarray(axial_profile(z, y_mid, y_end, R, L))
        vd = float(_V_disp(y_mid, y_end, R, L))
    else:
        y = np.asarray(profile, float)
        vd = float(y[0] - y[n_z // 2])
    y_c, a_z = (float(v) for v in fit_chou_lee(z, y, L))
    ax.plot(z * 100, y * 100, color="crimson", lw=2, label=label or "Eq. [2] (this model)")
    zz = z[::5]
    ax.plot(
        zz * 100,
        np.asarray(chou_lee(zz, y_c, a_z, L)) * 100,
        "o",
        mfc="none",
        color="navy",
        label=f"Eq. [1] fit: $y_c$ = {y_c * 100:.2f} cm, $\\alpha_z$ = {a_z:.3g} 1/m",
    )
    ax.annotate(
        "", xy=(L * 100, y[0] * 100), xytext=(L * 100, (y[0] - vd) * 100), arrowprops=dict(arrowstyle="<->", color="k")
    )
    ax.hlines((y[0] - vd) * 100, L * 50, L * 100, colors="0.5", linestyles=":")
    ax.text(L * 100 * 0.95, (y[0] - vd / 2) * 100, f"$V_{{disp}}$ = {vd * 100:.3f} cm", ha="right", va="center")
    ax.set_xlabel("axial position z (cm)")
    ax.set_ylabel("surface height above drum bottom y (cm)")
    ax.set_title("Axial surface profile")
    ax.legend(fontsize=8, loc="upper center")
    return ax


def plot_sweep(results, output: str, ax=None):
    """An output against the first swept input, one line per combination of the others. A case
    whose solve did not succeed is marked by a red x at its input, labelled "not solved
    (status)": at its value where the scene keeps the last iterates, else (its features NaN) at
    the foot of the axes."""
    from .._scene.run import unsolved

    ax = ax or plt.subplots(figsize=(6, 4))[1]
    keys = list(results.varying)
    x = results.varying[keys[0]]
    y = results.outputs[output]
    scale, unit = _unit(output)
    if results.scene.sweep_mode == "grid" and len(keys) > 1:
        shape = results.scene.grid_shape
        xs = x.reshape(shape)
        ys = np.where(unsolved(results.status), np.nan, y).reshape(shape)  # no line through an unsolved case
        others = np.moveaxis(ys, 0, -1).reshape(-1, shape[0])
        ox = np.moveaxis(xs, 0, -1).reshape(-1, shape[0])
        labels = [
            ", ".join(
                f"{k.split('.')[-1]}={results.varying[k].reshape(shape)[(0,) + idx]:g}"
                for k, idx in zip(keys[1:], [idx] * (len(keys) - 1))
            )
            for idx in np.ndindex(*shape[1:])
        ]
        for xi, yi, lab in zip(ox, others, labels):
            ax.plot(xi, yi * scale, "o-", ms=3, label=lab)
        handles = ax.get_lines()[: len(labels)] if len(labels) <= 8 else []
    else:
        order = np.argsort(x)
        yo = np.where(unsolved(results.status[order]), np.nan, y[order])  # no line through an unsolved case
        ax.plot(x[order], yo * scale, "o-", ms=3)
        handles = []
    bad = unsolved(results.status)
    for status in sorted(set(results.status[bad].tolist())):
        sel = results.status == status
        xs, ys = x[sel], y[sel] * scale
        at = np.isfinite(ys)
        style = dict(marker="x", ls="none", color="red", ms=7, mew=1.5)
        mark = None
        if at.any():
            mark = ax.plot(xs[at], ys[at], **style)[0]
        if (~at).any():
            mark = ax.plot(xs[~at], np.full((~at).sum(), 0.03), transform=ax.get_xaxis_transform(), **style)[0]
        mark.set_label(f"not solved ({status})")
        handles.append(mark)
    if handles:
        ax.legend(handles=handles, fontsize=7)
    ax.set_xlabel(_input_label(keys[0]))
    ax.set_ylabel(f"{output} ({unit})")
    return ax


_INPUT_UNITS = {f: spelled(u, "-", "deg") for f, u in INPUT_UNITS.items()}


def _input_label(key: str) -> str:
    name = key.split(".")[-1]
    return f"{key} ({_INPUT_UNITS.get(name, '-')})"


def _unit(output: str) -> tuple[float, str]:
    if (
        output.startswith(("azimuthal.", "axial."))
        and not output.endswith(("fill", "newton_steps", "solver_tier"))
        or output == "chou_lee.y_c"
    ):
        return 100.0, "cm"
    if output == "chou_lee.alpha_z":
        return 1.0, "1/m"
    if output == "omega":
        return 1.0, "rad/s"
    return 1.0, "SI" if output.startswith("sensitivities") else "-"


def scene_figures(results) -> dict[str, plt.Figure]:
    """The figures ``jaxdrum run`` writes, by file name."""
    figs = {}
    scene = results.scene
    if not scene.sweep:
        from .._scene.run import unsolved

        inputs = jax.tree_util.tree_map(lambda a: a[0], scene.inputs())
        fig, ax = plt.subplots(figsize=(5.2, 5))
        status = str(results.status[0])
        if unsolved(results.status)[0] and not scene.keep_unsolved:
            R = float(inputs.radius) * 100
            phi = np.linspace(0, 2 * np.pi, 400)
            ax.plot(R * np.cos(phi), R * np.sin(phi), color="0.3", lw=1.5)
            ax.text(0, 0, f"not solved ({status}):\nno surface drawn", ha="center", va="center", color="red")
            ax.set_aspect("equal")
            ax.set_xlabel("x (cm)")
            ax.set_ylabel("y (cm)")
            ax.set_title(f"Azimuthal free surface ({scene.models.azimuthal.name}): not solved")
            fig.tight_layout()
            figs["azimuthal.png"] = fig
            return figs
        keys = ("x_mid", "y_mid", "solver_tier")
        solved = (
            {k: float(results[f"azimuthal.{k}"][0]) for k in keys}
            if all(f"azimuthal.{k}" in results.outputs for k in keys)
            else None
        )
        plot_azimuthal(inputs, scene.settings, ax, solved=solved, model=scene.models.azimuthal)
        if unsolved(results.status)[0]:
            ax.set_title(f"not solved ({status}): last iterate\n{ax.get_title()}", color="red")
        fig.tight_layout()
        figs["azimuthal.png"] = fig
        if "axial" in scene.effects or "chou_lee" in scene.effects:
            fig, ax = plt.subplots(figsize=(6.4, 4.2))
            plot_axial(
                inputs,
                float(results["azimuthal.y_mid"][0]) if "azimuthal.y_mid" in results.outputs else _ymid(inputs, scene),
                float(results["azimuthal.y_end"][0]) if "azimuthal.y_end" in results.outputs else _yend(inputs, scene),
                ax,
                scene.axial_points,
                **_axial_model_profile(inputs, scene),
            )
            fig.tight_layout()
            figs["axial.png"] = fig
        return figs
    wanted = [
        k for k in ("azimuthal.y_mid", "azimuthal.y_end", "axial.V_disp", "chou_lee.alpha_z") if k in results.outputs
    ]
    fig, axes = plt.subplots(1, len(wanted), figsize=(4.2 * len(wanted), 3.8), squeeze=False)
    for ax, out in zip(axes[0], wanted):
        plot_sweep(results, out, ax)
    fig.suptitle(f"Sweep over {', '.join(results.varying)} ({results.n_cases} cases)")
    fig.tight_layout()
    figs["sweep.png"] = fig
    return figs


def _features(inputs, scene):
    from .._azimuthal import azimuthal

    s = jax.jit(azimuthal, static_argnames=("settings", "model"))(inputs, scene.settings, scene.models.azimuthal)
    return float(s.y_mid), float(s.y_end)


def _axial_model_profile(inputs, scene) -> dict:
    """For an axial model other than Eq. [2]: its heights over [0, L] at the scene's axial points."""
    from .._axial import Parabola
    from .._azimuthal import azimuthal

    models = scene.models
    if isinstance(models.axial, Parabola):
        return {}

    @jax.jit
    def heights(x):
        surf = azimuthal(x, scene.settings, models.azimuthal)
        z = jax.numpy.linspace(0.0, 1.0, scene.axial_points) * x.length
        return models.axial.profile(z, x, models.azimuthal, scene.settings, surf)[0]

    return {"profile": np.asarray(heights(inputs)), "label": f"{models.axial.name} model"}


def _ymid(inputs, scene):
    return _features(inputs, scene)[0]


def _yend(inputs, scene):
    return _features(inputs, scene)[1]
