"""The flowing layer of particle data (``jaxdrum.extract_flowing_layer``) against a known layer.

The known answer: a flat surface inclined at 35 deg, under it a layer of thickness h0 whose velocity
along the surface falls linearly, u(n) = u_s (1 - n / h0) downslope, above a bed in solid-body
rotation; particles drawn at random, afresh in every frame, with a velocity noise. The measurement
must recover h0, the top layer's velocity (its centres lie from 0 to d below the surface, so its mean
is u(d / 2) = u_s (1 - d / (2 h0))) and the layer's depth average u_s / 2 within the sigmas it states.
One real DEM dump (committed under fitting/data/dem/cascading/) is checked for a layer that is thin
at the toe and thickens upslope, and a dump without velocities is refused in one line.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import jaxdrum
from jaxdrum import InputError

R, L, D = 0.06, 0.02, 0.003
H0, US, OMEGA, THETA, Y0 = 0.012, 0.4, 3.8, np.radians(35.0), -0.01
CASCADING = Path(__file__).resolve().parents[2] / "fitting" / "data" / "dem" / "cascading"


def _scene():
    return jaxdrum.parse_scene({"drum": {"radius": R, "length": L}, "material": {"particle_diameter": D}})


def _write_dump(path, n_frames=12, seed=1, phi=0.55, velocities=True):
    rng = np.random.default_rng(seed)
    t = np.array([np.cos(THETA), np.sin(THETA)])
    up = np.array([-t[1], t[0]])
    n_try = int(phi * (2 * R) ** 2 * L / (np.pi / 6 * D**3))
    cols = "id x y z radius vx vy vz" if velocities else "id x y z radius"
    lines = []
    for f in range(n_frames):
        P = rng.uniform(-R, R, (n_try, 2))
        z = rng.uniform(D / 2, L - D / 2, n_try)
        depth = -((P - [0.0, Y0]) @ up)
        ok = (depth >= 0) & (np.hypot(*P.T) < R - D / 2)
        P, z, depth = P[ok], z[ok], depth[ok]
        V = np.c_[-OMEGA * P[:, 1], OMEGA * P[:, 0]]  # solid-body rotation, counter-clockwise
        lay = depth < H0
        V[lay] = -(US * (1 - depth[lay] / H0))[:, None] * t  # downslope
        V += rng.normal(0.0, 0.02, V.shape)
        lines += ["ITEM: TIMESTEP", str(1000 * f), "ITEM: NUMBER OF ATOMS", str(len(P))]
        lines += ["ITEM: BOX BOUNDS ff ff ff", f"{-R} {R}", f"{-R} {R}", f"0 {L}", f"ITEM: ATOMS {cols}"]
        for i in range(len(P)):
            row = f"{i + 1} {P[i, 0]:.7g} {P[i, 1]:.7g} {z[i]:.7g} {D / 2}"
            lines.append(row + (f" {V[i, 0]:.6g} {V[i, 1]:.6g} 0" if velocities else ""))
    path.write_text("\n".join(lines) + "\n")
    xs = np.sort(np.roots([1 + np.tan(THETA) ** 2, 2 * Y0 * np.tan(THETA), Y0**2 - R**2]).real)
    x = np.linspace(xs[0], xs[1], 80)
    return x, Y0 + np.tan(THETA) * x


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    path = tmp_path_factory.mktemp("layer") / "dump.drum"
    surface = _write_dump(path)
    return jaxdrum.extract_flowing_layer(path, _scene(), surface)


def test_recovers_the_layer_thickness(synthetic):
    p = synthetic
    assert len(p.h) >= 15 and np.all(np.isfinite(p.h))
    z = (p.h - H0) / p.sigma_h
    assert np.all(np.abs(z) < 2.0), z
    assert np.all(p.sigma_h < D / 3)  # a measurement, not a sigma that holds anything
    # the station mean, its sigma reduced by the stations' effective number only
    n_eff = p.sigma_parts["h"]["n_eff"]
    assert abs(np.mean(p.h) - H0) < 2.0 * np.mean(p.sigma_h) / np.sqrt(n_eff) + D / np.sqrt(12 * 4)


def test_recovers_the_surface_and_mean_velocity(synthetic):
    p = synthetic
    top = US * (1 - D / (2 * H0))
    assert np.all(np.abs(p.u_surface - top) < 2.0 * p.sigma_u_surface)
    assert np.all(np.abs(p.u_mean - US / 2) < 2.0 * p.sigma_u_mean + 0.02 * US)
    assert np.all(p.sigma_u_surface < 0.15 * US)
    # a wrong layer would fail: the top layer is not the layer's depth average
    assert np.all(np.abs(p.u_mean - top) > 3.0 * p.sigma_u_mean)


def test_a_dump_without_velocities_is_refused(tmp_path):
    path = tmp_path / "novel.drum"
    surface = _write_dump(path, n_frames=1, velocities=False)
    with pytest.raises(InputError, match="lacks vx, vy, vz") as err:
        jaxdrum.extract_flowing_layer(path, _scene(), surface)
    assert "\n" not in str(err.value)


def test_a_real_dem_dump():
    case = CASCADING / "fill35_crit60"
    if not (case / "dump.drum.gz").exists():
        pytest.skip("the cascading DEM cases are not committed")
    scene = jaxdrum.load_scene(case / "scene.toml")
    p = jaxdrum.extract_flowing_layer(case / "dump.drum.gz", scene)
    ok = np.isfinite(p.h)
    assert ok.sum() >= 0.8 * len(p.h)
    d = float(scene.values["material.particle_diameter"])
    # a layer a few grains deep at the toe, thickening upslope, flowing downslope at a fraction of a m/s
    assert 1.0 * d < p.h[ok][0] < p.h[ok][-1] < 15 * d
    assert np.all(p.sigma_h[ok] < 0.5 * d)
    assert np.all((p.u_surface[ok] > 0.05) & (p.u_surface[ok] < 2.0))
    assert np.all(p.u_surface[ok] > p.u_mean[ok])


@pytest.mark.parametrize("velocities", [True, False])
def test_jaxdrum_surface_writes_the_layer_profile_when_the_dump_has_velocities(tmp_path, capsys, velocities):
    """``jaxdrum surface`` on a dump with velocities writes layer_profile.csv (SI columns, the
    definition of h in its header) and notes it in surface.json; without velocities it writes no
    layer file and says so."""
    import json

    pytest.importorskip("skimage")
    from jaxdrum.cli import main

    dump = tmp_path / "dump.drum"
    _write_dump(dump, n_frames=6, velocities=velocities)
    (tmp_path / "drum.toml").write_text(f"[drum]\nradius = {R}\nlength = {L}\n[material]\nparticle_diameter = {D}\n")
    out = tmp_path / "out"
    assert main(["surface", str(dump), "--drum", str(tmp_path / "drum.toml"), "--out", str(out), "--no-figures"]) == 0
    printed = capsys.readouterr().out
    info = json.loads((out / "surface.json").read_text())
    if not velocities:
        assert not (out / "layer_profile.csv").exists() and "layer_profile" not in info["files"]
        assert "no velocities" in printed
        return
    text = (out / "layer_profile.csv").read_text().splitlines()
    header = next(ln for ln in text if not ln.startswith("#"))
    assert header == "xi,x,y,h,sigma_h,u_surface,sigma_u_surface,u_mean,sigma_u_mean"
    assert any(ln.startswith("# h: layer thickness (m): depth below the surface") for ln in text)
    assert info["files"]["layer_profile"] == "layer_profile.csv" and info["flowing_layer"]["columns"]["h"] == "m"
    rows = np.array([[float(v) for v in ln.split(",")] for ln in text if ln[0] not in "#x"])
    h = rows[:, 3]
    assert np.nanmedian(h) == pytest.approx(H0, abs=2 * D)  # the known layer, in metres
    assert "flowing layer:" in printed and "layer_profile.csv" in printed


def test_local_rms_keeps_the_station_count_when_stations_are_fewer_than_the_window():
    """A short surface (a small long-drum test case gave 3 stations against a 5-station window):
    the bin-size systematic has one value per station, each the RMS over the window's finite values."""
    from jaxdrum._particles.layer import _local_rms

    r = _local_rms(np.array([1.0, -1.0, np.nan]), 2)
    assert r.shape == (3,)
    np.testing.assert_allclose(r, 1.0)
    long = np.array([3.0, 4.0, np.nan, 0.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(_local_rms(long, 1)[:2], [np.sqrt(12.5), np.sqrt(12.5)])
