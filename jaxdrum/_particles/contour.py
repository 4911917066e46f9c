"""Step 3 of the extraction (``jaxdrum._particles.extract``): the level-set surface as a graph y(x)
from toe to shoulder, its ends continued to the shell, and the curve geometry it uses (arc length,
resampling, total-least-squares direction)."""

from __future__ import annotations

import numpy as np

from .field import Grid

#: wall margin (particle diameters) and end-fit window (margins)
MARGIN = 1.2
_WINDOW = 3.0
#: a free surface is a graph y(x) no steeper than 80 deg: x advances at least sin(10 deg) per arc
STEEP = float(np.sin(np.radians(10.0)))


def arclength(P):
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(P, axis=0).T))]


def resample(P, n):
    s = arclength(P)
    t = np.linspace(0.0, s[-1], n)
    return np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])]


def resample_marked(P, n, graph_arc):
    """``resample(P, n)`` and which of its points lie outside ``graph_arc`` = (s_lo, s_hi), the arc
    lengths along P where the measured run starts and ends: the points continued to the shell."""
    s = arclength(P)
    t = np.linspace(0.0, s[-1], n)
    tol = 1e-9 * s[-1]
    lo, hi = graph_arc
    return np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])], (t < lo - tol) | (t > hi + tol)


def direction(Q):
    """Unit direction of a total-least-squares line through the points Q, pointing from Q[0] to Q[-1]."""
    c = Q - Q.mean(axis=0)
    u = np.linalg.svd(c, full_matrices=False)[2][0]
    return u if np.dot(u, Q[-1] - Q[0]) >= 0 else -u


def _to_shell(p, u, R):
    """p + t u on the circle r = R, t >= 0 (p inside)."""
    b = float(np.dot(p, u))
    t = -b + np.sqrt(max(b * b - float(np.dot(p, p)) + R * R, 0.0))
    return p + t * u


def surface_line(
    field,
    grid: Grid,
    level: float,
    R: float,
    margin: float,
    shoulder_margin: float | None = None,
    x_range=None,
    info: dict | None = None,
):
    """The free surface as a polyline from toe to shoulder (m), ends on the shell; None if none.
    ``shoulder_margin`` (m, at least ``margin``): the wall margin at the shoulder end. ``x_range``:
    (x_toe, x_shoulder) where the graph part of the mean field's run ends (a single frame's contour
    is too noisy to find its own; its run is clipped there instead); ``info`` receives the range."""
    from skimage import measure

    best, best_len = None, 0.0
    for c in measure.find_contours(field, level):
        xy = grid.to_xy(c)
        inside = np.hypot(xy[:, 0], xy[:, 1]) < R - margin
        if not inside.any():
            continue
        closed = np.allclose(c[0], c[-1])
        if closed and not inside.all():  # start the loop outside, so no run wraps around
            k = int(np.argmin(inside))
            xy, inside = np.roll(xy[:-1], -k, axis=0), np.roll(inside[:-1], -k)
        edges = np.flatnonzero(np.diff(np.r_[0, inside.astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2]):
            if b - a < 3:
                continue
            run = xy[a:b]
            ln = arclength(run)[-1]
            if ln > best_len:
                best, best_len = run, ln
    if best is None:
        return None
    if best[0, 1] > best[-1, 1]:
        best = best[::-1]
    sx = 1.0 if best[-1, 0] >= best[0, 0] else -1.0  # x grows from toe to shoulder (-1: bed rising left)
    if x_range is None:
        best = _graph_part(best, sx, margin)
    else:
        lo, hi = sorted(x_range)
        ok = (best[:, 0] >= lo) & (best[:, 0] <= hi)
        edges = np.flatnonzero(np.diff(np.r_[0, ok.astype(np.int8), 0]))
        pieces = [best[a:b] for a, b in zip(edges[::2], edges[1::2]) if b - a >= 3]
        best = max(pieces, key=lambda q: arclength(q)[-1]) if pieces else None
    if best is None:
        return None
    if info is not None:
        info["x_range"] = (float(best[0, 0]), float(best[-1, 0]))
    if shoulder_margin is not None and shoulder_margin > margin:
        keep = np.flatnonzero(np.hypot(best[:, 0], best[:, 1]) < R - shoulder_margin)
        if len(keep) < 3:
            return None
        best = best[: keep[-1] + 1]
    s = arclength(best)
    win = _WINDOW * margin
    win_end = _WINDOW * max(margin, shoulder_margin or 0.0)
    head = best[s <= min(win, s[-1] / 4) + 1e-15]
    tail = best[s >= s[-1] - min(win_end, s[-1] / 4) - 1e-15]
    if len(head) < 2:
        head = best[:2]
    if len(tail) < 2:
        tail = best[-2:]
    toe = _extend(head[::-1], R, margin, -sx)
    shoulder = _extend(tail, R, margin, sx)
    if info is not None:  # the arc length (from the toe's shell end) where the measured run lies
        s_lo = float(arclength(np.vstack([toe[::-1], best[:1]]))[-1])
        info["graph_arc"] = (s_lo, s_lo + float(arclength(best)[-1]))
    return np.vstack([toe[::-1], best, shoulder])


def _graph_part(P, sx, margin):
    """The part of the run P (toe -> shoulder) that is a graph y(x): from its point closest to the
    axis, out to where x stops advancing, i.e. where over the next ``margin`` of arc x advances (in
    the sense sx) less than sin(10 deg) of that arc: the curve turns within 10 deg of vertical or
    back (a contour along the shell, or round a layer on it), beyond the grid's noise. None if
    fewer than 3 points remain."""
    s = arclength(P)
    x = sx * P[:, 0]
    i0 = int(np.argmin(np.hypot(P[:, 0], P[:, 1])))
    lo, hi = 0, len(P) - 1
    for i in range(i0, len(P)):  # towards the shoulder
        j = int(np.searchsorted(s, s[i] + margin))
        if j >= len(P):
            break
        if x[j] - x[i] < STEEP * (s[j] - s[i]):
            hi = i
            break
    for i in range(i0, -1, -1):  # towards the toe
        j = int(np.searchsorted(s, s[i] - margin, side="right")) - 1
        if j < 0:
            break
        if x[i] - x[j] < STEEP * (s[i] - s[j]):
            lo = i
            break
    return P[lo : hi + 1] if hi - lo >= 2 else None


def _extend(Q, R, margin, sx=None):
    """Points continuing the end Q[-1] of the run Q (ordered towards that end) to the shell r = R:
    a parabola fitted in the frame of Q's total-least-squares line (a straight line where the fit
    is poor, never reaches the shell, or turns on the way within 10 deg of vertical or back, so
    that the continued surface stays a graph y(x); sx: the sense of x along Q, +1 or -1)."""
    u = direction(Q)
    line = _to_shell(Q[-1], u, R)[None]
    if len(Q) < 5:
        return line
    v = np.array([-u[1], u[0]])
    c = Q.mean(axis=0)
    a, b = (Q - c) @ u, (Q - c) @ v
    k2, k1, k0 = np.polyfit(a, b, 2)
    reach = float(np.hypot(*(line[0] - Q[-1])))
    t = np.linspace(a[-1], a[-1] + 2.0 * reach + 2.0 * margin, 400)
    pts = c + np.outer(t, u) + np.outer(k2 * t * t + k1 * t + k0, v)
    r = np.hypot(pts[:, 0], pts[:, 1])
    out = np.flatnonzero(r >= R)
    if len(out) == 0 or out[0] == 0:
        return line
    j = out[0]
    f = (R - r[j - 1]) / (r[j] - r[j - 1])
    end = pts[j - 1] + f * (pts[j] - pts[j - 1])
    if sx is not None:  # the parabola's own course (its start lies within the fit's residual of Q[-1])
        step = np.diff(np.vstack([pts[:j], end]), axis=0)
        if np.any(sx * step[:, 0] < STEEP * np.hypot(step[:, 0], step[:, 1])):
            return line
    return np.vstack([pts[1:j], end])
