"""The flowing layer in the forward outputs: ``jaxdrum run`` with a model that has a layer writes
``layer.h_k`` / ``layer.u_k`` at the stations ``LAYER_STATIONS`` along the chord, and half_chord,
h_max, to results.json, results.csv and results.nc; a model without a layer writes none.

The reference is ``jaxdrum.layer_profile`` of each case, resampled here along the chord of its own
surface with NumPy (not the simulator's code)."""

from __future__ import annotations

import csv
import json

import jax
import numpy as np
import pytest

import jaxdrum
from jaxdrum._simulate.simulator import LAYER_STATIONS
from jaxdrum.cli import main

R, L, D = 0.06, 0.02, 0.003
FRACTIONS = (0.3, 0.6)
SCENE = f"""[drum]
radius = {R}
length = {L}
[material]
particle_diameter = {D}
friction = 0.0
[operation]
fill = 0.35
[model]
azimuthal = "flowing_layer"
[model.flowing_layer]
end_wall_friction = 0.6
rheology_coefficient = 2.7
[sweep]
"operation.critical_speed_fraction" = [{FRACTIONS[0]}, {FRACTIONS[1]}]
"""


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    d = tmp_path_factory.mktemp("layer_run")
    (d / "scene.toml").write_text(SCENE)
    out = d / "out"
    assert main(["run", str(d / "scene.toml"), "--no-figures", "--out", str(out), "-q"]) == 0
    return out


@jax.jit
def _layer_fn(x):
    return {k: v for k, v in jaxdrum.layer_profile(x, n_points=801).items() if k != "surface"}


def _reference(frac):
    x = jaxdrum.Inputs(
        radius=R,
        length=L,
        particle_diameter=D,
        fill=0.35,
        friction=0.0,
        end_wall_friction=0.6,
        rheology_coefficient=2.7,
        speed=float(jaxdrum.speed_from_fraction(frac, R, jaxdrum.GRAVITY)),
    )
    lp = {k: np.asarray(v) for k, v in _layer_fn(x.as_arrays()).items()}
    P = np.c_[lp["x"], lp["y"]]
    c = P[-1] - P[0]
    half = 0.5 * np.hypot(*c)
    xi = (P - 0.5 * (P[0] + P[-1])) @ (c / np.hypot(*c))
    t = np.asarray(LAYER_STATIONS) * half
    return half, np.interp(t, xi, lp["h"]), np.interp(t, xi, lp["u"]), lp["h"].max()


def test_results_json_holds_the_layer_at_the_stations(run):
    out = json.loads((run / "results.json").read_text())
    lay = out["layer"]
    for i, frac in enumerate(FRACTIONS):
        half, h, u, hmax = _reference(frac)
        assert lay["half_chord"][i] == pytest.approx(half, rel=1e-6)
        got_h = np.array([lay[f"h_{k}"][i] for k in range(len(LAYER_STATIONS))])
        got_u = np.array([lay[f"u_{k}"][i] for k in range(len(LAYER_STATIONS))])
        # 201 samples against 801: the linear interpolation's error, well under a micrometre of h
        np.testing.assert_allclose(got_h, h, rtol=0, atol=2e-3 * D)
        np.testing.assert_allclose(got_u, u, rtol=2e-3)
        assert lay["h_max"][i] == pytest.approx(hmax, rel=2e-3)
        assert np.all(got_h > 0) and got_h[4] == pytest.approx(got_h.max(), rel=0.2)


def test_results_csv_and_nc_carry_the_same_columns(run):
    with open(run / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    out = json.loads((run / "results.json").read_text())
    for k in range(len(LAYER_STATIONS)):
        for q in ("h", "u"):
            assert [float(r[f"layer.{q}_{k}"]) for r in rows] == out["layer"][f"{q}_{k}"]
    xr = pytest.importorskip("xarray")
    ds = xr.open_dataset(run / "results.nc")
    assert ds["layer.h_4"].attrs["units"] == "m" and ds["layer.u_4"].attrs["units"] == "m/s"
    np.testing.assert_array_equal(ds["layer.h_4"].values, out["layer"]["h_4"])


def test_a_model_without_a_layer_writes_none(tmp_path):
    (tmp_path / "zik.toml").write_text(
        f"[drum]\nradius = {R}\nlength = {L}\n[material]\nparticle_diameter = {D}\n[operation]\nfill = 0.35\n"
    )
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "zik.toml"), "--no-figures", "--out", str(out), "-q"]) == 0
    assert "layer" not in json.loads((out / "results.json").read_text())
