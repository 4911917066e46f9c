"""Free surfaces from particle data: a solids-fraction (occupancy) field and its half-bulk level set.

Method
------
Coordinates as in ``jaxdrum._particles.readers`` (axis z from 0 to L, gravity along -y, bed rising to the
right; a drum turning clockwise seen from +z is mirrored, x -> -x, first).

1. **Field.** Particles of the *central part* of the drum, ``|z - L/2| <= central_fraction L/2``
   (default: the central half; the end walls distort the surface within a few grains of them,
   and Eq. [2] of the paper puts the azimuthal Zik surface at the middle, z = L/2), are deposited
   on a square grid of the cross-section (cell h = max(d/4, 2R/400)) as spheres: each centre's
   volume (4/3) pi a^3 is spread over the cells by the sphere's projected chord length
   2 sqrt(a^2 - rho^2) (a = mean particle radius, normalised on the grid), smoothed by a
   Gaussian of d/4, and divided by h^2 times the slab length: a solids fraction phi(x, y), one
   per frame, and their mean. Near the shell the kernel reaches where no centre can lie
   (r > R - a); the field is divided by the fraction of each cell's kernel that lies where
   centres can (normalised convolution), so the bed keeps its bulk value up to the wall and the
   level set is not pulled in there. The correction is capped: a corrected cell rises at most to
   the bulk value (step 2; never below its uncorrected value), what a kernel full of bed holds.
   Uncapped, the shell's ordering of centres into a layer at r = R - a (which the correction
   assumes spread evenly) amplified the outermost cells to solids fractions of 1.3-1.8 in DEM
   output, and lifted a sparse layer carried up the shell above half the bulk. A tracer location deposits its residence time the same way
   (kernel radius the larger of the particle radius and R sqrt(300 / n), n the locations in the
   slab, so that a kernel holds ~300 of them), normalised by the total time: an occupancy
   density (1/m^3).
2. **Bulk value and level.** An Otsu threshold (scikit-image) splits the drum's cells into bed and
   air; the bulk value is the median field over bed cells at least two kernel radii inside the
   bed and 2 d inside the shell; the surface is the contour of the mean field at half that
   bulk value (``skimage.measure.find_contours``, linear interpolation between cells). For a
   photo, the grey levels inside the drum circle are the field and the Otsu threshold between
   bed and air is the level.
3. **Free surface.** The contour's points farther than a wall margin (1.2 d; a photo: 3 pixels)
   from the shell are candidates; the longest such run is kept and oriented from the toe
   (lower end) to the shoulder (upper end). A free surface of the model is a graph y(x), x
   growing from toe to shoulder: from the run's point closest to the axis, the run is cut on
   each side where x stops advancing, i.e. over the next margin of arc x advances less than
   sin 10 deg of it (the contour turns within 10 deg of vertical or back: along the shell or
   round a layer on it). At the shoulder the shell moves up out of the bed and (rough) carries
   particles up with it: their centres lie at least a from the shell and they reach the field a
   kernel support (a + 3 sigma_smooth) further, so the shoulder end is cut at a margin of
   a + that support (1.75 d by default) from the shell. Each end is continued to the shell
   r = R along a parabola fitted (in the frame of its least-squares line) over its last 3
   margins of arc (a straight line where the parabola would turn within 10 deg of vertical or
   back before the shell). The
   profile points are this curve resampled evenly in arc length, about one point per particle
   diameter (21 to 201 points).
4. **Features.** Inflection point (x_mid, y_mid): the point of the profile closest to the axis
   (vertex of a parabola fitted to r^2(s) within +-10 % of the arc length s of the closest
   sample). Shoulder (x_end, y_end) and toe (x_start, y_start): the ends on the shell. Dynamic
   angle of repose: the slope of a total-least-squares line through the middle third (by arc
   length) of the profile, in degrees (the local slope at the inflection point, over +-10 % of
   the arc, is reported too). Measured fill: the area of the cross-section below the surface
   (bounded by the profile and the shell arc through the drum bottom) / (pi R^2).
5. **Axial profile.** Axial slabs of width max(2 d, L/40) across 0 <= z <= L; in each, the field
   of a strip around x = x_mid is built the same way (normalised by the slab's length where
   centres can lie, a from the end walls) and the surface height is where the column
   at x_mid falls through half the bulk value (the crossing nearest y_mid), reported as the
   height above the drum bottom, y + R (Eq. [2]).
6. **Uncertainty.** Every step is repeated on each frame (tracer: each time block) alone (a
   frame's contour, too noisy for the graph test of step 3, is clipped to the x range where the
   mean's graph part ends, with the same margins). A profile point's ``sigma`` is the total
   sqrt(n / n_eff) sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2), the one fits use:
   ``sigma_stat`` the standard error of the mean of its per-frame normal offsets,
   std / sqrt(n_frames) (frames treated as independent); ``sigma_level`` half the spread of the
   mean field's surfaces at 35 % and 65 % of the bulk value (``LEVEL_BAND``) about the one at
   50 % (where the surface of a dilated flowing layer lies is a choice within that band);
   ``sigma_grid`` the running RMS over 5 points of the offset of the whole extraction repeated
   on cells ``GRID_FACTOR`` = 1.5 times larger (the floor h / sqrt(12) where that finds no
   surface). Neighbouring points are correlated (a kernel spans about one point spacing): rho
   is the pooled lag-1 autocorrelation along the profile of the frames' fluctuations about
   their mean, over the measured (not continued) points, n_eff = n (1 - rho) / (1 + rho) with
   rho clipped to [0, 0.9], and the total is inflated by sqrt(n / n_eff): the variance of the
   mean of an AR(1) series is (sigma^2 / n) (1 + rho) / (1 - rho), so a fit that weights the n
   points as independent gets what n_eff independent points hold, no more. The points continued
   to the shell (step 3) are marked (``continued``). The axial profile's sigma has the same
   terms, per slab. The features' sigmas have the same three terms (not inflated). A photo:
   ``sigma_level`` from the grey levels 35 % and 65 % of the way from the air's mean to the
   bed's, ``sigma_grid`` the pixel / sqrt(12), no ``sigma_stat``; its plane is the end wall.
7. **Cross-section features along z** (``AxialFeatures``, a long drum: at least
   ``MIN_FEATURE_SLABS`` slabs of width max(4 d, L/40)). In each slab the cross-section field is
   built from the slab's particles alone as in step 1 (the central part's cell, kernel,
   smoothing and shell correction; normalised by the slab's length where centres can lie), its
   surface found at the central part's level (half its bulk value) as in step 3, and its
   features as in step 4: z (the slab's centre), y_mid, y_end and the local dynamic angle. Each
   feature's sigma has the terms of step 6 for the features: the frames' standard error (each
   frame's slab surface, clipped to the slab mean's x range), half the spread of the surfaces at
   35 % and 65 % of the bulk value, and the cell floor h / sqrt(12) (0 for the angle) for the
   grid. A slab whose field has no surface is left out and counted.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .._errors import InputError
from .readers import ParticleData

#: grid cells across the drum diameter at most
MAX_CELLS = 400
#: wall margin (particle diameters) and end-fit window (margins)
_MARGIN = 1.2
_WINDOW = 3.0
#: tracer locations per kernel area (pi R^2 / n_slab per location)
_TRACER_COUNT = 300.0
#: a free surface is a graph y(x) no steeper than 80 deg: x advances at least sin(10 deg) per arc
_STEEP = float(np.sin(np.radians(10.0)))
#: the surface's level (fraction of the bulk value) and the band of levels re-extracted for sigma_level
LEVEL = 0.5
LEVEL_BAND = (0.35, 0.65)
#: the second cell size (times the first) of the re-extraction for sigma_grid, and the half-width
#: (points) of the running RMS that turns the point-wise difference into a local magnitude
GRID_FACTOR = 1.5
_GRID_WINDOW = 2
#: largest lag-1 autocorrelation used for n_eff (n_eff >= n (1 - 0.9) / (1 + 0.9) = n / 19)
RHO_MAX = 0.9
#: the per-slab cross-section features (step 7): slab width max(FEATURE_SLAB_D d, L / 40), and the
#: fewest slabs for which a drum counts as long (they are written)
FEATURE_SLAB_D = 4.0
MIN_FEATURE_SLABS = 3
#: the per-slab features and their units
SLAB_FEATURES = {"y_mid": "m", "y_end": "m", "angle": "deg"}


@dataclasses.dataclass(frozen=True)
class AxialFeatures:
    """The cross-section features per axial slab (step 7 of the module docstring; m, degrees).

    Attributes:
        z: slab centres from the end wall (m), slabs with a surface only.
        values: ``{"y_mid", "y_end", "angle"} -> (n,)``: inflection and shoulder heights above
            the axis (m), local dynamic angle of repose (degrees).
        sigmas: the same keys: the total sqrt(stat^2 + level^2 + grid^2) (not inflated).
        parts: the same keys -> {"sigma_stat", "sigma_level", "sigma_grid"} arrays.
        frames_used: (n,) frames whose own slab surface was found.
        slab_width: m; n_slabs: slabs across L; slabs_without_surface: those left out.
        top_z, top_x, top_height: the bed seen from above, for the figure: cell centres (m, cells
            of one diameter) and the height above the drum bottom (m) of the highest sphere top
            in each (z, x) cell, mean over the frames (NaN where no sphere lay).
    """

    z: np.ndarray
    values: dict
    sigmas: dict
    parts: dict
    frames_used: np.ndarray
    slab_width: float
    n_slabs: int
    slabs_without_surface: int
    top_z: np.ndarray | None = None
    top_x: np.ndarray | None = None
    top_height: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class FreeSurface:
    """A free surface extracted from particle data (metres, origin on the axis, bed rising right).

    Attributes:
        x, y, sigma: azimuthal profile points from toe to shoulder, and the standard error of
            each point normal to the curve (m).
        z, y_axial, sigma_axial: axial profile (m): z from the end wall, y the surface height
            above the drum bottom (y + R) at x = x_mid; None for a photo.
        x_mid, y_mid, x_end, y_end, x_start, y_start: inflection point, shoulder, toe (m).
        repose_angle: dynamic angle of repose (degrees), slope of the middle third.
        repose_angle_inflection: local slope angle at the inflection point (degrees).
        fill: measured fill fraction (area below the surface / pi R^2).
        sigmas: standard error of each feature (same units), from the spread between frames.
        radius, length: the drum (m), from the scene.
        particle_diameter: d (m) used for the kernel and the margins.
        n_frames: frames (or tracer time blocks) averaged; unit: "frames", "time blocks" or "photo".
        n_used: frames whose own surface was found (those entering the spread).
        mirrored: True when the data were mirrored (x -> -x, a drum turning clockwise).
        kind, source, origin: data kind, file, and what the data are (e.g. "DEM output").
        bulk, level: bulk value of the field and the level of the surface.
        field, field_x, field_y: mean cross-section field (ny, nx) and its cell centres (m).
        axial_field, axial_z, axial_yc: (ny, nz) density in the (z, y) plane near x_mid; None for a photo.
        settings: the method's numbers (cell size, kernel radius, z range, slab width, ...).
        continued: (n,) bool, True for the profile points continued to the shell (extrapolated,
            not measured); fits leave them out unless asked.
        sigma_parts, sigma_parts_axial: the terms of ``sigma`` / ``sigma_axial`` (module
            docstring, step 6): ``sigma_stat``, ``sigma_level``, ``sigma_grid`` (m, arrays), the
            lag-1 autocorrelation ``rho_lag1``, ``n_points``, ``n_eff`` and the ``inflation``
            sqrt(n / n_eff) of the total.
        plane: which cross-section the profile is: "mid" (the central part of the length) or
            "end_wall" (a photo through the end window: the surface at the wall).
        feature_sigma_parts: per feature, its (stat, level, grid) standard deviations.
        axial_features: the cross-section features per axial slab (``AxialFeatures``) of a long
            drum (particle data with at least ``MIN_FEATURE_SLABS`` slabs), else None.
    """

    x: np.ndarray
    y: np.ndarray
    sigma: np.ndarray
    z: np.ndarray | None
    y_axial: np.ndarray | None
    sigma_axial: np.ndarray | None
    x_mid: float
    y_mid: float
    x_end: float
    y_end: float
    x_start: float
    y_start: float
    repose_angle: float
    repose_angle_inflection: float
    fill: float
    sigmas: dict
    radius: float
    length: float
    particle_diameter: float
    n_frames: int
    unit: str
    n_used: int
    mirrored: bool
    kind: str
    source: str | None
    origin: str
    bulk: float
    level: float
    field: np.ndarray
    field_x: np.ndarray
    field_y: np.ndarray
    axial_field: np.ndarray | None = None
    axial_z: np.ndarray | None = None
    axial_y: np.ndarray | None = None
    settings: dict = dataclasses.field(default_factory=dict)
    continued: np.ndarray | None = None
    sigma_parts: dict | None = None
    sigma_parts_axial: dict | None = None
    plane: str = "mid"
    feature_sigma_parts: dict = dataclasses.field(default_factory=dict)
    axial_features: AxialFeatures | None = None

    @property
    def features(self) -> dict:
        """The features by name (m, degrees, -)."""
        names = (
            "x_mid",
            "y_mid",
            "x_end",
            "y_end",
            "x_start",
            "y_start",
            "repose_angle",
            "repose_angle_inflection",
            "fill",
        )
        return {n: float(getattr(self, n)) for n in names}


# --------------------------------------------------------------------------- grid and field
@dataclasses.dataclass(frozen=True)
class _Grid:
    """Cell centres x = x0 + col hx, y = y0 + row hy (m)."""

    x0: float
    y0: float
    hx: float
    hy: float
    nx: int
    ny: int

    @property
    def xc(self):
        return self.x0 + self.hx * np.arange(self.nx)

    @property
    def yc(self):
        return self.y0 + self.hy * np.arange(self.ny)

    def to_xy(self, rc):
        return np.c_[self.x0 + rc[:, 1] * self.hx, self.y0 + rc[:, 0] * self.hy]


def _kernel(a: float, h: float, smoothing: float = 0.0) -> np.ndarray:
    """Projected sphere of radius a (chord length 2 sqrt(a^2 - rho^2)) on cells of size h,
    convolved with a Gaussian of standard deviation ``smoothing`` (m); sum 1."""
    k = _sphere_kernel(a, h)
    if smoothing > 0.25 * h:
        from scipy.ndimage import gaussian_filter

        k = gaussian_filter(np.pad(k, int(np.ceil(3 * smoothing / h))), smoothing / h, mode="constant", truncate=3.0)
    return k / k.sum()


def _sphere_kernel(a: float, h: float) -> np.ndarray:
    m = int(np.ceil(a / h))
    if a < 0.5 * h:
        return np.ones((1, 1))
    sub = 5
    off = (np.arange(sub) + 0.5) / sub - 0.5
    c = np.arange(-m, m + 1)
    gx = (c[:, None] + off[None, :]).reshape(-1) * h
    X, Y = np.meshgrid(gx, gx)
    k = 2.0 * np.sqrt(np.clip(a * a - X * X - Y * Y, 0.0, None))
    k = k.reshape(2 * m + 1, sub, 2 * m + 1, sub).sum(axis=(1, 3))
    return k / k.sum()


def _deposit(x, y, w, group, n_groups, grid: _Grid, kernel) -> np.ndarray:
    """Sum of w per cell and group, convolved with the kernel: (n_groups, ny, nx)."""
    from scipy.signal import fftconvolve

    col = np.floor((x - (grid.x0 - 0.5 * grid.hx)) / grid.hx).astype(np.int64)
    row = np.floor((y - (grid.y0 - 0.5 * grid.hy)) / grid.hy).astype(np.int64)
    ok = (col >= 0) & (col < grid.nx) & (row >= 0) & (row < grid.ny)
    idx = (group[ok] * grid.ny + row[ok]) * grid.nx + col[ok]
    H = np.bincount(idx, weights=w[ok], minlength=n_groups * grid.ny * grid.nx).reshape(n_groups, grid.ny, grid.nx)
    if kernel.size == 1:
        return H
    return np.clip(fftconvolve(H, kernel[None], mode="same", axes=(1, 2)), 0.0, None)


def _coverage(grid: _Grid, R_centres: float, kernel) -> np.ndarray:
    """Fraction of each cell's kernel footprint where a centre can lie (r < R_centres): the
    normalisation that keeps the field at its bulk value up to the shell (normalised convolution)."""
    from scipy.signal import fftconvolve

    X, Y = np.meshgrid(grid.xc, grid.yc)
    allowed = (np.hypot(X, Y) < R_centres).astype(float)
    if kernel.size == 1:
        return allowed
    return np.clip(fftconvolve(allowed, kernel, mode="same"), 0.0, 1.0)


def _normalise(F, cover):
    """F / coverage where the coverage is above 0.25 (inside the shell), F elsewhere."""
    return np.where(cover > 0.25, F / np.maximum(cover, 0.25), F)


def _cap(corrected, raw, bulk):
    """The shell correction limited to what a full kernel of bed holds: a corrected cell may rise
    to the bulk value but not beyond it (nor below its uncorrected value). Dividing by the coverage
    assumes centres spread evenly up to r = R - a; the shell orders them into a layer at R - a,
    so the outermost cells, whose kernel sees little besides that layer, would be amplified well
    past the bulk (to solids fractions above 1), and a sparse layer carried up the shell above the
    bed past half the bulk value."""
    return np.minimum(corrected, np.maximum(raw, bulk))


# --------------------------------------------------------------------------- curve geometry
def _arclength(P):
    return np.r_[0.0, np.cumsum(np.hypot(*np.diff(P, axis=0).T))]


def _resample(P, n):
    s = _arclength(P)
    t = np.linspace(0.0, s[-1], n)
    return np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])]


def _resample_marked(P, n, graph_arc):
    """``_resample(P, n)`` and which of its points lie outside ``graph_arc`` = (s_lo, s_hi), the arc
    lengths along P where the measured run starts and ends: the points continued to the shell."""
    s = _arclength(P)
    t = np.linspace(0.0, s[-1], n)
    tol = 1e-9 * s[-1]
    lo, hi = graph_arc
    return np.c_[np.interp(t, s, P[:, 0]), np.interp(t, s, P[:, 1])], (t < lo - tol) | (t > hi + tol)


def _direction(Q):
    """Unit direction of a total-least-squares line through the points Q, pointing from Q[0] to Q[-1]."""
    c = Q - Q.mean(axis=0)
    u = np.linalg.svd(c, full_matrices=False)[2][0]
    return u if np.dot(u, Q[-1] - Q[0]) >= 0 else -u


def _to_shell(p, u, R):
    """p + t u on the circle r = R, t >= 0 (p inside)."""
    b = float(np.dot(p, u))
    t = -b + np.sqrt(max(b * b - float(np.dot(p, p)) + R * R, 0.0))
    return p + t * u


def _surface_line(
    field,
    grid: _Grid,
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
            ln = _arclength(run)[-1]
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
        best = max(pieces, key=lambda q: _arclength(q)[-1]) if pieces else None
    if best is None:
        return None
    if info is not None:
        info["x_range"] = (float(best[0, 0]), float(best[-1, 0]))
    if shoulder_margin is not None and shoulder_margin > margin:
        keep = np.flatnonzero(np.hypot(best[:, 0], best[:, 1]) < R - shoulder_margin)
        if len(keep) < 3:
            return None
        best = best[: keep[-1] + 1]
    s = _arclength(best)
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
        s_lo = float(_arclength(np.vstack([toe[::-1], best[:1]]))[-1])
        info["graph_arc"] = (s_lo, s_lo + float(_arclength(best)[-1]))
    return np.vstack([toe[::-1], best, shoulder])


def _graph_part(P, sx, margin):
    """The part of the run P (toe -> shoulder) that is a graph y(x): from its point closest to the
    axis, out to where x stops advancing, i.e. where over the next ``margin`` of arc x advances (in
    the sense sx) less than sin(10 deg) of that arc: the curve turns within 10 deg of vertical or
    back (a contour along the shell, or round a layer on it), beyond the grid's noise. None if
    fewer than 3 points remain."""
    s = _arclength(P)
    x = sx * P[:, 0]
    i0 = int(np.argmin(np.hypot(P[:, 0], P[:, 1])))
    lo, hi = 0, len(P) - 1
    for i in range(i0, len(P)):  # towards the shoulder
        j = int(np.searchsorted(s, s[i] + margin))
        if j >= len(P):
            break
        if x[j] - x[i] < _STEEP * (s[j] - s[i]):
            hi = i
            break
    for i in range(i0, -1, -1):  # towards the toe
        j = int(np.searchsorted(s, s[i] - margin, side="right")) - 1
        if j < 0:
            break
        if x[i] - x[j] < _STEEP * (s[i] - s[j]):
            lo = i
            break
    return P[lo : hi + 1] if hi - lo >= 2 else None


def _extend(Q, R, margin, sx=None):
    """Points continuing the end Q[-1] of the run Q (ordered towards that end) to the shell r = R:
    a parabola fitted in the frame of Q's total-least-squares line (a straight line where the fit
    is poor, never reaches the shell, or turns on the way within 10 deg of vertical or back, so
    that the continued surface stays a graph y(x); sx: the sense of x along Q, +1 or -1)."""
    u = _direction(Q)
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
        if np.any(sx * step[:, 0] < _STEEP * np.hypot(step[:, 0], step[:, 1])):
            return line
    return np.vstack([pts[1:j], end])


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


def _features(P, R) -> dict:
    s = _arclength(P)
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
    u = _direction(D[third])
    near = np.abs(t - s_star) <= 0.1 * L
    ui = _direction(D[near])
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


def _normal_offsets(Q, lines):
    """(n_lines, len(Q)) offsets of each polyline from the points Q along Q's normals (NaN: no line)."""
    from scipy.spatial import cKDTree

    T = np.gradient(Q, axis=0)
    T /= np.hypot(T[:, 0], T[:, 1])[:, None]
    N = np.c_[-T[:, 1], T[:, 0]]
    out = np.full((len(lines), len(Q)), np.nan)
    for k, P in enumerate(lines):
        if P is None:
            continue
        D = _resample(P, max(2000, 4 * len(P)))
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


def _half_spread(a, b):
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


def _total(stat, level, grid, rho, n_points, floor, grid_term):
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


def _band(Q, off, lv_lines, P2, h, continued):
    """The terms of the azimuthal profile's sigma: the frames' standard error (off: (n_frames, n)
    normal offsets), half the spread of the surfaces at the band's levels, the local RMS offset of
    the surface on the second grid P2 (the floor h / sqrt(12) where it has none), and n_eff from
    the frames' lag-1 autocorrelation over the measured (not continued) points."""
    stat = _sem(off, 0.0)
    lv = _normal_offsets(Q, lv_lines)
    level = _half_spread(lv[0], lv[1])
    floor = h / np.sqrt(12.0)
    if P2 is not None:
        grid, kind = _local_rms(_normal_offsets(Q, [P2])[0], _GRID_WINDOW), "re-extracted at the second cell size"
    else:
        grid, kind = np.full(len(Q), floor), "cell size / sqrt(12) (no surface on the second grid)"
    keep = ~np.asarray(continued, bool)
    return _total(stat, level, grid, _lag1(off[:, keep]), int(keep.sum()), floor, kind)


def _band_axial(ymean, yper, ylev, y2, h):
    """The terms of the axial profile's sigma (as ``_band``'s; heights y (m) per slab)."""
    stat = _sem(yper, 0.0)
    level = _half_spread(ylev[0] - ymean, ylev[1] - ymean)
    floor = h / np.sqrt(12.0)
    if np.isfinite(y2).any():
        grid, kind = _local_rms(y2 - ymean, 1), "re-extracted at the second cell size"
    else:
        grid, kind = np.full(len(ymean), floor), "cell size / sqrt(12) (no surface on the second grid)"
    return _total(stat, level, grid, _lag1(yper), len(ymean), floor, kind)


def _feature_sigma(value, vals, lv_vals, g_val, floor):
    """(total, stat, level, grid) standard deviation of one feature: the frames' standard error,
    half the spread at the band's levels, the change on the second grid (``floor`` without one)."""
    stat = float(_sem(np.asarray(vals, float)[:, None], 0.0)[0])
    d = [np.nan if v is None else v - value for v in lv_vals]
    level = float(_half_spread(np.array([d[0]]), np.array([d[1]]))[0])
    grid = floor if g_val is None else abs(g_val - value)
    return float(np.sqrt(stat**2 + level**2 + grid**2)), stat, level, float(grid)


# --------------------------------------------------------------------------- the extraction
def _scene_drum(scene):
    if getattr(scene, "sweep", None):
        raise InputError(f"{scene.source or 'scene'}: [sweep] describes several drums; give the scene of one drum")
    v = scene.values
    return float(v["drum.radius"]), float(v["drum.length"]), float(v["material.particle_diameter"])


def _bulk_and_level(field, grid: _Grid, R, d, kernel_radius):
    from scipy import ndimage
    from skimage.filters import threshold_otsu

    X, Y = np.meshgrid(grid.xc, grid.yc)
    disk = np.hypot(X, Y) < R
    vals = field[disk]
    if not np.any(vals > 0) or np.ptp(vals) == 0:
        return None, None
    t = threshold_otsu(vals)
    bed = (field > t) & disk
    k = int(np.ceil(2 * kernel_radius / abs(grid.hx))) + 1
    core = ndimage.binary_erosion(bed, iterations=k) & (np.hypot(X, Y) < R - 2 * d)
    use = core if core.sum() >= 10 else bed
    bulk = float(np.median(field[use]))
    return bulk, 0.5 * bulk


def extract_free_surface(
    data: ParticleData,
    scene,
    *,
    clockwise: bool = False,
    central_fraction: float = 0.5,
    origin: str | None = None,
    smoothing: float | None = None,
    axial_features: bool | None = None,
) -> FreeSurface:
    """The time-averaged free surface of particle, tracer or photo data (method in this module's docstring).

    Args:
        data: from ``read_particle_data``.
        scene: a ``jaxdrum.Scene``: its drum radius R and length L (m) and particle diameter d (m,
            used where the data carry no radius, and for the grid, kernel and margins); its fill
            is not used (the measured fill is reported).
        clockwise: the drum turned clockwise seen from +z (bed rising to the left): mirror x -> -x.
        central_fraction: the central part of the length whose particles make the azimuthal profile.
        origin: what the data are, for the provenance ("DEM output", "measurement"); default by kind.
        smoothing: standard deviation (m) of the Gaussian that smooths the field on top of the
            sphere kernel; default a quarter of a particle diameter.
        axial_features: extract the cross-section features per axial slab (step 7); default
            (None): for particle data (not a tracer) of a long drum, at least MIN_FEATURE_SLABS
            slabs of max(4 d, L/40).

    Returns a ``FreeSurface`` (metres, degrees). Raises ``InputError`` (one line) when no particle
    lies in the drum, no surface is found, or the bed rises to the left without ``clockwise``.
    """
    R, L, d_scene = _scene_drum(scene)
    src = data.source or "particle data"
    if not (0.0 < central_fraction <= 1.0):
        raise InputError(f"central_fraction = {central_fraction!r}: must be in (0, 1]")
    if clockwise:
        data = data.mirrored()
    if origin is None:
        origin = {
            "lammps": "simulation output (LAMMPS dump)",
            "csv": "particle snapshots (origin not stated)",
            "tracer": "measurement (positron emission particle tracking)",
            "image": "measurement (photo)",
        }[data.kind]
    if data.kind == "image":
        return _from_image(data, R, L, d_scene, src, clockwise, origin)
    pos = data.positions
    if data.radius is not None:
        rad = data.radius
        d = 2.0 * float(np.mean(rad)) if np.all(rad > 0) else d_scene
    else:
        rad = np.full(len(pos), 0.5 * d_scene)
        d = d_scene
    a = 0.5 * d
    r_xy = np.hypot(pos[:, 0], pos[:, 1])
    tol = 0.5 * d
    ind = (r_xy <= R + tol) & (pos[:, 2] >= -tol) & (pos[:, 2] <= L + tol)
    if not ind.any():
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        raise InputError(
            f"{src}: no particles inside the drum (R = {R:g} m, 0 <= z <= L = {L:g} m) in any of {data.n_frames} frame(s); "
            f"the data span x {lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g}, z {lo[2]:g}..{hi[2]:g}: coordinates must be metres with the axis at x = y = 0"
        )
    pos, rad = pos[ind], rad[ind]
    frame = data.frame[ind]
    nf = data.n_frames
    tracer = data.kind == "tracer"
    w_all = data.weight[ind] if tracer else (4.0 / 3.0) * np.pi * rad**3
    unit = "time blocks" if tracer else "frames"
    h = max(d / 4.0, 2.0 * R / MAX_CELLS)
    z0, z1 = 0.5 * L * (1 - central_fraction), 0.5 * L * (1 + central_fraction)
    sel = (pos[:, 2] >= z0) & (pos[:, 2] <= z1)
    if not sel.any():
        raise InputError(
            f"{src}: no particles in the central part of the drum, {z0:g} <= z <= {z1:g} m (central_fraction {central_fraction:g})"
        )
    ka = a
    if tracer:
        ka = max(a, R * np.sqrt(_TRACER_COUNT / sel.sum()))
    smooth = 0.25 * d if smoothing is None else float(smoothing)
    slab = z1 - z0
    present = np.bincount(frame[sel], minlength=nf) > 0
    if tracer:
        tot = np.bincount(frame, weights=w_all, minlength=nf)  # time per block (s), whole length
        tot = np.where(tot > 0, tot, 1.0)

    def field_at(hh):
        """(grid, kernel, per-frame field, bulk) of the cross-section on cells of size hh (m)."""
        nn = int(np.ceil(2 * R / hh)) + 2
        g = _Grid(-0.5 * (nn - 1) * hh, -0.5 * (nn - 1) * hh, hh, hh, nn, nn)
        kk = _kernel(ka, hh, smooth)
        raw = _deposit(pos[sel, 0], pos[sel, 1], w_all[sel], frame[sel], nf, g, kk)
        raw = raw / (hh * hh * slab * (tot[:, None, None] if tracer else 1.0))
        pf = _normalise(raw, _coverage(g, R - a, kk)[None])
        # the bulk value comes from cells 2 d inside the shell, whose kernel the shell does not cut
        bk, _ = _bulk_and_level(pf[present].mean(axis=0), g, R, d, ka)
        if bk is None or not bk > 0:
            return g, kk, None, None
        return g, kk, _cap(pf, raw, bk), bk

    grid, kern, per, bulk = field_at(h)
    if bulk is None:
        raise InputError(f"{src}: the field of the central part is uniform: no bed and no free surface to find")
    level = LEVEL * bulk
    n = grid.nx
    mean = per[present].mean(axis=0)
    margin = _MARGIN * d
    # above the shoulder the shell, moving up out of the bed, carries particles (a rough shell: a
    # layer touching it); they reach the field up to a kernel support beyond their centres, which
    # lie at least a from the shell: the shoulder end is cut that far from the shell
    shoulder_margin = max(margin, a + ka + 3.0 * smooth)
    info = {}
    P = _surface_line(mean, grid, level, R, margin, shoulder_margin, info=info)
    if P is None:
        raise InputError(
            f"{src}: no free surface: the {'occupancy' if tracer else 'solids fraction'} never crosses half its bulk value inside the drum"
        )
    feats = _features(P, R)
    if feats["x_end"] < feats["x_start"]:
        raise InputError(
            f"{src}: the bed rises to the left (shoulder at x = {feats['x_end']:.4g} m, toe at x = {feats['x_start']:.4g} m): "
            f"the drum turns {'counter-clockwise' if clockwise else 'clockwise'} seen from +z; "
            f"{'drop' if clockwise else 'pass'} --clockwise (clockwise={not clockwise}) to mirror it"
        )
    n_pts = int(np.clip(round(_arclength(P)[-1] / d), 21, 201))
    Q, continued = _resample_marked(P, n_pts, info["graph_arc"])
    lines, fts = [], []
    for f in range(nf):
        Pf = (
            _surface_line(per[f], grid, level, R, margin, shoulder_margin, x_range=info["x_range"])
            if present[f]
            else None
        )
        lines.append(Pf)
        fts.append(_features(Pf, R) if Pf is not None else None)
    off = _normal_offsets(Q, lines)
    n_used = sum(p is not None for p in lines)
    # systematic band 1: the level (35 % and 65 % of the bulk value instead of 50 %)
    lv_lines = [_surface_line(mean, grid, f * bulk, R, margin, shoulder_margin) for f in LEVEL_BAND]
    # systematic band 2: the grid (the whole extraction again on cells GRID_FACTOR times larger)
    h2 = GRID_FACTOR * h
    grid2, kern2, per2, bulk2 = field_at(h2)
    P2 = None
    if bulk2 is not None:
        P2 = _surface_line(per2[present].mean(axis=0), grid2, LEVEL * bulk2, R, margin, shoulder_margin)
    del per2
    parts = _band(Q, off, lv_lines, P2, h, continued)
    sig, sig_parts = {}, {}
    feats_lv = [_features(p, R) if p is not None else None for p in lv_lines]
    feats_g = _features(P2, R) if P2 is not None else None
    for k in feats:
        vals = [ft[k] if ft is not None else np.nan for ft in fts]
        fl = 0.0 if k == "fill" or k.startswith("repose") else h / np.sqrt(12.0)
        total, *sig_parts[k] = _feature_sigma(
            feats[k],
            vals,
            [ft[k] if ft is not None else None for ft in feats_lv],
            None if feats_g is None else feats_g[k],
            fl,
        )
        sig[k] = total

    # axial profile: slabs over the whole length, the column at x = x_mid
    wz = max(2.0 * d, L / 40.0)
    n_slabs = max(3, int(L // wz))
    edges = np.linspace(0.0, L, n_slabs + 1)
    xm = feats["x_mid"]
    # the length of each slab where centres can lie (a from the end walls): the end slabs are not
    # diluted by the layer next to the wall that no centre reaches
    span = np.clip(np.minimum(edges[1:], L - a) - np.maximum(edges[:-1], a), 0.25 * np.diff(edges), None)

    def axial_at(g, hh, kk, bk):
        """Surface heights y (not + R) of the slabs' columns at x_mid on cells of size hh: the mean
        field's (n_slabs,), each frame's (nf, n_slabs), the mean at the band's levels (2, n_slabs)."""
        half = ka + 3 * hh
        ncol = 2 * int(np.ceil(half / hh)) + 1
        sgrid = _Grid(xm - (ncol // 2) * hh, g.y0, hh, hh, ncol, g.ny)
        strip = np.abs(pos[:, 0] - xm) <= half + ka
        zs = np.clip(np.searchsorted(edges, pos[strip, 2], side="right") - 1, 0, n_slabs - 1)
        grp = zs * nf + frame[strip]
        F = _deposit(pos[strip, 0], pos[strip, 1], w_all[strip], grp, n_slabs * nf, sgrid, kk)
        F = F.reshape(n_slabs, nf, g.ny, ncol)
        F = F / (hh * hh * span[:, None, None, None] * (tot[None, :, None, None] if tracer else 1.0))
        F = _cap(_normalise(F, _coverage(sgrid, R - a, kk)[None, None]), F, bk)
        cnt = np.bincount(grp, minlength=n_slabs * nf).reshape(n_slabs, nf) > 0
        j = ncol // 2  # the column centred on x_mid
        ym, yp, yl = np.full(n_slabs, np.nan), np.full((nf, n_slabs), np.nan), np.full((2, n_slabs), np.nan)
        for s in range(n_slabs):
            if cnt[s].any():
                col = F[s][cnt[s]].mean(axis=0)[:, j]
                ym[s] = _crossing(col, g.yc, LEVEL * bk, feats["y_mid"])
                for i, f in enumerate(LEVEL_BAND):
                    yl[i, s] = _crossing(col, g.yc, f * bk, feats["y_mid"])
            for f in range(nf):
                if cnt[s, f]:
                    yp[f, s] = _crossing(F[s, f][:, j], g.yc, LEVEL * bk, feats["y_mid"])
        return ym, yp, yl

    ymean, yper, ylev = axial_at(grid, h, kern, bulk)
    good = np.isfinite(ymean)
    if not good.any():
        raise InputError(f"{src}: no axial slab has a surface crossing at x = x_mid = {xm:.4g} m")
    ym2 = axial_at(grid2, h2, kern2, bulk2)[0] if bulk2 is not None else np.full(n_slabs, np.nan)
    zc = 0.5 * (edges[1:] + edges[:-1])
    parts_ax = _band_axial(ymean[good], yper[:, good], ylev[:, good], ym2[good], h)
    # density in the (z, y) plane near x_mid, for the figure
    nz_img = max(int(round(L / h)), 20)
    zgrid = _Grid(0.5 * L / nz_img, grid.y0, L / nz_img, h, nz_img, n)
    near = np.abs(pos[:, 0] - xm) <= 2 * d
    A = _deposit(pos[near, 2], pos[near, 1], w_all[near], np.zeros(near.sum(), np.int64), 1, zgrid, kern)[0]
    settings = {
        "cell_size_m": h,
        "second_cell_size_m": h2,
        "kernel_radius_m": ka,
        "smoothing_m": smooth,
        "particle_diameter_m": d,
        "central_z_m": [z0, z1],
        "central_fraction": central_fraction,
        "wall_margin_m": margin,
        "shoulder_margin_m": shoulder_margin,
        "level_fraction_of_bulk": LEVEL,
        "level_band_fractions_of_bulk": list(LEVEL_BAND),
        "slab_width_m": float(L / n_slabs),
        "n_slabs": n_slabs,
        "slabs_without_surface": int((~good).sum()),
        "points_in_drum": int(ind.sum()),
        "points_outside_drum": int((~ind).sum()),
        "n_profile_points": n_pts,
        "n_continued_points": int(continued.sum()),
    }
    wf = max(FEATURE_SLAB_D * d, L / 40.0)
    if axial_features is None:
        axial_features = not tracer and int(L // wf) >= MIN_FEATURE_SLABS
    feats_z = None
    if axial_features:
        if tracer or int(L // wf) < MIN_FEATURE_SLABS:
            raise InputError(
                f"{src}: axial features need particle data of a drum at least {MIN_FEATURE_SLABS} slabs of "
                f"{wf:.4g} m long (L = {L:g} m)"
            )
        feats_z = _slab_features(
            pos, w_all, frame, nf, R, L, a, wf, grid, kern, bulk, margin, shoulder_margin, present, h
        )
    return FreeSurface(
        x=Q[:, 0],
        y=Q[:, 1],
        sigma=parts["sigma"],
        z=zc[good],
        y_axial=ymean[good] + R,
        sigma_axial=parts_ax["sigma"],
        **{k: float(v) for k, v in feats.items()},
        sigmas=sig,
        radius=R,
        length=L,
        particle_diameter=d,
        n_frames=int(present.sum()),
        unit=unit,
        n_used=n_used,
        mirrored=bool(clockwise),
        kind=data.kind,
        source=data.source,
        origin=origin,
        bulk=bulk,
        level=level,
        field=mean,
        field_x=grid.xc,
        field_y=grid.yc,
        axial_field=A / max(A.max(), 1e-300),
        axial_z=zgrid.xc,
        axial_y=zgrid.yc,
        settings=settings,
        continued=continued,
        sigma_parts=parts,
        sigma_parts_axial=parts_ax,
        plane="mid",
        feature_sigma_parts=sig_parts,
        axial_features=feats_z,
    )


def _slab_features(pos, w, frame, nf, R, L, a, width, grid, kern, bulk, margin, shoulder_margin, present, h):
    """Step 7: the cross-section features (y_mid, y_end, angle) of each axial slab, with sigmas."""
    n_slabs = int(L // width)
    edges = np.linspace(0.0, L, n_slabs + 1)
    span = np.clip(np.minimum(edges[1:], L - a) - np.maximum(edges[:-1], a), 0.25 * np.diff(edges), None)
    zs = np.clip(np.searchsorted(edges, pos[:, 2], side="right") - 1, 0, n_slabs - 1)
    cover = _coverage(grid, R - a, kern)[None]
    level = LEVEL * bulk
    floor_len = h / np.sqrt(12.0)
    keys = {"y_mid": "y_mid", "y_end": "y_end", "angle": "repose_angle"}
    rows, z_ok, used = [], [], []
    for s in range(n_slabs):
        m = zs == s
        raw = _deposit(pos[m, 0], pos[m, 1], w[m], frame[m], nf, grid, kern) / (h * h * span[s])
        F = _cap(_normalise(raw, cover), raw, bulk)
        here = present & (np.bincount(frame[m], minlength=nf) > 0)
        if not here.any():
            continue
        mean = F[here].mean(axis=0)
        info: dict = {}
        P = _surface_line(mean, grid, level, R, margin, shoulder_margin, info=info)
        if P is None:
            continue
        ft = _features(P, R)
        fts = []
        for f in np.flatnonzero(here):
            Pf = _surface_line(F[f], grid, level, R, margin, shoulder_margin, x_range=info["x_range"])
            fts.append(_features(Pf, R) if Pf is not None else None)
        flv = [_surface_line(mean, grid, fr * bulk, R, margin, shoulder_margin) for fr in LEVEL_BAND]
        flv = [_features(q, R) if q is not None else None for q in flv]
        row = {}
        for name, k in keys.items():
            row[name] = (
                ft[k],
                *_feature_sigma(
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


def _from_image(data: ParticleData, R, L, d, src, mirrored, origin) -> FreeSurface:
    from skimage.filters import threshold_otsu

    g = data.image
    cx, cy = data.centre_px
    rpx = data.radius_px
    s = R / rpx
    hgt, wid = g.shape
    grid = _Grid(-cx * s, cy * s, s, -s, wid, hgt)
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
    P = _surface_line(field, grid, level, R, margin, info=info)
    if P is None:
        raise InputError(f"{src}: no bed/air boundary inside the drum circle (Otsu threshold {t:.3g})")
    feats = _features(P, R)
    if feats["x_end"] < feats["x_start"]:
        raise InputError(
            f"{src}: the bed rises to the left (shoulder at x = {feats['x_end']:.4g} m, toe at x = {feats['x_start']:.4g} m): "
            f"{'drop' if mirrored else 'pass'} --clockwise (clockwise={not mirrored}) to mirror it"
        )
    n_pts = int(np.clip(round(_arclength(P)[-1] / (4 * s)), 21, 201))
    Q, continued = _resample_marked(P, n_pts, info["graph_arc"])
    floor = s / np.sqrt(12.0)
    # the level band: the grey levels 35 % and 65 % of the way from the air's mean to the bed's
    # (the Otsu threshold plays the half-bulk level)
    inside = r < R
    bed_mean = float(np.mean(field[inside & (field > level)]))
    air_mean = float(np.mean(field[inside & (field <= level)]))
    lv_lines = [_surface_line(field, grid, air_mean + f * (bed_mean - air_mean), R, margin) for f in LEVEL_BAND]
    lv = _normal_offsets(Q, lv_lines)
    parts = _total(
        np.zeros(n_pts),
        _half_spread(lv[0], lv[1]),
        np.full(n_pts, floor),
        float("nan"),
        int((~continued).sum()),
        floor,
        "pixel size / sqrt(12)",
    )
    feats_lv = [_features(p, R) if p is not None else None for p in lv_lines]
    sig, sig_parts = {}, {}
    for k in feats:
        fl = 0.0 if k == "fill" or k.startswith("repose") else floor
        total, *sig_parts[k] = _feature_sigma(
            feats[k], [np.nan], [ft[k] if ft is not None else None for ft in feats_lv], None, fl
        )
        sig[k] = total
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
