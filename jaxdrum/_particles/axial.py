"""Steps 5 and 7 of the extraction (``jaxdrum._particles.extract``): the axial profile (the surface
height of each axial slab's column at x = x_mid), the density in the (z, y) plane for the figure,
and the cross-section features per axial slab of a long drum (``AxialFeatures``)."""

from __future__ import annotations

import dataclasses

import numpy as np

from .._errors import InputError
from .contour import surface_line
from .features import surface_features
from .field import LEVEL, Bed, Grid, cap, coverage, deposit, normalise
from .free_surface import AxialFeatures
from .uncertainty import LEVEL_BAND, axial_sigma, feature_sigma

#: the per-slab cross-section features (step 7): slab width max(FEATURE_SLAB_D d, L / 40), and the
#: fewest slabs for which a drum counts as long (they are written)
FEATURE_SLAB_D = 4.0
MIN_FEATURE_SLABS = 3
#: the per-slab features and their units
SLAB_FEATURES = {"y_mid": "m", "y_end": "m", "angle": "deg"}


@dataclasses.dataclass(frozen=True)
class AxialProfile:
    """The axial profile (step 5), the slabs with a surface crossing only.

    Attributes:
        z: slab centres from the end wall (m).
        height: the surface height above the drum bottom, y + R (m).
        parts: the terms of its sigma (``axial_sigma``; ``parts["sigma"]`` the total, m).
        n_slabs: slabs across L; ``slab_width`` their width (m).
        slabs_without_surface: the slabs left out.
    """

    z: np.ndarray
    height: np.ndarray
    parts: dict
    n_slabs: int
    slab_width: float
    slabs_without_surface: int


def _slab_edges(bed: Bed, n_slabs: int) -> tuple[np.ndarray, np.ndarray]:
    """The slab edges across 0..L and each slab's length where centres can lie (a from the end
    walls), at least a quarter of the slab: the end slabs are not diluted by the layer next to the
    wall that no centre reaches."""
    L, a = bed.length, bed.a
    edges = np.linspace(0.0, L, n_slabs + 1)
    span = np.clip(np.minimum(edges[1:], L - a) - np.maximum(edges[:-1], a), 0.25 * np.diff(edges), None)
    return edges, span


def _column_heights(bed, edges, span, x_mid, y_mid, ka, g, hh, kk, bk):
    """Surface heights y (not + R) of the slabs' columns at x_mid on the grid ``g`` of cells ``hh``
    (m) with kernel ``kk`` and bulk value ``bk``: the mean field's (n_slabs,), each frame's
    (n_frames, n_slabs), the mean's at the band's levels (2, n_slabs); NaN where none."""
    pos, w_all, frame, nf = bed.pos, bed.weight, bed.frame, bed.n_frames
    R, a, tracer, tot = bed.radius, bed.a, bed.tracer, bed.block_time
    n_slabs = len(span)
    xm = x_mid
    half = ka + 3 * hh
    ncol = 2 * int(np.ceil(half / hh)) + 1
    sgrid = Grid(xm - (ncol // 2) * hh, g.y0, hh, hh, ncol, g.ny)
    strip = np.abs(pos[:, 0] - xm) <= half + ka
    zs = np.clip(np.searchsorted(edges, pos[strip, 2], side="right") - 1, 0, n_slabs - 1)
    grp = zs * nf + frame[strip]
    F = deposit(pos[strip, 0], pos[strip, 1], w_all[strip], grp, n_slabs * nf, sgrid, kk)
    F = F.reshape(n_slabs, nf, g.ny, ncol)
    F = F / (hh * hh * span[:, None, None, None] * (tot[None, :, None, None] if tracer else 1.0))
    F = cap(normalise(F, coverage(sgrid, R - a, kk)[None, None]), F, bk)
    cnt = np.bincount(grp, minlength=n_slabs * nf).reshape(n_slabs, nf) > 0
    j = ncol // 2  # the column centred on x_mid
    ym, yp, yl = np.full(n_slabs, np.nan), np.full((nf, n_slabs), np.nan), np.full((2, n_slabs), np.nan)
    for s in range(n_slabs):
        if cnt[s].any():
            col = F[s][cnt[s]].mean(axis=0)[:, j]
            ym[s] = _crossing(col, g.yc, LEVEL * bk, y_mid)
            for i, f in enumerate(LEVEL_BAND):
                yl[i, s] = _crossing(col, g.yc, f * bk, y_mid)
        for f in range(nf):
            if cnt[s, f]:
                yp[f, s] = _crossing(F[s, f][:, j], g.yc, LEVEL * bk, y_mid)
    return ym, yp, yl


def axial_profile(
    bed: Bed, x_mid: float, y_mid: float, ka: float, first: tuple, second: tuple, src: str
) -> AxialProfile:
    """The axial profile (step 5): slabs of width max(2 d, L / 40) across the whole length, the
    surface height of each slab's column at x = x_mid, with the terms of its sigma (step 6).

    Args:
        bed: the particles inside the drum.
        x_mid: the inflection point's x (m); ``y_mid`` its height (m): of several crossings in a
            column, the one nearest it.
        ka: the kernel radius (m).
        first: (grid, cell size (m), kernel, bulk value) of the central part's field.
        second: the same on the second grid (bulk value None where it has no bed).
        src: the data's name in messages.

    Returns:
        The ``AxialProfile``.

    Raises:
        InputError: no slab has a surface crossing at x = x_mid.
    """
    d, L = bed.diameter, bed.length
    wz = max(2.0 * d, L / 40.0)
    n_slabs = max(3, int(L // wz))
    edges, span = _slab_edges(bed, n_slabs)
    grid, h, kern, bulk = first
    grid2, h2, kern2, bulk2 = second
    ymean, yper, ylev = _column_heights(bed, edges, span, x_mid, y_mid, ka, grid, h, kern, bulk)
    good = np.isfinite(ymean)
    if not good.any():
        raise InputError(f"{src}: no axial slab has a surface crossing at x = x_mid = {x_mid:.4g} m")
    if bulk2 is not None:
        ym2 = _column_heights(bed, edges, span, x_mid, y_mid, ka, grid2, h2, kern2, bulk2)[0]
    else:
        ym2 = np.full(n_slabs, np.nan)
    zc = 0.5 * (edges[1:] + edges[:-1])
    parts = axial_sigma(ymean[good], yper[:, good], ylev[:, good], ym2[good], h)
    return AxialProfile(
        z=zc[good],
        height=ymean[good] + bed.radius,
        parts=parts,
        n_slabs=n_slabs,
        slab_width=float(L / n_slabs),
        slabs_without_surface=int((~good).sum()),
    )


def axial_image(bed: Bed, x_mid: float, grid: Grid, h: float, kern: np.ndarray) -> tuple[np.ndarray, Grid]:
    """The density in the (z, y) plane within 2 d of x = x_mid, for the figure: (ny, nz) scaled to
    a maximum of 1, and its grid (x: z from the end wall, y: height above the axis; m)."""
    pos, w_all, L = bed.pos, bed.weight, bed.length
    nz_img = max(int(round(L / h)), 20)
    zgrid = Grid(0.5 * L / nz_img, grid.y0, L / nz_img, h, nz_img, grid.nx)
    near = np.abs(pos[:, 0] - x_mid) <= 2 * bed.diameter
    A = deposit(pos[near, 2], pos[near, 1], w_all[near], np.zeros(near.sum(), np.int64), 1, zgrid, kern)[0]
    return A / max(A.max(), 1e-300), zgrid


def feature_slab_width(bed: Bed) -> float:
    """The width of the slabs of step 7, max(FEATURE_SLAB_D d, L / 40) (m)."""
    return max(FEATURE_SLAB_D * bed.diameter, bed.length / 40.0)


def slab_features(
    bed: Bed,
    width: float,
    grid: Grid,
    kern: np.ndarray,
    bulk: float,
    margin: float,
    shoulder_margin: float,
    present: np.ndarray,
    h: float,
) -> AxialFeatures | None:
    """The cross-section features (y_mid, y_end, angle) of each axial slab, with sigmas (step 7).

    Args:
        bed: the particles inside the drum.
        width: the slab width asked for (m); the slabs are L // width equal ones across L.
        grid: the central part's cross-section grid, ``kern`` its kernel, ``h`` its cell size (m).
        bulk: the central part's bulk value; each slab's surface lies at ``LEVEL`` times it.
        margin: the wall margin (m); ``shoulder_margin`` the one at the shoulder end (m).
        present: (n_frames,) bool: the frames of the central part.

    Returns:
        The ``AxialFeatures`` of the slabs whose field has a surface; None if none has.
    """
    pos, w, frame, nf = bed.pos, bed.weight, bed.frame, bed.n_frames
    R, L, a = bed.radius, bed.length, bed.a
    n_slabs = int(L // width)
    edges, span = _slab_edges(bed, n_slabs)
    zs = np.clip(np.searchsorted(edges, pos[:, 2], side="right") - 1, 0, n_slabs - 1)
    cover = coverage(grid, R - a, kern)[None]
    level = LEVEL * bulk
    floor_len = h / np.sqrt(12.0)
    keys = {"y_mid": "y_mid", "y_end": "y_end", "angle": "repose_angle"}
    rows, z_ok, used = [], [], []
    for s in range(n_slabs):
        m = zs == s
        raw = deposit(pos[m, 0], pos[m, 1], w[m], frame[m], nf, grid, kern) / (h * h * span[s])
        F = cap(normalise(raw, cover), raw, bulk)
        here = present & (np.bincount(frame[m], minlength=nf) > 0)
        if not here.any():
            continue
        mean = F[here].mean(axis=0)
        info: dict = {}
        P = surface_line(mean, grid, level, R, margin, shoulder_margin, info=info)
        if P is None:
            continue
        ft = surface_features(P, R)
        fts = []
        for f in np.flatnonzero(here):
            Pf = surface_line(F[f], grid, level, R, margin, shoulder_margin, x_range=info["x_range"])
            fts.append(surface_features(Pf, R) if Pf is not None else None)
        flv = [surface_line(mean, grid, fr * bulk, R, margin, shoulder_margin) for fr in LEVEL_BAND]
        flv = [surface_features(q, R) if q is not None else None for q in flv]
        row = {}
        for name, k in keys.items():
            row[name] = (
                ft[k],
                *feature_sigma(
                    ft[k],
                    [f_[k] if f_ is not None else np.nan for f_ in fts],
                    [f_[k] if f_ is not None else None for f_ in flv],
                    None,
                    0.0 if name == "angle" else floor_len,
                ),
            )
        rows.append(row)
        z_ok.append(0.5 * (edges[s] + edges[s + 1]))
        used.append(sum(f_ is not None for f_ in fts))
    if not rows:
        return None
    parts = {
        k: {n: np.array([r[k][i] for r in rows]) for i, n in ((2, "sigma_stat"), (3, "sigma_level"), (4, "sigma_grid"))}
        for k in keys
    }
    # the bed from above: the highest sphere top per (z, x) cell of one diameter, mean over frames
    d = 2.0 * a
    nz, nx = max(1, int(round(L / d))), max(1, int(round(2 * R / d)))
    iz = np.clip((pos[:, 2] / L * nz).astype(np.int64), 0, nz - 1)
    ix = np.clip(((pos[:, 0] + R) / (2 * R) * nx).astype(np.int64), 0, nx - 1)
    top = np.full(nf * nz * nx, -np.inf)
    np.maximum.at(top, (frame * nz + iz) * nx + ix, pos[:, 1] + a + R)
    top = top.reshape(nf, nz, nx)[present]
    seen = np.isfinite(top)
    cnt = seen.sum(axis=0)
    top_mean = np.where(cnt > 0, np.where(seen, top, 0.0).sum(axis=0) / np.maximum(cnt, 1), np.nan)
    return AxialFeatures(
        top_z=(np.arange(nz) + 0.5) * L / nz,
        top_x=(np.arange(nx) + 0.5) * 2 * R / nx - R,
        top_height=top_mean,
        z=np.array(z_ok),
        values={k: np.array([r[k][0] for r in rows]) for k in keys},
        sigmas={k: np.array([r[k][1] for r in rows]) for k in keys},
        parts=parts,
        frames_used=np.array(used, int),
        slab_width=float(L / n_slabs),
        n_slabs=n_slabs,
        slabs_without_surface=n_slabs - len(rows),
    )


def _crossing(col, yc, level, y_ref):
    """Height where the column falls through ``level`` going up (the crossing nearest y_ref), or NaN."""
    above = col >= level
    i = np.flatnonzero(above[:-1] & ~above[1:])
    if len(i) == 0:
        return np.nan
    y = yc[i] + (col[i] - level) / (col[i] - col[i + 1]) * (yc[i + 1] - yc[i])
    return float(y[np.argmin(np.abs(y - y_ref))])
