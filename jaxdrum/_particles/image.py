"""The extraction of a photo through the end wall (``jaxdrum._particles.extract``, steps 2-4 and 6
for a photo): the grey levels inside the drum circle are the field, the Otsu threshold between bed
and air is the level, the level band runs 35 % to 65 % of the way from the air's mean grey level to
the bed's, and the grid term is the pixel / sqrt(12)."""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .contour import arclength, resample_marked, surface_line
from .features import surface_features
from .field import Grid
from .free_surface import FreeSurface
from .readers import ParticleData
from .uncertainty import LEVEL_BAND, feature_sigmas, half_spread, normal_offsets, sigma_total


def from_image(data: ParticleData, R: float, L: float, d: float, src: str, mirrored: bool, origin: str) -> FreeSurface:
    """The free surface of a photo (``data.kind == "image"``, mirrored already where asked).

    Args:
        data: the photo, with the drum's centre and radius in pixels.
        R: drum radius (m).
        L: drum length (m), reported only.
        d: particle diameter (m), reported only.
        src: the data's name in messages.
        mirrored: the photo was mirrored (x -> -x) before.
        origin: what the data are, for the provenance.

    Returns:
        The ``FreeSurface`` at the end wall (``plane = "end_wall"``, no axial profile).

    Raises:
        InputError: no bed/air boundary inside the drum circle, or the bed rises to the left.
    """
    from skimage.filters import threshold_otsu

    g = data.image
    cx, cy = data.centre_px
    rpx = data.radius_px
    s = R / rpx
    hgt, wid = g.shape
    grid = Grid(-cx * s, cy * s, s, -s, wid, hgt)
    X, Y = np.meshgrid(grid.xc, grid.yc)
    r = np.hypot(X, Y)
    inner = r < R - 2 * s
    t = float(threshold_otsu(g[inner]))
    bottom = inner & (Y < -0.7 * R)
    bright = float(np.mean(g[bottom])) > t if bottom.any() else True
    field = g.copy() if bright else -g
    level = t if bright else -t
    air = float(field[inner].min())
    field[~(r < R)] = air
    margin = 3 * s
    info = {}
    P = surface_line(field, grid, level, R, margin, info=info)
    if P is None:
        raise InputError(f"{src}: no bed/air boundary inside the drum circle (Otsu threshold {t:.3g})")
    feats = surface_features(P, R)
    if feats["x_end"] < feats["x_start"]:
        raise InputError(
            f"{src}: the bed rises to the left (shoulder at x = {feats['x_end']:.4g} m, toe at x = {feats['x_start']:.4g} m): "
            f"{'drop' if mirrored else 'pass'} --clockwise (clockwise={not mirrored}) to mirror it"
        )
    n_pts = int(np.clip(round(arclength(P)[-1] / (4 * s)), 21, 201))
    Q, continued = resample_marked(P, n_pts, info["graph_arc"])
    floor = s / np.sqrt(12.0)
    # the level band: the grey levels 35 % and 65 % of the way from the air's mean to the bed's
    # (the Otsu threshold plays the half-bulk level)
    inside = r < R
    bed_mean = float(np.mean(field[inside & (field > level)]))
    air_mean = float(np.mean(field[inside & (field <= level)]))
    lv_lines = [surface_line(field, grid, air_mean + f * (bed_mean - air_mean), R, margin) for f in LEVEL_BAND]
    lv = normal_offsets(Q, lv_lines)
    parts = sigma_total(
        np.zeros(n_pts),
        half_spread(lv[0], lv[1]),
        np.full(n_pts, floor),
        float("nan"),
        int((~continued).sum()),
        floor,
        "pixel size / sqrt(12)",
    )
    feats_lv = [surface_features(p, R) if p is not None else None for p in lv_lines]
    sig, sig_parts = feature_sigmas(feats, [None], feats_lv, None, floor)  # a photo: no frames, no second grid
    settings = {
        "pixel_size_m": s,
        "pixel_convention": "pixel centres at integer (column, row); the image spans -0.5 to width - 0.5",
        "otsu_threshold": t,
        "bed_is_bright": bool(bright),
        "level_band_fractions_air_to_bed": list(LEVEL_BAND),
        "wall_margin_m": margin,
        "centre_px": list(data.centre_px),
        "radius_px": rpx,
        "n_profile_points": n_pts,
        "n_continued_points": int(continued.sum()),
    }
    return FreeSurface(
        x=Q[:, 0],
        y=Q[:, 1],
        sigma=parts["sigma"],
        z=None,
        y_axial=None,
        sigma_axial=None,
        **{k: float(v) for k, v in feats.items()},
        sigmas=sig,
        radius=R,
        length=L,
        particle_diameter=d,
        n_frames=1,
        unit="photo",
        n_used=1,
        mirrored=bool(mirrored),
        kind="image",
        source=data.source,
        origin=origin,
        bulk=t,
        level=t,
        field=g,
        field_x=grid.xc,
        field_y=grid.yc,
        settings=settings,
        continued=continued,
        sigma_parts=parts,
        plane="end_wall",
        feature_sigma_parts=sig_parts,
    )
