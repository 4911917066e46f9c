"""Figures of a fit: per experiment, the measured points, the fitted Eq. [2] and the Chou & Lee
Eq. [1] parabola fitted to the same points, with the residuals below (cm)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import jaxdrum


def plot_experiment(result, i: int, fig=None):
    """Figure of experiment i (0-based) of a ``FitResult``: profile (top), residuals (bottom)."""
    cal = result.calibration
    e = cal.experiments[i]
    x = result.inputs(i)
    R, L = float(x.radius), float(x.length)
    fig = fig or plt.figure(figsize=(6.4, 5.2))
    ax, axr = fig.subplots(2, 1, sharex=True, gridspec_kw={"height_ratios": [3, 1]})
    z, y, s = e.profile.z, e.profile.y, e.profile.sigma
    zz = np.linspace(0.0, L, 201)
    y2 = np.asarray(jaxdrum.axial_profile(zz, result.y_mid[i], result.y_end[i], R, L))
    w = None if s is None else 1.0 / s**2
    y_c, a_z = (float(v) for v in jaxdrum.fit_chou_lee(z, y, L, w))
    y1 = np.asarray(jaxdrum.chou_lee(zz, y_c, a_z, L))
    if s is None:
        ax.plot(z * 100, y * 100, "o", ms=3.5, color="0.25", label="measured")
    else:
        ax.errorbar(z * 100, y * 100, yerr=s * 100, fmt="o", ms=3.5, color="0.25", ecolor="0.6", label="measured (±sigma)")
    ax.plot(zz * 100, y2 * 100, color="crimson", lw=2, label=f"fitted Eq. [2], $\\Lambda$ = {result.Lambda[i]:.4g}")
    ax.plot(zz * 100, y1 * 100, "--", color="navy", lw=1.5, label=f"Chou-Lee Eq. [1] fit: $\\alpha_z$ = {a_z:.3g} 1/m")
    ax.set_ylabel("surface height y (cm)\nabove the drum bottom")
    speed = (f"{e.critical_speed_fraction:.0%} of critical" if e.critical_speed_fraction is not None else f"omega = {float(x.speed):.3g} rad/s")
    ax.set_title(f"{e.name}: {speed}, fill {float(x.fill):.2f}", fontsize=10)
    ax.legend(fontsize=8, loc="upper center")
    res = np.asarray(jaxdrum.axial_profile(z, result.y_mid[i], result.y_end[i], R, L)) - y
    axr.axhline(0, color="crimson", lw=1)
    axr.plot(z * 100, res * 1000, "o", ms=3, color="0.25")
    axr.set_xlabel("axial position z (cm)")
    axr.set_ylabel("model - data\n(mm)")
    fig.tight_layout()
    return fig


def fit_figures(result) -> dict[str, "plt.Figure"]:
    """One figure per experiment, by file name (``<experiment name>.png``)."""
    return {f"{e.name}.png": plot_experiment(result, i) for i, e in enumerate(result.calibration.experiments)}
