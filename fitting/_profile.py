"""Measured axial profiles: reading and checking the CSV format.

A profile is a text CSV file. Lines starting with ``#`` are comments (use them to say where the
data came from). The first other line is the header, naming the columns ``z`` and ``y`` and
optionally ``sigma``, in any order; every further line is one point:

* ``z``: position along the drum axis from one end wall (m), 0 <= z <= L;
* ``y``: height of the free surface above the drum bottom (m), as in Eq. [2], 0 <= y <= 2 R;
* ``sigma``: standard deviation of that y (m), > 0. Without it, the points are weighted equally
  and the noise level is estimated from the residuals.

Every problem is reported in one line as ``FILE:LINE: what is wrong``.
"""

from __future__ import annotations

import csv
import dataclasses
import difflib
import math
import os
from pathlib import Path

import numpy as np

from jaxdrum import InputError

COLUMNS = ("z", "y", "sigma")


class ProfileError(InputError):
    """A problem with a profile file; the message starts with ``FILE:LINE:``."""


@dataclasses.dataclass(frozen=True)
class Profile:
    """One measured axial profile.

    Attributes:
        z: axial positions (m), shape (n,).
        y: surface heights above the drum bottom (m), shape (n,).
        sigma: per-point standard deviations of y (m), shape (n,), or None when the file has none.
        source: the file it was read from (None when built in memory).
        lines: the file line of each point (1-based), for messages.
    """

    z: np.ndarray
    y: np.ndarray
    sigma: np.ndarray | None = None
    source: str | None = None
    lines: tuple[int, ...] | None = None

    @property
    def n(self) -> int:
        return int(self.z.shape[0])

    def with_y(self, y) -> "Profile":
        """The same points with new heights (m), e.g. another noise realisation."""
        return dataclasses.replace(self, y=np.asarray(y, np.float64).copy())


def _where(path, line) -> str:
    return f"{path}:{line}"


def _parse_float(text: str, path, line: int, column: str) -> float:
    try:
        v = float(text)
    except ValueError:
        shown = text if text.strip() else "(empty)"
        raise ProfileError(f"{_where(path, line)}: column {column}: {shown!r} is not a number") from None
    if not math.isfinite(v):
        raise ProfileError(f"{_where(path, line)}: column {column}: {text.strip()!r} is not a finite number")
    return v


def read_profile(path: str | os.PathLike) -> Profile:
    """Read a profile CSV (format in the module docstring) without range checks.

    Raises ``InputError`` for an unreadable file, a bad header, a row with the wrong number of
    cells or a non-numeric, non-finite or non-positive (sigma) cell, naming file and line.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"{p}: profile file not found") from None
    except UnicodeDecodeError:
        raise ProfileError(f"{p}: not a UTF-8 text file") from None
    except OSError as err:
        raise ProfileError(f"{p}: cannot read profile ({err.strerror or err})") from None
    header = None
    idx: dict[str, int] = {}
    z, y, s, lines = [], [], [], []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        row = next(csv.reader([line]), [])
        cells = [c.strip() for c in row]
        if header is None:
            header = cells
            for j, name in enumerate(cells):
                if name not in COLUMNS:
                    close = difflib.get_close_matches(name.lower(), COLUMNS, n=1, cutoff=0.5)
                    hint = f" (did you mean {close[0]!r}?)" if close else ""
                    raise ProfileError(
                        f"{_where(p, lineno)}: unknown column {name!r}{hint}; the header must name z, y and optionally sigma (metres)"
                    )
                if name in idx:
                    raise ProfileError(f"{_where(p, lineno)}: column {name!r} appears twice in the header")
                idx[name] = j
            missing = [c for c in ("z", "y") if c not in idx]
            if missing:
                raise ProfileError(
                    f"{_where(p, lineno)}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                    f"the header must name z, y and optionally sigma (metres), got {', '.join(cells)}"
                )
            continue
        if len(cells) != len(header):
            raise ProfileError(f"{_where(p, lineno)}: expected {len(header)} cells ({', '.join(header)}), got {len(cells)}")
        z.append(_parse_float(cells[idx["z"]], p, lineno, "z"))
        y.append(_parse_float(cells[idx["y"]], p, lineno, "y"))
        if "sigma" in idx:
            v = _parse_float(cells[idx["sigma"]], p, lineno, "sigma")
            if not v > 0:
                raise ProfileError(f"{_where(p, lineno)}: sigma = {v!r} m: must be > 0")
            s.append(v)
        lines.append(lineno)
    if header is None:
        raise ProfileError(f"{p}: empty profile: no header line (expected columns z, y and optionally sigma)")
    return Profile(
        z=np.asarray(z, np.float64), y=np.asarray(y, np.float64),
        sigma=np.asarray(s, np.float64) if "sigma" in idx else None,
        source=str(p), lines=tuple(lines),
    )


def check_profile(profile: Profile, radius: float, length: float, n_parameters: int) -> None:
    """Range checks against the drum of its experiment: 0 <= z <= L, 0 <= y <= 2 R (m), no
    repeated z, and at least as many points as fitted parameters. Raises ``InputError``."""
    src = profile.source or "profile"
    lines = profile.lines or tuple(range(1, profile.n + 1))
    if profile.n < max(n_parameters, 1):
        raise ProfileError(
            f"{src}: {profile.n} data point{'s' if profile.n != 1 else ''}, fewer than the {n_parameters} fitted parameter{'s' if n_parameters != 1 else ''}"
        )
    seen: dict[float, int] = {}
    for i in range(profile.n):
        zi, yi = float(profile.z[i]), float(profile.y[i])
        if not 0.0 <= zi <= length:
            raise ProfileError(f"{_where(src, lines[i])}: z = {zi!r} m is outside the drum, valid range is [0, L = {length:g} m]")
        if not 0.0 <= yi <= 2.0 * radius:
            raise ProfileError(
                f"{_where(src, lines[i])}: y = {yi!r} m is outside the drum, valid range is [0, 2 R = {2 * radius:g} m] (heights in metres above the drum bottom)"
            )
        if zi in seen:
            raise ProfileError(f"{_where(src, lines[i])}: duplicate z = {zi!r} m (also on line {seen[zi]})")
        seen[zi] = lines[i]
