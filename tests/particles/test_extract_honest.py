"""The extraction's uncertainty is its uncertainty (issue 21, items 4, 6 and 9).

A dilated flowing layer with a known density profile: particles packed below a plane surface at
solids fraction 0.6, thinned so that the solids fraction falls linearly from the bulk value
3 d below the plane to 0 at 1 d above it (W = 4 d). The half-bulk surface is then the plane
shifted down by 1 d, and the surfaces at 35 % and 65 % of the bulk lie 0.15 W = 0.6 d either
side of it: the level band is known without the extraction. Also: n_eff's autocorrelation
against an AR(1) series of known rho; the fit's reading of the continued points, the end-wall
plane and a bed rising to the left; the photo's pixel convention.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import jaxdrum
from jaxdrum._particles.uncertainty import _lag1

pytest.importorskip("skimage")

R, L, D = 0.05, 0.03, 0.002  # drum radius and length, particle diameter (m)
THETA = np.radians(35.0)  # slope of the plane surface
C = -0.012  # its height on the axis (m)
W, ABOVE = 4 * D, 1.0 * D  # the ramp of the solids fraction and how far it reaches above the plane
HALF_DEPTH = 0.5 * W - ABOVE  # the half-bulk surface lies this far below the plane (1 d)
BAND = 0.15 * W  # half the spread of the 35 % and 65 % surfaces (0.6 d)


def _depth(x, y):
    """Depth below the plane y = C + x tan(THETA), normal to it (m)."""
    return -(-np.sin(THETA) * x + np.cos(THETA) * (y - C))


def _dilated_layer(rng, n_frames=12):
    s = D * (np.pi / 6 / 0.6) ** (1 / 3)  # a lattice at solids fraction 0.6
    frames = []
    for _ in range(n_frames):
        layers = []
        for z in np.arange(rng.uniform(0, s), L, s):
            off, th = rng.uniform(0, s, 2), rng.uniform(0, np.pi)
            g = np.arange(-1.5 * R, 1.5 * R, s)
            X, Y = np.meshgrid(g + off[0], g + off[1])
            X, Y = X.ravel(), Y.ravel()
            layers.append(np.c_[np.cos(th) * X - np.sin(th) * Y, np.sin(th) * X + np.cos(th) * Y, np.full(X.size, z)])
        P = np.vstack(layers)
        P += rng.normal(0, 0.1 * D, P.shape)
        keep_p = np.clip((_depth(P[:, 0], P[:, 1]) + ABOVE) / W, 0.0, 1.0)  # the flowing layer's density
        inside = (np.hypot(P[:, 0], P[:, 1]) < R - D / 2) & (P[:, 2] > D / 2) & (P[:, 2] < L - D / 2)
        frames.append(P[inside & (rng.uniform(size=len(P)) < keep_p)])
    pos = np.vstack(frames)
    frame = np.concatenate([np.full(len(f), i) for i, f in enumerate(frames)])
    return jaxdrum.ParticleData(
        "lammps", None, pos, frame, np.arange(n_frames, dtype=float), radius=np.full(len(pos), D / 2)
    )


@pytest.fixture(scope="module")
def layer():
    scene = jaxdrum.parse_scene({"drum": {"radius": R, "length": L}, "material": {"particle_diameter": D}})
    return jaxdrum.extract_free_surface(_dilated_layer(np.random.default_rng(21)), scene)


def test_dilated_layer_within_band(layer):
    s, p = layer, layer.sigma_parts
    meas = ~s.continued
    err = _depth(s.x, s.y) - HALF_DEPTH  # distance from the known half-bulk surface (m)
    h = s.settings["cell_size_m"]
    old = np.sqrt(p["sigma_stat"] ** 2 + h**2 / 12)  # the sigma reported before: stat + the grid floor
    lv = np.median(p["sigma_level"][meas])
    print(
        f"dilated layer: |error| max {np.abs(err[meas]).max() / D:.3f} d, median {np.median(np.abs(err[meas])) / D:.3f} d; "
        f"sigma median {np.median(s.sigma[meas]) / D:.3f} d (old {np.median(old[meas]) / D:.3f} d); "
        f"sigma_level median {lv / D:.3f} d (known {BAND / D:.2f} d); sigma_grid median "
        f"{np.median(p['sigma_grid'][meas]) / D:.3f} d; rho {p['rho_lag1']:.3f}, n_eff {p['n_eff']:.1f} of {p['n_points']}"
    )
    # the known half-bulk surface lies within the reported band at every measured point
    assert np.all(np.abs(err[meas]) < 2 * s.sigma[meas])
    # the band is the level band the density profile implies (0.6 d), not the old sigma (~0.1 d)
    assert 0.75 * BAND < lv < 1.25 * BAND
    assert np.median(s.sigma[meas]) > 4 * np.median(old[meas])
    # the surfaces at the band's levels are where the density profile puts them
    assert np.all(s.sigma >= p["sigma_level"])
    assert 0 < p["n_eff"] <= p["n_points"] and p["inflation"] == pytest.approx(np.sqrt(p["n_points"] / p["n_eff"]))


def test_continued_points_marked(layer):
    """The points continued to the shell are the ones beyond the wall margin (1.2 d at the toe,
    the shoulder's margin at the shoulder), at both ends; the measured ones lie inside it."""
    s = layer
    r = np.hypot(s.x, s.y)
    c = s.continued
    assert c[0] and c[-1] and not c[len(c) // 2]
    assert 2 <= c.sum() <= 8
    assert np.all(r[~c] < R - s.settings["wall_margin_m"] + 1e-9)
    assert np.all(r[c] > R - s.settings["shoulder_margin_m"] - 1.5 * D)
    n = len(c)
    assert np.all(c == (np.arange(n) < np.argmin(c)) | (np.arange(n) > n - 1 - np.argmin(c[::-1])))  # ends only


def test_lag1_against_ar1():
    """The pooled lag-1 autocorrelation of AR(1) series along the profile (rho = 0.5 known)."""
    rng = np.random.default_rng(5)
    n_frames, n, rho = 400, 60, 0.5
    e = np.empty((n_frames, n))
    e[:, 0] = rng.normal(size=n_frames)
    for i in range(1, n):
        e[:, i] = rho * e[:, i - 1] + np.sqrt(1 - rho**2) * rng.normal(size=n_frames)
    assert abs(_lag1(e + np.linspace(0, 3, n)) - rho) < 0.03  # a mean profile does not enter
    assert abs(_lag1(rng.normal(size=(400, 60)))) < 0.03


# --------------------------------------------------------------------------- the fit's reading
def _cross_section_csv(path, x, y, continued=None, plane=None):
    lines = [f"# plane: {plane}"] if plane else []
    lines.append("x,y,sigma" + (",continued" if continued is not None else ""))
    for i in range(len(x)):
        row = f"{float(x[i])!r},{float(y[i])!r},0.001"
        lines.append(row + (f",{int(continued[i])}" if continued is not None else ""))
    path.write_text("\n".join(lines) + "\n")


def _calibration(tmp_path, **experiment):
    from fitting._problem.calibration_file import parse_calibration

    data = {
        "drum": {"radius": 0.1, "length": 0.2},
        "operation": {"fill": 0.35, "critical_speed_fraction": 0.3},
        "fit": {"parameters": ["granular_viscosity", "friction"]},
        "experiment": [{"azimuthal_profile": "xs.csv", **experiment}],
    }
    return parse_calibration(data, base_dir=tmp_path)


def _line(n=20, slope=0.6):
    x = np.linspace(-0.08, 0.08, n)
    return x, slope * x - 0.01


def test_continued_left_out_unless_asked(tmp_path):
    x, y = _line()
    cont = np.zeros(20, bool)
    cont[[0, 1, 18, 19]] = True
    _cross_section_csv(tmp_path / "xs.csv", x, y, cont)
    az = _calibration(tmp_path).experiments[0].azimuthal
    assert az.n == 16 and np.array_equal(az.x, x[~cont]) and az.lines == tuple(range(4, 20))
    assert _calibration(tmp_path, include_continued=True).experiments[0].azimuthal.n == 20


def test_end_wall_photo_warns(tmp_path):
    from fitting._problem.profiles import ProfileWarning

    x, y = _line()
    _cross_section_csv(tmp_path / "xs.csv", x, y, plane="end_wall")
    with pytest.warns(ProfileWarning, match=r"end wall .* fitted as the model's mid-drum cross-section.*plane") as rec:
        _calibration(tmp_path)
    assert len(rec) == 1 and "\n" not in str(rec[0].message)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        _calibration(tmp_path, plane="end_wall")  # acknowledged: silent
        _calibration(tmp_path, plane="mid")
        _cross_section_csv(tmp_path / "xs.csv", x, y, plane="mid")
        _calibration(tmp_path)  # a mid-drum profile: silent


def test_bed_rising_left_refused_names_mirror(tmp_path):
    x, y = _line()
    _cross_section_csv(tmp_path / "xs.csv", -x, y)
    with pytest.raises(jaxdrum.InputError, match=r"rises to the left.*mirror = true") as err:
        _calibration(tmp_path)
    assert "\n" not in str(err.value)
    az = _calibration(tmp_path, mirror=True).experiments[0].azimuthal
    assert np.array_equal(az.x, x)


def test_photo_profile_is_end_wall(tmp_path):
    """A photo's profile is labelled end_wall in its CSV and surface.json, and the fit reads it so;
    a photo cropped at the rim (406 px, circle of 203 px about its centre) is accepted, the
    centre given either as 202.5 (pixel centres at integers) or 203 (within half a pixel)."""
    import json

    from skimage import io

    from fitting._problem.profiles import read_azimuthal_profile
    from jaxdrum._particles.readers import read_image

    n, rpx = 406, 203.0
    c = (n - 1) / 2
    img = np.full((n, n), 0.15)
    yy, xx = np.mgrid[0:n, 0:n]
    X, Y = (xx - c) / rpx * R, (c - yy) / rpx * R
    img[(np.hypot(X, Y) < R) & (Y < C + X * np.tan(THETA))] = 0.8
    png = tmp_path / "rim.png"
    io.imsave(png, (img * 255).astype(np.uint8), check_contrast=False)
    for centre in ((c, c), (203.0, 203.0)):
        assert read_image(png, centre, rpx).radius_px == rpx
    with pytest.raises(jaxdrum.InputError, match="outside"):
        read_image(png, (c, c), rpx + 1.5)
    scene = jaxdrum.parse_scene({"drum": {"radius": R, "length": L}, "material": {"particle_diameter": D}})
    surf = jaxdrum.extract_free_surface(read_image(png, (c, c), rpx), scene)
    out = tmp_path / "out"
    jaxdrum.write_free_surface(surf, out, figures=False)
    assert json.loads((out / "surface.json").read_text())["plane"] == "end_wall"
    prof = read_azimuthal_profile(out / "azimuthal_profile.csv")
    assert prof.plane == "end_wall" and prof.continued is not None and prof.continued[0] and prof.continued[-1]
    meas = ~prof.continued
    err = np.abs(_depth(prof.x[meas], prof.y[meas]))
    assert err.max() < 2 * R / rpx  # two pixels
