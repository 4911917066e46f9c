"""Steps 1 and 2 of the extraction (``jaxdrum._particles.extract``): the grid of the cross-section,
the particles deposited on it through a smoothed sphere kernel, the shell correction (normalised
convolution, capped at the bulk value), and the bulk value and level of the field."""

from __future__ import annotations

import dataclasses

import numpy as np

#: grid cells across the drum diameter at most
MAX_CELLS = 400
#: tracer locations per kernel area (pi R^2 / n_slab per location)
TRACER_COUNT = 300.0
#: the surface's level (fraction of the bulk value)
LEVEL = 0.5


@dataclasses.dataclass(frozen=True)
class Grid:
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


def smoothed_kernel(a: float, h: float, smoothing: float = 0.0) -> np.ndarray:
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


def deposit(x, y, w, group, n_groups, grid: Grid, kernel) -> np.ndarray:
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


def coverage(grid: Grid, R_centres: float, kernel) -> np.ndarray:
    """Fraction of each cell's kernel footprint where a centre can lie (r < R_centres): the
    normalisation that keeps the field at its bulk value up to the shell (normalised convolution)."""
    from scipy.signal import fftconvolve

    X, Y = np.meshgrid(grid.xc, grid.yc)
    allowed = (np.hypot(X, Y) < R_centres).astype(float)
    if kernel.size == 1:
        return allowed
    return np.clip(fftconvolve(allowed, kernel, mode="same"), 0.0, 1.0)


def normalise(F, cover):
    """F / coverage where the coverage is above 0.25 (inside the shell), F elsewhere."""
    return np.where(cover > 0.25, F / np.maximum(cover, 0.25), F)


def cap(corrected, raw, bulk):
    """The shell correction limited to what a full kernel of bed holds: a corrected cell may rise
    to the bulk value but not beyond it (nor below its uncorrected value). Dividing by the coverage
    assumes centres spread evenly up to r = R - a; the shell orders them into a layer at R - a,
    so the outermost cells, whose kernel sees little besides that layer, would be amplified well
    past the bulk (to solids fractions above 1), and a sparse layer carried up the shell above the
    bed past half the bulk value."""
    return np.minimum(corrected, np.maximum(raw, bulk))


def bulk_and_level(field, grid: Grid, R, d, kernel_radius):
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


@dataclasses.dataclass(frozen=True)
class Bed:
    """The particle centres inside the drum and what each deposits on the field (SI units).

    Attributes:
        pos: (n, 3) centres (m), axis z from the end wall, the axis at x = y = 0.
        weight: (n,) what each deposits: the sphere's volume (m^3), or a tracer location's
            residence time (s).
        frame: (n,) the frame (tracer: time block) of each centre.
        n_frames: frames (time blocks) of the data.
        radius: drum radius R (m).
        length: drum length L (m).
        diameter: particle diameter d (m); ``a`` = d / 2 its radius.
        tracer: the data are a tracer's locations (an occupancy density, not a solids fraction).
        block_time: a tracer's time per block (s, over the whole length; 1 where none), else None.
        n_inside: data points inside the drum (with a tolerance of d / 2).
        n_outside: data points outside it (left out).
    """

    pos: np.ndarray
    weight: np.ndarray
    frame: np.ndarray
    n_frames: int
    radius: float
    length: float
    diameter: float
    a: float
    tracer: bool
    block_time: np.ndarray | None
    n_inside: int
    n_outside: int


@dataclasses.dataclass(frozen=True)
class Section:
    """The central part of the drum whose particles make the cross-section field (step 1).

    Attributes:
        bed: the particles inside the drum.
        inside: (n,) bool: those of ``bed`` in the central part, z0 <= z <= z1.
        z_range: (z0, z1) (m).
        present: (n_frames,) bool: the frames with a particle in the central part.
        kernel_radius: radius of the sphere kernel (m): a, or for a tracer a kernel that holds
            ``TRACER_COUNT`` locations.
        smoothing: standard deviation of the Gaussian on top of the sphere kernel (m).
    """

    bed: Bed
    inside: np.ndarray
    z_range: tuple[float, float]
    present: np.ndarray
    kernel_radius: float
    smoothing: float


def section_field(sec: Section, cell: float) -> tuple[Grid, np.ndarray, np.ndarray | None, float | None]:
    """The cross-section field of the central part on cells of ``cell`` (m) (steps 1 and 2).

    Args:
        sec: the central part and its kernel.
        cell: the cell size h (m).

    Returns:
        (grid, kernel, per-frame field (n_frames, ny, nx), bulk value); the last two None where
        the field is uniform (no bed).
    """
    b = sec.bed
    R, a, d, ka = b.radius, b.a, b.diameter, sec.kernel_radius
    nn = int(np.ceil(2 * R / cell)) + 2
    g = Grid(-0.5 * (nn - 1) * cell, -0.5 * (nn - 1) * cell, cell, cell, nn, nn)
    kk = smoothed_kernel(ka, cell, sec.smoothing)
    sel = sec.inside
    raw = deposit(b.pos[sel, 0], b.pos[sel, 1], b.weight[sel], b.frame[sel], b.n_frames, g, kk)
    z0, z1 = sec.z_range
    raw = raw / (cell * cell * (z1 - z0) * (b.block_time[:, None, None] if b.tracer else 1.0))
    pf = normalise(raw, coverage(g, R - a, kk)[None])
    # the bulk value comes from cells 2 d inside the shell, whose kernel the shell does not cut
    bk, _ = bulk_and_level(pf[sec.present].mean(axis=0), g, R, d, ka)
    if bk is None or not bk > 0:
        return g, kk, None, None
    return g, kk, cap(pf, raw, bk), bk
