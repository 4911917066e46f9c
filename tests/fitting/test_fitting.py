"""Calibration (`fitting/`, `jaxdrum fit`): recovery of eta and mu, honest standard errors,
non-identifiability warnings, the paper's Table I target, bad-input handling, the CLI and the
notebook.

Compiles are shared: every fit of the two-experiment example (eta, mu) reuses one compiled
objective (module-scoped fixtures, data passed as float64 arrays), the one-profile
(eta, omega) fit another.
"""

import dataclasses
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitting
import jaxdrum
from jaxdrum._outputs.results import MARKER  # the output directory's marker file
from jaxdrum.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "fitting" / "data"
EXAMPLE = DATA / "example_calibration.toml"
TRUTH = {"granular_viscosity": 0.004, "friction": 0.45}  # stated in fitting/data/make_synthetic.py
TRUTH_V = np.array([TRUTH["granular_viscosity"], TRUTH["friction"]])


def unweighted(cal):
    """The same calibration with the sigma column dropped (noise level estimated from residuals)."""
    exps = tuple(dataclasses.replace(e, profile=dataclasses.replace(e.profile, sigma=None)) for e in cal.experiments)
    return dataclasses.replace(cal, experiments=exps)


@pytest.fixture(scope="module")
def example():
    return fitting.load_calibration(EXAMPLE)


@pytest.fixture(scope="module")
def clean_heights(example):
    return fitting.predict(example, TRUTH)


@pytest.fixture(scope="module")
def clean(example, clean_heights):
    return example.with_profiles(clean_heights)


@pytest.fixture(scope="module")
def clean_fit(clean):
    return fitting.fit(clean)


# --------------------------------------------------------------------------- recovery
def test_noise_free_recovery(clean_fit, clean):
    r = clean_fit
    assert r.converged, r.message
    assert r.parameters == ("granular_viscosity", "friction")
    np.testing.assert_allclose(r.value, TRUTH_V, rtol=1e-6)
    # the fitted Lambda of each experiment is Eq. [4] at the truth
    for i, e in enumerate(clean.experiments):
        x = e.inputs.replace(**TRUTH)
        assert r.Lambda[i] == pytest.approx(float(jaxdrum.Lambda(x)), rel=1e-6)
    assert r.loss < 1e-12 * r.loss_history[0]
    assert r.iterations == r.lbfgs_iterations + r.lm_iterations > 0
    assert not any("not identifiable" in w for w in r.warnings)


@pytest.mark.parametrize("eta0", [TRUTH["granular_viscosity"] / 10**0.5, TRUTH["granular_viscosity"] * 10**0.5])
@pytest.mark.parametrize("mu0", [0.1, 1.0])
def test_converges_from_spread_starting_guesses(clean, eta0, mu0):
    """Starting guesses spread over a factor 10 in eta and over 0.1-1.0 in mu."""
    r = fitting.fit(clean.with_start(eta=eta0, mu=mu0))
    assert r.converged, r.message
    np.testing.assert_allclose(r.value, TRUTH_V, rtol=1e-6)


def test_any_continuous_input_can_be_fitted(clean):
    """Fill (a bounded input, fitted as a logistic) alongside eta and mu: two profiles give four
    numbers for three parameters, so all three are recovered from noise-free data."""
    cal = dataclasses.replace(
        clean, parameters=("granular_viscosity", "friction", "fill"), start=np.array([0.01, 0.3, 0.3])
    )
    r = fitting.fit(cal)
    assert r.converged, r.message
    np.testing.assert_allclose(r.value, [*TRUTH_V, 0.35], rtol=1e-6)
    assert r.uncertainty.identifiable.all()


def test_predict_matches_forward_model(example, clean_heights):
    """The fit's compiled objective and jaxdrum's simulator give the same Eq. [2] heights."""
    inputs = [e.inputs.replace(**TRUTH) for e in example.experiments]
    ref = fitting.model_heights(inputs, [e.profile.z for e in example.experiments], example.settings)
    for a, b in zip(clean_heights, ref):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_jacobian_matches_finite_differences(example):
    """J = dr/du from reverse mode through the shooting solve, against central differences."""
    evaluate = fitting.compiled_objective(example.parameters, example.settings)
    data = jax.tree_util.tree_map(np.asarray, fitting.pack(example))
    u0 = np.array([np.log(0.006), 0.2])
    out = jax.device_get(evaluate(u0, data))
    assert np.all(out["status"] == 0)
    np.testing.assert_allclose(out["grad"], out["J"].T @ out["r"], rtol=1e-10)
    for j in range(2):
        h = np.zeros(2)
        h[j] = 1e-5
        fd = (np.asarray(evaluate(u0 + h, data)["r"]) - np.asarray(evaluate(u0 - h, data)["r"])) / 2e-5
        np.testing.assert_allclose(out["J"][:, j], fd, rtol=1e-5, atol=1e-6 * np.abs(fd).max())


def test_sigma_and_residual_variance_scaling(example, clean_heights):
    """Without sigma the covariance is scaled by the residual variance: the same data fitted with
    and without a sigma column give standard errors in the ratio sqrt(s^2) / sigma for the
    unscaled (stated-sigma) errors of the weighted fit."""
    rng = np.random.default_rng(7)
    noisy = example.with_profiles([y + rng.normal(0, 2e-4, y.shape) for y in clean_heights])
    rw = fitting.fit(noisy)
    ru = fitting.fit(unweighted(noisy))
    assert rw.converged and ru.converged
    np.testing.assert_allclose(rw.value, ru.value, rtol=1e-7)  # equal sigmas: same minimum
    s2 = ru.uncertainty.residual_variance
    assert ru.uncertainty.dof == noisy.n_points - 2
    np.testing.assert_allclose(ru.stderr, rw.stderr_unscaled * np.sqrt(s2) / 2e-4, rtol=1e-6)
    assert ru.stderr_scale == 1.0 and ru.chi2_p_value is None
    assert rw.uncertainty.residual_variance == max(1.0, 2 * rw.loss / rw.uncertainty.dof)
    assert np.sqrt(s2) == pytest.approx(2e-4, rel=0.3)  # the estimated noise level is the true one


# --------------------------------------------------------------------------- Birge scaling, goodness of fit
def with_sigma(cal, sigma: float):
    """The same calibration with every point's sigma set to ``sigma`` (m)."""
    exps = tuple(
        dataclasses.replace(e, profile=dataclasses.replace(e.profile, sigma=np.full(e.profile.n, sigma)))
        for e in cal.experiments
    )
    return dataclasses.replace(cal, experiments=exps)


@pytest.fixture(scope="module")
def noisy_02(example, clean_heights):
    """The example's profiles with 0.2 mm Gaussian noise (seed 7)."""
    rng = np.random.default_rng(7)
    return example.with_profiles([y + rng.normal(0, 2e-4, y.shape) for y in clean_heights])


@pytest.fixture(scope="module")
def optimistic_fits(noisy_02):
    """The 0.2 mm-noise data fitted with stated sigmas of 0.1 mm and 0.1 / 3 mm (both optimistic)."""
    return fitting.fit(with_sigma(noisy_02, 1e-4)), fitting.fit(with_sigma(noisy_02, 1e-4 / 3))


def test_optimistic_sigmas_do_not_shrink_the_error_bars(optimistic_fits):
    """Issue 21 item 2: the same data with every sigma divided by 3 give the same fitted values and
    the same (scaled) standard errors, the unscaled ones 3 times smaller; the scale factor is
    sqrt(chi^2 / dof) from the residuals in metres (computed here). Before, stderr was 3x smaller."""
    a, b = optimistic_fits
    assert a.converged and b.converged
    np.testing.assert_allclose(a.value, b.value, rtol=1e-7)
    np.testing.assert_allclose(b.stderr, a.stderr, rtol=1e-6)
    np.testing.assert_allclose(b.stderr_unscaled, a.stderr_unscaled / 3, rtol=1e-6)
    np.testing.assert_allclose(b.Lambda_stderr, a.Lambda_stderr, rtol=1e-6)
    for r, sigma in ((a, 1e-4), (b, 1e-4 / 3)):
        chi2 = sum(float(np.sum((res / sigma) ** 2)) for res in r.residuals)
        dof = r.calibration.n_points - 2
        assert chi2 / dof > 1.0
        assert r.stderr_scale == pytest.approx(np.sqrt(chi2 / dof), rel=1e-9)
        np.testing.assert_allclose(r.stderr, r.stderr_unscaled * np.sqrt(chi2 / dof), rtol=1e-12)
        d = r.as_dict()
        for j, f in enumerate(r.parameters):
            assert d["parameters"][f]["stderr"] == pytest.approx(float(r.stderr[j]), rel=1e-12)
            assert d["parameters"][f]["stderr_unscaled"] == pytest.approx(float(r.stderr_unscaled[j]), rel=1e-12)
        assert d["stderr_scale"] == r.stderr_scale
    assert b.stderr_scale == pytest.approx(3 * a.stderr_scale, rel=1e-6)


def test_goodness_of_fit_p_value_and_rejection_warning(noisy_02, optimistic_fits):
    """The chi^2 p-value of every weighted fit against scipy's chi^2 survival function of the chi^2
    recomputed here from the residuals (m) and sigma; the rejection warning appears for the
    optimistic sigmas (0.1 / 3 mm against 0.2 mm noise: chi^2 / dof ~ 36) and not for generous
    ones (0.25 mm: chi^2 / dof ~ 0.6), where the scaled error equals the unscaled one."""
    from scipy import stats

    from fitting.cli import summary

    generous = fitting.fit(with_sigma(noisy_02, 2.5e-4))
    bad = optimistic_fits[1]
    for r, sigma in ((generous, 2.5e-4), (bad, 1e-4 / 3)):
        chi2 = sum(float(np.sum((res / sigma) ** 2)) for res in r.residuals)
        dof = r.calibration.n_points - 2
        p = stats.chi2.sf(chi2, dof)
        assert r.chi2_p_value == pytest.approx(p, rel=1e-9, abs=1e-300)
        d = r.as_dict()
        assert d["chi2_p_value"] == r.chi2_p_value and d["chi2"] == pytest.approx(chi2, rel=1e-9)
        assert f"goodness-of-fit p = {p:.3g}" in summary(r)
    chi2_g = 2 * generous.loss
    assert chi2_g / generous.uncertainty.dof < 1.0 and generous.chi2_p_value > 0.01
    assert generous.stderr_scale == 1.0 and np.array_equal(generous.stderr, generous.stderr_unscaled)
    assert not generous.rejected and not any("rejected" in w for w in generous.warnings)
    assert "not rejected" in summary(generous) and "[unscaled" not in summary(generous)
    assert bad.rejected and bad.as_dict()["rejected"] is True
    assert any(w.startswith("the model is rejected by the data") for w in bad.warnings)
    assert "REJECTED" in summary(bad) and "[unscaled ±" in summary(bad)


def test_identifiability_threshold_uses_the_scaled_chi2(example):
    """``laplace`` sets the variance factor to c-hat = chi^2 / dof (> 1) with sigma (before: 1), and
    ``lambda_bounds`` measures Delta chi^2 in it: a flat limit 50 above the minimum in raw chi^2 is
    "not excluded" (< 9) when chi^2 / dof = 10 (50 / 10 = 5), and excluded when chi^2 / dof < 1."""
    from fitting._fit import lambda_bounds
    from fitting._least_squares import uncertainty

    rng = np.random.default_rng(0)
    n = 82
    J = rng.normal(size=(n, 2))
    u = np.array([np.log(0.004), 0.3])
    for chi2_dof, fires in ((10.0, True), (0.9, False)):
        r = rng.normal(size=n)
        r *= np.sqrt(chi2_dof * (n - 2)) / np.linalg.norm(r)
        unc = uncertainty.laplace(example.parameters, u, J, r, True, n)
        assert unc.residual_variance == pytest.approx(max(1.0, chi2_dof), rel=1e-12)
        assert unc.scale == pytest.approx(np.sqrt(max(1.0, chi2_dof)), rel=1e-12)
        loss = 0.5 * float(r @ r)

        def evaluate(v, data, r=r, loss=loss):  # chi^2 50 above the minimum wherever eta moves
            far = abs(float(v[0]) - u[0]) > 1e-9
            rr = r * np.sqrt((2 * loss + (50.0 if far else 0.0)) / (r @ r))
            return {"status": np.zeros(2, int), "r": rr}

        out = lambda_bounds.lambda_bounds(example, evaluate, None, u, loss, unc, np.array([1.0, 0.6]))
        assert bool(out["warning"]) is fires, (chi2_dof, out)


def test_multistart_thresholds_use_the_scaled_chi2(example):
    """The multi-start's unit of Delta chi^2 is c-hat = max(1, chi^2 / dof) with sigma (before: 1):
    two minima 20 apart in raw chi^2 at chi^2 / dof = 70 are "within Delta chi^2 < 3.84" (20 / 70),
    and fits whose predictions differ by 0.5 in raw chi^2 are one minimum (0.5 / 70 < 0.01)."""
    from fitting._ensemble import multistart

    dof = example.n_points - 2
    loss = 0.5 * 70.0 * dof
    assert multistart._residual_variance(example, loss) == pytest.approx(70.0, rel=1e-12)
    assert multistart._residual_variance(example, 0.5 * 0.5 * dof) == 1.0
    r0 = np.zeros(example.n_points)
    r1 = r0.copy()
    r1[0] = np.sqrt(0.5)
    lanes = {
        "ok": np.array([True, True]),
        "converged": np.array([True, True]),
        "loss": np.array([loss, loss + 0.01]),
        "r": np.stack([r0, r1]),
        "u": np.array([[np.log(0.004), 0.3], [np.log(0.0041), 0.3]]),
        "features": np.zeros((2, 2, 8)),
    }
    assert len(multistart.group_minima(lanes, example.parameters, 70.0)) == 1
    assert len(multistart.group_minima(lanes, example.parameters, 1.0)) == 2
    mins = multistart.group_minima(lanes, example.parameters, 1.0)
    mins[1].loss = loss + 10.0  # Delta chi^2 raw 20
    ens = {"lanes": {**lanes, "loss": np.array([loss, loss + 10.0])}, "minima": mins, "n": 2}
    _, warnings = multistart.starts_report(example, ens, loss)
    assert any("within Delta chi^2 < 3.84" in w for w in warnings), warnings
    _, warnings = multistart.starts_report(example, ens, 0.5 * 0.5 * dof)  # chi^2 / dof < 1: raw units
    assert not any("within Delta chi^2" in w for w in warnings), warnings


def test_bootstrap_draws_do_not_depend_on_the_sigma_scale(example, noisy_02, optimistic_fits):
    """The residual bootstrap resamples the actual residuals: the same data and fit with every
    sigma divided by 3 give the same resampled heights (m), so its intervals need no Birge factor."""
    from fitting._ensemble import bootstrap
    from fitting._least_squares.objective import compiled_objective, pack

    a = optimistic_fits[0]
    ys = []
    for sigma in (1e-4, 1e-4 / 3):
        cal = with_sigma(noisy_02, sigma)
        out = jax.device_get(compiled_objective(cal.parameters, cal.settings, cal.models)(a.u, pack(cal)))
        ys.append(np.asarray(bootstrap.bootstrap_data(cal, a.u, dict(out), 16, 3).y))
    np.testing.assert_allclose(ys[0], ys[1], rtol=0, atol=1e-12)


@pytest.mark.slow
def test_stderrs_are_honest_over_noise_realisations(example, clean_heights):
    """100 noise realisations (sigma = 0.2 mm, no sigma column: residual-variance scaling), one
    compiled objective: the truth lies within 2 standard errors in >= 90 % of them, and the mean
    standard error matches the spread of the estimates within 30 %."""
    base = unweighted(example).with_start(**TRUTH)
    values, stderrs = [], []
    for seed in range(100):
        rng = np.random.default_rng(1000 + seed)
        r = fitting.fit(base.with_profiles([y + rng.normal(0, 2e-4, y.shape) for y in clean_heights]))
        assert r.converged, r.message
        values.append(r.value)
        stderrs.append(r.stderr)
    values, stderrs = np.array(values), np.array(stderrs)
    coverage = np.mean(np.abs(values - TRUTH_V) <= 2 * stderrs, axis=0)
    ratio = stderrs.mean(axis=0) / values.std(axis=0, ddof=1)
    print(f"coverage {coverage}, mean stderr / spread {ratio}")
    assert np.all(coverage >= 0.9), coverage
    assert np.all(np.abs(ratio - 1) <= 0.3), ratio


# --------------------------------------------------------------------------- identifiability
@pytest.fixture(scope="module")
def eta_speed_single(tmp_path_factory):
    """One profile, fitting eta and omega: degenerate (only Lambda ~ 1 / (eta omega) is seen)."""
    d = tmp_path_factory.mktemp("degenerate")
    shutil.copy(DATA / "synthetic_30pct.csv", d / "p.csv")
    (d / "cal.toml").write_text(
        "[drum]\nradius = 0.15\nlength = 0.30\n[material]\ngranular_viscosity = 0.01\nfriction = 0.45\n"
        "[operation]\nfill = 0.35\ncritical_speed_fraction = 0.3\n"
        '[fit]\nparameters = ["eta", "omega"]\n[[experiment]]\nprofile = "p.csv"\n'
    )
    cal = fitting.load_calibration(d / "cal.toml")
    return cal, fitting.fit(cal)


def test_eta_and_speed_from_one_profile_are_not_identifiable(eta_speed_single):
    cal, r = eta_speed_single
    assert r.parameters == ("granular_viscosity", "speed")
    assert not r.uncertainty.identifiable.any()
    assert np.all(np.isnan(r.stderr))
    text = " ".join(r.warnings)
    assert "not identifiable" in text and "eta * omega" in text and "Lambda" in text
    # what the profile does determine: Lambda, with a finite standard error
    assert np.isfinite(r.Lambda_stderr[0]) and r.Lambda_stderr[0] > 0
    x = cal.experiments[0].inputs.replace(granular_viscosity=TRUTH["granular_viscosity"])
    assert abs(r.Lambda[0] - float(jaxdrum.Lambda(x))) < 4 * r.Lambda_stderr[0]
    d = r.as_dict()
    assert d["parameters"]["granular_viscosity"]["stderr"] is None
    assert d["parameters"]["speed"]["identifiable"] is False


def test_two_speeds_identify_eta(tmp_path):
    """The shipped two-speed example: eta and mu identified, with finite standard errors."""
    out = tmp_path / "out"
    t0 = time.perf_counter()
    rc = main(["fit", str(EXAMPLE), "--out", str(out)])
    wall = time.perf_counter() - t0
    assert rc == 0
    d = json.loads((out / "fit.json").read_text())
    print(
        f"jaxdrum fit on the shipped example: {wall:.1f} s, {d['iterations']} iterations, {d['evaluations']} evaluations"
    )
    assert d["converged"] is True
    assert not any("not identifiable" in w for w in d["warnings"])
    for name, truth in TRUTH.items():
        p = d["parameters"][name]
        assert p["stderr"] is not None and 0 < p["stderr"] < 0.1 * p["value"]
        assert abs(p["value"] - truth) < 3 * p["stderr"]
    assert len(d["Lambda"]) == 2 and all(v > 0 for v in d["Lambda"])
    assert set(d) >= {"parameters", "Lambda", "loss", "converged", "iterations", "warnings", "loss_history"}
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == ["fast.png", "fit.json", "slow.png"]
    assert d["chi2"] / d["dof"] == pytest.approx(1.0, abs=0.5)


# --------------------------------------------------------------------------- the paper's Table I
def test_paper_table1_target():
    """Which eta reproduces the paper's y_mid = -1.92 cm, y_end = 16.34 cm with mu = 0.4?"""
    t = fitting.paper_target_eta()
    assert t.converged
    print(
        f"Table I target: eta = {t.eta:.6g} Pa s (least squares), y_end alone {t.eta_y_end:.6g}, "
        f"y_mid alone {t.eta_y_mid:.6g}; (eta, mu) free: ({t.eta_free:.6g}, {t.mu_free:.4g})"
    )
    # each single-height eta reproduces its height, checked with jaxdrum's own simulator
    sim = jaxdrum.compiled_simulator(("azimuthal",), batched=True)
    base = jaxdrum.Inputs().as_arrays()
    etas = np.array([t.eta_y_end, t.eta_y_mid, t.eta_free, t.eta])
    mus = np.array([0.4, 0.4, t.mu_free, 0.4])
    batch = jax.tree_util.tree_map(lambda v: np.full(4, float(v)), base).replace(granular_viscosity=etas, friction=mus)
    az = jax.device_get(sim(batch))["azimuthal"]
    assert az["y_end"][0] == pytest.approx(0.1634, abs=1e-9)
    assert az["y_mid"][1] == pytest.approx(-0.0192, abs=1e-9)
    assert az["y_mid"][2] == pytest.approx(-0.0192, abs=1e-9) and az["y_end"][2] == pytest.approx(0.1634, abs=1e-9)
    # the least-squares eta sits between the two single-height answers and fits y_end to 0.1 mm
    assert min(t.eta_y_end, t.eta_y_mid) < t.eta < max(t.eta_y_end, t.eta_y_mid)
    assert t.y_end == pytest.approx(az["y_end"][3], abs=1e-12) and abs(t.y_end - 0.1634) < 1e-4
    # our y_end at Table I's eta = 0.006 is 16.72 cm > 16.34 cm, so a smaller eta (larger Lambda) is needed
    assert t.eta_y_end < 0.006 and t.Lambda > float(jaxdrum.Lambda(base))


# --------------------------------------------------------------------------- bad input
GOOD_CSV = (DATA / "synthetic_30pct.csv").read_text()


def _calib(tmp_path, toml: str | None = None, csv: str | None = None, csv2: str | None = None) -> Path:
    (tmp_path / "a.csv").write_text(GOOD_CSV if csv is None else csv)
    (tmp_path / "b.csv").write_text((DATA / "synthetic_55pct.csv").read_text() if csv2 is None else csv2)
    text = (
        toml
        if toml is not None
        else (
            "[drum]\nradius = 0.15\nlength = 0.30\n[material]\ngranular_viscosity = 0.01\nfriction = 0.3\n"
            '[operation]\nfill = 0.35\n[fit]\nparameters = ["granular_viscosity", "friction"]\n'
            '[[experiment]]\ncritical_speed_fraction = 0.3\nprofile = "a.csv"\n'
            '[[experiment]]\ncritical_speed_fraction = 0.55\nprofile = "b.csv"\n'
        )
    )
    (tmp_path / "cal.toml").write_text(text)
    return tmp_path / "cal.toml"


def _data_lines(text: str) -> list[str]:
    return text.splitlines()


def _with_line(n_comment_plus_header: int, row: int, new: str) -> tuple[str, int]:
    """GOOD_CSV with data row `row` (0-based) replaced; returns (text, its 1-based file line)."""
    lines = GOOD_CSV.splitlines()
    k = n_comment_plus_header + row
    lines[k] = new
    return "\n".join(lines) + "\n", k + 1


_HEAD = next(i for i, l in enumerate(GOOD_CSV.splitlines()) if l.startswith("z,")) + 1  # lines before the first row


def _expect_error(capsys, cal: Path, *fragments):
    out = cal.parent / "out"
    rc = main(["fit", str(cal), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert "Traceback" not in err
    assert err.startswith("jaxdrum fit: error: ") and err.count("\n") == 1, err
    for f in fragments:
        assert f in err, (f, err)
    assert not out.exists()
    assert not list(cal.parent.glob(".out*"))  # no temporary directory left behind
    return err


_LINE_CASES = {
    "non-numeric": ("0.0375,abc,0.0002", "column y: 'abc' is not a number"),
    "empty cell": ("0.0375,,0.0002", "column y: '(empty)' is not a number"),
    "nan": ("0.0375,nan,0.0002", "not a finite number"),
    "z outside": ("0.5,0.125,0.0002", "z = 0.5 m is outside the drum, valid range is [0, L = 0.3 m]"),
    "negative z": ("-0.01,0.125,0.0002", "outside the drum"),
    "y in cm": ("0.0375,12.5,0.0002", "y = 12.5 m is outside the drum"),
    "duplicate z": ("0.0,0.125,0.0002", "duplicate z = 0.0 m (also on line"),
    "cells": ("0.0375,0.125", "expected 3 cells (z, y, sigma), got 2"),
    "sigma": ("0.0375,0.125,0", "sigma = 0.0 m: must be > 0"),
}


@pytest.mark.parametrize("case", list(_LINE_CASES))
def test_bad_profile_rows(tmp_path, capsys, case):
    row, msg = _LINE_CASES[case]
    text, line = _with_line(_HEAD, 5, row)
    err = _expect_error(capsys, _calib(tmp_path, csv=text), msg)
    assert f"a.csv:{line}:" in err


@pytest.mark.parametrize(
    "header, msg",
    [
        ("z,height,sigma", "unknown column 'height'"),
        ("z,y,sigm", "unknown column 'sigm' (did you mean 'sigma'?)"),
        ("z,sigma", "missing column y"),
        ("y,y,sigma", "appears twice"),
    ],
)
def test_bad_profile_header(tmp_path, capsys, header, msg):
    lines = GOOD_CSV.splitlines()
    lines[_HEAD - 1] = header
    err = _expect_error(capsys, _calib(tmp_path, csv="\n".join(lines) + "\n"), msg)
    assert f"a.csv:{_HEAD}:" in err


def test_too_few_points(tmp_path, capsys):
    lines = GOOD_CSV.splitlines()[: _HEAD + 1]
    _expect_error(
        capsys, _calib(tmp_path, csv="\n".join(lines) + "\n"), "a.csv: 1 data point, fewer than the 2 fitted parameters"
    )


def test_empty_profile(tmp_path, capsys):
    _expect_error(capsys, _calib(tmp_path, csv="# nothing here\n"), "a.csv: empty profile")


def test_missing_profile_file(tmp_path, capsys):
    cal = _calib(tmp_path)
    (tmp_path / "b.csv").unlink()
    _expect_error(capsys, cal, "b.csv: profile file not found")


def test_mixed_sigma(tmp_path, capsys):
    no_sigma = "z,y\n" + "\n".join(",".join(l.split(",")[:2]) for l in GOOD_CSV.splitlines()[_HEAD:]) + "\n"
    _expect_error(capsys, _calib(tmp_path, csv=no_sigma), "sigma: given for b but not for a")


_TOML = (
    "[drum]\nradius = 0.15\nlength = 0.30\n[material]\ngranular_viscosity = 0.01\nfriction = 0.3\n"
    "[operation]\nfill = 0.35\n"
)
_FIT = '[fit]\nparameters = ["granular_viscosity", "friction"]\n'
_EXP = '[[experiment]]\ncritical_speed_fraction = 0.3\nprofile = "a.csv"\n'


@pytest.mark.parametrize(
    "toml, msg",
    [
        (
            _TOML + '[fit]\nparameters = ["granular_viscocity", "friction"]\n' + _EXP,
            "(did you mean 'granular_viscosity'?)",
        ),
        (_TOML + '[fit]\nparamters = ["eta"]\n' + _EXP, "fit.paramters: unknown key (did you mean 'parameters'?)"),
        (_TOML + '[fit]\nparameters = ["critical_speed_fraction"]\n' + _EXP, "cannot be fitted"),
        (_TOML + '[fit]\nparameters = ["eta", "granular_viscosity"]\n' + _EXP, "names the same input twice"),
        (_TOML + "[fit]\nparameters = []\n" + _EXP, "must be a non-empty list"),
        (_TOML + _EXP, "[fit]: missing"),
        (_TOML + _FIT, "[[experiment]]: missing"),
        (
            _TOML + _FIT + '[[experiment]]\nfil = 0.3\nprofile = "a.csv"\n',
            "experiment[1].fil: unknown key (did you mean 'fill'?)",
        ),
        (
            _TOML + _FIT + '[[experiment]]\nfriction = 0.4\nprofile = "a.csv"\n',
            "experiment[1].friction: friction is a fitted parameter",
        ),
        (_TOML + _FIT + "[[experiment]]\nfill = 0.35\n", "experiment[1].profile: missing"),
        (_TOML + _FIT + '[[experiment]]\nfill = 1.5\nprofile = "a.csv"\n', "experiment[1]: operation.fill = 1.5"),
        (
            _TOML + _FIT + '[[experiment]]\ncritical_speed_fraction = 1.2\nprofile = "a.csv"\n',
            "experiment[1]: operation.critical_speed_fraction = 1.2",
        ),
        (_TOML + _FIT + _EXP + _EXP, "repeats the name of experiment[1]"),
        (_TOML.replace("friction = 0.3", "friction = 0.0") + _FIT + _EXP, "must lie strictly inside (0, sqrt(3))"),
        (_TOML.replace("friction = 0.3", "friction = 1.8") + _FIT + _EXP, "material.friction = 1.8"),
        (
            _TOML + '[sweep]\n"operation.fill" = [0.3, 0.4]\n' + _FIT + _EXP,
            "[sweep]: a calibration file takes no sweep",
        ),
        (_TOML + "[fitt]\n" + _EXP, "[fitt]: unknown table"),
        (_TOML + _FIT + "[experiment\n", "invalid TOML"),
        (_TOML + '[simulate]\neffects = ["azimuthal"]\n' + _FIT + _EXP, "simulate.effects: not used by a calibration"),
        (_TOML + "[simulate]\naxial_points = 51\n" + _FIT + _EXP, "simulate.axial_points: not used by a calibration"),
        (_TOML + "[simulate]\nchunk_size = 8\n" + _FIT + _EXP, "simulate.chunk_size: not used by a calibration"),
    ],
)
def test_bad_calibration_file(tmp_path, capsys, toml, msg):
    cal = _calib(tmp_path, toml=toml)
    err = _expect_error(capsys, cal, msg)
    assert str(cal) in err


def test_missing_calibration_file(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["fit", str(tmp_path / "nope.toml"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "nope.toml: cannot read calibration file" in err and err.count("\n") == 1
    assert not out.exists()


def test_start_where_the_solve_fails(tmp_path, capsys):
    """A start where the model cannot be evaluated gives a clear error before anything is written.

    The solver now converges over the whole valid range (Lambda down to 1e-15 was checked), so
    the failing start is eta = 1e-320 Pa s: positive, hence valid, but Lambda overflows to inf."""
    toml = (
        _TOML.replace("granular_viscosity = 0.01", "granular_viscosity = 1e-320")
        + _FIT
        + _EXP
        + '[[experiment]]\ncritical_speed_fraction = 0.55\nprofile = "b.csv"\n'
    )
    _expect_error(capsys, _calib(tmp_path, toml=toml), "the surface solve fails at the starting guess for experiment a")


def test_profile_reader_format(tmp_path):
    (tmp_path / "p.csv").write_text('# a comment, with "quotes\n\n y , z \n0.1, 0.0\n0.12,0.05\n')
    p = fitting.read_profile(tmp_path / "p.csv")
    np.testing.assert_array_equal(p.z, [0.0, 0.05])
    np.testing.assert_array_equal(p.y, [0.1, 0.12])
    assert p.sigma is None and p.lines == (4, 5)


def test_nothing_written_when_writing_fails(clean_fit, tmp_path, monkeypatch):
    import fitting._outputs.figures

    def boom(result):
        raise RuntimeError("figure failed")

    monkeypatch.setattr(fitting._outputs.figures, "fit_figures", boom)
    with pytest.raises(RuntimeError):
        fitting.write_fit(clean_fit, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []


def test_jaxdrum_does_not_import_fitting():
    """jaxdrum never imports the inverse layer; `jaxdrum fit` reaches it only through the
    jaxdrum.commands entry point, which loads the light fitting.cli alone."""
    code = (
        "import sys, jaxdrum; assert not any(m.startswith('fitting') for m in sys.modules); "
        "import jaxdrum.cli; jaxdrum.cli.build_parser(); "
        "assert 'fitting.cli' in sys.modules and 'fitting._fit' not in sys.modules"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)
    for f in (ROOT / "jaxdrum").glob("*.py"):
        text = f.read_text()
        assert "import fitting" not in text and "from fitting" not in text, f


def test_shipped_data_are_labelled_synthetic():
    for f in ("synthetic_30pct.csv", "synthetic_55pct.csv"):
        assert (DATA / f).read_text().startswith("# SYNTHETIC DATA - NOT A MEASUREMENT")
    assert "SYNTHETIC" in (DATA / "README.md").read_text()
    assert "SYNTHETIC" in EXAMPLE.read_text()


# --------------------------------------------------------------------------- notebook
@pytest.mark.slow
@pytest.mark.skipif(
    os.environ.get("JAXDRUM_EXECUTE_NOTEBOOKS") != "1",
    reason="executes the notebook at reduced size (4-6 min on 2 cores); the committed notebook's printed numbers are "
    "checked against the code by test_notebook_numbers.py and its API use by test_notebooks.py; "
    "JAXDRUM_EXECUTE_NOTEBOOKS=1 runs it",
)
def test_calibration_notebook_executes():
    import nbformat
    from nbclient import NotebookClient

    nb = nbformat.read(ROOT / "notebooks" / "calibration.ipynb", as_version=4)
    env = {"JAXDRUM_NB_FAST": "1", "JAXDRUM_CACHE_DIR": os.environ.get("JAXDRUM_CACHE_DIR") or str(ROOT / ".jax-cache")}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        NotebookClient(
            nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(ROOT / "notebooks")}}
        ).execute()
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "not identifiable" in text
    assert "Error" not in text


def test_objective_flags_an_experiment_without_derivatives(example, monkeypatch):
    """An experiment whose solve converges but whose Jacobian is not finite (injected: NaN) is not
    ok for the fit (status derivative_non_finite, so the evaluation is rejected and a failing start
    is reported), instead of contributing a silent zero gradient."""
    from jaxdrum._solve import adjoint

    real = adjoint._jacobian
    monkeypatch.setattr(
        adjoint, "_jacobian", lambda d, p, settings, tier, law: real(d, p, settings, tier, law) * jnp.nan
    )
    adjoint.solver_for.cache_clear()
    try:
        st = jaxdrum.SolverSettings(fallback=False)  # the primary tier only: a short compile
        evaluate = fitting.compiled_objective.__wrapped__(example.parameters, st)
        data = jax.tree_util.tree_map(np.asarray, fitting.pack(example))
        out = jax.device_get(evaluate(np.array([np.log(0.006), 0.2]), data))
    finally:
        adjoint.solver_for.cache_clear()
    assert {jaxdrum.STATUS_NAMES[int(s)] for s in out["status"]} == {"derivative_non_finite"}
