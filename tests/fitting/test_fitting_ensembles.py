"""Calibration ensembles (`fitting/_ensemble/`): multi-start (`[fit] starts`) and the residual
bootstrap (`[fit] bootstrap`), batched fits in-process, sharded over host devices, and on a Dask
cluster.

References: the single fit (`fitting.fit`, L-BFGS + Levenberg-Marquardt, checked against the
truth and against noise realisations in test_fitting.py) for the minimum a multi-start must find;
the Gauss-Newton standard errors scaled by sqrt(chi^2 / dof) (what a residual bootstrap estimates:
it resamples the actual scatter) for the bootstrap's spread; the noise-free limit (every refit is
the fit); the definition of the resampling (every resampled residual is one of the profile's
modified, centred residuals; a moved cross-section point lies at its drawn distance from the
fitted surface; in test_fitting_azimuthal.py, which holds the cross-section fit's compiled
objective). The example calibration (two axial profiles, eta and mu) is shared, so one lane
program is compiled for the module.
"""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fitting
from fitting._ensemble import bootstrap, lane_optimiser, multistart
from fitting._least_squares import objective
from fitting._least_squares.objective import compiled_objective, pack
from fitting._problem import parameters
from jaxdrum._outputs.results import MARKER
from jaxdrum.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "fitting" / "data"
EXAMPLE = DATA / "example_calibration.toml"
TRUTH = {"granular_viscosity": 0.004, "friction": 0.45}  # fitting/data/make_synthetic.py


@pytest.fixture(scope="module")
def example():
    return fitting.load_calibration(EXAMPLE)


@pytest.fixture(scope="module")
def single(example):
    return fitting.fit(example)


@pytest.fixture(scope="module")
def multi(example):
    # 7 Sobol points + the file's guess: one chunk of ENSEMBLE_LANES lanes
    return fitting.fit(dataclasses.replace(example, starts=7, seed=1))


# --------------------------------------------------------------------------- multi-start
def test_start_points_are_a_sobol_sample_of_the_box(example):
    cal = dataclasses.replace(example, starts=32, seed=5, box=(("granular_viscosity", (1e-3, 0.1)),))
    U = multistart.start_points(cal)
    assert U.shape == (33, 2)
    values = np.array([parameters.physical_numpy(cal.parameters, u) for u in U])
    np.testing.assert_allclose(values[0], example.start, rtol=1e-14)  # the file's guess first
    eta, mu = values[1:, 0], values[1:, 1]
    assert np.all((eta > 1e-3) & (eta < 0.1))
    lo, hi = multistart.default_box("friction", 0.3)
    assert (lo, hi) == pytest.approx((0.05 * np.sqrt(3), 0.95 * np.sqrt(3)))
    assert np.all((mu > lo) & (mu < hi))
    # log-uniform in eta: each decade holds half of the points (a Sobol sample: to within 2)
    assert abs(np.sum(eta < 1e-2) - 16) <= 2
    assert abs(np.sum(mu < 0.5 * (lo + hi)) - 16) <= 2
    np.testing.assert_array_equal(U, multistart.start_points(cal))  # reproducible
    assert not np.allclose(U[1:], multistart.start_points(dataclasses.replace(cal, seed=6))[1:])


def test_multistart_finds_the_single_fits_minimum(multi, single, example):
    s = multi.starts
    assert s["n_starts"] == 8 and s["converged"] + s["failed"] <= 8 and s["converged"] >= 6
    assert len(s["minima"]) == 1, s["minima"]
    m = s["minima"][0]
    assert m["from_file_start"] and m["starts"] == s["converged"] and m["delta_chi2"] == 0.0
    for j, f in enumerate(example.parameters):
        # every start's fit stops at the single fit's minimum (to the optimiser's tolerance) ...
        assert m["parameters"][f]["low"] == pytest.approx(single.value[j], rel=1e-6)
        assert m["parameters"][f]["high"] == pytest.approx(single.value[j], rel=1e-6)
    # ... and the reported fit, polished from it, is the single fit
    np.testing.assert_allclose(multi.value, single.value, rtol=1e-8)
    np.testing.assert_allclose(multi.stderr, single.stderr, rtol=1e-6)
    assert multi.loss == pytest.approx(single.loss, rel=1e-10)
    assert not any("multi-start" in w for w in multi.warnings)
    d = multi.as_dict()
    assert d["starts"]["box"]["granular_viscosity"] == pytest.approx([1e-3, 0.1])
    assert d["bootstrap"] is None and single.as_dict()["starts"] is None


def _lanes(r_rows, loss, ok=None, converged=None):
    K = len(r_rows)
    return {
        "u": np.log(np.arange(1, K + 1, dtype=float))[:, None] * np.ones((1, 2)),
        "loss": np.asarray(loss, float),
        "ok": np.ones(K, bool) if ok is None else np.asarray(ok),
        "converged": np.ones(K, bool) if converged is None else np.asarray(converged),
        "features": np.ones((K, 1, 8)),
        "r": np.asarray(r_rows, float),
    }


def test_group_minima_by_predictions():
    """Fits whose predictions agree (|dr|^2 / s^2 < SAME_MINIMUM) are one minimum whatever their
    parameters (a flat valley of the loss, such as eta and omega from one speed, is one minimum
    with a range of parameter values); distinct predictions are distinct minima, best first;
    unconverged and failed fits are no minima."""
    a, b = np.array([1.0, 0.0, 0.0]), np.array([0.0, 2.0, 0.0])
    tiny = np.array([0.0, 0.0, 0.9 * np.sqrt(multistart.SAME_MINIMUM)])  # s^2 = 1
    lanes = _lanes(
        [b, a, a + tiny, b + 2 * tiny, a, b],
        loss=[2.0, 0.5, 0.5 + 1e-9, 2.1, 0.4, 0.1],
        ok=[True, True, True, True, True, False],
        converged=[True, True, True, True, False, True],
    )
    minima = multistart.group_minima(lanes, ("granular_viscosity", "speed"), 1.0)
    assert [m.starts for m in minima] == [2, 1, 1]  # a (lanes 1, 2), then b (0), then b + 2 tiny (3)
    assert [m.loss for m in minima] == [0.5, 2.0, 2.1]
    assert [m.from_file_start for m in minima] == [False, True, False]
    np.testing.assert_allclose(minima[0].low, [2.0, 2.0])  # lanes 1 and 2: u = ln 2, ln 3
    np.testing.assert_allclose(minima[0].high, [3.0, 3.0])
    # with a larger noise level the last two are the same minimum
    assert [m.starts for m in multistart.group_minima(lanes, ("granular_viscosity", "speed"), 100.0)] == [2, 2]


class _TwoMinima:
    """A stand-in lane program with two minima in u0: r = (u0^2 - 1, 0.3 (u0 - 1), u1 - u0), the
    global one at u = (1, 1) (r = 0), a local one near u0 = -1 (r2 = -0.6); exact Jacobian."""

    def __call__(self, tree):
        U, _ = tree
        u0, u1 = U[:, 0], U[:, 1]
        K = len(U)
        r = np.stack([u0**2 - 1.0, 0.3 * (u0 - 1.0), u1 - u0], axis=1)
        J = np.zeros((K, 3, 2))
        J[:, 0, 0] = 2.0 * u0
        J[:, 1, 0] = 0.3
        J[:, 2, 0] = -1.0
        J[:, 2, 1] = 1.0
        return {"r": r, "J": J, "features": np.zeros((K, 1, 8)), "status": np.zeros((K, 1), int)}

    @staticmethod
    def residuals(u):
        return np.array([u[0] ** 2 - 1.0, 0.3 * (u[0] - 1.0), u[1] - u[0]])


def test_lane_levenberg_marquardt_matches_scipy_and_finds_both_minima(example):
    """The batched Levenberg-Marquardt of the ensembles, on a problem with two minima, against
    SciPy's MINPACK Levenberg-Marquardt (scipy.optimize.least_squares(method="lm")) from the same
    starts; then the multi-start report: two distinct minima, and a warning that the file's guess
    (lane 0, started in the local minimum's basin) stops there."""
    from scipy.optimize import least_squares

    U0 = np.array([[-2.0, 0.0], [2.0, 0.0], [-0.5, 3.0], [0.4, -1.0], [-3.0, 1.0], [1.5, 2.0], [-1.2, 0.0], [3.0, 3.0]])
    lanes = lane_optimiser.fit_chunks(_TwoMinima(), U0, np.zeros((8, 1)), max_iterations=200)
    assert lanes["converged"].all() and lanes["ok"].all()
    for k, u0 in enumerate(U0):
        ref = least_squares(_TwoMinima.residuals, u0, method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15)
        np.testing.assert_allclose(lanes["u"][k], ref.x, atol=1e-7)
    assert np.all(lanes["loss"][lanes["u"][:, 0] > 0] < 1e-20)
    # the local minimum: u1 = u0 and d loss / d u0 = 2 u0 (u0^2 - 1) + 0.09 (u0 - 1) = 0 near u0 = -1
    local = lanes["u"][lanes["u"][:, 0] < 0]
    x = local[:, 0]
    assert len(local) == 4 and np.all(np.abs(2 * x * (x**2 - 1) + 0.09 * (x - 1)) < 1e-8) and np.all(x < -0.9)
    np.testing.assert_allclose(local[:, 1], x, atol=1e-9)
    minima = multistart.group_minima(lanes, example.parameters, 1.0)
    assert [m.starts for m in minima] == [4, 4] and minima[0].loss < 1e-20 < minima[1].loss
    assert minima[1].from_file_start and not minima[0].from_file_start
    ens = {"lanes": lanes, "minima": minima, "n": 8, "best_u": minima[0].u}
    cal = dataclasses.replace(example, starts=7)
    report, warnings = multistart.starts_report(cal, ens, minima[0].loss)
    assert len(report["minima"]) == 2 and report["minima"][1]["delta_chi2"] == pytest.approx(2 * minima[1].loss)
    assert any("stops in a local minimum" in w for w in warnings), warnings


def test_bootstrap_report_withholds_what_the_data_do_not_determine(example):
    """A parameter that is not identifiable gets no interval (its refits cannot move along the
    flat direction), nor do the Lambdas when Lambda is only bounded; an infinite Lambda of a
    refit counts as the largest value; unconverged refits are counted and used."""
    rng = np.random.default_rng(0)
    K = 40
    u = np.stack([np.log(0.004) + 0.01 * rng.normal(size=K), rng.normal(size=K) * 0.1], axis=1)
    lam = np.abs(rng.normal(1.0, 0.1, size=(K, 2)))
    lam[0, 0] = np.inf
    feats = np.zeros((K, 2, 8))
    feats[:, :, objective.FEATURES.index("Lambda")] = lam
    lanes = {
        "u": u,
        "ok": np.r_[np.ones(K - 2, bool), False, True],
        "converged": np.r_[np.ones(K - 5, bool), np.zeros(5, bool)],
        "features": feats,
    }
    cal = dataclasses.replace(example, bootstrap=K)
    report, warnings = bootstrap.bootstrap_report(cal, lanes, identifiable=np.array([True, False]))
    assert report["converged"] == K - 5 and report["failed"] == 1 and report["stopped_unconverged"] == 4
    eta = report["parameters"]["granular_viscosity"]
    assert eta["n"] == K - 1 and eta["p2.5"] < 0.004 < eta["p97.5"] and eta["std"] > 0
    assert report["parameters"]["friction"]["withheld"] == "not identifiable from these data"
    slow = report["Lambda"]["slow"]
    # the infinite value is the largest: the 95 % interval is open above (None), the 68 % one is not
    assert slow["n_infinite"] == 1 and slow["std"] is None and slow["p97.5"] is None and slow["p84"] is not None
    assert any("no interval for friction" in w for w in warnings)
    assert any("refits converged" in w for w in warnings)  # 35 of 40 < 90 %
    bounded, _ = bootstrap.bootstrap_report(cal, lanes, lambda_bounded=True)
    assert all("withheld" in q for q in bounded["Lambda"].values())


# --------------------------------------------------------------------------- bootstrap
def test_bootstrap_spread_matches_gauss_newton(example, single):
    """200 refits: the bootstrap's standard deviation is the Gauss-Newton standard error, which is
    scaled by sqrt(chi^2 / dof) = 1.08 here (the bootstrap resamples the actual scatter, as the
    Birge scaling assumes), to within the sampling error of 200 refits (5 %) and the curvature of
    the loss; the 95 % interval holds the fit."""
    r = fitting.fit(dataclasses.replace(example, bootstrap=200, seed=2))
    b = r.bootstrap
    assert b["n"] == 200 and b["converged"] == 200
    scale = np.sqrt(2 * r.loss / r.uncertainty.dof)
    assert scale > 1 and r.stderr_scale == pytest.approx(scale, rel=1e-12)
    for j, f in enumerate(r.parameters):
        q = b["parameters"][f]
        ratio = q["std"] / (r.stderr_unscaled[j] * scale)
        assert ratio == pytest.approx(q["std"] / r.stderr[j], rel=1e-12)
        print(f"{f}: bootstrap sd / (GN stderr sqrt(chi2/dof)) = {ratio:.3f}")
        assert 0.8 < ratio < 1.25, ratio
        assert q["p2.5"] < r.value[j] < q["p97.5"]
        assert q["p2.5"] < q["p16"] < q["median"] < q["p84"] < q["p97.5"]
    for i, e in enumerate(example.experiments):
        q = b["Lambda"][e.name]
        assert q["p2.5"] < r.Lambda[i] < q["p97.5"]
    assert not any("bootstrap" in w for w in r.warnings)


def test_bootstrap_resamples_the_modified_residuals(example, single):
    """Every resampled height's residual about the fit is one of its profile's leverage-modified,
    centred residuals (Davison & Hinkley 1997, Algorithm 6.1: e / sqrt(1 - h), h the hat matrix's
    diagonal, here computed independently from a QR factorisation of the Jacobian), each profile
    resampling its own; and the draws are reproducible from the seed."""
    cal = example
    out = compiled_objective(cal.parameters, cal.settings, cal.models)(single.u, pack(cal))
    out = {k: np.asarray(v) for k, v in out.items()}
    data = bootstrap.bootstrap_data(cal, single.u, out, 5, seed=9)
    np.testing.assert_array_equal(data.y, bootstrap.bootstrap_data(cal, single.u, out, 5, seed=9).y)
    assert not np.array_equal(data.y, bootstrap.bootstrap_data(cal, single.u, out, 5, seed=10).y)
    m = objective.mask(cal)
    q, _ = np.linalg.qr(out["J"][m])
    h = np.zeros(m.size)
    h[m] = np.sum(q * q, axis=1)
    base = pack(cal)
    N = base.y.shape[1]
    for i, e in enumerate(cal.experiments):
        n, sigma = e.profile.n, e.profile.sigma
        y_model = e.profile.y + single.residuals[i]
        pool = (e.profile.y - y_model) / sigma / np.sqrt(1.0 - h[i * N : i * N + n])
        pool = pool - pool.mean()
        drawn = (data.y[:, i, :n] - y_model) / sigma
        gap = np.min(np.abs(drawn.ravel()[:, None] - pool[None, :]), axis=1)
        assert np.max(gap) < 1e-9, np.max(gap)
        assert len(np.unique(np.round(drawn, 9))) > n // 2  # draws with replacement, not one value
        np.testing.assert_array_equal(data.sqrt_w[:, i], np.broadcast_to(base.sqrt_w[i], (5, N)))
        np.testing.assert_array_equal(data.z[:, i], np.broadcast_to(base.z[i], (5, N)))


def test_bootstrap_of_noise_free_data_is_the_fit(example):
    """Noise-free profiles: every residual is zero, so every refit is the fit (spread ~ 0)."""
    clean = example.with_profiles(fitting.predict(example, TRUTH)).with_start(**TRUTH)
    r = fitting.fit(dataclasses.replace(clean, bootstrap=10))
    for j, f in enumerate(r.parameters):
        q = r.bootstrap["parameters"][f]
        assert q["std"] < 1e-8 * r.value[j]
        assert q["median"] == pytest.approx(TRUTH[f], rel=1e-6)


# --------------------------------------------------------------------------- the command line
ENSEMBLE_TOML = """
[fit]
parameters = ["granular_viscosity", "friction"]
starts = 7
bootstrap = 10
seed = 3
[fit.box]
eta = [0.002, 0.02]
"""


@pytest.fixture(scope="module")
def ensemble_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("ensemble")
    for f in ("synthetic_30pct.csv", "synthetic_55pct.csv"):
        shutil.copy(DATA / f, d / f)
    text = EXAMPLE.read_text().replace('[fit]\nparameters = ["granular_viscosity", "friction"]\n', ENSEMBLE_TOML)
    (d / "cal.toml").write_text(text)
    return d / "cal.toml"


def _ensembles(path):
    d = json.loads((path / "fit.json").read_text())
    return {k: d[k] for k in ("parameters", "starts", "bootstrap", "Lambda", "loss")}


def test_ensembles_bit_identical_in_process_sharded_and_on_a_cluster(ensemble_file, tmp_path):
    """The same fit.json ensembles from `jaxdrum fit` in this process (one device), in a child
    process with two host devices (whose ensembles run on one of them) and on a local
    cluster of two worker processes (one task per chunk), bit for bit."""
    pytest.importorskip("distributed")
    here, child, cluster = tmp_path / "here", tmp_path / "child", tmp_path / "cluster"
    assert main(["fit", str(ensemble_file), "--out", str(here), "-q", "--no-figures"]) == 0
    env = dict(os.environ, JAXDRUM_DEVICES="2")
    cmd = [sys.executable, "-m", "jaxdrum.cli", "fit", str(ensemble_file), "--out", str(child), "-q", "--no-figures"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr
    code = main(["fit", str(ensemble_file), "--out", str(cluster), "--workers", "2", "-q", "--no-figures"])
    assert code == 0
    a, b, c = _ensembles(here), _ensembles(child), _ensembles(cluster)
    assert a == b
    assert a == c
    assert a["starts"]["n_starts"] == 8 and a["bootstrap"]["n"] == 10 and a["bootstrap"]["converged"] == 10
    assert a["starts"]["box"]["granular_viscosity"] == [0.002, 0.02]
    assert sorted(p.name for p in here.iterdir() if p.name != MARKER) == ["fit.json"]


def test_fit_with_an_unreachable_scheduler(ensemble_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["fit", str(ensemble_file), "--out", str(out), "--scheduler", "tcp://127.0.0.1:9", "-q"]) == 2
    err = capsys.readouterr().err
    assert "tcp://127.0.0.1:9: cannot reach a Dask scheduler" in err and err.count("\n") == 1
    assert not out.exists()


_BASE = EXAMPLE.read_text()


@pytest.mark.parametrize(
    "fit_table, msg",
    [
        ("starts = 1", "fit.starts = 1: must be 0 (none) or an integer in [2, 65536]"),
        ("starts = 2.5", "fit.starts = 2.5"),
        ("bootstrap = 5", "fit.bootstrap = 5: must be 0 (none) or an integer in [10, 100000]"),
        ("bootstrap = true", "fit.bootstrap = True"),
        ("seed = -1", "fit.seed = -1: must be an integer in [0, 2^32)"),
        (
            "starts = 4\n[fit.box]\neta = [0.02, 0.002]",
            "fit.box.eta = [0.02, 0.002]: must be [low, high] with low < high (Pa s)",
        ),
        (
            "starts = 4\n[fit.box]\nfriction = [0.1, 2.0]",
            "fit.box.friction: bound friction = 2.0: must lie strictly inside (0, sqrt(3))",
        ),
        (
            "starts = 4\n[fit.box]\nfill = [0.1, 0.5]",
            "fit.box.fill: not a fitted parameter; fitted: granular_viscosity, friction",
        ),
        (
            "starts = 4\n[fit.box]\neta = [0.001, 0.1]\ngranular_viscosity = [0.002, 0.1]",
            "fit.box.granular_viscosity: names granular_viscosity again (as fit.box.eta)",
        ),
        ("[fit.box]\neta = [0.001, 0.1]", "fit.box: the box of a multi-start; give fit.starts = N too"),
        ("bootstrap = 20\n[compute]\nchunk_size = 8", "compute.chunk_size: not used by a fit"),
        ("bootstrap = 20\n[compute]\nworkers = 0", "compute.workers = 0: must be an integer in [1, 4096]"),
    ],
)
def test_bad_ensemble_settings(tmp_path, capsys, fit_table, msg):
    for f in ("synthetic_30pct.csv", "synthetic_55pct.csv"):
        shutil.copy(DATA / f, tmp_path / f)
    head, tail = _BASE.split("[[experiment]]", 1)
    head = head.replace(
        'parameters = ["granular_viscosity", "friction"]\n',
        'parameters = ["granular_viscosity", "friction"]\n' + fit_table + "\n",
    )
    (tmp_path / "cal.toml").write_text(head + "[[experiment]]" + tail)
    out = tmp_path / "out"
    assert main(["fit", str(tmp_path / "cal.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert msg in err, err
    assert err.count("\n") == 1
    assert not out.exists()
