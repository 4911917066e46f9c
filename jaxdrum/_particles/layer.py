"""The flowing layer of particle data: its thickness h and surface velocity along the free surface.

What is measured
----------------
Coordinates as in ``jaxdrum._particles.readers`` (axis z from 0 to L, gravity along -y, the drum
turning counter-clockwise seen from +z, bed rising to the right; a drum turning clockwise is
mirrored, x -> -x and vx -> -vx, first). A LAMMPS custom dump with velocity columns ``vx vy vz``
(m/s) besides ``x y z`` is read twice by ``readers.read_lammps_dump`` (the second time with the
velocity columns named x y z), so every check of the reader applies to both.

1. **Frame.** The particles of the central part of the length (``|z - L/2| <= central_fraction
   L/2``, the central half by default, as the surface extraction) are referred to the
   time-averaged free surface (``extract_free_surface``'s profile, or one given), smoothed along
   its arc by a Gaussian of ``SMOOTH_D`` = 2 d (the mean surface's wiggles over a few d would fan
   its normals out and leave deep bins empty): each centre's nearest point on that curve gives its arc length s from the toe, the local unit tangent
   t (pointing to the shoulder) and its depth n below the surface, measured along the local
   normal (positive into the bed). Its velocity along the surface is u = -v . t: positive
   downslope, towards the toe, the direction of the flowing layer.
2. **Stations and depth bins.** Stations of width ``station_width`` (2 d by default) along the
   measured part of the surface (not the points the extraction continued to the shell), depth
   bins of ``depth_bin`` (d / 2) from -d to ``max_depth`` (R / 2). In each frame, and over all
   frames, the particle-weighted mean u of each bin (the mean over centres, so a solids-fraction
   weighted velocity).
3. **Layer thickness h.** The depth where the velocity along the surface changes sign: from the
   top of the profile down, the first depth where the downslope velocity u(n) of the
   time-averaged profile crosses zero (linear interpolation between bin centres). Above it the
   grains flow down the slope; below it the bed is carried up the slope by the rotation (its
   velocity along the surface is omega times its distance from the axis measured along the normal,
   upslope wherever the surface lies below the axis, fill < 0.5). This is the definition of the
   rotating-drum literature's layer thickness, the depth of zero streamwise velocity (Orpe &
   Khakhar, Phys. Rev. E 64, 031302, 2001, and J. Fluid Mech. 571, 2007; GDR MiDi, Eur. Phys. J. E
   14, 341, 2004, section on rotating drums) [recalled from those papers, whose texts were not
   read here: check before quoting]. It is also the model's h (``jaxdrum.layer_profile``): the
   depth where the layer's shear stress reaches yield and its velocity relative to the bed
   vanishes; the two differ by the bed's own velocity at the interface, omega times the interface's
   distance from the axis (a small fraction of the layer's velocity at the speeds of interest). A
   station whose top bin does not flow downslope, or whose profile never turns, has h = NaN.
   For fill > 0.5 (the surface above the axis) the rotation itself moves the top of the bed
   downslope and the sign change is no longer the layer's base: not used there.
4. **Surface velocity.** The mean u of the particles of the top layer: centres from half a
   diameter above the surface line to one diameter below it (``top_layer`` = (-0.5, 1.0) d). The
   **depth-averaged velocity** of the layer is the mean u of the centres from -d/2 to h (the
   model's u is a depth average: for the model's own profile the surface velocity is 7/3 of it).
5. **Uncertainty** (as the surface extraction's step 6). Each quantity is computed on every frame
   alone; ``sigma_stat`` is the standard error of the frames' values, std / sqrt(n_frames) (frames
   as independent); ``sigma_bin`` the bin-size systematic, the running RMS over 5 stations of the
   change when the depth bins, the stations and the top layer are all 1.5 times larger (for h, in
   quadrature with depth_bin / sqrt(12): the zero lies between two bin centres, and where the
   profile jumps there, from the layer's last downslope velocity to the bed's upslope one, linear
   interpolation cannot place it closer; a synthetic layer over a rotating bed showed that bias,
   0.13 d at bins of d / 2); the
   total ``sigma = sqrt((1 + rho) / (1 - rho)) sqrt(sigma_stat^2 + sigma_bin^2)`` with rho the
   pooled lag-1 autocorrelation along the stations of the frames' fluctuations about their mean
   (clipped to [0, 0.9]): n_eff = n (1 - rho) / (1 + rho) independent stations, as the surface's
   sigma.

All lengths in m, velocities in m/s.
"""

from __future__ import annotations

import dataclasses
import gzip
import os
import re
from pathlib import Path

import numpy as np

from .._errors import InputError
from .readers import read_lammps_dump

#: largest lag-1 autocorrelation used for n_eff (as the surface extraction's)
RHO_MAX = 0.9
#: the second bin size (times the first) for the bin-size systematic, and the running RMS half-width
BIN_FACTOR = 1.5
_BIN_WINDOW = 2
#: the top layer, in particle diameters of depth below the surface (centres)
TOP_LAYER = (-0.5, 1.0)
#: the surface curve is smoothed (Gaussian along its arc, this many d) before particles are referred
#: to it: a wiggle of the mean surface over a few d fans its normals out and leaves deep bins empty
SMOOTH_D = 2.0
#: fewest particles (over all frames) for a depth bin of the time-averaged profile to count
MIN_BIN_COUNT = 3


@dataclasses.dataclass(frozen=True)
class FlowingLayerProfile:
    """The flowing layer along the free surface of particle data (module docstring for the method).

    Attributes:
        s: (n,) arc length of each station's centre along the surface from the toe (m).
        x, y: (n,) the surface point at each station (m, origin on the axis).
        xi: (n,) the station's position along the surface's chord (toe to shoulder), from the
            chord's midpoint (m).
        h, sigma_h: layer thickness (m, the depth of zero velocity along the surface) and its sigma.
        u_surface, sigma_u_surface: mean velocity along the surface, downslope, of the top layer (m/s).
        u_mean, sigma_u_mean: depth-averaged (particle-weighted) velocity over 0..h (m/s).
        sigma_parts: for each of ``h``, ``u_surface``, ``u_mean``: ``sigma_stat``, ``sigma_bin``
            (arrays), ``rho_lag1``, ``n_eff``, ``inflation``.
        depth: (m,) depth bin centres (m); velocity: (n, m) the time-averaged u(depth) (m/s, NaN
            where a bin holds fewer than MIN_BIN_COUNT centres); count: (n, m) centres per bin
            over all frames.
        n_frames: frames used. settings: the method's numbers. definition: what h and u are.
        source: the dump.
    """

    s: np.ndarray
    x: np.ndarray
    y: np.ndarray
    xi: np.ndarray
    h: np.ndarray
    sigma_h: np.ndarray
    u_surface: np.ndarray
    sigma_u_surface: np.ndarray
    u_mean: np.ndarray
    sigma_u_mean: np.ndarray
    sigma_parts: dict
    depth: np.ndarray
    velocity: np.ndarray
    count: np.ndarray
    n_frames: int
    settings: dict
    definition: dict
    source: str | None


# --------------------------------------------------------------------------- reading
def _text(p: Path) -> str:
    try:
        raw = p.read_bytes()
    except OSError as err:
        raise InputError(f"{p}: cannot read ({err.strerror or err})") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as err:
            raise InputError(f"{p}: truncated or corrupt gzip file ({err})") from None
    return raw.decode("utf-8", errors="replace")


def dump_has_velocities(path: str | os.PathLike) -> bool:
    """True when ``path`` is a LAMMPS dump (text or gzip) whose first ``ITEM: ATOMS`` line names
    ``vx vy vz`` (read up to that line only); False for any other file."""
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            gz = fh.read(2) == b"\x1f\x8b"
        opener = gzip.open if gz else open
        with opener(p, "rt", encoding="utf-8", errors="replace") as fh:
            for i, line in enumerate(fh):
                if line.startswith("ITEM: ATOMS"):
                    return all(c in line.split() for c in ("vx", "vy", "vz"))
                if i > 100_000:
                    break
    except (OSError, EOFError):
        return False
    return False


_RENAME = {"x": "px", "y": "py", "z": "pz", "vx": "x", "vy": "y", "vz": "z"}


def read_dump_velocities(path: str | os.PathLike):
    """(ParticleData of the positions, (N, 3) velocities in m/s) of a LAMMPS dump with ``vx vy vz``."""
    p = Path(path)
    text = _text(p)
    head = re.search(r"^ITEM: ATOMS(.*)$", text, flags=re.M)
    cols = head.group(1).split() if head else []
    missing = [c for c in ("vx", "vy", "vz") if c not in cols]
    if head and missing:
        raise InputError(
            f"{p}: ITEM: ATOMS lacks {', '.join(missing)}: the flowing layer needs velocities "
            f"(dump columns id x y z radius vx vy vz), got {' '.join(cols)}"
        )
    data = read_lammps_dump(p, text=text)

    def rename(m):
        return "ITEM: ATOMS " + " ".join(_RENAME.get(c, c) for c in m.group(1).split())

    vel = read_lammps_dump(p, text=re.sub(r"^ITEM: ATOMS(.*)$", rename, text, flags=re.M)).positions
    return data, vel


# --------------------------------------------------------------------------- helpers
def _lag1(v):
    """Pooled lag-1 autocorrelation along axis 1 of the fluctuations about the mean over axis 0
    (each column scaled by its standard deviation); NaN with fewer than 3 rows or 10 pairs."""
    v = np.asarray(v, float)
    if v.ndim != 2 or v.shape[0] < 3 or v.shape[1] < 3:
        return float("nan")
    with np.errstate(invalid="ignore", divide="ignore"):
        cnt = np.sum(np.isfinite(v), axis=0)
        mean = np.where(cnt > 0, np.nansum(v, axis=0) / np.maximum(cnt, 1), np.nan)
        e = v - mean
        sd = np.sqrt(np.where(cnt > 0, np.nansum(e**2, axis=0) / np.maximum(cnt, 1), np.nan))
        e = e / np.where(sd > 0, sd, np.nan)
    a, b = e[:, :-1], e[:, 1:]
    ok = np.isfinite(a) & np.isfinite(b)
    if ok.sum() < 10:
        return float("nan")
    return float(np.sum(a[ok] * b[ok]) / np.sqrt(np.sum(a[ok] ** 2) * np.sum(b[ok] ** 2)))


def _sem(per_frame):
    v = np.asarray(per_frame, float)
    n = np.sum(np.isfinite(v), axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        cnt = np.maximum(n, 1)
        mean = np.nansum(v, axis=0) / cnt
        var = np.nansum((v - mean) ** 2, axis=0) / np.maximum(n - 1, 1)
    return np.where(n >= 2, np.sqrt(var / cnt), np.nan)


def _local_rms(v, half):
    """RMS of the finite values of v within +-half stations of each station (same length as v,
    also when v has fewer than 2 half + 1 stations, where ``np.convolve(..., "same")`` would
    return the kernel's length)."""
    ok = np.isfinite(v)
    v2 = np.where(ok, v, 0.0) ** 2
    k = np.ones(2 * half + 1)
    n = len(v2)

    def window_sum(a):
        return np.convolve(a, k, "full")[half : half + n]

    with np.errstate(invalid="ignore", divide="ignore"):
        return np.sqrt(window_sum(v2) / window_sum(ok.astype(float)))


def _total(value, per_frame, alt, floor=0.0):
    stat = _sem(per_frame)
    bin_ = np.sqrt(np.nan_to_num(_local_rms(alt - value, _BIN_WINDOW)) ** 2 + floor**2)
    rho = _lag1(per_frame)
    r = float(np.clip(rho, 0.0, RHO_MAX)) if np.isfinite(rho) else 0.0
    infl = float(np.sqrt((1.0 + r) / (1.0 - r)))
    n = int(np.sum(np.isfinite(value)))
    total = infl * np.sqrt(np.nan_to_num(stat) ** 2 + np.nan_to_num(bin_) ** 2)
    total = np.where(np.isfinite(value), total, np.nan)
    parts = {
        "sigma_stat": stat,
        "sigma_bin": bin_,
        "rho_lag1": float(rho),
        "n_points": n,
        "n_eff": n * (1.0 - r) / (1.0 + r),
        "inflation": infl,
    }
    return total, parts


def _zero_depth(u, depth):
    """Depth of the first downward sign change (positive to non-positive) of u (NaN if none;
    NaN bins skipped; NaN when the first finite bin does not flow downslope)."""
    ok = np.isfinite(u)
    if ok.sum() < 2:
        return np.nan
    uu, dd = u[ok], depth[ok]
    if uu[0] <= 0:
        return np.nan
    k = np.nonzero(uu <= 0)[0]
    if not len(k):
        return np.nan
    j = k[0]
    return float(dd[j - 1] + (dd[j] - dd[j - 1]) * uu[j - 1] / (uu[j - 1] - uu[j]))


def _surface_frame(sx, sy, smooth, n_dense=4000):
    from scipy.ndimage import gaussian_filter1d

    P = np.c_[sx, sy]
    seg = np.hypot(*np.diff(P, axis=0).T)
    arc = np.r_[0.0, np.cumsum(seg)]
    sd = np.linspace(0.0, arc[-1], n_dense)
    D = np.c_[np.interp(sd, arc, P[:, 0]), np.interp(sd, arc, P[:, 1])]
    if smooth > 0:
        D = gaussian_filter1d(D, smooth / (sd[1] - sd[0]), axis=0, mode="nearest")
    T = np.gradient(D, sd, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    return arc, sd, D, T


def _profiles(s, n, u, frame, nf, edges, dedges, top, min_count):
    """Per station: the time-averaged h, u_surface, u_mean, and the same per frame."""
    ns, nd = len(edges) - 1, len(dedges) - 1
    si = np.digitize(s, edges) - 1
    di = np.digitize(n, dedges) - 1
    ok = (si >= 0) & (si < ns) & (di >= 0) & (di < nd)
    si, di, uu, fr, nn = si[ok], di[ok], u[ok], frame[ok], n[ok]
    flat = si * nd + di
    cnt = np.bincount(flat, minlength=ns * nd).reshape(ns, nd)
    sm = np.bincount(flat, weights=uu, minlength=ns * nd).reshape(ns, nd)
    with np.errstate(invalid="ignore", divide="ignore"):
        vel = np.where(cnt >= min_count, sm / cnt, np.nan)
    fcnt = np.bincount(fr * ns * nd + flat, minlength=nf * ns * nd).reshape(nf, ns, nd)
    fsm = np.bincount(fr * ns * nd + flat, weights=uu, minlength=nf * ns * nd).reshape(nf, ns, nd)
    with np.errstate(invalid="ignore", divide="ignore"):
        fvel = np.where(fcnt > 0, fsm / fcnt, np.nan)
    dc = 0.5 * (dedges[1:] + dedges[:-1])
    h = np.array([_zero_depth(vel[k], dc) for k in range(ns)])
    hf = np.array([[_zero_depth(fvel[f, k], dc) for k in range(ns)] for f in range(nf)])

    def mean_in(lo, hi, frame_sel=None):
        out = np.full(ns, np.nan)
        sel = frame_sel if frame_sel is not None else np.ones_like(si, bool)
        for k in range(ns):
            if not np.isfinite(hi[k]):
                continue
            m = sel & (si == k) & (nn >= lo) & (nn < hi[k])
            if m.any():
                out[k] = float(np.mean(uu[m]))
        return out

    top_hi = np.full(ns, top[1])
    us = mean_in(top[0], top_hi)
    um = mean_in(top[0], h)
    usf = np.array([mean_in(top[0], top_hi, fr == f) for f in range(nf)])
    umf = np.array([mean_in(top[0], h, fr == f) for f in range(nf)])
    return dict(h=h, hf=hf, us=us, usf=usf, um=um, umf=umf, vel=vel, cnt=cnt, depth=dc)


# --------------------------------------------------------------------------- the measurement
def extract_flowing_layer(
    path: str | os.PathLike,
    scene,
    surface=None,
    *,
    clockwise: bool = False,
    central_fraction: float = 0.5,
    station_width: float | None = None,
    depth_bin: float | None = None,
    max_depth: float | None = None,
) -> FlowingLayerProfile:
    """The flowing layer of a LAMMPS dump with velocities (method in this module's docstring).

    Args:
        path: a LAMMPS custom dump (text or gzip) with columns ``x y z vx vy vz`` (m, m/s).
        scene: a ``jaxdrum.Scene`` of the drum (radius, length, particle diameter, m).
        surface: the time-averaged free surface: a ``FreeSurface`` (its measured, not continued,
            points bound the stations) or an (x, y) pair of arrays toe to shoulder (m); default:
            ``extract_free_surface`` of the same dump.
        clockwise: the drum turned clockwise seen from +z: mirror x -> -x, vx -> -vx.
        central_fraction: the central part of the length whose particles are used.
        station_width: width of the stations along the surface (m); default 2 d.
        depth_bin: height of the depth bins normal to the surface (m); default d / 2.
        max_depth: the deepest depth looked at (m); default R / 2.

    Returns a ``FlowingLayerProfile`` (m, m/s). Raises ``InputError`` (one line) for a dump without
    velocities, a bad option, or no particles near the surface.
    """
    from .extract import extract_free_surface
    from .free_surface import FreeSurface

    v = scene.values
    R, L, d = float(v["drum.radius"]), float(v["drum.length"]), float(v["material.particle_diameter"])
    if not (0.0 < central_fraction <= 1.0):
        raise InputError(f"central_fraction = {central_fraction!r}: must be in (0, 1]")
    w = 2.0 * d if station_width is None else float(station_width)
    db = 0.5 * d if depth_bin is None else float(depth_bin)
    dmax = 0.5 * R if max_depth is None else float(max_depth)
    for name, val, hi in (("station_width", w, R), ("depth_bin", db, R), ("max_depth", dmax, 2 * R)):
        if not (0.0 < val <= hi):
            raise InputError(f"{name} = {val!r} m: must be in (0, {hi:g}] m")
    data, vel = read_dump_velocities(path)
    src = data.source
    if surface is None:
        surface = extract_free_surface(data, scene, clockwise=clockwise, central_fraction=central_fraction)
    if clockwise:
        data = data.mirrored()
        vel = vel * np.array([-1.0, 1.0, 1.0])
    if isinstance(surface, FreeSurface):
        sx, sy = np.asarray(surface.x, float), np.asarray(surface.y, float)
        cont = np.zeros(len(sx), bool) if surface.continued is None else np.asarray(surface.continued, bool)
    else:
        sx, sy = (np.asarray(a, float) for a in surface)
        cont = np.zeros(len(sx), bool)
    if len(sx) < 3 or len(sx) != len(sy):
        raise InputError(f"surface: needs x and y of at least 3 points (toe to shoulder), got {len(sx)} and {len(sy)}")
    pos, frame, nf = data.positions, data.frame, data.n_frames
    z0, z1 = 0.5 * L * (1 - central_fraction), 0.5 * L * (1 + central_fraction)
    sel = (pos[:, 2] >= z0) & (pos[:, 2] <= z1) & (np.hypot(pos[:, 0], pos[:, 1]) <= R + d)
    pos, vel, frame = pos[sel], vel[sel], frame[sel]
    arc, sd, D, T = _surface_frame(sx, sy, SMOOTH_D * d)
    from scipy.spatial import cKDTree

    _, j = cKDTree(D).query(pos[:, :2])
    t = T[j]
    nrm_up = np.c_[-t[:, 1], t[:, 0]]
    depth = -np.sum((pos[:, :2] - D[j]) * nrm_up, axis=1)
    s = sd[j]
    u = -np.sum(vel[:, :2] * t, axis=1)
    interior = (j > 0) & (j < len(sd) - 1) & (depth >= -d) & (depth <= dmax)
    s, depth, u, frame = s[interior], depth[interior], u[interior], frame[interior]
    if not len(s):
        raise InputError(f"{src}: no particle centres within {dmax:g} m below the surface in the central part")
    measured = np.nonzero(~cont)[0]
    s_lo, s_hi = (arc[measured[0]], arc[measured[-1]]) if len(measured) >= 2 else (arc[0], arc[-1])
    top = (TOP_LAYER[0] * d, TOP_LAYER[1] * d)

    def run(width, dbin, top_):
        ns = max(int(np.floor((s_hi - s_lo) / width)), 1)
        edges = s_lo + 0.5 * ((s_hi - s_lo) - ns * width) + width * np.arange(ns + 1)
        dedges = -d + dbin * np.arange(int(np.ceil((dmax + d) / dbin)) + 1)
        return edges, _profiles(s, depth, u, frame, nf, edges, dedges, top_, MIN_BIN_COUNT)

    edges, p = run(w, db, top)
    sc = 0.5 * (edges[1:] + edges[:-1])
    e2, p2 = run(BIN_FACTOR * w, BIN_FACTOR * db, (top[0] * BIN_FACTOR, top[1] * BIN_FACTOR))
    sc2 = 0.5 * (e2[1:] + e2[:-1])

    def alt(a):
        ok = np.isfinite(a)
        return np.interp(sc, sc2[ok], a[ok], left=np.nan, right=np.nan) if ok.sum() >= 2 else np.full(len(sc), np.nan)

    out = {}
    for key, mean, per in (("h", "h", "hf"), ("u_surface", "us", "usf"), ("u_mean", "um", "umf")):
        floor = db / np.sqrt(12.0) if key == "h" else 0.0  # the zero lies between two bin centres
        out[key] = (p[mean],) + _total(p[mean], p[per], alt(p2[mean]), floor)
    xs, ys = np.interp(sc, arc, sx), np.interp(sc, arc, sy)
    c0, c1 = np.array([sx[0], sy[0]]), np.array([sx[-1], sy[-1]])
    chord = (c1 - c0) / np.linalg.norm(c1 - c0)
    xi = (np.c_[xs, ys] - 0.5 * (c0 + c1)) @ chord
    return FlowingLayerProfile(
        s=sc,
        x=xs,
        y=ys,
        xi=xi,
        h=out["h"][0],
        sigma_h=out["h"][1],
        u_surface=out["u_surface"][0],
        sigma_u_surface=out["u_surface"][1],
        u_mean=out["u_mean"][0],
        sigma_u_mean=out["u_mean"][1],
        sigma_parts={k: v[2] for k, v in out.items()},
        depth=p["depth"],
        velocity=p["vel"],
        count=p["cnt"],
        n_frames=nf,
        settings={
            "station_width_m": w,
            "depth_bin_m": db,
            "max_depth_m": dmax,
            "central_z_m": [z0, z1],
            "top_layer_m": list(top),
            "bin_factor": BIN_FACTOR,
            "min_bin_count": MIN_BIN_COUNT,
            "surface_smoothing_m": SMOOTH_D * d,
        },
        definition={
            "h": "depth below the surface, normal to it, where the mean velocity along the surface changes sign "
            "(zero streamwise velocity: flowing layer above, bed carried upslope below)",
            "u_surface": "mean velocity along the surface, downslope positive, of centres from d/2 above to d below the surface",
            "u_mean": "mean (particle-weighted) downslope velocity of centres from d/2 above the surface to depth h",
        },
        source=src,
    )
