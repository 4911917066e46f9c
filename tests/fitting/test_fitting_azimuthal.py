"""Calibration against cross-sections (azimuthal profiles): the signed distance to the model's
curve against an independent SciPy computation, its gradient through the shooting solve against
finite differences, recovery of eta and mu from synthetic cross-sections within their standard
errors, a joint axial + cross-section fit, the "Lambda only bounded" warning on a nearly flat
surface, and bad files through the CLI (one line, exit status 2, nothing written).

Compiles: one objective for the two-cross-section calibrations (the shipped example, its
noise-free twin, the flat-surface case and the gradient check all have the same shapes), one for
the joint fit, one short curve program per solver tier for the distance check.
"""

import dataclasses
import json
import math
from pathlib import Path

import jax
import numpy as np
import pytest
from reference import reference_surface, slope_root
from scipy import integrate, optimize

import fitting
import jaxdrum
from fitting._ensemble import bootstrap
from fitting._least_squares import objective
from jaxdrum.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "fitting" / "data"
EXAMPLE = DATA / "example_azimuthal_calibration.toml"
TRUTH = np.array([0.004, 0.45])  # stated in fitting/data/make_synthetic.py
NOISE = 2e-4


# --------------------------------------------------------------------------- distance function
def _reference_branches(Lam, mu, alpha):
    """The surface from the independent SciPy reference: d from ``reference_surface``, then both
    branches integrated in arc length from the inflection point to the shell (DOP853), dense."""
    d = reference_surface(Lam, mu, alpha, rtol=1e-11)["d"]

    def theta(x, y):
        return math.atan(slope_root((1.0 - x * x - y * y) / Lam, mu))

    def rhs(sign):
        return lambda s, q: [sign * math.cos(theta(*q)), sign * math.sin(theta(*q))]

    def shell(s, q):
        return q[0] ** 2 + q[1] ** 2 - 1.0

    shell.terminal = True
    th0 = math.atan(slope_root((1.0 - d * d) / Lam, mu))  # at the inflection point, r = |d|
    p0 = [-d * math.sin(th0), d * math.cos(th0)]
    sols = []
    for sign in (1.0, -1.0):
        sols.append(
            integrate.solve_ivp(
                rhs(sign), (0.0, 4.0), p0, method="DOP853", rtol=1e-11, atol=1e-12, events=shell, dense_output=True
            )
        )
    return d, sols


def _reference_distance(p, sols):
    """Signed distance of p from the reference curve: scipy minimisation over the arc length of
    each branch, sign from the tangent (positive on the left of toe -> shoulder)."""
    best = None
    for sign, sol in zip((1.0, -1.0), sols):
        s_end = sol.t_events[0][0]
        grid = np.linspace(0.0, s_end, 400)
        q = sol.sol(grid)
        k = int(np.argmin((q[0] - p[0]) ** 2 + (q[1] - p[1]) ** 2))
        lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
        res = optimize.minimize_scalar(
            lambda s: float(np.sum((sol.sol(s) - p) ** 2)), bounds=(lo, hi), method="bounded", options={"xatol": 1e-13}
        )
        if best is None or res.fun < best[0]:
            s = res.x
            tangent = sign * (sol.sol(s + 1e-6) - sol.sol(s - 1e-6))  # toe -> shoulder direction
            gap = p - sol.sol(s)
            cross = tangent[0] * gap[1] - tangent[1] * gap[0]
            best = (res.fun, math.copysign(math.sqrt(res.fun), cross))
    return best[1]


@pytest.mark.parametrize("Lam, mu, alpha", [(0.3, 0.5, 0.35), (2.0, 0.4, 0.55)])
def test_distance_matches_independent_scipy_curve(Lam, mu, alpha):
    """jaxdrum.curve_distance to differentiable_curve (257 samples) against scipy minimisation of
    the distance to the independently integrated reference curve, to 2e-5 R."""
    d_ref, sols = _reference_branches(Lam, mu, alpha)
    surf = jaxdrum.solve_surface(Lam, mu, alpha)
    assert float(surf.inflection_distance) == pytest.approx(d_ref, abs=1e-7)
    curve = jaxdrum.differentiable_curve(surf.inflection_distance, Lam, mu, surf.fallback, 257)
    rng = np.random.default_rng(1)
    # points near the reference curve (both sides, up to 0.05 R), and a few far from it
    ref_pts = np.concatenate(
        [
            sols[1].sol(np.linspace(0.02, sols[1].t_events[0][0] - 0.02, 6)),
            sols[0].sol(np.linspace(0.02, sols[0].t_events[0][0] - 0.02, 6)),
        ],
        axis=1,
    ).T
    pts = ref_pts + rng.uniform(-0.05, 0.05, ref_pts.shape)
    pts = np.concatenate([pts, [[0.0, 0.0], [-0.5, 0.6], [0.4, -0.7]]])
    got = np.asarray(jaxdrum.curve_distance(pts, curve))
    want = np.array([_reference_distance(p, sols) for p in pts])
    np.testing.assert_allclose(got, want, rtol=0, atol=2e-5)
    assert np.sign(got[-2]) > 0 and np.sign(got[-1]) < 0  # above-left positive, below-right (in the bed) negative


def test_differentiable_curve_rejects_even_sample_counts():
    with pytest.raises(ValueError, match="odd"):
        jaxdrum.differentiable_curve(0.1, 1.0, 0.4, 0, 256)


# --------------------------------------------------------------------------- fits
@pytest.fixture(scope="module")
def example():
    return fitting.load_calibration(EXAMPLE)


@pytest.fixture(scope="module")
def truth_curves(example):
    return fitting.model_cross_sections(
        [e.inputs.replace(granular_viscosity=TRUTH[0], friction=TRUTH[1]) for e in example.experiments]
    )


@pytest.fixture(scope="module")
def example_fit(example):
    return fitting.fit(example)


def test_recovers_eta_and_mu_from_synthetic_cross_sections(example_fit):
    """The shipped SYNTHETIC cross-sections (noise 0.2 mm, fixed seeds): eta and mu within two
    standard errors of the truth, chi^2 consistent with the stated sigma."""
    r = example_fit
    assert r.converged, r.message
    assert np.all(np.isfinite(r.stderr))
    z = (r.value - TRUTH) / r.stderr
    assert np.all(np.abs(z) < 2.0), (r.value, r.stderr)
    assert r.stderr[0] / r.value[0] < 0.1  # eta is measured, not merely bounded
    dof = r.uncertainty.dof
    assert abs(2 * r.loss - dof) < 4 * math.sqrt(2 * dof)
    assert not any("only bounded" in w for w in r.warnings)
    rms = np.sqrt(np.mean(np.concatenate(r.azimuthal_residuals) ** 2))
    assert rms == pytest.approx(NOISE, rel=0.3)


def test_noise_free_cross_sections_recover_the_truth(example, truth_curves, example_fit):
    """Points exactly on the model curve (dense sampling): the fit lands on the truth, to far
    below the standard errors of the noisy fit (what is left is the 257-point polyline's error)."""
    pts = [fitting.sample_cross_section(c, 40, 0.0, 0) for c in truth_curves]
    r = fitting.fit(example.with_azimuthal(pts))
    assert r.converged
    assert np.all(np.abs(r.value - TRUTH) < 0.02 * example_fit.stderr), (r.value - TRUTH, example_fit.stderr)


def test_loss_gradient_matches_finite_differences(example):
    """grad (reverse mode through the shooting solve, d's IFT derivatives and the curve's
    custom_jvp) and J against central differences of the compiled objective."""
    evaluate = fitting.compiled_objective(example.parameters, example.settings)
    data = jax.tree_util.tree_map(np.asarray, fitting.pack(example))
    u0 = np.array([np.log(0.006), 0.2])
    out = jax.device_get(evaluate(u0, data))
    assert np.all(out["status"] == 0)
    np.testing.assert_allclose(out["grad"], out["J"].T @ out["r"], rtol=1e-9)
    h = 1e-5
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        rp, rm = (np.asarray(evaluate(u0 + s * e, data)["r"]) for s in (1, -1))
        fd_loss = (0.5 * rp @ rp - 0.5 * rm @ rm) / (2 * h)
        assert out["grad"][j] == pytest.approx(fd_loss, rel=1e-5)
        np.testing.assert_allclose(
            out["J"][:, j], (rp - rm) / (2 * h), rtol=1e-4, atol=1e-5 * np.abs(out["J"][:, j]).max()
        )


def test_nearly_flat_surface_says_lambda_is_only_bounded(example):
    """At a tiny eta (Lambda ~ 1e4) the surface is the straight chord to far below the noise:
    the fit must say Lambda is only bounded and report no error bar for eta."""
    eta_true = 4e-7
    inputs = [e.inputs.replace(granular_viscosity=eta_true, friction=0.45) for e in example.experiments]
    pts = [fitting.sample_cross_section(c, 40, NOISE, s) for c, s in zip(fitting.model_cross_sections(inputs), (3, 4))]
    cal = example.with_azimuthal(pts).with_start(granular_viscosity=4e-6)
    r = fitting.fit(cal)
    w = [x for x in r.warnings if "only bounded" in x]
    assert w, r.warnings
    assert "Lambda" in w[0] and "slow_xs" in w[0] and "flat limit" in w[0]
    assert math.isnan(r.stderr_of("eta")) and np.all(np.isnan(r.Lambda_stderr))
    assert math.isfinite(r.stderr_of("mu")) and abs(r["mu"] - 0.45) < 5 * r.stderr_of("mu")
    d = r.as_dict()
    assert d["parameters"]["granular_viscosity"]["stderr"] is None
    assert d["lambda_only_bounded"]["parameter"] == "granular_viscosity"
    from fitting.cli import summary

    text = summary(r)
    assert "only bounded by the data" in text and "±" not in text.splitlines()[0]  # eta: no error bar


def test_bootstrap_moves_cross_section_points_along_the_normal(example, example_fit):
    """A resampled cross-section point lies on the normal of the fitted surface through its
    measured point, at a signed distance that is one of its profile's leverage-modified, centred
    residuals (times its sigma; Davison & Hinkley 1997, Algorithm 6.1). The leverages here are
    computed independently, from a QR factorisation of the Jacobian."""
    cal, u = example, example_fit.u
    data0 = fitting.pack(cal)
    out = fitting.compiled_objective(cal.parameters, cal.settings, cal.models)(u, data0)
    out = {k: np.asarray(v) for k, v in out.items()}
    data = bootstrap.bootstrap_data(cal, u, out, 3, seed=4)
    prog = bootstrap._curves_program(cal.parameters, cal.settings, cal.models)
    curves = np.asarray(prog(out["features"], u, data0))
    E, N = data0.y.shape
    M = data0.az_xy.shape[1]
    m = objective.mask(cal)
    q, _ = np.linalg.qr(out["J"][m])
    h = np.zeros(m.size)
    h[m] = np.sum(q * q, axis=1)
    r_az = out["r"][E * N :].reshape(E, M)
    h_az = h[E * N :].reshape(E, M)
    for i, e in enumerate(cal.experiments):
        n = e.azimuthal.n
        R = float(e.inputs.radius)
        sw = data0.az_sqrt_w[i, :n]
        before = np.asarray(jaxdrum.curve_distance(data0.az_xy[i, :n], curves[i]))
        np.testing.assert_allclose(before * sw, r_az[i, :n], atol=1e-9)
        pool = r_az[i, :n] / np.sqrt(1.0 - h_az[i, :n])
        pool = pool - pool.mean()
        for b in range(3):
            after = np.asarray(jaxdrum.curve_distance(data.az_xy[b, i, :n], curves[i]))
            moved = data.az_xy[b, i, :n] - data0.az_xy[i, :n]
            # moved along the normal: the distance changed by the length of the move
            np.testing.assert_allclose(np.abs(after - before), np.linalg.norm(moved, axis=1), atol=1e-9 * R)
            gap = np.min(np.abs(after[:, None] * sw[:, None] - pool[None, :]), axis=1)
            assert np.max(gap) < 1e-6, np.max(gap)  # in units of sigma


@pytest.fixture(scope="module")
def joint(example):
    """Axial profile and cross-section of the slow experiment, cross-section only of the fast."""
    base = fitting.load_calibration(DATA / "example_calibration.toml")
    exps = (dataclasses.replace(example.experiments[0], profile=base.experiments[0].profile), example.experiments[1])
    return dataclasses.replace(example, experiments=exps)


def test_joint_axial_and_cross_section_fit(joint, example_fit, tmp_path):
    r = fitting.fit(joint)
    assert r.converged
    z = (r.value - TRUTH) / r.stderr
    assert np.all(np.abs(z) < 2.5), (r.value, r.stderr)
    # the axial profile adds information: smaller standard errors than the cross-sections alone
    assert np.all(r.stderr < example_fit.stderr)
    assert r.residuals[1] is None and r.residuals[0].shape == (41,)
    assert r.azimuthal_residuals[0].shape == (40,)
    out = fitting.write_fit(r, tmp_path / "out")
    d = json.loads((tmp_path / "out" / "fit.json").read_text())
    e0, e1 = d["experiments"]
    assert set(e0["rms_residual_by_profile"]) == {"axial", "azimuthal"} and set(e1["rms_residual_by_profile"]) == {
        "azimuthal"
    }
    rms = e0["rms_residual_by_profile"]["azimuthal"]
    assert rms["particle_diameters"] == pytest.approx(rms["m"] / 0.003)  # Table I particle diameter
    assert d["n_points"] == 41 + 80
    assert {p.name for p in out} == {"fit.json", "slow_xs.png", "fast_xs.png"}


# --------------------------------------------------------------------------- bad files (CLI)
GOOD_XS = (DATA / "synthetic_xs_30pct.csv").read_text()
_HEAD = next(i for i, l in enumerate(GOOD_XS.splitlines()) if l.startswith("x,")) + 1


def _calib(tmp_path, xs: str) -> Path:
    (tmp_path / "a.csv").write_text(xs)
    (tmp_path / "cal.toml").write_text(
        "[drum]\nradius = 0.15\nlength = 0.30\n[material]\ngranular_viscosity = 0.01\nfriction = 0.3\n"
        '[operation]\nfill = 0.35\n[fit]\nparameters = ["granular_viscosity", "friction"]\n'
        '[[experiment]]\ncritical_speed_fraction = 0.3\nazimuthal_profile = "a.csv"\n'
    )
    return tmp_path / "cal.toml"


def _replace_row(row: int, new: str) -> tuple[str, int]:
    lines = GOOD_XS.splitlines()
    lines[_HEAD + row] = new
    return "\n".join(lines) + "\n", _HEAD + row + 1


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
    return err


@pytest.mark.parametrize(
    "row, msg",
    [
        ("0.2,0.1,0.0002", "is outside the drum: its distance from the axis"),
        ("0.01,abc,0.0002", "column y: 'abc' is not a number"),
        ("0.01,0.02", "expected 3 cells (x, y, sigma), got 2"),
        ("0.01,0.02,-1", "sigma = -1.0 m: must be > 0"),
    ],
)
def test_bad_cross_section_rows(tmp_path, capsys, row, msg):
    text, line = _replace_row(3, row)
    err = _expect_error(capsys, _calib(tmp_path, text), msg)
    assert f"a.csv:{line}:" in err


def test_cross_section_without_x_column(tmp_path, capsys):
    text = GOOD_XS.replace("x,y,sigma", "z,y,sigma")
    err = _expect_error(capsys, _calib(tmp_path, text), "unknown column 'z'", "x, y and optionally sigma")
    assert f"a.csv:{_HEAD}:" in err
    no_x = (
        "\n".join(l if l.startswith("#") else l.split(",", 1)[1] for l in GOOD_XS.splitlines()) + "\n"
    )  # header y,sigma
    _expect_error(capsys, _calib(tmp_path, no_x), "missing column x;")


def test_cross_section_too_short_or_too_few_points(tmp_path, capsys):
    lines = GOOD_XS.splitlines()
    _expect_error(
        capsys,
        _calib(tmp_path, "\n".join(lines[: _HEAD + 1]) + "\n"),
        "a.csv: 1 data point, fewer than the 2 fitted parameters",
    )
    _expect_error(capsys, _calib(tmp_path, "\n".join(lines[: _HEAD + 3]) + "\n"), "less than R / 2")


def test_experiment_without_any_profile(tmp_path, capsys):
    cal = _calib(tmp_path, GOOD_XS)
    cal.write_text(cal.read_text().replace('azimuthal_profile = "a.csv"', 'name = "nothing"'))
    _expect_error(capsys, cal, "experiment[1].profile: missing", "azimuthal_profile")


def test_shipped_cross_sections_are_labelled_synthetic():
    for f in ("synthetic_xs_30pct.csv", "synthetic_xs_55pct.csv"):
        assert (DATA / f).read_text().startswith("# SYNTHETIC DATA - NOT A MEASUREMENT")
    assert "SYNTHETIC" in EXAMPLE.read_text()


def test_parameter_at_its_bound_is_reported_as_such():
    """A fit that runs mu to 0 (as DEM cross-sections steeper than any Zik surface do) says the
    parameter ran to its bound, not that the data do not depend on it, and gives no error bar."""
    from fitting._least_squares.uncertainty import laplace

    rng = np.random.default_rng(0)
    J = np.stack([rng.normal(size=40), np.zeros(40)], axis=1)  # d r / d u: mu's column has vanished
    r = rng.normal(size=40)
    unc = laplace(("granular_viscosity", "friction"), np.array([np.log(0.03), -38.0]), J, r, True, 40)
    assert list(unc.identifiable) == [True, False]
    assert np.isfinite(unc.stderr[0]) and np.isnan(unc.stderr[1])
    assert any("friction ran to its lower bound 0" in w for w in unc.warnings), unc.warnings
    assert not any("do not depend on it" in w for w in unc.warnings)
    inside = laplace(("granular_viscosity", "friction"), np.array([np.log(0.03), -3.0]), J, r, True, 40)
    assert any("friction is not identifiable" in w for w in inside.warnings)
