"""Figures of an extracted free surface: each profile over the particle density (azimuthal.png,
axial.png) and, for a long drum, the cross-section features along z (axial_features.png)."""

from __future__ import annotations

import numpy as np

from .free_surface import FreeSurface


def surface_figures(s: FreeSurface) -> dict:
    """``{"azimuthal.png": Figure, "axial.png": Figure}``: each profile over the density (cm)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cm = 100.0
    figs = {}
    fig, ax = plt.subplots(figsize=(6, 5.4))
    ext = [s.field_x[0] * cm, s.field_x[-1] * cm, s.field_y[0] * cm, s.field_y[-1] * cm]
    label = {"tracer": "occupancy (normalised)", "image": "grey level"}.get(s.kind, "solids fraction")
    fld = s.field / s.bulk if s.kind == "tracer" else s.field
    im = ax.imshow(
        fld,
        origin="lower",
        extent=ext,
        cmap="gray" if s.kind == "image" else "Greys",  # row i at field_y[i]
        interpolation="nearest",
        vmin=0,
    )
    fig.colorbar(im, ax=ax, label=label, shrink=0.8)
    phi = np.linspace(0, 2 * np.pi, 400)
    ax.plot(s.radius * cm * np.cos(phi), s.radius * cm * np.sin(phi), color="0.4", lw=1)
    ax.plot(s.x * cm, s.y * cm, color="crimson", lw=1.5, label="free surface (half bulk)")
    if np.any(s.sigma > 0):
        ax.fill_between(s.x * cm, (s.y - 2 * s.sigma) * cm, (s.y + 2 * s.sigma) * cm, color="crimson", alpha=0.25, lw=0)
    ax.plot(s.x_mid * cm, s.y_mid * cm, "o", color="navy", label=f"inflection, y_mid = {s.y_mid * cm:.2f} cm")
    ax.plot(s.x_end * cm, s.y_end * cm, "s", color="darkgreen", label=f"shoulder, y_end = {s.y_end * cm:.2f} cm")
    ax.plot(
        s.x_start * cm,
        s.y_start * cm,
        "^",
        color="darkorange",
        label=f"toe ({s.x_start * cm:.2f}, {s.y_start * cm:.2f}) cm",
    )
    th = np.radians(s.repose_angle)
    ell = 0.35 * s.radius
    ax.plot(
        [(s.x_mid - ell * np.cos(th)) * cm, (s.x_mid + ell * np.cos(th)) * cm],
        [(s.y_mid - ell * np.sin(th)) * cm, (s.y_mid + ell * np.sin(th)) * cm],
        "--",
        color="navy",
        lw=1,
        label=f"dynamic angle of repose {s.repose_angle:.1f} deg",
    )
    ax.set_xlim(-1.05 * s.radius * cm, 1.05 * s.radius * cm)
    ax.set_ylim(-1.05 * s.radius * cm, 1.05 * s.radius * cm)
    ax.set_aspect("equal")
    ax.set_xlabel("x (cm)")
    ax.set_ylabel("y (cm)")
    ax.set_title(
        f"Azimuthal free surface, fill {s.fill:.3f}{' (mirrored)' if s.mirrored else ''}\n{s.n_frames} {s.unit}, {s.origin}",
        fontsize=9,
    )
    ax.legend(loc="upper left", fontsize=7)
    fig.tight_layout()
    figs["azimuthal.png"] = fig
    if s.z is not None:
        fig, ax = plt.subplots(figsize=(7, 4))
        ext = [0, s.length * cm, (s.axial_y[0] + s.radius) * cm, (s.axial_y[-1] + s.radius) * cm]
        im = ax.imshow(
            s.axial_field, origin="lower", extent=ext, cmap="Greys", aspect="auto", interpolation="nearest", vmin=0
        )
        fig.colorbar(
            im,
            ax=ax,
            label=f"{'occupancy' if s.kind == 'tracer' else 'particle density'} within 2 d of x_mid (normalised)",
            shrink=0.85,
        )
        ax.errorbar(
            s.z * cm,
            s.y_axial * cm,
            yerr=2 * s.sigma_axial * cm,
            fmt="o-",
            color="crimson",
            ms=3,
            label="surface height at x = x_mid (+-2 sigma)",
        )
        ax.axhline(
            (s.y_mid + s.radius) * cm,
            color="navy",
            ls=":",
            lw=1,
            label=f"y_mid + R = {(s.y_mid + s.radius) * cm:.2f} cm (azimuthal)",
        )
        lo, hi = np.nanmin(s.y_axial), np.nanmax(s.y_axial)
        pad = max(0.15 * s.radius, 3 * (hi - lo))
        ax.set_ylim((lo - pad) * cm, (hi + pad) * cm)
        ax.set_xlim(0, s.length * cm)
        ax.set_xlabel("z, from the end wall (cm)")
        ax.set_ylabel("height above the drum bottom (cm)")
        ax.set_title(f"Axial profile at x = {s.x_mid * cm:.2f} cm over the particle density near it", fontsize=9)
        ax.legend(fontsize=7, loc="upper center")
        fig.tight_layout()
        figs["axial.png"] = fig
    af = s.axial_features
    if af is not None:
        fig, axs = plt.subplots(3, 1, figsize=(7, 8), sharex=True, gridspec_kw={"height_ratios": [1.3, 1, 1]})
        if af.top_height is not None:
            ext = [0, s.length * cm, -s.radius * cm, s.radius * cm]
            im = axs[0].imshow(af.top_height.T * cm, origin="lower", extent=ext, aspect="auto", cmap="viridis")
            fig.colorbar(im, ax=axs[0], label="bed top above the drum bottom (cm)", shrink=0.9)
        axs[0].set_ylabel("x (cm)")
        axs[0].set_title("The bed seen from above (highest sphere top per cell of d, mean over frames)", fontsize=9)
        for k, lab, c in (("y_mid", "y_mid (inflection)", "navy"), ("y_end", "y_end (shoulder)", "darkgreen")):
            axs[1].errorbar(
                af.z * cm, af.values[k] * cm, yerr=2 * af.sigmas[k] * cm, fmt="o-", ms=3, color=c, label=lab
            )
        axs[1].set_ylabel("height above the axis (cm)")
        axs[1].legend(fontsize=7)
        axs[2].errorbar(af.z * cm, af.values["angle"], yerr=2 * af.sigmas["angle"], fmt="o-", ms=3, color="crimson")
        axs[2].set_ylabel("local dynamic angle (deg)")
        axs[2].set_xlabel("z, from the end wall (cm)")
        axs[2].set_xlim(0, s.length * cm)
        axs[1].set_title(f"Cross-section features per slab of {af.slab_width * cm:.2g} cm (+-2 sigma)", fontsize=9)
        fig.tight_layout()
        figs["axial_features.png"] = fig
    return figs
