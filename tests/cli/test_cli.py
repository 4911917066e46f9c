"""`jaxdrum run`: the default Table I job, a sweep scene, and the files they write."""

import csv
import json

import numpy as np
import pytest

from jaxdrum.cli import main


@pytest.fixture(scope="module")
def table1_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "out"
    assert main(["run", "--out", str(out), "-q"]) == 0
    return out


def test_default_run_writes_table1(table1_out):
    res = json.loads((table1_out / "results.json").read_text())
    assert res["scene"]["drum"]["radius"] == 0.238
    assert res["scene"]["operation"]["critical_speed_fraction"] == 0.6
    assert res["Lambda"] == pytest.approx(0.19315, rel=1e-4)
    assert res["azimuthal"]["y_mid"] == pytest.approx(-0.01908, abs=5e-6)
    assert res["azimuthal"]["y_end"] == pytest.approx(0.1672, abs=5e-5)
    assert set(res["azimuthal"]) >= {"y_mid", "x_mid", "y_end", "x_end", "x_start", "y_start", "fill"}
    assert set(res["axial"]) == {"V_disp", "y_center"}
    assert set(res["chou_lee"]) == {"y_c", "alpha_z"}
    assert res["status"] == "ok"
    assert "sensitivities" not in res  # not asked for
    for png in ("azimuthal.png", "axial.png"):
        assert (table1_out / png).stat().st_size > 10_000
    rows = list(csv.DictReader(open(table1_out / "results.csv")))
    assert len(rows) == 1 and float(rows[0]["azimuthal.y_end"]) == pytest.approx(res["azimuthal"]["y_end"], rel=1e-15)


def test_sweep_scene(tmp_path):
    scene = tmp_path / "speeds.toml"
    scene.write_text(
        """
[simulate]
effects = ["azimuthal", "axial"]
sensitivities = ["eta", "mu", "omega"]
[sweep]
mode = "grid"
"operation.critical_speed_fraction" = [0.01, 0.4, 0.85]
"operation.fill" = [0.2, 0.4]
"""
    )
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    assert res["n_cases"] == 6
    assert len(res["azimuthal"]["y_end"]) == 6 and "chou_lee" not in res
    assert res["swept"]["operation.critical_speed_fraction"] == [0.01, 0.01, 0.4, 0.4, 0.85, 0.85]
    vd = np.array(res["axial"]["V_disp"]).reshape(3, 2)
    assert np.all(np.diff(vd, axis=0) > 0)  # V_disp grows with speed (paper, Figure 4)
    assert vd[0, 0] < 0.01 and vd[1, 1] < 0.015  # 1 %: < 1 cm; 40 %: < 1.5 cm
    assert set(res["sensitivities"]["V_disp"]) == {"eta", "mu", "omega"}
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert len(rows) == 6
    assert {
        "operation.critical_speed_fraction",
        "operation.fill",
        "sensitivities.V_disp.eta",
        "azimuthal.y_mid",
    } <= set(rows[0])
    assert (out / "sweep.png").exists()


def test_accuracy_flag_overrides_the_scene(tmp_path, table1_out):
    from jaxdrum._scene.scene import ACCURACY

    out = tmp_path / "fast"
    assert main(["run", "--accuracy", "fast", "--no-figures", "--out", str(out), "-q"]) == 0
    res = json.loads((out / "results.json").read_text())
    fast = ACCURACY["fast"]
    assert res["scene"]["simulate"]["solver"] == fast.solver
    assert res["scene"]["simulate"]["n_steps"] == (fast.n_steps if fast.n_steps is not None else "adaptive")
    default = json.loads((table1_out / "results.json").read_text())
    assert res["status"] == "ok"
    # "fast" is accurate to ~1e-6 R (benchmarks/results/work_precision.md); R = 0.238 m
    assert res["azimuthal"]["y_end"] == pytest.approx(default["azimuthal"]["y_end"], abs=1e-6 * 0.238)
    assert not list(out.glob("*.png"))


def _changed(settings):
    import dataclasses

    return dataclasses.replace(settings, max_newton=9, ell=0.5, fallback=False, max_steps=1000, newton_atol=2e-7)


@pytest.mark.parametrize("preset", ["fast", "default", "high"])
def test_resolved_scene_round_trips_every_setting(preset):
    """results.json's resolved scene, read back (as JSON), gives the very same scene: every
    SolverSettings field (tol, fallback, fallback_rtol, ...), the preset, and the rest; also
    with settings changed away from the preset (no solve: a rerun with equal settings runs the
    same compiled program)."""
    import dataclasses

    from jaxdrum._scene.scene import ACCURACY, load_scene, parse_scene, resolved_scene

    for settings in (
        ACCURACY[preset],
        _changed(ACCURACY[preset]),
        dataclasses.replace(ACCURACY[preset], n_steps=None, rtol=1e-9),
    ):
        scene = dataclasses.replace(load_scene(None), settings=settings, axial_points=51)
        text = json.dumps(resolved_scene(scene))
        again = parse_scene(json.loads(text))
        assert again.settings == scene.settings, (preset, settings)
        assert dataclasses.replace(again, source=None) == dataclasses.replace(scene, source=None)
        assert json.dumps(resolved_scene(again)) == text
    assert (
        resolved_scene(dataclasses.replace(load_scene(None), settings=ACCURACY[preset]))["simulate"]["accuracy"]
        == preset
    )


def test_rerun_of_results_json_is_bit_identical(tmp_path):
    """``jaxdrum run OUT/results.json`` reruns the resolved scene of a run made with --accuracy and
    writes identical results (a bit-for-bit comparison of results.json and results.csv)."""
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["run", "--accuracy", "fast", "--no-figures", "--out", str(a), "-q"]) == 0
    assert main(["run", str(a / "results.json"), "--no-figures", "--out", str(b), "-q"]) == 0
    assert json.loads((a / "results.json").read_text())["scene"]["simulate"]["settings"]["tol"] == 1e-6
    assert (b / "results.json").read_bytes() == (a / "results.json").read_bytes()
    assert (b / "results.csv").read_bytes() == (a / "results.csv").read_bytes()


def test_two_runs_sharing_one_cache_directory(tmp_path):
    """Two ``jaxdrum run`` processes started together on one empty compilation cache both write
    the right results (identical to each other and to a third run that reads the cache they
    filled), so no cache entry was corrupted by the concurrent writes."""
    import os
    import subprocess
    import sys

    env = dict(os.environ, JAXDRUM_CACHE_DIR=str(tmp_path / "cache"), JAX_PLATFORMS="cpu")
    cmd = [sys.executable, "-m", "jaxdrum.cli", "run", "--accuracy", "fast", "--no-figures", "-q", "--out"]
    procs = [subprocess.Popen(cmd + [str(tmp_path / f"run{i}")], env=env, stderr=subprocess.PIPE) for i in (0, 1)]
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err.decode()
    assert any((tmp_path / "cache").iterdir())  # the cache was written
    third = subprocess.run(cmd + [str(tmp_path / "run2")], env=env, capture_output=True, timeout=600)
    assert third.returncode == 0, third.stderr.decode()
    texts = [(tmp_path / f"run{i}" / "results.json").read_bytes() for i in range(3)]
    assert texts[0] == texts[1] == texts[2]
    res = json.loads(texts[0])
    assert res["status"] == "ok" and res["azimuthal"]["y_end"] == pytest.approx(0.1672, abs=5e-5)
