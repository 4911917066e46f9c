"""Reading particle data: LAMMPS custom dumps, CSV snapshots, a tracer (PEPT) trajectory, a photo.

Coordinates: drum axis = z from the end wall at z = 0 to the one at z = L,
the axis through x = y = 0, gravity along -y, SI units (m, s). Formats:

* **LAMMPS custom dump** (text, optionally gzip-compressed, ``.gz``): frames of
  ``ITEM: TIMESTEP`` / ``ITEM: NUMBER OF ATOMS`` / ``ITEM: BOX BOUNDS ...`` (3 lines) /
  ``ITEM: ATOMS id x y z radius`` + one row per atom. Columns ``x y z`` are needed, ``radius``
  (m) is optional (the scene's particle diameter otherwise), other columns are ignored.
* **CSV snapshots**: ``#`` comment lines, a header naming ``t, id, x, y, z`` and optionally
  ``radius``; one frame per distinct ``t`` (s).
* **Tracer trajectory** (positron emission particle tracking): ``#`` comments, header
  ``t, x, y, z``; one tracer over a long time. Each location carries its residence time
  (half the interval to its neighbours, s), and the run is cut into ``n_blocks`` equal time
  blocks that play the part of frames.
* **Photo** (PNG/JPEG through a transparent end wall): the drum's centre (column, row) and radius
  in pixels are given (``centre_px``, ``radius_px``); pixel rows grow downwards. Pixel
  convention: pixel centres at integer coordinates (the top-left pixel's centre is (0, 0)), so
  a W x H image spans -0.5 to W - 0.5 in columns and -0.5 to H - 0.5 in rows, and its centre is
  ((W - 1) / 2, (H - 1) / 2). The drum circle must lie in the image to within half a pixel (a
  circle touching the image's edge, whatever the user's convention, is accepted).

The readers parse whole files with numpy (one ``split`` and one float conversion per file, no
per-line Python on the good path). Every problem is an ``InputError`` of one line naming the
file, the line or frame and what is wrong.
"""

from __future__ import annotations

import dataclasses
import gzip
import os
from pathlib import Path

import numpy as np

from .._errors import InputError

KINDS = ("lammps", "csv", "tracer", "image")
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp")
#: fewest tracer locations accepted (and fewest per time block)
MIN_TRACER_POINTS = 200
MIN_POINTS_PER_BLOCK = 20
#: how far (pixels) the drum circle of a photo may reach past the image's edge
EDGE_TOLERANCE_PX = 0.5


@dataclasses.dataclass(frozen=True)
class ParticleData:
    """Particle or tracer positions (or a photo) read from one file.

    Attributes:
        kind: ``"lammps"``, ``"csv"``, ``"tracer"`` or ``"image"``.
        source: the file it was read from (None when built in memory).
        positions: (N, 3) particle centres or tracer locations (m), every frame stacked.
        frame: (N,) int, the frame (tracer: time block) of each row, 0 .. n_frames - 1.
        times: (n_frames,) time of each frame (LAMMPS: the timestep number; CSV: t in s;
            tracer: the start of each block, s).
        radius: (N,) particle radii (m), or None when the file has none.
        weight: (N,) weight of each row: 1 for a particle, the residence time (s) for a tracer
            location.
        image: (H, W) grey levels of a photo (float, 0..1), else None.
        centre_px: (column, row) of the drum centre in the photo (pixels), else None.
        radius_px: drum radius in the photo (pixels), else None.
    """

    kind: str
    source: str | None
    positions: np.ndarray
    frame: np.ndarray
    times: np.ndarray
    radius: np.ndarray | None = None
    weight: np.ndarray | None = None
    image: np.ndarray | None = None
    centre_px: tuple[float, float] | None = None
    radius_px: float | None = None

    @property
    def n_frames(self) -> int:
        return int(len(self.times))

    @property
    def n_points(self) -> int:
        return int(self.positions.shape[0])

    def mirrored(self) -> ParticleData:
        """The same data seen as from a drum turning the other way: x -> -x (a photo: columns reversed)."""
        if self.kind == "image":
            w = self.image.shape[1]
            return dataclasses.replace(
                self, image=self.image[:, ::-1].copy(), centre_px=(w - 1 - self.centre_px[0], self.centre_px[1])
            )
        pos = self.positions.copy()
        pos[:, 0] *= -1.0
        return dataclasses.replace(self, positions=pos)


# --------------------------------------------------------------------------- helpers
def _read_text(p: Path) -> str:
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise InputError(f"{p}: file not found") from None
    except OSError as err:
        raise InputError(f"{p}: cannot read ({err.strerror or err})") from None
    if raw[:2] == b"\x1f\x8b":
        try:
            raw = gzip.decompress(raw)
        except (OSError, EOFError) as err:
            raise InputError(f"{p}: truncated or corrupt gzip file ({err})") from None
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise InputError(f"{p}: not a UTF-8 text file (byte {err.start})") from None


def _floats(cells: list[str], p: Path, where) -> np.ndarray:
    """Convert cells to float64 at once; on failure find the first bad cell (``where(i)`` names it)."""
    try:
        out = np.array(cells, dtype=np.float64)
    except ValueError:
        for i, c in enumerate(cells):
            try:
                float(c)
            except ValueError:
                raise InputError(f"{p}: {where(i)}: {c!r} is not a number") from None
        raise
    bad = ~np.isfinite(out)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(f"{p}: {where(i)}: {cells[i]!r} is not a finite number")
    return out


def _kind_of(p: Path, text_head: str | None) -> str:
    name = p.name.lower()
    if name.endswith(_IMAGE_SUFFIXES):
        return "image"
    if text_head is None:
        raise InputError(f"{p}: cannot tell the kind of data from the name; give kind (lammps, csv, tracer, image)")
    for line in text_head.splitlines():
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        if s.startswith("ITEM:"):
            return "lammps"
        cols = [c.strip().lower() for c in s.split(",")]
        if "id" in cols:
            return "csv"
        if {"t", "x", "y", "z"} <= set(cols):
            return "tracer"
        break
    if ".dump" in name or name.startswith("dump") or name.endswith((".lammpstrj", ".lammpstrj.gz")):
        return "lammps"
    raise InputError(
        f"{p}: cannot tell the kind of data: neither a LAMMPS dump (ITEM: lines) nor a CSV header "
        "with t,id,x,y,z (snapshots) or t,x,y,z (tracer); give kind explicitly"
    )


# --------------------------------------------------------------------------- LAMMPS
def read_lammps_dump(path: str | os.PathLike, text: str | None = None) -> ParticleData:
    """Read a LAMMPS custom dump (several frames; text or gzip). Positions in m (the dump's
    units must be SI), radius in m if the dump has a ``radius`` column."""
    p = Path(path)
    text = _read_text(p) if text is None else text
    lines = text.split("\n")
    if "ITEM: UNITS" in text or "ITEM: TIME\n" in text:  # dump_modify units/time yes: one value each, dropped
        drop = {j for i, ln in enumerate(lines) if ln.strip() in ("ITEM: UNITS", "ITEM: TIME") for j in (i, i + 1)}
        lines = [ln for i, ln in enumerate(lines) if i not in drop]
    starts = [i for i, ln in enumerate(lines) if ln.startswith("ITEM: TIMESTEP")]
    if not starts:
        what = "empty file" if not text.strip() else "no 'ITEM: TIMESTEP' line"
        raise InputError(f"{p}: {what}: not a LAMMPS dump with at least one frame")
    first_item = next(i for i, ln in enumerate(lines) if ln.strip())
    if first_item != starts[0]:
        raise InputError(f"{p}: line {first_item + 1}: expected 'ITEM: TIMESTEP', got {lines[first_item][:40]!r}")
    pos, rad, frame, times = [], [], [], []
    columns0 = None
    for f, s in enumerate(starts):

        def need(i, prefix):
            if i >= len(lines) or not lines[i].startswith(prefix):
                got = repr(lines[i][:40]) if i < len(lines) and lines[i].strip() else "end of file"
                raise InputError(
                    f"{p}: frame {f} (line {i + 1}): truncated or malformed: expected {prefix!r}, got {got}"
                )

        try:
            step = int(lines[s + 1].split()[0])
        except (IndexError, ValueError):
            raise InputError(
                f"{p}: frame {f} (line {s + 2}): truncated or malformed: expected the timestep number"
            ) from None
        need(s + 2, "ITEM: NUMBER OF ATOMS")
        try:
            n = int(lines[s + 3].split()[0])
        except (IndexError, ValueError):
            raise InputError(
                f"{p}: frame {f} (line {s + 4}): truncated or malformed: expected the number of atoms"
            ) from None
        need(s + 4, "ITEM: BOX BOUNDS")
        need(s + 8, "ITEM: ATOMS")
        cols = lines[s + 8].split()[2:]
        missing = [c for c in ("x", "y", "z") if c not in cols]
        if missing:
            raise InputError(
                f"{p}: frame {f} (line {s + 9}): ITEM: ATOMS lacks column{'s' if len(missing) > 1 else ''} "
                f"{', '.join(missing)}; need id x y z [radius] (unscaled coordinates, m), got {' '.join(cols) or 'none'}"
            )
        if columns0 is None:
            columns0 = cols
        elif cols != columns0:
            raise InputError(
                f"{p}: frame {f} (line {s + 9}): columns {' '.join(cols)} differ from frame 0's {' '.join(columns0)}"
            )
        a = s + 9
        end = starts[f + 1] if f + 1 < len(starts) else len(lines)
        body = lines[a:end]
        while body and not body[-1].strip():
            body.pop()
        if len(body) != n:
            raise InputError(
                f"{p}: frame {f} (line {a + 1}): truncated: NUMBER OF ATOMS says {n}, found {len(body)} atom lines"
            )
        if n == 0:
            times.append(step)
            continue
        cells = " ".join(body).split()
        if len(cells) != n * len(cols):
            counts = [len(b.split()) for b in body]
            k = next(i for i, c in enumerate(counts) if c != len(cols))
            raise InputError(
                f"{p}: frame {f} (line {a + k + 1}): expected {len(cols)} values ({' '.join(cols)}), got {counts[k]}"
            )
        nc = len(cols)
        arr = _floats(cells, p, lambda i: f"frame {f} (line {a + i // nc + 1}), column {cols[i % nc]}").reshape(n, nc)
        pos.append(arr[:, [cols.index("x"), cols.index("y"), cols.index("z")]])
        if "radius" in cols:
            rad.append(arr[:, cols.index("radius")])
        frame.append(np.full(n, f, np.int64))
        times.append(step)
    if not pos:
        raise InputError(f"{p}: every frame has 0 atoms")
    return ParticleData(
        kind="lammps",
        source=str(p),
        positions=np.concatenate(pos),
        frame=np.concatenate(frame),
        times=np.asarray(times, np.float64),
        radius=np.concatenate(rad) if rad else None,
        weight=None,
    )


# --------------------------------------------------------------------------- CSV
def _csv_table(p: Path, text: str, required: tuple[str, ...], optional: tuple[str, ...], what: str):
    """Header and numeric body of a ``#``-commented CSV: (columns, (n, ncol) array, first data line number)."""
    lines = text.split("\n")
    keep = [i for i, ln in enumerate(lines) if ln.strip() and not ln.lstrip().startswith("#")]
    if not keep:
        raise InputError(f"{p}: empty file: no header line (expected {what})")
    h = keep[0]
    cols = [c.strip().lower() for c in lines[h].split(",")]
    missing = [c for c in required if c not in cols]
    if missing:
        raise InputError(
            f"{p}: line {h + 1}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
            f"the header must name {what}, got {', '.join(cols)}"
        )
    rows = keep[1:]
    if not rows:
        raise InputError(f"{p}: no data lines after the header (line {h + 1})")
    nc = len(cols)
    body = [lines[i] for i in rows]
    cells = ",".join(body).split(",")
    if len(cells) != len(rows) * nc:
        k = next(j for j, b in enumerate(body) if b.count(",") != nc - 1)
        raise InputError(
            f"{p}: line {rows[k] + 1}: expected {nc} cells ({', '.join(cols)}), got {body[k].count(',') + 1}"
        )
    arr = _floats([c.strip() for c in cells], p, lambda i: f"line {rows[i // nc] + 1}, column {cols[i % nc]}").reshape(
        len(rows), nc
    )
    return cols, arr, rows


def read_csv_snapshots(path: str | os.PathLike, text: str | None = None) -> ParticleData:
    """Read CSV snapshots (header ``t,id,x,y,z[,radius]``; one frame per distinct t)."""
    p = Path(path)
    text = _read_text(p) if text is None else text
    cols, arr, _ = _csv_table(
        p, text, ("t", "id", "x", "y", "z"), ("radius",), "t, id, x, y, z and optionally radius (SI units)"
    )
    t = arr[:, cols.index("t")]
    times, frame = np.unique(t, return_inverse=True)
    pos = arr[:, [cols.index("x"), cols.index("y"), cols.index("z")]]
    rad = arr[:, cols.index("radius")] if "radius" in cols else None
    return ParticleData(kind="csv", source=str(p), positions=pos, frame=frame.astype(np.int64), times=times, radius=rad)


def read_tracer(path: str | os.PathLike, text: str | None = None, n_blocks: int = 8) -> ParticleData:
    """Read a tracer trajectory CSV (``t,x,y,z``, t increasing, s and m). Each location's weight is
    its residence time (half the intervals to its neighbours); ``n_blocks`` equal time blocks
    take the place of frames."""
    p = Path(path)
    text = _read_text(p) if text is None else text
    cols, arr, rows = _csv_table(p, text, ("t", "x", "y", "z"), (), "t, x, y, z (s and m)")
    n = arr.shape[0]
    need = max(MIN_TRACER_POINTS, MIN_POINTS_PER_BLOCK * n_blocks)
    if n < need:
        raise InputError(
            f"{p}: {n} tracer location{'s' if n != 1 else ''}, too few for an occupancy field: at least {need} needed "
            f"({n_blocks} time blocks of at least {MIN_POINTS_PER_BLOCK})"
        )
    t = arr[:, cols.index("t")]
    dt = np.diff(t)
    if np.any(dt <= 0):
        k = int(np.argmax(dt <= 0)) + 1
        raise InputError(
            f"{p}: line {rows[k] + 1}: t = {float(t[k])!r} s does not increase (previous {float(t[k - 1])!r} s); a trajectory must be in time order"
        )
    w = np.empty(n)
    w[1:-1] = 0.5 * (t[2:] - t[:-2])
    w[0], w[-1] = 0.5 * dt[0], 0.5 * dt[-1]
    edges = np.linspace(t[0], t[-1], n_blocks + 1)
    block = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, n_blocks - 1)
    counts = np.bincount(block, minlength=n_blocks)
    if counts.min() < MIN_POINTS_PER_BLOCK:
        b = int(np.argmin(counts))
        raise InputError(
            f"{p}: time block {b} ({edges[b]:g} to {edges[b + 1]:g} s) has {counts[b]} tracer locations, "
            f"fewer than {MIN_POINTS_PER_BLOCK}: the trajectory has a gap; use fewer blocks"
        )
    pos = arr[:, [cols.index("x"), cols.index("y"), cols.index("z")]]
    return ParticleData(
        kind="tracer", source=str(p), positions=pos, frame=block.astype(np.int64), times=edges[:-1], weight=w
    )


# --------------------------------------------------------------------------- photo
def read_image(path: str | os.PathLike, centre_px=None, radius_px=None) -> ParticleData:
    """Read a photo of the bed through a transparent end wall as grey levels (0..1).

    Args:
        centre_px: (column, row) of the drum centre (pixels, rows counted downwards from the top;
            pixel centres at integer coordinates: a W px wide image's middle is column (W - 1) / 2).
        radius_px: drum radius (pixels).

    The circle must lie within the image, -0.5 to W - 0.5 and -0.5 to H - 0.5, to within a further
    half pixel (``EDGE_TOLERANCE_PX``): a circle touching the edge is accepted.
    """
    p = Path(path)
    if centre_px is None or radius_px is None:
        raise InputError(f"{p}: a photo needs the drum centre and radius in pixels (--centre COL ROW --radius-px R)")
    try:
        cx, cy = (float(v) for v in centre_px)
        r = float(radius_px)
    except (TypeError, ValueError):
        raise InputError(
            f"{p}: centre_px must be (column, row) and radius_px a number, got {centre_px!r}, {radius_px!r}"
        ) from None
    if not r > 2:
        raise InputError(f"{p}: radius_px = {r:g}: must be > 2 pixels")
    from skimage import color, io

    try:
        img = io.imread(p)
    except FileNotFoundError:
        raise InputError(f"{p}: file not found") from None
    except Exception as err:  # noqa: BLE001 (any decoder error: one line)
        raise InputError(
            f"{p}: cannot read the image ({type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''})"
        ) from None
    img = np.asarray(img)
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = img[:, :, :3]
        img = color.rgb2gray(img)
    elif img.ndim != 2:
        raise InputError(f"{p}: not a 2-D image (shape {img.shape})")
    img = img.astype(np.float64)
    if img.max() > 1.0:
        img = img / (65535.0 if img.max() > 255 else 255.0)
    h, w = img.shape
    lo, tol = -0.5, EDGE_TOLERANCE_PX  # the image's edge (pixel centres at integers) and the tolerance
    if cx - r < lo - tol or cy - r < lo - tol or cx + r > w + lo + tol or cy + r > h + lo + tol:
        raise InputError(
            f"{p}: the drum circle (centre column {cx:g}, row {cy:g}, radius {r:g} px) lies outside "
            f"the {w} x {h} px image: columns {cx - r:g} to {cx + r:g} and rows {cy - r:g} to {cy + r:g} must lie in "
            f"-0.5 to {w - 0.5:g} and -0.5 to {h - 0.5:g} (pixel centres at integer coordinates; {tol:g} px tolerance)"
        )
    return ParticleData(
        kind="image",
        source=str(p),
        positions=np.zeros((0, 3)),
        frame=np.zeros(0, np.int64),
        times=np.zeros(1),
        image=img,
        centre_px=(cx, cy),
        radius_px=r,
    )


# --------------------------------------------------------------------------- dispatch
def read_particle_data(path: str | os.PathLike, kind: str | None = None, **options) -> ParticleData:
    """Read particle, tracer or photo data (format in this module's docstring).

    Args:
        path: the file (a ``.gz`` file is decompressed).
        kind: ``"lammps"``, ``"csv"``, ``"tracer"``, ``"image"``, or None to tell from the file
            name (images) or the first line (``ITEM:``: LAMMPS; a header with ``id``: CSV
            snapshots; ``t,x,y,z``: tracer).
        **options: ``centre_px=(column, row)``, ``radius_px`` (pixels) for a photo;
            ``n_blocks`` (default 8) for a tracer.

    Returns:
        The ``ParticleData`` (m, s; a photo's grey levels 0..1).

    Raises:
        InputError: (one line: file, line or frame, what is wrong) a missing or unreadable file,
            an unknown kind, a malformed row or frame, or a photo without its drum circle.
    """
    p = Path(path)
    if kind is not None and kind not in KINDS:
        raise InputError(f"kind = {kind!r}: must be one of {', '.join(KINDS)}")
    allowed = {"image": ("centre_px", "radius_px"), "tracer": ("n_blocks",)}
    if kind is None and p.name.lower().endswith(_IMAGE_SUFFIXES):
        kind = "image"
    text = None
    if kind != "image":
        text = _read_text(p)
        kind = kind or _kind_of(p, text[:4096])
    extra = [k for k in options if options[k] is not None and k not in allowed.get(kind, ())]
    if extra:
        raise InputError(f"{p}: option{'s' if len(extra) > 1 else ''} {', '.join(extra)} do not apply to {kind} data")
    if kind == "image":
        return read_image(p, options.get("centre_px"), options.get("radius_px"))
    if kind == "lammps":
        return read_lammps_dump(p, text)
    if kind == "csv":
        return read_csv_snapshots(p, text)
    n_blocks = options.get("n_blocks") or 8
    if int(n_blocks) != n_blocks or n_blocks < 1:
        raise InputError(f"n_blocks = {n_blocks!r}: must be an integer >= 1")
    return read_tracer(p, text, int(n_blocks))
