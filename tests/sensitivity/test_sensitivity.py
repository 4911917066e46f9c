"""Sensitivities: local (jacfwd elasticities against finite differences, the structure of Lambda),
global (Sobol indices through SALib, checked on the Ishigami function and on the drum), the
``jaxdrum sensitivity`` command, sweep output to netCDF, and the sweeps / sensitivity notebooks.

One compiled entry point per kind of evaluation, all called with the same batch shape (4 cases),
so the module compiles each once.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import catalogue
import jax
import numpy as np
import pytest
from ishigami import ISHIGAMI_INDICES, ishigami_indices, ishigami_model

import jaxdrum
from jaxdrum import INPUT_FIELDS, Inputs
from jaxdrum._outputs.results import MARKER  # the output directory's marker file

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
BATCH = 4  # every call of the Jacobian entry point has this many cases

# held points: Table I, and three others across speed, fill, friction and scale
HELD = {
    "radius": [0.238, 0.238, 1.0, 0.5],
    "length": [0.476, 0.476, 3.0, 0.4],
    "speed_fraction": [0.6, 0.05, 0.9, 0.3],
    "fill": [0.4, 0.25, 0.7, 0.3],
    "friction": [0.4, 0.6, 0.3, 0.8],
    "granular_viscosity": [0.006, 0.006, 0.004, 0.01],
    "layer_depth": [1.3, 1.3, 1.0, 2.0],
}


#: the inputs the default models (Zik's Eq. [3], the paper's Eq. [2]) read: every field but the
#: parameters of the other surface models (what ``sensitivities = "all"`` means for such a scene)
OTHER_MODELS = catalogue.parameters(exclude=("zik", "parabola"))  # from the registries
ZIK_INPUTS = tuple(f for f in INPUT_FIELDS if f not in OTHER_MODELS)


def held_inputs() -> Inputs:
    base = Inputs()
    f = {k: np.full(BATCH, float(getattr(base, k))) for k in INPUT_FIELDS}
    for k, v in HELD.items():
        if k != "speed_fraction":
            f[k] = np.asarray(v, float)
    f["speed"] = np.asarray(HELD["speed_fraction"]) * np.sqrt(f["gravity"] / f["radius"])
    return Inputs(**f)


@pytest.fixture(scope="module")
def jac_fn():
    """simulate with every effect and the Jacobian with respect to every input (same options as
    a scene with ``[simulate] sensitivities = "all"``, so run_scene reuses this compile)."""
    return jaxdrum.compiled_simulator(jaxdrum.EFFECTS, ZIK_INPUTS, jaxdrum.SolverSettings(), 101, True)


@pytest.fixture(scope="module")
def held(jac_fn):
    x = held_inputs()
    return x, jax.device_get(jac_fn(x))


OUTPUT_PATH = {
    "y_mid": ("azimuthal", "y_mid"),
    "y_end": ("azimuthal", "y_end"),
    "V_disp": ("axial", "V_disp"),
    "alpha_z": ("chou_lee", "alpha_z"),
}


def _value(out, name):
    g, k = OUTPUT_PATH[name]
    return np.asarray(out[g][k])


# --------------------------------------------------------------------------- local sensitivities
def test_elasticities_match_central_differences(jac_fn, held):
    x, out = held
    assert (out["status"] == 0).all()
    outputs = jaxdrum.SENSITIVITY_OUTPUTS
    assert set(out["elasticities"]) == set(outputs)
    for o in ("y_mid", "y_end"):  # elasticities of heights are ill-conditioned near 0: keep away from it
        assert (np.abs(_value(out, o)) > 0.02 * np.asarray(x.radius)).all()
    h = 1e-4  # relative step
    cases = []
    for f in ZIK_INPUTS:
        for sign in (1.0, -1.0):
            v = np.asarray(getattr(x, f))
            cases.append(x.replace(**{f: v * (1 + sign * h)}))
    stacked = jax.tree_util.tree_map(lambda *a: np.concatenate(a), *cases)
    fd = jaxdrum.run_batched(jac_fn, stacked, chunk_size=BATCH, progress=False)
    assert (fd["status"] == 0).all()
    worst = 0.0
    for i, f in enumerate(ZIK_INPUTS):
        sl_p = slice((2 * i) * BATCH, (2 * i + 1) * BATCH)
        sl_m = slice((2 * i + 1) * BATCH, (2 * i + 2) * BATCH)
        for o in outputs:
            y0 = _value(out, o)
            e_fd = (_value(fd, o)[sl_p] - _value(fd, o)[sl_m]) / (2 * h) / y0
            e_ad = np.asarray(out["elasticities"][o][f])
            d_ad = np.asarray(out["sensitivities"][o][f])
            np.testing.assert_allclose(e_ad, d_ad * np.asarray(getattr(x, f)) / y0, rtol=1e-12, atol=0)
            np.testing.assert_allclose(e_ad, e_fd, rtol=1e-5, atol=1e-9, err_msg=f"d ln {o} / d ln {f}")
            worst = max(worst, float(np.max(np.abs(e_ad - e_fd) / np.maximum(np.abs(e_fd), 1e-3))))
    print(f"worst relative difference jacfwd vs central differences: {worst:.2e}")


def test_eta_omega_degeneracy_and_lambda_structure(held):
    """Lambda = 2 P0^3 / (3 eta omega rho_b^2 g^2 R^2) with P0 = rho_b g h0 d cos(theta0): eta and
    omega enter only through Lambda, with the same power, so their elasticities are identical;
    rho, phi, g enter as Lambda^(+1) and h0, d as Lambda^(+3)."""
    _, out = held
    for o, e in out["elasticities"].items():
        eta = np.asarray(e["granular_viscosity"])
        assert np.all(np.abs(eta) > 1e-3), o  # not a trivially equal pair of zeros
        np.testing.assert_allclose(e["speed"], eta, rtol=1e-10, err_msg=o)
        for f in ("particle_density", "solids_fraction", "gravity"):
            np.testing.assert_allclose(e[f], -eta, rtol=1e-10, err_msg=f"{o}, {f}")
        for f in ("layer_depth", "particle_diameter"):
            np.testing.assert_allclose(e[f], -3 * eta, rtol=1e-10, err_msg=f"{o}, {f}")
    # V_disp is proportional to L; y_mid and y_end do not depend on L
    np.testing.assert_allclose(out["elasticities"]["V_disp"]["length"], 1.0, rtol=1e-12)
    np.testing.assert_allclose(out["elasticities"]["y_end"]["length"], 0.0, atol=1e-15)


def test_scene_sensitivities_reach_results_files_and_netcdf(tmp_path, jac_fn):
    scene = jaxdrum.parse_scene(
        {
            "simulate": {"sensitivities": "all", "chunk_size": BATCH},
            "sweep": {"operation.fill": [0.3, 0.5], "operation.critical_speed_fraction": [0.2, 0.5, 0.8]},
        }
    )
    assert scene.sensitivities == ZIK_INPUTS
    res = jaxdrum.run_scene(scene, progress=False)
    files = {p.name for p in jaxdrum.write_results(res, tmp_path, figures=False)}
    assert {"results.json", "results.csv", "results.nc"} <= files
    js = json.loads((tmp_path / "results.json").read_text())
    for kind in ("sensitivities", "elasticities"):
        for o in jaxdrum.SENSITIVITY_OUTPUTS:
            assert set(js[kind][o]) == set(ZIK_INPUTS)
            assert len(js[kind][o]["granular_viscosity"]) == 6
    e = np.asarray(js["elasticities"]["V_disp"]["granular_viscosity"])
    np.testing.assert_allclose(js["elasticities"]["V_disp"]["speed"], e, rtol=1e-10)
    with open(tmp_path / "results.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6
    np.testing.assert_allclose([float(r["elasticities.V_disp.granular_viscosity"]) for r in rows], e, rtol=1e-14)
    assert "sensitivities.alpha_z.friction" in rows[0]

    import xarray as xr

    with xr.open_dataset(tmp_path / "results.nc", engine="scipy") as ds:
        ds.load()
    assert ds["axial.V_disp"].dims == ("operation.fill", "operation.critical_speed_fraction")
    np.testing.assert_array_equal(ds["operation.fill"].values, [0.3, 0.5])
    np.testing.assert_array_equal(ds["operation.critical_speed_fraction"].values, [0.2, 0.5, 0.8])
    assert ds["axial.V_disp"].attrs["units"] == "m"
    assert ds["sensitivities.V_disp.granular_viscosity"].attrs["units"] == "m / (Pa s)"
    assert ds["elasticities.y_end.speed"].attrs["units"] == "1"
    vf, vs = res.varying["operation.fill"], res.varying["operation.critical_speed_fraction"]
    for i in range(6):
        at = {"operation.fill": vf[i], "operation.critical_speed_fraction": vs[i]}
        assert float(ds["axial.V_disp"].sel(at)) == res["axial.V_disp"][i]
        assert float(ds["elasticities.V_disp.friction"].sel(at)) == res["elasticities.V_disp.friction"][i]
        assert str(ds["status"].sel(at).values) == res.status[i]
        assert str(ds["regime"].sel(at).values) == res.regime[i]
    assert json.loads(ds.attrs["scene"])["sweep"]["mode"] == "grid"

    zipped = jaxdrum.sweep_dataset(
        jaxdrum.run_scene(
            jaxdrum.parse_scene(
                {
                    "simulate": {"sensitivities": "all", "chunk_size": BATCH},
                    "sweep": {"mode": "zip", "operation.fill": [0.2, 0.3, 0.4], "drum.length": [0.3, 0.4, 0.5]},
                }
            ),
            progress=False,
        )
    )
    assert zipped["azimuthal.y_end"].dims == ("case",)
    np.testing.assert_array_equal(zipped["drum.length"].values, [0.3, 0.4, 0.5])


# --------------------------------------------------------------------------- Sobol: Ishigami
def test_ishigami_formula_matches_published_values():
    exact = ishigami_indices(7.0, 0.1)

    for k in ("S1", "ST"):
        np.testing.assert_allclose(exact[k], ISHIGAMI_INDICES[k], atol=6e-5)


def test_sobol_indices_of_ishigami_within_bootstrap_interval():
    ranges = {k: (-np.pi, np.pi) for k in ("x1", "x2", "x3")}
    r = jaxdrum.sobol_indices(ishigami_model(), ranges, 2**12, num_resamples=200, seed=0)
    assert r.n_samples == 2**12 * 5 and r.names == ("x1", "x2", "x3")
    exact = ishigami_indices()
    for k in ("S1", "ST"):
        est, conf = getattr(r, k)["y"], getattr(r, k + "_conf")["y"]
        assert np.all(conf < 0.06), (k, conf)  # the intervals are informative, not a free pass
        assert np.all(np.abs(est - exact[k]) <= conf), (k, est, conf, exact[k])
    assert r.dominant("y", "S1") == "x2" and r.dominant("y", "ST") == "x1"
    rows = r.rows()
    assert len(rows) == 3 and rows[2]["input"] == "x3" and rows[2]["ST_low"] <= exact["ST"][2] <= rows[2]["ST_high"]


def test_sobol_rejects_failed_evaluations():
    def model(x):
        y = np.asarray(x["a"]) * 1.0
        y[3] = np.nan
        return {"y": y}

    with pytest.raises(ValueError, match="not finite at 1 of"):
        jaxdrum.sobol_indices(model, {"a": (0.0, 1.0), "b": (0.0, 1.0)}, 16)


# --------------------------------------------------------------------------- Sobol: the drum
SENS_SCENE = """
[simulate]
accuracy = "fast"
effects = ["azimuthal", "axial"]

[ranges]
eta = [0.004, 0.008]                # same ratio upper/lower as the speed range:
"operation.speed" = [2.0, 4.0]      # eta and omega enter only as eta * omega
"drum.length" = [0.45, 0.5]

[sobol]
samples = 128
outputs = ["y_end", "V_disp"]
resamples = 200
"""


def test_sensitivity_command_on_the_drum(tmp_path):
    from jaxdrum.cli import main

    scene = tmp_path / "sens.toml"
    scene.write_text(SENS_SCENE)
    out = tmp_path / "out"
    assert main(["sensitivity", str(scene), "--out", str(out), "-q"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["sobol.csv", "sobol.json", "sobol.png"]
    js = json.loads((out / "sobol.json").read_text())
    assert js["n_samples"] == 128 * 5
    assert list(js["ranges"]) == ["material.granular_viscosity", "operation.speed", "drum.length"]
    idx = js["indices"]
    # y_end does not depend on L: its index for L is exactly zero (each sample pair differs only in L)
    assert abs(idx["y_end"]["ST"]["drum.length"]) < 1e-12 and abs(idx["y_end"]["S1"]["drum.length"]) < 1e-12
    # V_disp is proportional to L: a real share of its variance
    assert idx["V_disp"]["ST"]["drum.length"] > 0.1
    # eta / eta_lo and omega / omega_lo are identically distributed and enter symmetrically
    for o in ("y_end", "V_disp"):
        for k in ("S1", "ST"):
            a, b = idx[o][k]["material.granular_viscosity"], idx[o][k]["operation.speed"]
            ca, cb = idx[o][k + "_conf"]["material.granular_viscosity"], idx[o][k + "_conf"]["operation.speed"]
            assert a > 0.1 and abs(a - b) <= ca + cb, (o, k, a, b, ca, cb)
    with open(out / "sobol.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and rows[0]["output"] == "y_end" and float(rows[0]["S1_low"]) <= float(rows[0]["S1"])


@pytest.mark.parametrize(
    "text, message",
    [
        ("", "[ranges]: missing"),
        ('[ranges]\n"material.granular_viscocity" = [0.003, 0.009]', "did you mean 'material.granular_viscosity'"),
        ("[ranges]\nmu = [0.6, 0.3]", "lower must be below upper"),
        ("[ranges]\nmu = 0.4", "must be [lower, upper]"),
        ("[ranges]\nmu = [0.4, 2.0]", 'ranges."mu"[1] = 2.0'),
        ('[ranges]\n"operation.critical_speed_fraction" = [0.5, 1.2]', "valid range is (0, 1)"),
        ("[ranges]\nmu = [0.3, 0.5]\nfriction = [0.3, 0.5]", "given twice"),
        ('[ranges]\n"operation.speed" = [1, 2]\n"operation.critical_speed_fraction" = [0.2, 0.5]', "not both"),
        ('[operation]\nspeed = 6.0\n[ranges]\n"drum.radius" = [0.2, 0.3]', "at a corner of the ranges"),
        ("[ranges]\nmu = [0.3, 0.5]\n[sobol]\nsamples = 1000", "sobol.samples = 1000: must be a power of 2"),
        ('[ranges]\nmu = [0.3, 0.5]\n[sobol]\noutputs = ["V_dsp"]', "did you mean 'V_disp'"),
        ("[ranges]\nmu = [0.3, 0.5]\n[sobol]\nsample = 64", "did you mean 'samples'"),
        ("[ranges]\nmu = [0.3, 0.5]\n[sobol]\nconf_level = 95", "sobol.conf_level = 95"),
        ('[ranges]\nmu = [0.3, 0.5]\n[sweep]\n"operation.fill" = [0.2, 0.3]', "remove the [sweep] table"),
        (
            '[ranges]\nmu = [0.3, 0.5]\n[simulate]\nsensitivities = ["eta"]',
            "simulate.sensitivities: not used by jaxdrum sensitivity",
        ),
    ],
)
def test_sensitivity_scene_errors_are_one_line(tmp_path, text, message):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(jaxdrum.InputError) as err:
        jaxdrum.load_sensitivity_scene(p)
    msg = str(err.value)
    assert "\n" not in msg and message in msg and str(p) in msg, msg


def test_sensitivity_scene_accepts_aliases_and_defaults(tmp_path):
    p = tmp_path / "ok.toml"
    p.write_text('[ranges]\neta = [0.003, 0.009]\n"material.friction" = [0.3, 0.5]\n')
    scene, ranges, options = jaxdrum.load_sensitivity_scene(p)
    assert ranges == {"material.granular_viscosity": (0.003, 0.009), "material.friction": (0.3, 0.5)}
    assert options == jaxdrum.SobolOptions() and not scene.sweep


# --------------------------------------------------------------------------- notebooks
@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("JAXDRUM_EXECUTE_NOTEBOOKS") != "1",
    reason="executes the notebook at reduced size (3-6 min on 2 cores); the committed notebook's printed numbers are "
    "checked against the code by test_notebook_numbers.py and its API use by test_notebooks.py; "
    "JAXDRUM_EXECUTE_NOTEBOOKS=1 runs it",
)
@pytest.mark.parametrize(
    "name, expected",
    [
        ("sweeps.ipynb", ["V_disp rises monotonically with speed: True", "V_disp(2R) / V_disp(R) = 2.000000"]),
        ("sensitivity.ipynb", ["eta and omega elasticities agree to", "rank 1", "worst |fast - default|"]),
    ],
)
def test_notebook_executes_at_reduced_size(name, expected, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    monkeypatch.setenv("JAXDRUM_NB_FAST", "1")
    monkeypatch.setenv("JAXDRUM_CACHE_DIR", os.environ.get("JAXDRUM_CACHE_DIR") or str(ROOT / ".jax-cache"))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    text = "".join(o.get("text", "") for o in outputs)
    assert "fast mode" in text  # it really ran at reduced size
    for e in expected:
        assert e in text, e
    if name == "sensitivity.ipynb":
        import re

        agree = float(re.search(r"eta and omega elasticities agree to ([0-9.e+-]+)", text).group(1))
        assert agree < 1e-10, agree
