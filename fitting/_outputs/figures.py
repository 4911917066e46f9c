"""Figures of a fit: per experiment, the measured axial points, the fitted Eq. [2] and the Chou &
Lee Eq. [1] parabola fitted to the same points, with the residuals below; and for a cross-section,
its points over the fitted free surface in the drum, with their signed distances below."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxdrum

from .._forward.predict import axial_profile_fn, curve_at


def _title(result, i: int) -> str:
    e = result.calibration.experiments[i]
    x = result.inputs(i)
    speed = (
        f"{e.critical_speed_fraction:.0%} of critical"
        if e.critical_speed_fraction is not None
        else f"omega = {float(x.speed):.3g} rad/s"
    )
    return f"{e.name}: {speed}, fill {float(x.fill):.2f}"


def plot_experiment(result, i: int, fig=None):
    """Figure of experiment i (0-based) of a ``FitResult``: for each of its profiles (axial,
    cross-section, side by side) the data over the fit (top) and the residuals (bottom)."""
    e = result.calibration.experiments[i]
    kinds = [
        k
        for k, p in (("axial", e.profile), ("azimuthal", e.azimuthal), ("layer", getattr(e, "layer", None)))
        if p is not None
    ]
    fig = fig or plt.figure(figsize=(6.4 * len(kinds), 5.2))
    axes = fig.subplots(2, len(kinds), squeeze=False, gridspec_kw={"height_ratios": [3, 1]})
    plot = {"axial": _plot_axial, "azimuthal": _plot_azimuthal, "layer": _plot_layer}
    for c, kind in enumerate(kinds):
        plot[kind](result, i, axes[0, c], axes[1, c])
    fig.tight_layout()
    return fig


def _plot_layer(result, i: int, ax, axr):
    """Layer profile: each fitted field against the along-chord position (cm), data with sigma and
    the fitted model (data + residual) at the stations; residuals over sigma below."""
    e = result.calibration.experiments[i]
    lay = e.layer
    res = result.layer_residuals[i]
    for j, f in enumerate(lay.fields):
        xi, v, sg = lay.of(f)
        scale, unit = (100.0, "cm") if f == "h" else (1.0, "m/s")
        mk = "os^"[j % 3]
        ax.errorbar(xi * 100, v * scale, yerr=sg * scale, fmt=mk, ms=3, lw=0.6, label=f"{f} ({unit}), data")
        ax.plot(xi * 100, (v + res[f]) * scale, "-", lw=1.4, label=f"{f}, model")
        axr.plot(xi * 100, res[f] / sg, mk, ms=3, label=f)
    axr.axhline(0.0, color="0.5", lw=0.8)
    ax.set_title(_title(result, i) + " (layer)", fontsize=9)
    ax.legend(fontsize=7)
    axr.set_xlabel("position along the chord xi (cm)")
    axr.set_ylabel("(model - data) / sigma")


def _plot_azimuthal(result, i: int, ax, axr):
    """Cross-section: drum, measured points, fitted surface (cm); signed distances (mm)."""
    e = result.calibration.experiments[i]
    x = result.inputs(i)
    R = float(x.radius)
    p = e.azimuthal
    model = result.calibration.models.azimuthal
    curve = R * np.asarray(
        curve_at(model, 201, result.calibration.settings)(result.inflection_distance[i], x, int(result.tier[i]))
    )
    th = np.linspace(0.0, 2.0 * np.pi, 361)
    ax.plot(R * np.cos(th) * 100, R * np.sin(th) * 100, color="0.5", lw=1, label="drum shell")
    if p.sigma is None:
        ax.plot(p.x * 100, p.y * 100, "o", ms=3, color="0.25", label="measured cross-section")
    else:
        ax.errorbar(
            p.x * 100,
            p.y * 100,
            yerr=p.sigma * 100,
            fmt="o",
            ms=3,
            color="0.25",
            ecolor="0.6",
            label="measured cross-section (±sigma)",
        )
    ax.plot(
        curve[:, 0] * 100,
        curve[:, 1] * 100,
        color="crimson",
        lw=2,
        label=rf"fitted surface ({model.name}), $\Lambda$ = {result.Lambda[i]:.4g}",
    )
    mid = curve[len(curve) // 2]  # the samples run toe -> inflection point -> shoulder
    ax.plot([mid[0] * 100], [mid[1] * 100], "D", color="crimson", ms=5, label="inflection point")
    ax.set_aspect("equal")
    ax.set_xlabel("horizontal position x (cm), from the drum axis")
    ax.set_ylabel("height y (cm) above the drum axis")
    ax.set_title(_title(result, i) + " (cross-section)", fontsize=10)
    ax.legend(fontsize=7, loc="upper left")
    axr.axhline(0, color="crimson", lw=1)
    axr.plot(p.x * 100, result.azimuthal_residuals[i] * 1000, "o", ms=3, color="0.25")
    axr.set_xlabel("horizontal position x (cm)")
    axr.set_ylabel("distance above\nthe fit (mm)")


def _fitted_profile(result, i: int, z) -> np.ndarray:
    """The fitted axial model's heights (m above the drum bottom) of experiment i at z (m)."""
    cal = result.calibration
    x = result.inputs(i)
    if cal.models.axial == jaxdrum.Models().axial:
        return np.asarray(jaxdrum.axial_profile(z, result.y_mid[i], result.y_end[i], float(x.radius), float(x.length)))
    return np.asarray(axial_profile_fn(cal.models, cal.settings)(x, np.asarray(z, float)))


def _plot_axial(result, i: int, ax, axr):
    cal = result.calibration
    e = cal.experiments[i]
    x = result.inputs(i)
    L = float(x.length)
    axr.sharex(ax)
    z, y, s = e.profile.z, e.profile.y, e.profile.sigma
    zz = np.linspace(0.0, L, 201)
    y2 = _fitted_profile(result, i, zz)
    w = None if s is None else 1.0 / s**2
    y_c, a_z = (float(v) for v in jaxdrum.fit_chou_lee(z, y, L, w))
    y1 = np.asarray(jaxdrum.chou_lee(zz, y_c, a_z, L))
    if s is None:
        ax.plot(z * 100, y * 100, "o", ms=3.5, color="0.25", label="measured")
    else:
        ax.errorbar(
            z * 100, y * 100, yerr=s * 100, fmt="o", ms=3.5, color="0.25", ecolor="0.6", label="measured (±sigma)"
        )
    what = (
        "Eq. [2]"
        if cal.models.axial == jaxdrum.Models().axial
        else f"{cal.models.azimuthal.name} + {cal.models.axial.name}"
    )
    ax.plot(zz * 100, y2 * 100, color="crimson", lw=2, label=f"fitted {what}, $\\Lambda$ = {result.Lambda[i]:.4g}")
    ax.plot(zz * 100, y1 * 100, "--", color="navy", lw=1.5, label=f"Chou-Lee Eq. [1] fit: $\\alpha_z$ = {a_z:.3g} 1/m")
    ax.set_ylabel("surface height y (cm)\nabove the drum bottom")
    ax.set_title(_title(result, i), fontsize=10)
    ax.legend(fontsize=8, loc="upper center")
    res = _fitted_profile(result, i, z) - y
    axr.axhline(0, color="crimson", lw=1)
    axr.plot(z * 100, res * 1000, "o", ms=3, color="0.25")
    axr.set_xlabel("axial position z (cm)")
    axr.set_ylabel("model - data\n(mm)")


def fit_figures(result) -> dict[str, plt.Figure]:
    """One figure per experiment, by file name (``<experiment name>.png``)."""
    return {f"{e.name}.png": plot_experiment(result, i) for i, e in enumerate(result.calibration.experiments)}
