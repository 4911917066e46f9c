"""Output files say what was solved: unsolved lanes have no features (unless asked for), figures
mark them, and a run's results.json re-runs as the scene it ran.

One scene serves every test here (one compiled program): a zipped 2-case sweep over three keys
that have defaults (granular_viscosity, friction, fill), with the fallback off and the accepted
error ``tol`` between the two lanes' error estimates, so that lane 0 is ``ok`` and lane 1
``inaccurate`` (measured error estimates 1.1e-10 m and 2.6e-10 m, i.e. 4.7e-10 R and 1.1e-9 R,
against tol = 7e-10 R).
"""

import csv
import dataclasses
import json

import numpy as np
import pytest

from jaxdrum._azimuthal import AZIMUTHAL_MODELS
from jaxdrum._errors import InputError
from jaxdrum._scene.keys import SWEEPABLE
from jaxdrum._scene.run import KEPT_FOR_UNSOLVED
from jaxdrum._scene.scene import load_scene, parse_scene, resolved_scene
from jaxdrum.cli import main

SCENE = """
[simulate.settings]
tol = 7e-10
fallback = false
[sweep]
mode = "zip"
"material.granular_viscosity" = [0.006, 0.02]
"material.friction" = [0.5, 0.9]
"operation.fill" = [0.35, 0.6]
"""
FEATURES = ("azimuthal.y_mid", "azimuthal.y_end", "azimuthal.x_start", "axial.V_disp", "chou_lee.alpha_z")


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The scene's run (default: unsolved features withheld), in ``out``."""
    d = tmp_path_factory.mktemp("honest")
    (d / "scene.toml").write_text(SCENE)
    assert main(["run", str(d / "scene.toml"), "--no-figures", "-q", "--out", str(d / "out")]) == 0
    return d


@pytest.fixture(scope="module")
def kept(runs):
    """The same run with --keep-unsolved (the same compiled program)."""
    assert (
        main(["run", str(runs / "scene.toml"), "--no-figures", "-q", "--keep-unsolved", "--out", str(runs / "kept")])
        == 0
    )
    return runs / "kept"


def _csv(path):
    return list(csv.DictReader(open(path)))


def test_the_scene_has_one_solved_and_one_unsolved_lane(kept):
    rows = _csv(kept / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "inaccurate"]
    err = [float(r["azimuthal.solver_error"]) / 0.238 for r in rows]  # units of R
    assert err[0] < 7e-10 < err[1]


def test_unsolved_features_are_nan_in_every_file(runs):
    import xarray as xr

    out = runs / "out"
    rows = _csv(out / "results.csv")
    assert [r["status"] for r in rows] == ["ok", "inaccurate"]
    res = json.loads((out / "results.json").read_text())
    assert res["status"] == ["ok", "inaccurate"]
    assert res["unsolved"] == {"cases": 1, "features": "withheld (null)"}
    with xr.open_dataset(out / "results.nc", engine="scipy") as ds:
        nc = {k: ds[k].values for k in FEATURES}
        assert "NaN" in ds.attrs["unsolved_features"]
    for k in FEATURES:
        group, name = k.split(".")
        assert np.isfinite(float(rows[0][k])) and np.isnan(float(rows[1][k])), k
        assert res[group][name][0] is not None and res[group][name][1] is None, k
        assert np.isfinite(nc[k][0]) and np.isnan(nc[k][1]), k
    # the inputs' functions and the diagnostics stay, for every lane
    for k in KEPT_FOR_UNSOLVED:
        assert np.isfinite(float(rows[1][k])), k


def test_keep_unsolved_keeps_the_last_iterates(runs, kept):
    rows = _csv(kept / "results.csv")
    assert rows[0] == _csv(runs / "out" / "results.csv")[0]  # the solved lane: the same either way
    res = json.loads((kept / "results.json").read_text())
    assert res["scene"]["simulate"]["keep_unsolved"] is True
    assert res["unsolved"]["features"].startswith("last iterate")
    for k in FEATURES:
        assert np.isfinite(float(rows[1][k])), k
    # the last iterate is the surface the solve reached: a converged Newton (fill residual below
    # newton_atol = 1e-7) whose error estimate (2.6e-10 m) only misses the strict tol
    assert abs(float(rows[1]["azimuthal.fill_residual"])) < 1e-7
    assert float(rows[1]["azimuthal.fill"]) == pytest.approx(0.6, abs=1e-7)
    # the scene key does what the flag does, and is validated
    scene = parse_scene({"simulate": {"keep_unsolved": True}})
    assert scene.keep_unsolved and resolved_scene(scene)["simulate"]["keep_unsolved"] is True
    assert "keep_unsolved" not in resolved_scene(parse_scene({}))["simulate"]
    with pytest.raises(InputError, match="simulate.keep_unsolved = 'yes': must be true"):
        parse_scene({"simulate": {"keep_unsolved": "yes"}})


def test_the_sweep_figure_marks_unsolved_lanes(runs):
    import matplotlib.pyplot as plt

    from jaxdrum import run_scene
    from jaxdrum._outputs.plots import plot_sweep

    for keep in (False, True):
        scene = dataclasses.replace(load_scene(runs / "scene.toml"), keep_unsolved=keep)
        results = run_scene(scene, progress=False)  # the fixture's compiled program
        ax = plot_sweep(results, "azimuthal.y_end")
        marks = [ln for ln in ax.get_lines() if ln.get_marker() == "x"]
        assert [m.get_label() for m in marks] == ["not solved (inaccurate)"]
        x = np.asarray(marks[0].get_xdata(), float)
        assert x.tolist() == [0.02]  # at the unsolved lane's swept value
        if keep:  # at its last iterate (cm)
            assert marks[0].get_ydata()[0] == pytest.approx(results["azimuthal.y_end"][1] * 100, rel=1e-12)
        legend = [t.get_text() for t in ax.get_legend().get_texts()]
        assert "not solved (inaccurate)" in legend
        plt.close(ax.figure)


def test_a_streamed_run_withholds_them_too(runs, tmp_path):
    from jaxdrum._outputs.stream import open_results

    assert main(["run", str(runs / "scene.toml"), "--stream", "-q", "--out", str(tmp_path / "s")]) == 0
    ds = open_results(tmp_path / "s")
    assert ds["status"].values.tolist() == ["ok", "inaccurate"]
    rows = _csv(runs / "out" / "results.csv")
    for k in FEATURES:
        v = ds[k].values
        assert v[0] == float(rows[0][k]) and np.isnan(v[1]), k


def test_rerun_of_a_zipped_sweep_over_keys_with_defaults(runs, tmp_path):
    """``jaxdrum run OUT/results.json`` of the zipped sweep over granular_viscosity, friction and
    fill (keys with defaults) runs, and writes the very same results.json and results.csv."""
    out = runs / "out"
    assert main(["run", str(out / "results.json"), "--no-figures", "-q", "--out", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "results.json").read_bytes() == (out / "results.json").read_bytes()
    assert (tmp_path / "again" / "results.csv").read_bytes() == (out / "results.csv").read_bytes()


def _two_values(key: str, scene) -> list[float]:
    base = scene.values.get(key)
    if base is None:  # operation.speed (the default scene gives the critical-speed fraction)
        base = float(scene.inputs().speed[0])
    return [base, base * 1.01]


@pytest.mark.parametrize("mode", ["zip", "grid"])
def test_resolved_scene_of_a_sweep_over_every_key_reruns(mode):
    """For every sweepable scene key (the registry, not a list here), alone and with two others
    that have defaults, in both sweep modes: the resolved scene of results.json, read back as
    JSON, parses to the same scene (so a rerun runs the same program on the same cases)."""
    for key in SWEEPABLE:
        owner = key.split(".")[1] if key.startswith("model.") else None
        model = {}
        if owner in AZIMUTHAL_MODELS:
            model = {"model": {"azimuthal": owner}}
        elif owner is not None:
            model = {"model": {"axial": owner}}
        base = parse_scene(dict(model))
        others = [k for k in ("material.granular_viscosity", "operation.fill") if k != key]
        for keys in ([key], [key, *others]):
            sweep = {"mode": mode, **{k: _two_values(k, base) for k in keys}}
            scene = parse_scene({**model, "sweep": sweep})
            text = json.dumps(resolved_scene(scene))
            again = parse_scene(json.loads(text))
            assert again == scene, (key, keys)
            assert json.dumps(resolved_scene(again)) == text, key
            a, b = scene.inputs(), again.inputs()
            for f in dataclasses.fields(a):
                np.testing.assert_array_equal(getattr(a, f.name), getattr(b, f.name), err_msg=key)
