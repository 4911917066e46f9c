"""``[[experiment]] layer_profile``: the flowing layer fitted jointly with a cross-section.

The known answer: a cross-section and a layer profile (h and the surface velocity) made from
``jaxdrum.layer_profile`` at known (chi, mu_w) of the ``flowing_layer`` model plus Gaussian noise
of the stated sigmas; the fit must recover both parameters within 3 of its standard errors, with
chi^2 / dof near 1. A model without a layer and a malformed CSV are refused in one line.

Costs (the file took 5 min cold on the loaded 2-core machine): one compiled fit shared by every test
(module fixture), the layer program compiled once (``_layer_fn``), both at ``SETTINGS``: tier 1's
scheme (Tsit5, 72 fixed steps) as the primary and no fallback tiers. Every lane of this drum is
solved by tier 1 with the default settings (benchmarks/results/model_cost.md), so the fit is the
same to 1e-15, but the adaptive Kvaerno5 tier under reverse mode is most of the compile (111 s ->
26 s). The refusals run on files written without any solve (``plain``) and check that nothing is
traced.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np
import pytest

import fitting
import jaxdrum
from jaxdrum import InputError

R, L, D = 0.06, 0.02, 0.003
TRUE = {"rheology_coefficient": 2.7, "end_wall_friction": 0.6}
SIG_XS, SIG_H, SIG_U = 0.3 * D, 0.3 * D, 0.04
SETTINGS = jaxdrum.SolverSettings(n_steps=72, fallback=None)


def _inputs(**kw):
    x = jaxdrum.Inputs(
        radius=R,
        length=L,
        particle_diameter=D,
        fill=0.35,
        friction=0.0,
        speed=float(jaxdrum.speed_from_fraction(0.3, R, jaxdrum.GRAVITY)),
        **{**TRUE, **kw},
    )
    return x.as_arrays()


@functools.cache
def _layer_fn():
    import jax

    return jax.jit(
        lambda x: {k: v for k, v in jaxdrum.layer_profile(x, SETTINGS, n_points=401).items() if k != "surface"}
    )


def _layer(x):
    return {k: np.asarray(v) for k, v in _layer_fn()(x).items()}


def _write(tmp_path, seed=3):
    rng = np.random.default_rng(seed)
    lp = _layer(_inputs())
    assert int(lp["status"]) == 0
    P = np.c_[lp["x"], lp["y"]]
    # cross-section: 40 points of the curve away from the shell, moved along the normal by the noise
    k = np.linspace(50, 350, 40).astype(int)
    T = np.gradient(P, axis=0)
    T /= np.linalg.norm(T, axis=1, keepdims=True)
    N = np.c_[-T[:, 1], T[:, 0]]
    xs = P[k] + N[k] * rng.normal(0.0, SIG_XS, (k.size, 1))
    with open(tmp_path / "xs.csv", "w") as fh:
        fh.write("x,y,sigma\n")
        for a, b in xs:
            fh.write(f"{float(a)!r},{float(b)!r},{SIG_XS!r}\n")
    c = P[-1] - P[0]
    t = c / np.linalg.norm(c)
    xi_m = (P - 0.5 * (P[0] + P[-1])) @ t
    xi = np.linspace(-0.8, 0.8, 17) * 0.5 * np.linalg.norm(c)
    h = np.interp(xi, xi_m, lp["h"]) + rng.normal(0.0, SIG_H, xi.size)
    us = np.interp(xi, xi_m, 7.0 / 3.0 * lp["u"]) + rng.normal(0.0, SIG_U, xi.size)
    with open(tmp_path / "layer.csv", "w") as fh:
        fh.write("# synthetic layer: flowing_layer at chi = 2.7, mu_w = 0.6, plus noise\n")
        fh.write("xi,h,sigma_h,u_surface,sigma_u_surface\n")
        for a, b, u in zip(xi, h, us):
            fh.write(f"{float(a)!r},{float(b)!r},{SIG_H!r},{float(u)!r},{SIG_U!r}\n")
        fh.write(f"{float(0.99 * xi[-1])!r},nan,nan,0.1,{SIG_U!r}\n")  # a station without h: used for u only
    return tmp_path


def _data(tmp_path, model="flowing_layer", **exp):
    return {
        "drum": {"radius": R, "length": L},
        "material": {"particle_diameter": D, "friction": 0.0},
        "operation": {"fill": 0.35, "critical_speed_fraction": 0.3},
        "model": {"azimuthal": model, "flowing_layer": {"rheology_coefficient": 2.2, "end_wall_friction": 0.75}}
        if model == "flowing_layer"
        else {"azimuthal": model},
        "fit": {"parameters": ["rheology_coefficient", "end_wall_friction"] if model == "flowing_layer" else ["eta"]},
        "experiment": [{"azimuthal_profile": "xs.csv", "layer_profile": "layer.csv", **exp}],
    }


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    return _write(tmp_path_factory.mktemp("layer_fit"))


@pytest.fixture(scope="module")
def plain(tmp_path_factory):
    """A cross-section and a layer profile written without solving anything (for the refusals)."""
    d = tmp_path_factory.mktemp("layer_plain")
    x = np.linspace(-0.04, 0.04, 9)
    (d / "xs.csv").write_text(
        "x,y,sigma\n" + "".join(f"{float(a)!r},{float(0.3 * a - 0.02)!r},{SIG_XS!r}\n" for a in x)
    )
    (d / "layer.csv").write_text("xi,h,sigma_h\n" + "".join(f"{float(a)!r},0.01,{SIG_H!r}\n" for a in x / 2))
    return d


@pytest.fixture
def traces_nothing():
    from jaxdrum._trace import TRACE_COUNTS

    before = dict(TRACE_COUNTS)
    yield
    assert dict(TRACE_COUNTS) == before


@pytest.fixture(scope="module")
def joint(files):
    cal = fitting.parse_calibration(_data(files, fields=["h", "u_surface"]), base_dir=files)
    return fitting.fit(dataclasses.replace(cal, settings=SETTINGS))


def test_joint_fit_recovers_the_parameters(joint):
    r = joint
    assert r.converged, r.message
    for k, v in TRUE.items():
        assert abs(r[k] - v) < 3.0 * r.stderr_of(k), (k, r[k], r.stderr_of(k))
        assert r.stderr_of(k) < 0.3 * v  # the data pin it down
    o = r.as_dict()
    assert 0.5 < o["chi2"] / o["dof"] < 1.6
    e = o["experiments"][0]
    assert e["n_layer_points"] == 17 + 18 and e["layer_fields"] == ["h", "u_surface"]
    assert set(e["chi2_by_profile"]) == {"azimuthal", "layer_h", "layer_u_surface"}
    total = sum(v["chi2"] for v in e["chi2_by_profile"].values())
    assert total == pytest.approx(o["chi2"], rel=1e-6)
    assert r.layer_residuals[0]["h"].shape == (17,)


def test_layer_residuals_are_the_model_minus_the_data(joint, files):
    lp = _layer(joint.inputs(0))
    P = np.c_[lp["x"], lp["y"]]
    c = P[-1] - P[0]
    xi_m = (P - 0.5 * (P[0] + P[-1])) @ (c / np.linalg.norm(c))
    lay = joint.calibration.experiments[0].layer
    xi, h, _ = lay.of("h")
    np.testing.assert_allclose(joint.layer_residuals[0]["h"], np.interp(xi, xi_m, lp["h"]) - h, atol=2e-3 * D)


def test_a_model_without_a_layer_is_refused(plain, traces_nothing):
    with pytest.raises(InputError) as err:
        fitting.parse_calibration(_data(plain, model="zik"), base_dir=plain)
    msg = str(err.value)
    assert "\n" not in msg and "layer_profile" in msg and "'zik'" in msg and "flowing_layer, taberlet" in msg


def test_the_cli_refuses_it_with_exit_2_and_writes_nothing(plain, tmp_path):
    files = plain
    import subprocess
    import sys

    (files / "bad.toml").write_text(
        f"[drum]\nradius = {R}\nlength = {L}\n[material]\nparticle_diameter = {D}\n"
        '[model]\nazimuthal = "rajchenbach"\n[fit]\nparameters = ["mu"]\n'
        '[[experiment]]\nazimuthal_profile = "xs.csv"\nlayer_profile = "layer.csv"\n'
    )
    out = tmp_path / "out"
    p = subprocess.run(
        [sys.executable, "-m", "jaxdrum.cli", "fit", str(files / "bad.toml"), "--out", str(out)],
        capture_output=True,
        text=True,
    )
    assert p.returncode == 2, p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "rajchenbach" in p.stderr
    assert not out.exists()


@pytest.mark.parametrize(
    "text, where",
    [
        ("xi,h\n0.0,0.01\n", "missing column sigma_h"),
        ("xi,h,sigma_h\n0.0,0.01\n", ":2: expected 3 cells"),
        ("xi,h,sigma_h\n0.0,abc,0.001\n", ":2: column h: 'abc' is not a number"),
        ("xi,h,sigma_h\n0.0,0.01,-0.001\n", ":2: sigma_h = -0.001"),
        ("xi,h,sigma_h\n0.5,0.01,0.001\n0.0,0.01,0.001\n", ":2: xi = 0.5 m is off the chord"),
    ],
)
def test_a_malformed_layer_csv_is_refused(plain, traces_nothing, tmp_path, text, where):
    import shutil

    shutil.copy(plain / "xs.csv", tmp_path / "xs.csv")
    (tmp_path / "layer.csv").write_text(text)
    with pytest.raises(InputError) as err:
        fitting.parse_calibration(_data(tmp_path), base_dir=tmp_path)
    assert where in str(err.value) and "layer.csv" in str(err.value) and "\n" not in str(err.value)


def test_fields_are_checked(plain, traces_nothing):
    with pytest.raises(InputError, match=r"fields: 'u_top' is not a layer quantity"):
        fitting.parse_calibration(_data(plain, fields=["h", "u_top"]), base_dir=plain)


def test_write_fit_writes_the_layer_figure_and_fit_json(joint, tmp_path):
    import json

    files = fitting.write_fit(joint, tmp_path / "out")
    names = {p.name for p in files}
    assert "fit.json" in names and any(n.endswith(".png") for n in names)
    e = json.loads((tmp_path / "out" / "fit.json").read_text())["experiments"][0]
    assert e["layer_profile"].endswith("layer.csv") and e["layer_residual"]["h"]["n"] == 17
