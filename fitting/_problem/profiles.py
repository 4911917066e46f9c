"""Measured axial profiles: reading and checking the CSV format.

A profile is a text CSV file. Lines starting with ``#`` are comments (use them to say where the
data came from). The first other line is the header, naming the columns ``z`` and ``y`` and
optionally ``sigma``, in any order; every further line is one point:

* ``z``: position along the drum axis from one end wall (m), 0 <= z <= L;
* ``y``: height of the free surface above the drum bottom (m), as in Eq. [2], 0 <= y <= 2 R;
* ``sigma``: standard deviation of that y (m), > 0. Without it, the points are weighted equally
  and the noise level is estimated from the residuals.

An azimuthal (cross-sectional) profile has the columns ``x``, ``y`` and optionally ``sigma``
(the format ``jaxdrum surface`` writes as ``azimuthal_profile.csv``):

* ``x``, ``y``: a point of the free surface in the drum's cross-section (m), origin on the drum
  axis, x horizontal, y up, the bed rising to the right (x > 0 at the shoulder); inside the
  drum, x^2 + y^2 <= R^2;
* ``sigma``: standard deviation of the point's distance from the surface (m), > 0.

Both kinds may carry the further columns ``jaxdrum surface`` writes: ``sigma_stat``,
``sigma_level``, ``sigma_grid`` (the terms of ``sigma``, m; read, not used: fits use ``sigma``,
the total) and, for a cross-section, ``continued`` (1 or 0, true or false: the point was
continued to the shell, not measured; a fit leaves such points out unless the experiment says
``include_continued = true``). A comment line ``# plane: end_wall`` (or ``mid``) says which
cross-section the profile is (a photo through the end window shows the surface at the wall).

Every problem is reported in one line as ``FILE:LINE: what is wrong``.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import re
from pathlib import Path

import numpy as np

from jaxdrum import InputError
from jaxdrum._internal import did_you_mean

COLUMNS = ("z", "y", "sigma")
AZIMUTHAL_COLUMNS = ("x", "y", "sigma")
#: columns read besides these: the terms of sigma (not used) and the continued-point mark
EXTRA_COLUMNS = ("sigma_stat", "sigma_level", "sigma_grid", "continued")
PLANES = ("mid", "end_wall")


class ProfileWarning(UserWarning):
    """A profile fitted as something it may not be (e.g. the end-wall surface as the mid-drum one)."""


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

    def with_y(self, y) -> Profile:
        """The same points with new heights (m), e.g. another noise realisation."""
        return dataclasses.replace(self, y=np.asarray(y, np.float64).copy())


@dataclasses.dataclass(frozen=True)
class AzimuthalProfile:
    """One measured cross-section of the free surface.

    Attributes:
        x, y: points of the surface (m), origin on the drum axis, bed rising to the right, (n,).
        sigma: per-point standard deviations of the distance from the surface (m), (n,), or None.
        source: the file it was read from (None when built in memory).
        lines: the file line of each point (1-based), for messages.
        continued: (n,) bool, True for points continued to the shell (not measured), or None.
        plane: "mid" or "end_wall" as the file states it (``# plane: ...``), or None.
    """

    x: np.ndarray
    y: np.ndarray
    sigma: np.ndarray | None = None
    source: str | None = None
    lines: tuple[int, ...] | None = None
    continued: np.ndarray | None = None
    plane: str | None = None

    @property
    def n(self) -> int:
        return int(self.x.shape[0])

    def with_points(self, x, y) -> AzimuthalProfile:
        """The same profile with new points (m), e.g. another noise realisation."""
        return dataclasses.replace(self, x=np.asarray(x, np.float64).copy(), y=np.asarray(y, np.float64).copy())

    def subset(self, keep) -> AzimuthalProfile:
        """The points where ``keep`` (a boolean mask) is True."""
        keep = np.asarray(keep, bool)
        pick = lambda v: None if v is None else np.asarray(v)[keep]  # noqa: E731
        lines = None if self.lines is None else tuple(np.asarray(self.lines)[keep].tolist())
        return dataclasses.replace(
            self, x=pick(self.x), y=pick(self.y), sigma=pick(self.sigma), continued=pick(self.continued), lines=lines
        )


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


def _parse_flag(text: str, path, line: int, column: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "1.0", "true"):
        return True
    if t in ("0", "0.0", "false"):
        return False
    raise ProfileError(f"{_where(path, line)}: column {column}: {text.strip()!r} must be 1 or 0 (true or false)")


def _read_columns(path, first: str, kind: str):
    """(first, y, sigma or None, lines, source, extra) of a profile CSV with columns first, y[,
    sigma] and optionally ``EXTRA_COLUMNS``; extra: {"continued": bool array or None, "plane": str or None}."""
    p = Path(path)
    columns = (first, "y", "sigma", *EXTRA_COLUMNS)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"{p}: {kind}profile file not found") from None
    except UnicodeDecodeError:
        raise ProfileError(f"{p}: not a UTF-8 text file") from None
    except OSError as err:
        raise ProfileError(f"{p}: cannot read {kind}profile ({err.strerror or err})") from None
    header = None
    idx: dict[str, int] = {}
    a, y, s, lines, cont = [], [], [], [], []
    plane = None
    for lineno, line in enumerate(text.splitlines(), start=1):
        if line.lstrip().startswith("#"):
            m = re.fullmatch(r"\s*#\s*plane\s*:\s*(\S+)\s*", line)
            if m:
                if m.group(1) not in PLANES:
                    raise ProfileError(
                        f"{_where(p, lineno)}: plane: {m.group(1)!r} is not a cross-section; valid: {', '.join(PLANES)}"
                    )
                plane = m.group(1)
            continue
        if not line.strip():
            continue
        row = next(csv.reader([line]), [])
        cells = [c.strip() for c in row]
        if header is None:
            header = cells
            for j, name in enumerate(cells):
                if name not in columns:
                    hint = did_you_mean(name.lower(), columns)
                    raise ProfileError(
                        f"{_where(p, lineno)}: unknown column {name!r}{hint}; the header must name {first}, y and optionally sigma (metres)"
                    )
                if name in idx:
                    raise ProfileError(f"{_where(p, lineno)}: column {name!r} appears twice in the header")
                idx[name] = j
            missing = [c for c in (first, "y") if c not in idx]
            if missing:
                raise ProfileError(
                    f"{_where(p, lineno)}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; "
                    f"the header must name {first}, y and optionally sigma (metres), got {', '.join(cells)}"
                )
            continue
        if len(cells) != len(header):
            raise ProfileError(
                f"{_where(p, lineno)}: expected {len(header)} cells ({', '.join(header)}), got {len(cells)}"
            )
        a.append(_parse_float(cells[idx[first]], p, lineno, first))
        y.append(_parse_float(cells[idx["y"]], p, lineno, "y"))
        if "sigma" in idx:
            v = _parse_float(cells[idx["sigma"]], p, lineno, "sigma")
            if not v > 0:
                raise ProfileError(f"{_where(p, lineno)}: sigma = {v!r} m: must be > 0")
            s.append(v)
        if "continued" in idx:
            cont.append(_parse_flag(cells[idx["continued"]], p, lineno, "continued"))
        lines.append(lineno)
    if header is None:
        raise ProfileError(
            f"{p}: empty {kind}profile: no header line (expected columns {first}, y and optionally sigma)"
        )
    sigma = np.asarray(s, np.float64) if "sigma" in idx else None
    extra = {"continued": np.asarray(cont, bool) if "continued" in idx else None, "plane": plane}
    return np.asarray(a, np.float64), np.asarray(y, np.float64), sigma, tuple(lines), str(p), extra


def read_profile(path: str | os.PathLike) -> Profile:
    """Read a profile CSV (format in the module docstring) without range checks.

    Raises ``InputError`` for an unreadable file, a bad header, a row with the wrong number of
    cells or a non-numeric, non-finite or non-positive (sigma) cell, naming file and line.
    """
    z, y, sigma, lines, source, _ = _read_columns(path, "z", "")
    return Profile(z=z, y=y, sigma=sigma, source=source, lines=lines)


#: the per-slab features of ``jaxdrum surface``'s axial_features.csv that a fit reads as an axial
#: profile, with what the model compares them with: y_mid + R is the height of the slab's
#: inflection point above the drum bottom, the model's axial profile h(z) (Eq. [2]); the model has
#: no per-slab shoulder height or angle along z to compare y_end or the angle with
AXIAL_FEATURES_FITTED = ("y_mid",)


def read_axial_feature(path: str | os.PathLike, feature: str, radius: float) -> Profile:
    """The ``feature`` column of an axial_features.csv (``jaxdrum surface``: z, y_mid, y_end, angle,
    sigma_<feature>, ...) as an axial profile: z (m), y = y_mid + ``radius`` (m, the height above the
    drum bottom) with sigma = sigma_y_mid. Raises ``InputError`` naming file and line."""
    if feature not in AXIAL_FEATURES_FITTED:
        raise InputError(
            f"axial_feature = {feature!r}: the model predicts only the height along z, which y_mid + R measures; "
            f"valid: {', '.join(repr(f) for f in AXIAL_FEATURES_FITTED)} (y_end and angle have no model counterpart along z)"
        )
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as err:
        raise ProfileError(f"{p}: cannot read the axial features ({err.strerror or err})") from None
    rows = [(i, ln) for i, ln in enumerate(lines, start=1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not rows:
        raise ProfileError(f"{p}: empty: no header line (expected z, {feature}, sigma_{feature})")
    header = [c.strip() for c in rows[0][1].split(",")]
    need = ("z", feature, f"sigma_{feature}")
    missing = [c for c in need if c not in header]
    if missing:
        raise ProfileError(f"{_where(p, rows[0][0])}: missing column(s) {', '.join(missing)}; got {', '.join(header)}")
    j = [header.index(c) for c in need]
    z, y, s, where = [], [], [], []
    for lineno, ln in rows[1:]:
        cells = [c.strip() for c in ln.split(",")]
        if len(cells) != len(header):
            raise ProfileError(f"{_where(p, lineno)}: expected {len(header)} cells, got {len(cells)}")
        z.append(_parse_float(cells[j[0]], p, lineno, "z"))
        y.append(_parse_float(cells[j[1]], p, lineno, feature) + radius)
        v = _parse_float(cells[j[2]], p, lineno, f"sigma_{feature}")
        if not v > 0:
            raise ProfileError(f"{_where(p, lineno)}: sigma_{feature} = {v!r}: must be > 0")
        s.append(v)
        where.append(lineno)
    return Profile(z=np.asarray(z), y=np.asarray(y), sigma=np.asarray(s), source=str(p), lines=tuple(where))


def read_azimuthal_profile(path: str | os.PathLike) -> AzimuthalProfile:
    """Read an azimuthal-profile CSV (columns x, y[, sigma], metres, origin on the axis) without
    range checks; errors as ``read_profile``'s, naming file and line."""
    x, y, sigma, lines, source, extra = _read_columns(path, "x", "azimuthal ")
    return AzimuthalProfile(x=x, y=y, sigma=sigma, source=source, lines=lines, **extra)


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
            raise ProfileError(
                f"{_where(src, lines[i])}: z = {zi!r} m is outside the drum, valid range is [0, L = {length:g} m]"
            )
        if not 0.0 <= yi <= 2.0 * radius:
            raise ProfileError(
                f"{_where(src, lines[i])}: y = {yi!r} m is outside the drum, valid range is [0, 2 R = {2 * radius:g} m] "
                "(heights in metres above the drum bottom)"
            )
        if zi in seen:
            raise ProfileError(f"{_where(src, lines[i])}: duplicate z = {zi!r} m (also on line {seen[zi]})")
        seen[zi] = lines[i]


def check_azimuthal_profile(profile: AzimuthalProfile, radius: float, n_parameters: int) -> None:
    """Range checks of a cross-section against its drum: every point inside the drum,
    x^2 + y^2 <= R^2 (m), no repeated point, at least as many points as fitted parameters, and
    points on both sides of the drum's vertical centre line or spread over at least R / 2 in x
    (a handful of points near one wall cannot place a curve), and a bed rising to the right (the
    least-squares slope of the middle half of the points, in x, is not negative). Raises ``InputError``."""
    src = profile.source or "azimuthal profile"
    lines = profile.lines or tuple(range(1, profile.n + 1))
    if profile.n < max(n_parameters, 1):
        raise ProfileError(
            f"{src}: {profile.n} data point{'s' if profile.n != 1 else ''}, fewer than the {n_parameters} fitted parameter{'s' if n_parameters != 1 else ''}"
        )
    seen: dict[tuple[float, float], int] = {}
    for i in range(profile.n):
        xi, yi = float(profile.x[i]), float(profile.y[i])
        r = math.hypot(xi, yi)
        if r > radius * (1.0 + 1e-9):
            raise ProfileError(
                f"{_where(src, lines[i])}: point (x, y) = ({xi!r}, {yi!r}) m is outside the drum: its distance from the axis "
                f"{r:.6g} m exceeds R = {radius:g} m (azimuthal profiles are in metres, origin on the drum axis)"
            )
        if (xi, yi) in seen:
            raise ProfileError(
                f"{_where(src, lines[i])}: duplicate point ({xi!r}, {yi!r}) m (also on line {seen[(xi, yi)]})"
            )
        seen[(xi, yi)] = lines[i]
    span = float(np.max(profile.x) - np.min(profile.x))
    if span < 0.5 * radius:
        raise ProfileError(
            f"{src}: the points span only {span:.3g} m in x, less than R / 2 = {0.5 * radius:g} m: too short a piece of the "
            "cross-section to place the surface (x is horizontal, origin on the drum axis)"
        )
    mid = (profile.x >= np.min(profile.x) + 0.25 * span) & (profile.x <= np.max(profile.x) - 0.25 * span)
    if mid.sum() < 3:
        mid = np.ones(profile.n, bool)
    slope = np.polyfit(profile.x[mid], profile.y[mid], 1)[0]
    if slope < 0:
        raise ProfileError(
            f"{src}: the bed rises to the left (the middle half of the points, in x, slopes at {math.degrees(math.atan(slope)):.1f} deg): "
            "the model's bed rises to the right (shoulder at x > 0); give mirror = true in its [[experiment]] to flip x -> -x"
        )


#: the quantities of a layer profile (``jaxdrum surface``'s layer_profile.csv) a fit may compare
#: with the model's layer (``jaxdrum.layer_profile``), each with its sigma column ``sigma_<field>``
#: and its unit: the layer thickness h (m), the top layer's velocity u_surface and the depth-averaged
#: velocity u_mean (m/s)
LAYER_FIELDS = {"h": "m", "u_surface": "m/s", "u_mean": "m/s"}
#: the fields fitted when the experiment does not say (``fields = [...]``)
DEFAULT_LAYER_FIELDS = ("h",)


@dataclasses.dataclass(frozen=True)
class LayerProfile:
    """A measured flowing layer along the surface, the selected quantities flattened station by
    station (field by field: all stations of ``fields[0]`` first).

    Attributes:
        xi: (n,) along-chord position of each value's station (m, from the midpoint of the chord
            joining the surface's ends, positive towards the shoulder).
        field: (n,) index into ``fields`` of each value.
        value: (n,) the measured values (m for h, m/s for the velocities).
        sigma: (n,) their standard deviations (same units), > 0.
        fields: the quantities fitted (keys of ``LAYER_FIELDS``).
        source: the file it was read from (None when built in memory).
        lines: the file line of each value (1-based), for messages.
    """

    xi: np.ndarray
    field: np.ndarray
    value: np.ndarray
    sigma: np.ndarray
    fields: tuple[str, ...] = DEFAULT_LAYER_FIELDS
    source: str | None = None
    lines: tuple[int, ...] | None = None

    @property
    def n(self) -> int:
        return int(self.xi.shape[0])

    def of(self, name: str):
        """(xi, value, sigma) of one fitted field."""
        k = np.asarray(self.field) == self.fields.index(name)
        return self.xi[k], self.value[k], self.sigma[k]

    def with_values(self, value) -> LayerProfile:
        """The same stations with new values (e.g. another noise realisation)."""
        return dataclasses.replace(self, value=np.asarray(value, np.float64).copy())


def read_layer_profile(path: str | os.PathLike, fields=DEFAULT_LAYER_FIELDS) -> LayerProfile:
    """Read a layer-profile CSV (``jaxdrum surface``'s layer_profile.csv: ``#`` comments, a header
    naming xi and, for each of ``fields``, the column and its ``sigma_<field>``; SI units) and keep
    the stations where a field and its sigma are both finite (``nan`` marks a station where the
    extraction found no value). Raises ``ProfileError`` naming file and line."""
    p = Path(path)
    fields = tuple(fields)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"{p}: layer profile file not found") from None
    except (OSError, UnicodeDecodeError) as err:
        raise ProfileError(f"{p}: cannot read the layer profile ({getattr(err, 'strerror', None) or err})") from None
    rows = [
        (i, ln) for i, ln in enumerate(text.splitlines(), start=1) if ln.strip() and not ln.lstrip().startswith("#")
    ]
    need = ("xi", *(c for f in fields for c in (f, f"sigma_{f}")))
    if not rows:
        raise ProfileError(f"{p}: empty layer profile: no header line (expected columns {', '.join(need)})")
    hline, header = rows[0][0], [c.strip() for c in next(csv.reader([rows[0][1]]))]
    missing = [c for c in need if c not in header]
    if missing:
        raise ProfileError(
            f"{_where(p, hline)}: missing column{'s' if len(missing) > 1 else ''} {', '.join(missing)}; a layer profile "
            f"needs xi (m) and, for each fitted field, the field and sigma_<field> (SI units), got {', '.join(header)}"
        )
    j = {c: header.index(c) for c in need}
    xi, fld, val, sig, where = [], [], [], [], []
    table = []
    for lineno, ln in rows[1:]:
        cells = [c.strip() for c in next(csv.reader([ln]))]
        if len(cells) != len(header):
            raise ProfileError(
                f"{_where(p, lineno)}: expected {len(header)} cells ({', '.join(header)}), got {len(cells)}"
            )
        vals = {}
        for c in need:
            t = cells[j[c]]
            if t.lower() == "nan" and c != "xi":
                vals[c] = math.nan
                continue
            vals[c] = _parse_float(t, p, lineno, c)
            if c.startswith("sigma_") and not vals[c] > 0:
                raise ProfileError(f"{_where(p, lineno)}: {c} = {vals[c]!r}: must be > 0 (or nan: not measured)")
        table.append((lineno, vals))
    for k, f in enumerate(fields):
        for lineno, vals in table:
            if math.isfinite(vals[f]) and math.isfinite(vals[f"sigma_{f}"]):
                xi.append(vals["xi"])
                fld.append(k)
                val.append(vals[f])
                sig.append(vals[f"sigma_{f}"])
                where.append(lineno)
    return LayerProfile(
        xi=np.asarray(xi, np.float64),
        field=np.asarray(fld, np.int32),
        value=np.asarray(val, np.float64),
        sigma=np.asarray(sig, np.float64),
        fields=fields,
        source=str(p),
        lines=tuple(where),
    )


def check_layer_profile(layer: LayerProfile, radius: float, n_parameters: int) -> None:
    """Range checks of a layer profile against its drum: every station on the chord, |xi| < R (m),
    h (m) between 0 and 2 R, at least as many values as fitted parameters. Raises ``InputError``."""
    src = layer.source or "layer profile"
    lines = layer.lines or tuple(range(1, layer.n + 1))
    if layer.n < max(n_parameters, 1):
        raise ProfileError(
            f"{src}: {layer.n} finite value{'s' if layer.n != 1 else ''} of {', '.join(layer.fields)}, fewer than the "
            f"{n_parameters} fitted parameter{'s' if n_parameters != 1 else ''}"
        )
    for i in range(layer.n):
        xi = float(layer.xi[i])
        if abs(xi) >= radius:
            raise ProfileError(
                f"{_where(src, lines[i])}: xi = {xi!r} m is off the chord: |xi| must be < R = {radius:g} m "
                "(along-chord position in metres from the chord's midpoint)"
            )
        f = layer.fields[int(layer.field[i])]
        if f == "h" and not 0.0 <= float(layer.value[i]) <= 2.0 * radius:
            raise ProfileError(
                f"{_where(src, lines[i])}: h = {float(layer.value[i])!r} m: valid range is [0, 2 R = {2 * radius:g} m] (metres)"
            )
