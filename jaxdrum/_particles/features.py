"""Step 4 of the extraction (``jaxdrum._particles.extract``): the features of a surface polyline
(inflection point, shoulder, toe, dynamic angle of repose, measured fill)."""

from __future__ import annotations

import numpy as np

from .contour import arclength, direction


def _bed_area(P, R):
    """Area below/right of the curve P (toe -> shoulder) inside the circle r = R (m^2)."""
    te = np.arctan2(P[-1, 1], P[-1, 0])
    ts = np.arctan2(P[0, 1], P[0, 0])
    while ts > te:
        ts -= 2 * np.pi
    arc = np.linspace(te, ts, 721)
    poly = np.vstack([P, np.c_[R * np.cos(arc), R * np.sin(arc)]])
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


def surface_features(P, R) -> dict:
    s = arclength(P)
    L = s[-1]
    t = np.linspace(0.0, L, 2001)
    D = np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])]
    r2 = (D * D).sum(axis=1)
    i = int(np.argmin(r2))
    w = np.abs(t - t[i]) <= 0.1 * L
    c2, c1, _ = np.polyfit(t[w] - t[i], r2[w], 2)
    s_star = t[i] - c1 / (2 * c2) if c2 > 0 else t[i]
    s_star = float(np.clip(s_star, t[w][0], t[w][-1]))
    mid = np.array([np.interp(s_star, s, P[:, 0]), np.interp(s_star, s, P[:, 1])])
    third = (t >= L / 3) & (t <= 2 * L / 3)
    u = direction(D[third])
    near = np.abs(t - s_star) <= 0.1 * L
    ui = direction(D[near])
    return {
        "x_mid": mid[0],
        "y_mid": mid[1],
        "x_end": P[-1, 0],
        "y_end": P[-1, 1],
        "x_start": P[0, 0],
        "y_start": P[0, 1],
        "repose_angle": float(np.degrees(np.arctan2(u[1], u[0]))),
        "repose_angle_inflection": float(np.degrees(np.arctan2(ui[1], ui[0]))),
        "fill": _bed_area(P, R) / (np.pi * R * R),
    }
