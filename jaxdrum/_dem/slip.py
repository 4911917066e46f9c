"""Does the rotating shell drive the bed? The slip of the particles on the shell of a DEM drum.

In the passive (rigidly rotating) part of the bed, the particles touching the shell turn with it:
their centres, at r ~ R - d/2, move tangentially at omega r. ``shell_slip`` takes the particles
whose centres lie within ``band`` particle diameters of the shell (r >= R - band d), finds the arc
of the shell the bed covers (the angular bins, 5 degrees wide, holding at least half the largest
bin's count of such particles, the contiguous run around the fullest bin), keeps the middle half
of that arc (away from the toe and the shoulder, where particles leave the shell to flow), and
compares their mean tangential velocity v_t = (x v_y - y v_x) / r with the rigid rotation:

    slip_ratio = <v_t> / (omega <r>)        (1: no slip; < 1: the bed lags behind the shell)

``shell_ratio`` = <v_t> / (omega R) is the same mean against the shell's own speed omega R. The
velocities are the dump's ``vx vy`` columns (``jaxdrum dem`` writes them). Positions of frames a
sixth of a turn apart do not serve: over such an interval a particle near the shoulder leaves the
shell and flows back, which reads as slip (measured on the committed fill 0.20 dump: 0.75).

Coordinates as in ``jaxdrum._particles.readers``: axis along z at x = y = 0, omega along +z (SI units).
"""

from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np

from .._errors import InputError

_BIN_DEG = 5.0


def read_dump_columns(path: str | Path) -> tuple[list[str], list[int], list[np.ndarray]]:
    """(column names, timesteps, one (n, n_columns) array per frame) of a LAMMPS custom dump (text or gzip)."""
    p = Path(path)
    opener = gzip.open if p.read_bytes()[:2] == b"\x1f\x8b" else open
    with opener(p, "rt") as fh:
        lines = fh.read().splitlines()
    cols, steps, frames, i = None, [], [], 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            steps.append(int(lines[i + 1].split()[0]))
            n = int(lines[i + 3].split()[0])
            c = lines[i + 8].split()[2:]
            if cols is None:
                cols = c
            body = " ".join(lines[i + 9 : i + 9 + n]).split()
            frames.append(np.asarray(body, dtype=np.float64).reshape(n, len(c)))
            i += 9 + n
        else:
            i += 1
    if cols is None:
        raise InputError(f"{p}: no 'ITEM: TIMESTEP' line: not a LAMMPS dump")
    return cols, steps, frames


def _passive_arc(theta: np.ndarray) -> tuple[float, float]:
    """(start, end) angles (rad, end > start, possibly past pi) of the middle half of the shell arc the bed covers."""
    nb = int(round(360.0 / _BIN_DEG))
    counts, _ = np.histogram(np.mod(theta, 2 * np.pi), bins=nb, range=(0.0, 2 * np.pi))
    full = counts >= 0.5 * counts.max()
    k = int(np.argmax(counts))
    lo = hi = k
    while full[(lo - 1) % nb] and hi - lo < nb - 1:
        lo -= 1
    while full[(hi + 1) % nb] and hi - lo < nb - 1:
        hi += 1
    w = 2 * np.pi / nb
    a, b = lo * w, (hi + 1) * w
    q = 0.25 * (b - a)
    return a + q, b - q


def _in_arc(theta, arc):
    a, b = arc
    return np.mod(theta - a, 2 * np.pi) <= (b - a)


def shell_slip(
    frames: list[np.ndarray],
    columns: list[str],
    radius: float,
    omega: float,
    diameter: float,
    *,
    band: float = 1.0,
) -> dict:
    """Slip of the particles on the shell (module docstring): ``frames`` of a dump with ``columns``
    (``x y vx vy`` among them), the drum
    radius R (m), its angular speed omega (rad/s, about +z) and the particle diameter d (m).

    Returns ``slip_ratio``, its standard error over frames ``slip_ratio_sem``, ``shell_ratio``,
    the particle-frames used ``n``, the arc used (degrees, counter-clockwise from +x) and the band
    (particle diameters)."""
    if not (radius > 0 and diameter > 0 and omega != 0):
        raise InputError(f"shell_slip: radius = {radius!r} m, diameter = {diameter!r} m, omega = {omega!r} rad/s")
    ix, iy = columns.index("x"), columns.index("y")
    near = [f[np.hypot(f[:, ix], f[:, iy]) >= radius - band * diameter] for f in frames]
    if sum(len(f) for f in near) == 0:
        raise InputError(f"shell_slip: no particle centre within {band} d of the shell")
    arc = _passive_arc(np.concatenate([np.arctan2(f[:, iy], f[:, ix]) for f in near]))
    vt, rr, per = [], [], []
    if "vx" in columns and "vy" in columns:
        ivx, ivy = columns.index("vx"), columns.index("vy")
        for f in near:
            r = np.hypot(f[:, ix], f[:, iy])
            use = _in_arc(np.arctan2(f[:, iy], f[:, ix]), arc)
            v = (f[use, ix] * f[use, ivy] - f[use, iy] * f[use, ivx]) / r[use]
            vt.append(v)
            rr.append(r[use])
            if use.any():
                per.append(v.mean() / (omega * r[use].mean()))
    else:
        raise InputError(
            f"shell_slip: the dump has no vx vy columns (got {' '.join(columns)}); write them (jaxdrum dem does)"
        )
    vt, rr = np.concatenate(vt), np.concatenate(rr)
    if len(vt) == 0:
        raise InputError("shell_slip: no particle in the passive arc of the shell")
    per = np.asarray(per)
    return {
        "slip_ratio": float(vt.mean() / (omega * rr.mean())),
        "slip_ratio_sem": float(per.std(ddof=1) / np.sqrt(len(per))) if len(per) > 1 else None,
        "shell_ratio": float(vt.mean() / (omega * radius)),
        "n": int(len(vt)),
        "arc_deg": [float(np.degrees(arc[0])), float(np.degrees(arc[1]))],
        "band_diameters": band,
    }


def dump_shell_slip(path, radius, omega, diameter, *, band=1.0) -> dict:
    """``shell_slip`` of a LAMMPS dump file (text or gzip)."""
    cols, _, frames = read_dump_columns(path)
    return shell_slip(frames, cols, radius, omega, diameter, band=band)
