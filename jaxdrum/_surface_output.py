"""Writing an extracted free surface: azimuthal_profile.csv, axial_profile.csv, surface.json and
figures of each profile over the particle density, whole or not at all."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from ._extract import FreeSurface
from ._output import atomic_output_dir, save_figures

METHOD = (
    "solids-fraction (tracer: occupancy; photo: grey-level) field on a grid, surface where it crosses "
    "half its bulk value (photo: the Otsu threshold); see README 'Free surfaces from particle data'"
)


def _provenance(s: FreeSurface) -> list[str]:
    spread = (
        (
            "standard error of the mean of the per-"
            + s.unit[:-1]
            + " offsets (n = "
            + str(s.n_used)
            + ") with the grid "
            "resolution floor in quadrature"
        )
        if s.unit != "photo"
        else "pixel size / sqrt(12) (one photo: no spread)"
    )
    return [
        f"source: {s.source}",
        f"data: {s.origin}; kind {s.kind}; {s.n_frames} {s.unit} averaged",
        f"method: {METHOD}",
        f"mirrored: {'yes (x -> -x: the drum turned clockwise seen from +z)' if s.mirrored else 'no (drum turning counter-clockwise seen from +z)'}",
        f"drum: R = {s.radius!r} m, L = {s.length!r} m, particle diameter {s.particle_diameter!r} m",
        f"sigma: {spread}",
        "units: metres",
    ]


def _write_csv(path: Path, header: list[str], cols, comments: list[str]) -> None:
    with open(path, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(header) + "\n")
        for row in zip(*cols):
            fh.write(",".join(repr(float(v)) for v in row) + "\n")


def surface_dict(s: FreeSurface) -> dict:
    """The content of surface.json."""

    def feat(name, unit):
        out = {"value": float(getattr(s, name)), "unit": unit}
        sg = s.sigmas.get(name)
        if sg is not None and sg > 0:
            out["sigma"] = float(sg)
        return out

    out = {
        "source": s.source,
        "kind": s.kind,
        "origin": s.origin,
        "method": METHOD,
        "mirrored": s.mirrored,
        "rotation": "clockwise seen from +z (mirrored x -> -x)" if s.mirrored else "counter-clockwise seen from +z",
        "units": {"length": "m", "angle": "degrees", "fill": "dimensionless"},
        "drum": {"radius": s.radius, "length": s.length, "particle_diameter": s.particle_diameter},
        ("n_blocks" if s.unit == "time blocks" else "n_frames"): s.n_frames,
        "n_used_for_sigma": s.n_used,
        "inflection": {"x_mid": feat("x_mid", "m"), "y_mid": feat("y_mid", "m")},
        "shoulder": {"x_end": feat("x_end", "m"), "y_end": feat("y_end", "m")},
        "toe": {"x_start": feat("x_start", "m"), "y_start": feat("y_start", "m")},
        "repose_angle": dict(
            feat("repose_angle", "degrees"),
            definition="slope of a total-least-squares line through the middle third of the profile (by arc length)",
        ),
        "repose_angle_inflection": dict(
            feat("repose_angle_inflection", "degrees"),
            definition="local slope at the inflection point (line over +-10 % of the arc length)",
        ),
        "fill": dict(
            feat("fill", "dimensionless"), definition="area of the cross-section below the surface / (pi R^2)"
        ),
        "bulk_value": s.bulk,
        "level": s.level,
        "settings": s.settings,
        "files": {
            "azimuthal_profile": "azimuthal_profile.csv",
            **({"axial_profile": "axial_profile.csv"} if s.z is not None else {}),
        },
    }
    if s.kind != "tracer" and s.kind != "image":
        out["bulk_solids_fraction"] = s.bulk
    return out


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
    return figs


def write_free_surface(surface: FreeSurface, out_dir: str | os.PathLike, figures: bool = True) -> list[Path]:
    """Write azimuthal_profile.csv (x,y,sigma), axial_profile.csv (z,y,sigma; not for a photo),
    surface.json and (optionally) azimuthal.png / axial.png into ``out_dir``, whole or not at all.
    Returns the paths written."""
    with atomic_output_dir(out_dir) as tmp:
        names = write_free_surface_files(surface, tmp, figures, relative_to=out_dir)
    return [Path(out_dir) / n for n in names]


def write_free_surface_files(
    surface: FreeSurface,
    directory: str | os.PathLike,
    figures: bool = True,
    relative_to: str | os.PathLike | None = None,
) -> list[str]:
    """The files of ``write_free_surface`` written straight into an existing ``directory`` (for a
    caller that stages a larger output itself, as ``jaxdrum dem`` does); the data file is recorded
    relative to ``relative_to`` (default: ``directory``). Returns the file names written."""
    s = surface
    tmp = Path(directory)
    if s.source and os.path.isabs(s.source):  # record the data file relative to the outputs: no machine paths
        s = dataclasses.replace(s, source=os.path.relpath(s.source, os.path.abspath(relative_to or directory)))
    prov = _provenance(s)
    _write_csv(
        tmp / "azimuthal_profile.csv",
        ["x", "y", "sigma"],
        (s.x, s.y, s.sigma),
        [
            "azimuthal (cross-section) free surface from toe to shoulder; x horizontal, y up, origin on the drum axis, "
            "bed rising to the right; sigma normal to the curve",
            *prov,
            f"central part: {s.settings.get('central_z_m', 'n/a')} m of z"
            if "central_z_m" in s.settings
            else "photo through the end wall",
        ],
    )
    names = ["azimuthal_profile.csv"]
    if s.z is not None:
        _write_csv(
            tmp / "axial_profile.csv",
            ["z", "y", "sigma"],
            (s.z, s.y_axial, s.sigma_axial),
            [
                f"axial free-surface profile: y = surface height above the drum bottom (y_axis + R) at x = x_mid = {s.x_mid!r} m, "
                f"z from the end wall (0 <= z <= L), slabs of {s.settings['slab_width_m']:.4g} m",
                *prov,
            ],
        )
        names.append("axial_profile.csv")
    with open(tmp / "surface.json", "w") as fh:
        json.dump(surface_dict(s), fh, indent=2)
    names.append("surface.json")
    if figures:
        figs = surface_figures(s)
        save_figures(figs, tmp)
        names += list(figs)
    return sorted(names)
