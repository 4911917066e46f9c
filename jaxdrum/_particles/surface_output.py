"""Writing an extracted free surface: azimuthal_profile.csv, axial_profile.csv, surface.json and
figures of each profile over the particle density, whole or not at all; for a long drum also
axial_features.csv (the cross-section features per axial slab) and axial_features.png."""

from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np

from .._outputs.results import atomic_output_dir, save_figures
from .free_surface import FreeSurface
from .surface_figures import surface_figures
from .uncertainty import GRID_FACTOR, LEVEL_BAND, RHO_MAX

METHOD = (
    "solids-fraction (tracer: occupancy; photo: grey-level) field on a grid, surface where it crosses "
    "half its bulk value (photo: the Otsu threshold); see README 'Free surfaces from particle data'"
)


AXIAL_FEATURES_CSV = "axial_features.csv"
#: the flowing layer along the surface (``extract_flowing_layer``), written when the dump has velocities
LAYER_PROFILE_CSV = "layer_profile.csv"
#: its columns: along-chord position, surface point, then each quantity with its total sigma (SI)
LAYER_COLUMNS = (
    "xi",
    "x",
    "y",
    "h",
    "sigma_h",
    "u_surface",
    "sigma_u_surface",
    "u_mean",
    "sigma_u_mean",
)

#: the columns of the profile CSVs after the coordinates; fits use ``sigma`` (the total)
SIGMA_COLUMNS = ("sigma", "sigma_stat", "sigma_level", "sigma_grid")


def _sigma_lines(s: FreeSurface, parts: dict | None) -> list[str]:
    """Comment lines saying what the sigma columns are, and the profile's n_eff."""
    if parts is None:
        return []
    stat = (
        f"standard error of the mean of the per-{s.unit[:-1]} offsets (n = {s.n_used})"
        if s.unit != "photo"
        else "0 (one photo: no spread)"
    )
    return [
        "sigma: total, the one fits use: sqrt(n / n_eff) * sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2)",
        f"sigma_stat: {stat}",
        f"sigma_level: half the spread of the surfaces at {LEVEL_BAND[0]:g} and {LEVEL_BAND[1]:g} of the bulk value "
        "(photo: of the way from air to bed grey level) about the one at the level",
        f"sigma_grid: {parts['grid_term']}"
        + (
            f" ({GRID_FACTOR:g} x the cell size; running RMS of the offset)"
            if "re-extracted" in parts["grid_term"]
            else ""
        ),
        f"n_eff: {parts['n_eff']:.4g} of n = {parts['n_points']} measured points (lag-1 autocorrelation rho = "
        f"{parts['rho_lag1']:.3g} of the {s.unit[:-1] if s.unit != 'photo' else 'frame'} fluctuations along the profile; "
        f"n_eff = n (1 - rho) / (1 + rho), rho clipped to [0, {RHO_MAX:g}]; sigma inflated by sqrt(n / n_eff) = {parts['inflation']:.4g})",
    ]


def _uncertainty(parts: dict | None) -> dict | None:
    """The scalar part of a profile's sigma terms, for surface.json."""
    if parts is None:
        return None
    out = {k: parts[k] for k in ("rho_lag1", "n_points", "n_eff", "inflation", "grid_term")}
    out["rho_lag1"] = None if not np.isfinite(out["rho_lag1"]) else out["rho_lag1"]
    out["sigma_columns"] = "sigma = sqrt(n / n_eff) * sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2); fits use sigma"
    for k in SIGMA_COLUMNS[1:]:
        out[f"median_{k}_m"] = float(np.median(parts[k]))
    return out


def _provenance(s: FreeSurface) -> list[str]:
    return [
        f"source: {s.source}",
        f"data: {s.origin}; kind {s.kind}; {s.n_frames} {s.unit} averaged",
        f"method: {METHOD}",
        f"mirrored: {'yes (x -> -x: the drum turned clockwise seen from +z)' if s.mirrored else 'no (drum turning counter-clockwise seen from +z)'}",
        f"drum: R = {s.radius!r} m, L = {s.length!r} m, particle diameter {s.particle_diameter!r} m",
        "units: metres",
    ]


def _write_csv(path: Path, header: list[str], cols, comments: list[str]) -> None:
    with open(path, "w") as fh:
        for c in comments:
            fh.write(f"# {c}\n")
        fh.write(",".join(header) + "\n")
        for row in zip(*cols):
            fh.write(",".join(str(int(v)) if isinstance(v, (bool, np.bool_)) else repr(float(v)) for v in row) + "\n")


def _columns(a, y, sigma, parts, names):
    """(columns, header) of a profile: the coordinates, the total sigma and its terms."""
    cols, header = [a, y, sigma], [*names, "sigma"]
    if parts is not None:
        cols += [parts[k] for k in SIGMA_COLUMNS[1:]]
        header += list(SIGMA_COLUMNS[1:])
    return cols, header


def surface_dict(s: FreeSurface) -> dict:
    """The content of surface.json."""

    def feat(name, unit):
        out = {"value": float(getattr(s, name)), "unit": unit}
        sg = s.sigmas.get(name)
        if sg is not None and sg > 0:
            out["sigma"] = float(sg)
            parts = s.feature_sigma_parts.get(name)
            if parts is not None:
                out.update(zip(("sigma_stat", "sigma_level", "sigma_grid"), (float(v) for v in parts)))
        return out

    out = {
        "source": s.source,
        "kind": s.kind,
        "origin": s.origin,
        "method": METHOD,
        "mirrored": s.mirrored,
        "plane": s.plane,
        "plane_meaning": (
            "end_wall: the surface seen at the end wall (a photo through the end window), steeper than mid-drum"
            if s.plane == "end_wall"
            else "mid: the time-averaged surface of the central part of the length"
        ),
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
        "azimuthal_uncertainty": _uncertainty(s.sigma_parts),
        **({"axial_uncertainty": _uncertainty(s.sigma_parts_axial)} if s.sigma_parts_axial is not None else {}),
        "n_continued_points": int(np.sum(s.continued)) if s.continued is not None else 0,
        "bulk_value": s.bulk,
        "level": s.level,
        "settings": s.settings,
        "files": {
            "azimuthal_profile": "azimuthal_profile.csv",
            **({"axial_profile": "axial_profile.csv"} if s.z is not None else {}),
            **({"axial_features": AXIAL_FEATURES_CSV} if s.axial_features is not None else {}),
        },
    }
    af = s.axial_features
    if af is not None:
        out["axial_features"] = {
            "file": AXIAL_FEATURES_CSV,
            "features": {"y_mid": "m", "y_end": "m", "angle": "degrees"},
            "slab_width_m": af.slab_width,
            "n_slabs": af.n_slabs,
            "slabs_without_surface": af.slabs_without_surface,
            "sigma": "sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2), not inflated: frames' standard error, "
            "half the spread at 35 %/65 % of the bulk value, cell floor h/sqrt(12) (0 for the angle)",
        }
    if s.kind != "tracer" and s.kind != "image":
        out["bulk_solids_fraction"] = s.bulk
    return out


def layer_dict(layer) -> dict:
    """The ``flowing_layer`` entry of surface.json: the file, its columns, the definitions of h and
    the velocities, the method's settings and the sigmas' correlation terms."""

    def part(k):
        p = layer.sigma_parts[k]
        rho = p["rho_lag1"]
        return {
            "rho_lag1": float(rho) if np.isfinite(rho) else None,
            "n_points": int(p["n_points"]),
            "n_eff": float(p["n_eff"]),
            "inflation": float(p["inflation"]),
        }

    ok = np.isfinite(layer.h)
    return {
        "file": LAYER_PROFILE_CSV,
        "columns": {
            "xi": "m",
            "x": "m",
            "y": "m",
            "h": "m",
            "sigma_h": "m",
            "u_surface": "m/s",
            "sigma_u_surface": "m/s",
            "u_mean": "m/s",
            "sigma_u_mean": "m/s",
        },
        "definition": dict(layer.definition),
        "xi": "position of the station along the chord joining the surface's ends (toe to shoulder), from the "
        "chord's midpoint, positive towards the shoulder (m)",
        "n_stations": int(len(layer.h)),
        "n_stations_with_h": int(np.sum(ok)),
        "n_frames": int(layer.n_frames),
        "median_h_m": float(np.median(layer.h[ok])) if ok.any() else None,
        "settings": dict(layer.settings),
        "uncertainty": {k: part(k) for k in ("h", "u_surface", "u_mean")},
        "sigma": "sqrt((1 + rho) / (1 - rho)) sqrt(sigma_stat^2 + sigma_bin^2): frames' standard error and the "
        "bin-size systematic (bins 1.5 x larger; for h in quadrature with depth_bin / sqrt(12)), inflated for the "
        "lag-1 autocorrelation rho between stations",
    }


def _write_layer(layer, directory: Path, prov: list[str]) -> None:
    cols = [np.asarray(getattr(layer, k), float) for k in LAYER_COLUMNS]
    d = layer.definition
    st = layer.settings
    _write_csv(
        directory / LAYER_PROFILE_CSV,
        list(LAYER_COLUMNS),
        cols,
        [
            "flowing layer along the free surface, stations toe to shoulder (jaxdrum.extract_flowing_layer)",
            f"h: layer thickness (m): {d['h']}",
            f"u_surface: (m/s) {d['u_surface']}",
            f"u_mean: depth-averaged velocity (m/s): {d['u_mean']}",
            "xi: along-chord position of the station (m) from the midpoint of the chord joining the surface's ends, "
            "positive towards the shoulder; x, y: the station's surface point (m, origin on the drum axis)",
            "sigma_<q>: total standard deviation of q: sqrt((1 + rho) / (1 - rho)) sqrt(sigma_stat^2 + sigma_bin^2) "
            "(frames' standard error, bin-size systematic; rho the lag-1 autocorrelation between stations)",
            f"stations {st['station_width_m']:.4g} m wide, depth bins {st['depth_bin_m']:.4g} m, central z "
            f"{st['central_z_m'][0]:.4g}..{st['central_z_m'][1]:.4g} m, {layer.n_frames} frames; nan: not measured there",
            *prov,
            'jaxdrum fit: [[experiment]] layer_profile = this file, fields = ["h"] (default) or ["h", "u_surface"]',
        ],
    )


def write_free_surface(
    surface: FreeSurface, out_dir: str | os.PathLike, figures: bool = True, layer=None
) -> list[Path]:
    """Write azimuthal_profile.csv (x,y,sigma), axial_profile.csv (z,y,sigma; not for a photo),
    surface.json and (optionally) azimuthal.png / axial.png into ``out_dir``, whole or not at all
    (for a long drum also axial_features.csv and axial_features.png; with ``layer``, layer_profile.csv).

    Args:
        surface: from ``extract_free_surface``.
        out_dir: the output directory (replaced whole at the end).
        figures: write the figures too.
        layer: the flowing layer (``extract_flowing_layer`` of a dump with velocities), or None.

    Returns:
        The paths written.
    """
    with atomic_output_dir(out_dir) as tmp:
        names = write_free_surface_files(surface, tmp, figures, relative_to=out_dir, layer=layer)
    return [Path(out_dir) / n for n in names]


def write_free_surface_files(
    surface: FreeSurface,
    directory: str | os.PathLike,
    figures: bool = True,
    relative_to: str | os.PathLike | None = None,
    layer=None,
) -> list[str]:
    """The files of ``write_free_surface`` written straight into an existing ``directory`` (for a
    caller that stages a larger output itself, as ``jaxdrum dem`` does); the data file is recorded
    relative to ``relative_to`` (default: ``directory``); ``layer`` (a ``FlowingLayerProfile`` or
    None) adds layer_profile.csv. Returns the file names written."""
    s = surface
    tmp = Path(directory)
    if s.source and os.path.isabs(s.source):  # record the data file relative to the outputs: no machine paths
        s = dataclasses.replace(s, source=os.path.relpath(s.source, os.path.abspath(relative_to or directory)))
    prov = _provenance(s)
    cols, names_a = _columns(s.x, s.y, s.sigma, s.sigma_parts, ("x", "y"))
    if s.continued is not None:
        cols.append(np.asarray(s.continued, bool))
        names_a.append("continued")
    _write_csv(
        tmp / "azimuthal_profile.csv",
        names_a,
        cols,
        [
            "azimuthal (cross-section) free surface from toe to shoulder; x horizontal, y up, origin on the drum axis, "
            "bed rising to the right; sigma normal to the curve",
            f"plane: {s.plane}",
            *prov,
            f"central part: {s.settings.get('central_z_m', 'n/a')} m of z"
            if "central_z_m" in s.settings
            else "photo through the end wall: the surface at the wall (plane end_wall), steeper than mid-drum",
            *_sigma_lines(s, s.sigma_parts),
            "continued: 1 for the points continued to the shell (extrapolated past the wall margin, not measured); "
            "jaxdrum fit leaves them out unless the experiment says include_continued = true",
        ],
    )
    names = ["azimuthal_profile.csv"]
    if s.z is not None:
        _write_csv(
            tmp / "axial_profile.csv",
            *_columns(s.z, s.y_axial, s.sigma_axial, s.sigma_parts_axial, ("z", "y"))[::-1],
            [
                f"axial free-surface profile: y = surface height above the drum bottom (y_axis + R) at x = x_mid = {s.x_mid!r} m, "
                f"z from the end wall (0 <= z <= L), slabs of {s.settings['slab_width_m']:.4g} m",
                *prov,
                *_sigma_lines(s, s.sigma_parts_axial),
            ],
        )
        names.append("axial_profile.csv")
    af = s.axial_features
    if af is not None:
        feats = ("y_mid", "y_end", "angle")
        header = ["z", *feats, *(f"sigma_{k}" for k in feats)]
        cols = [af.z, *(af.values[k] for k in feats), *(af.sigmas[k] for k in feats)]
        for part in ("sigma_stat", "sigma_level", "sigma_grid"):
            header += [f"{part}_{k}" for k in feats]
            cols += [af.parts[k][part] for k in feats]
        header.append("frames_used")
        cols.append(af.frames_used)
        _write_csv(
            tmp / AXIAL_FEATURES_CSV,
            header,
            cols,
            [
                "cross-section features per axial slab: z = slab centre from the end wall (m); y_mid, y_end = "
                "inflection and shoulder heights above the drum axis (m); angle = local dynamic angle of repose "
                f"(degrees); slabs of {af.slab_width:.4g} m, {af.slabs_without_surface} of {af.n_slabs} without a surface",
                *prov,
                "sigma_<f> = sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2) (not inflated): sigma_stat the frames' "
                "standard error, sigma_level half the spread of the surfaces at 35 % and 65 % of the bulk value, "
                "sigma_grid the cell floor h/sqrt(12) (0 for the angle); frames_used: frames whose own slab surface was found",
                'jaxdrum fit: [[experiment]] axial_features = this file (axial_feature = "y_mid" fits y_mid + R as '
                "the axial profile)",
            ],
        )
        names.append(AXIAL_FEATURES_CSV)
    info = surface_dict(s)
    if layer is not None:
        _write_layer(layer, tmp, prov)
        names.append(LAYER_PROFILE_CSV)
        info["files"]["layer_profile"] = LAYER_PROFILE_CSV
        info["flowing_layer"] = layer_dict(layer)
    with open(tmp / "surface.json", "w") as fh:
        json.dump(info, fh, indent=2)
    names.append("surface.json")
    if figures:
        figs = surface_figures(s)
        save_figures(figs, tmp)
        names += list(figs)
    return sorted(names)
