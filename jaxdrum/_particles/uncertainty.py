"""Step 6 of the extraction (``jaxdrum._particles.extract``): the uncertainty of the profiles and
features: the frames' standard error (sigma_stat), the level band (sigma_level), the second grid
(sigma_grid), and n_eff from the lag-1 autocorrelation along the profile."""

from __future__ import annotations

import numpy as np

from .contour import resample

#: the band of levels (fractions of the bulk value) re-extracted for sigma_level
LEVEL_BAND = (0.35, 0.65)
#: the second cell size (times the first) of the re-extraction for sigma_grid, and the half-width
#: (points) of the running RMS that turns the point-wise difference into a local magnitude
GRID_FACTOR = 1.5
_GRID_WINDOW = 2
#: largest lag-1 autocorrelation used for n_eff (n_eff >= n (1 - 0.9) / (1 + 0.9) = n / 19)
RHO_MAX = 0.9


def normal_offsets(Q, lines):
    """(n_lines, len(Q)) offsets of each polyline from the points Q along Q's normals (NaN: no line)."""
    from scipy.spatial import cKDTree

    T = np.gradient(Q, axis=0)
    T /= np.hypot(T[:, 0], T[:, 1])[:, None]
    N = np.c_[-T[:, 1], T[:, 0]]
    out = np.full((len(lines), len(Q)), np.nan)
    for k, P in enumerate(lines):
        if P is None:
            continue
        D = resample(P, max(2000, 4 * len(P)))
        _, j = cKDTree(D).query(Q)
        out[k] = ((D[j] - Q) * N).sum(axis=1)
    return out


def _sem(values, floor):
    """Standard error of the mean over axis 0 (NaN rows ignored) with a floor in quadrature."""
    v = np.asarray(values, float)
    n = np.sum(np.isfinite(v), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.where(n >= 2, np.nanstd(v, axis=0, ddof=1) if v.shape[0] >= 2 else 0.0, 0.0)
        sem = np.where(n >= 2, sd / np.sqrt(np.maximum(n, 1)), 0.0)
    return np.sqrt(sem**2 + floor**2)


def half_spread(a, b):
    """Half the spread of two offsets from the surface (m): 0.5 |a - b| where both exist, the one
    that exists (its distance from the surface, half a spread on one side) else, 0 where neither."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    out = np.where(np.isfinite(a) & np.isfinite(b), 0.5 * np.abs(a - b), np.nan)
    out = np.where(np.isfinite(out), out, np.abs(np.where(np.isfinite(a), a, b)))
    return np.where(np.isfinite(out), out, 0.0)


def _local_rms(v, half):
    """Running root mean square of v over 2 half + 1 neighbours (fewer at the ends; NaN as 0)."""
    v2 = np.nan_to_num(np.asarray(v, float)) ** 2
    k = np.ones(2 * half + 1)
    return np.sqrt(np.convolve(v2, k, "same") / np.convolve(np.ones_like(v2), k, "same"))


def _lag1(v):
    """Pooled lag-1 autocorrelation along the profile (axis 1) of the frames' fluctuations about
    their mean (axis 0), each point's fluctuations scaled by their standard deviation; NaN when
    fewer than 3 frames or 10 neighbouring pairs."""
    import warnings

    v = np.asarray(v, float)
    if v.ndim != 2 or v.shape[0] < 3 or v.shape[1] < 3:
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        e = v - np.nanmean(v, axis=0)
        sd = np.nanstd(v, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        e = e / np.where(sd > 0, sd, np.nan)
    a, b = e[:, :-1], e[:, 1:]
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return float("nan")
    return float(np.sum(a[ok] * b[ok]) / np.sqrt(np.sum(a[ok] ** 2) * np.sum(b[ok] ** 2)))


def sigma_total(stat, level, grid, rho, n_points, floor, grid_term):
    """The terms of a profile's sigma and their total (module docstring, step 6)."""
    r = float(np.clip(rho, 0.0, RHO_MAX)) if np.isfinite(rho) else 0.0
    n_eff = n_points * (1.0 - r) / (1.0 + r)
    infl = float(np.sqrt((1.0 + r) / (1.0 - r)))
    total = infl * np.sqrt(stat**2 + level**2 + grid**2)
    return {
        "sigma": np.where(total > 0, total, floor),
        "sigma_stat": stat,
        "sigma_level": level,
        "sigma_grid": grid,
        "rho_lag1": float(rho),
        "n_points": int(n_points),
        "n_eff": float(n_eff),
        "inflation": infl,
        "grid_term": grid_term,
    }


def profile_sigma(Q, off, lv_lines, P2, h, continued):
    """The terms of the azimuthal profile's sigma: the frames' standard error (off: (n_frames, n)
    normal offsets), half the spread of the surfaces at the band's levels, the local RMS offset of
    the surface on the second grid P2 (the floor h / sqrt(12) where it has none), and n_eff from
    the frames' lag-1 autocorrelation over the measured (not continued) points."""
    stat = _sem(off, 0.0)
    lv = normal_offsets(Q, lv_lines)
    level = half_spread(lv[0], lv[1])
    floor = h / np.sqrt(12.0)
    if P2 is not None:
        grid, kind = _local_rms(normal_offsets(Q, [P2])[0], _GRID_WINDOW), "re-extracted at the second cell size"
    else:
        grid, kind = np.full(len(Q), floor), "cell size / sqrt(12) (no surface on the second grid)"
    keep = ~np.asarray(continued, bool)
    return sigma_total(stat, level, grid, _lag1(off[:, keep]), int(keep.sum()), floor, kind)


def axial_sigma(ymean, yper, ylev, y2, h):
    """The terms of the axial profile's sigma (as ``profile_sigma``'s; heights y (m) per slab)."""
    stat = _sem(yper, 0.0)
    level = half_spread(ylev[0] - ymean, ylev[1] - ymean)
    floor = h / np.sqrt(12.0)
    if np.isfinite(y2).any():
        grid, kind = _local_rms(y2 - ymean, 1), "re-extracted at the second cell size"
    else:
        grid, kind = np.full(len(ymean), floor), "cell size / sqrt(12) (no surface on the second grid)"
    return sigma_total(stat, level, grid, _lag1(yper), len(ymean), floor, kind)


def feature_sigma(value, vals, lv_vals, g_val, floor):
    """(total, stat, level, grid) standard deviation of one feature: the frames' standard error,
    half the spread at the band's levels, the change on the second grid (``floor`` without one)."""
    stat = float(_sem(np.asarray(vals, float)[:, None], 0.0)[0])
    d = [np.nan if v is None else v - value for v in lv_vals]
    level = float(half_spread(np.array([d[0]]), np.array([d[1]]))[0])
    grid = floor if g_val is None else abs(g_val - value)
    return float(np.sqrt(stat**2 + level**2 + grid**2)), stat, level, float(grid)


def feature_sigmas(feats: dict, per_frame: list, band: list, second: dict | None, floor: float) -> tuple[dict, dict]:
    """The sigma of each feature and its terms (``feature_sigma``).

    Args:
        feats: the features of the mean's surface (``surface_features``).
        per_frame: each frame's features (None where its surface was not found).
        band: the features of the surfaces at the band's two levels (None where none).
        second: the features on the second grid (None without one).
        floor: the grid term without a second grid (m), used for lengths; the fill and the
            angles get 0.

    Returns:
        ({name: total}, {name: [stat, level, grid]}).
    """
    sig, parts = {}, {}
    for k in feats:
        fl = 0.0 if k == "fill" or k.startswith("repose") else floor
        total, *parts[k] = feature_sigma(
            feats[k],
            [ft[k] if ft is not None else np.nan for ft in per_frame],
            [ft[k] if ft is not None else None for ft in band],
            None if second is None else second[k],
            fl,
        )
        sig[k] = total
    return sig, parts
