"""The numbers the committed notebooks print are the numbers the code gives now.

The heavy notebooks (full-size sweeps, a 114,688-sample Sobol study, loss maps) are executed once and
committed with their outputs; re-executing them in CI would cost about 15 minutes. Instead, this
test reads the key numbers out of each committed notebook's printed output and recomputes them
directly with the current code (a few compiled solves), so that an output left stale by a change of
the code fails here. The reproduction notebook, which CI does execute, is compared line by line
against its fresh execution in ``test_notebooks.py``.

Tolerances are half a unit of the printed last digit, plus, where the notebook interpolates a
160-point sweep (``xarray.interp``), the linear-interpolation error, bounded here by evaluating the
curve at the notebook's own grid points around the value.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import jax
import nbformat
import numpy as np
import pytest

import jaxdrum

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
NUM = r"([-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?)"


def _printed(name: str, marker: str) -> str:
    """The printed (stream) output of the first code cell of ``name`` whose source contains ``marker``."""
    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    for cell in nb.cells:
        if cell.cell_type == "code" and marker in cell.source:
            text = "".join(o.get("text", "") for o in cell.outputs if o.get("output_type") == "stream")
            assert text, f"{name}.ipynb: the cell with {marker!r} has no printed output (not executed?)"
            return text
    raise AssertionError(f"{name}.ipynb: no code cell contains {marker!r}")


def _find(text: str, pattern: str) -> tuple[float, ...]:
    m = re.search(pattern, text)
    assert m, f"pattern {pattern!r} not found in the notebook output:\n{text}"
    return tuple(float(g) for g in m.groups())


def _decimals(text: str) -> float:
    """Half a unit of the last printed digit of a number written as ``text``."""
    mant = text.lower().split("e")[0]
    exp = int(text.lower().split("e")[1]) if "e" in text.lower() else 0
    dec = len(mant.split(".")[1]) if "." in mant else 0
    return 0.5 * 10.0 ** (exp - dec)


@pytest.fixture(scope="module")
def sim():
    """One compiled, batched simulator (azimuthal + axial, Jacobian in eta, mu, omega) for every check:
    the options and the batch of 8 lanes of test_cli.py::test_sweep_scene's scene, so the two files
    share one program through the persistent compilation cache."""
    return jaxdrum.compiled_simulator(
        ("azimuthal", "axial"), ("eta", "mu", "omega"), jaxdrum.SolverSettings(), 101, True
    )


def _run(sim, n: int = 8, **fields):
    """Table I with ``fields`` (arrays of up to n values) changed, padded to n lanes (one compile)."""
    base = jaxdrum.Inputs()
    k = max(np.size(v) for v in fields.values())
    cols = {}
    for f in jaxdrum.INPUT_FIELDS:
        v = np.broadcast_to(np.asarray(fields.get(f, getattr(base, f)), float), (k,))
        cols[f] = np.concatenate([v, np.full(n - k, v[-1])])
    out = jax.device_get(sim(jaxdrum.Inputs(**cols)))
    assert np.all(np.asarray(out["status"])[:k] == 0)
    return jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out)


def test_sweeps_speed_curve(sim):
    """sweeps.ipynb: V_disp at 1, 40 and 85 % of critical (interpolated on a 160-point log grid)."""
    text = _printed("sweeps", "curve_speeds = np.geomspace")
    omega_c = float(jaxdrum.critical_speed(0.238))
    grid = np.geomspace(0.003, 0.97, 160)
    for pct in (1, 40, 85):
        printed = re.search(rf"{pct:3d} % of critical \(\w+\): V_disp = {NUM} cm", text)
        assert printed, text
        frac = pct / 100
        j = int(np.searchsorted(grid, frac))
        out = _run(sim, speed=np.array([frac, grid[j - 1], grid[j]]) * omega_c)
        v, lo, hi = out["axial"]["V_disp"] * 100
        interp = abs(v - (lo + (hi - lo) * (frac - grid[j - 1]) / (grid[j] - grid[j - 1])))
        assert abs(float(printed.group(1)) - v) <= _decimals(printed.group(1)) + interp + 1e-9, (
            pct,
            printed.group(1),
            v,
        )


def test_sweeps_fill_table(sim):
    """sweeps.ipynb: V_disp and y_center (cm) against fill at 60 % of critical."""
    text = _printed("sweeps", "curve_fill = np.linspace")
    fills = np.array([0.1, 0.2, 0.4, 0.8])
    grid = np.linspace(0.03, 0.97, 160)
    out = _run(sim, fill=fills)
    for i, a in enumerate(fills):
        m = re.search(rf"\n\s*{a:4.1f}\s+{NUM}\s+{NUM}", "\n" + text)
        assert m, text
        j = int(np.searchsorted(grid, a))
        nb = _run(sim, fill=np.array([grid[j - 1], grid[j]]))
        for key, group, col in (("V_disp", 1, "axial"), ("y_center", 2, "axial")):
            v = out[col][key][i] * 100
            lo, hi = nb[col][key] * 100
            interp = abs(v - (lo + (hi - lo) * (a - grid[j - 1]) / (grid[j] - grid[j - 1])))
            assert abs(float(m.group(group)) - v) <= _decimals(m.group(group)) + interp + 1e-9, (
                a,
                key,
                m.group(group),
                v,
            )


def test_sweeps_length_doubling(sim):
    """sweeps.ipynb: V_disp doubles with L (Eq. [2]: V_disp is proportional to L at fixed R)."""
    text = _printed("sweeps", "curve_len = np.linspace")
    r21, r42 = _find(text, rf"V_disp\(2R\) / V_disp\(R\) = {NUM},\s+V_disp\(4R\) / V_disp\(2R\) = {NUM}")
    v = _run(sim, length=np.array([1.0, 2.0, 4.0]) * 0.238)["axial"]["V_disp"]
    assert abs(r21 - v[1] / v[0]) <= 5e-7 and abs(r42 - v[2] / v[1]) <= 5e-7


def test_sensitivity_table1_log_jacobian(sim):
    """sensitivity.ipynb: the log-Jacobian of y_mid, y_end, V_disp in eta, omega, mu at Table I."""
    text = _printed("sensitivity", "log-Jacobian at Table I")
    block = text.split("log-Jacobian at Table I")[1]
    printed = [re.findall(NUM, row) for row in block.split("\n")[1:4]]
    assert all(len(r) == 3 for r in printed), block
    el = _run(sim, fill=np.array([0.4]))["elasticities"]
    for i, o in enumerate(("y_mid", "y_end", "V_disp")):
        for k, n in enumerate(("eta", "omega", "mu")):
            assert abs(float(printed[i][k]) - el[o][n][0]) <= _decimals(printed[i][k]) + 1e-12, (
                o,
                n,
                printed[i][k],
                el[o][n][0],
            )


def test_sensitivity_elasticity_extremes(sim):
    """sensitivity.ipynb: the extreme elasticities of V_disp to eta over the speed x fill map, at the
    grid points the notebook names."""
    text = _printed("sensitivity", "def where_max")
    lo, s_lo, f_lo, hi, s_hi, f_hi = _find(
        text,
        rf"elasticity of V_disp to eta: from {NUM} \(at {NUM} % of critical, fill {NUM}\) to {NUM} \(at {NUM} %, fill {NUM}\)",
    )
    speeds, fills = np.geomspace(0.005, 0.95, 32), np.linspace(0.08, 0.92, 25)
    i_lo, i_hi = int(np.argmin(abs(speeds * 100 - s_lo))), int(np.argmin(abs(speeds * 100 - s_hi)))
    j_lo, j_hi = int(np.argmin(abs(fills - f_lo))), int(np.argmin(abs(fills - f_hi)))
    omega_c = float(jaxdrum.critical_speed(0.238))
    out = _run(sim, speed=np.array([speeds[i_lo], speeds[i_hi]]) * omega_c, fill=np.array([fills[j_lo], fills[j_hi]]))
    e = out["elasticities"]["V_disp"]["eta"]
    assert abs(lo - e[0]) <= 5e-4 + 1e-12 and abs(hi - e[1]) <= 5e-4 + 1e-12, ((lo, hi), e)


def test_calibration_paper_target():
    """calibration.ipynb: the least-squares eta for the paper's Table I heights."""
    fitting = pytest.importorskip("fitting")
    text = _printed("calibration", "paper_target_eta()")
    (eta,) = _find(text, rf"least squares on both heights: eta = {NUM} Pa s")
    (eta_end,) = _find(text, rf"y_end = 16.34 cm alone:\s+eta = {NUM} Pa s")
    (eta_mid,) = _find(text, rf"y_mid = -1.92 cm alone:\s+eta = {NUM} Pa s")
    t = fitting.paper_target_eta()
    for printed, value in ((eta, t.eta), (eta_end, t.eta_y_end), (eta_mid, t.eta_y_mid)):
        assert abs(printed - value) <= 5e-5 * abs(value), (printed, value)


def test_a_stale_number_fails(sim, monkeypatch):
    """The checks above can fail: the Table I log-Jacobian with one printed digit changed is rejected."""
    text = _printed("sensitivity", "log-Jacobian at Table I")
    first = re.findall(NUM, text.split("log-Jacobian at Table I")[1].split("\n")[1])[0]
    changed = f"{float(first) + 2e-6:.6f}"
    monkeypatch.setattr(
        sys.modules[__name__], "_printed", lambda name, marker: text.replace(first, changed, 1), raising=True
    )
    with pytest.raises(AssertionError):
        test_sensitivity_table1_log_jacobian(sim)


@pytest.fixture(scope="module")
def dem10_fit():
    """The cross-section fit at 10 % of critical of dem_validation.ipynb, from the committed DEM surface."""
    fitting = pytest.importorskip("fitting")
    import json
    import tomllib

    dem = Path(fitting.__file__).resolve().parent / "data" / "dem"
    scene = tomllib.loads((dem / "fill35_crit10.toml").read_text())
    surf = json.loads((dem / "fill35_crit10" / "surface.json").read_text())
    prov = json.loads((dem / "fill35_crit10" / "provenance.json").read_text())
    cal = fitting.parse_calibration(
        {
            "drum": scene["drum"],
            "material": {**scene["material"], "granular_viscosity": 0.01, "friction": 0.5},
            "fit": {"parameters": ["granular_viscosity", "friction"]},
            "experiment": [
                {
                    "name": "fill35_crit10",
                    "critical_speed_fraction": scene["operation"]["critical_speed_fraction"],
                    "fill": surf["fill"]["value"],
                    "solids_fraction": prov["bed_solids_fraction"]["value"],  # rho_b of the DEM bed
                    "azimuthal_profile": "fill35_crit10/azimuthal_profile.csv",
                }
            ],
        },
        base_dir=dem,
    )
    return fitting.fit(cal)


def test_dem_validation_fit_at_10_percent(dem10_fit):
    """dem_validation.ipynb: eta, mu, Lambda and the RMS residual of the cross-section fit at 10 % of
    critical (the DEM case the model describes), refitted from the committed DEM surface."""
    text = _printed("dem_validation", "fits[name] = fitting.fit(calibration([name]))")
    eta, mu = _find(text, rf"fill35_crit10: eta = {NUM} \+- {NUM} Pa s, mu = {NUM}")[0::2]
    lam, rms_d = _find(text, rf"fill35_crit10\s+Lambda = {NUM} \+- {NUM}\s+RMS residual {NUM} mm = {NUM} d")[0::3]
    f = dem10_fit
    out = f.as_dict()["experiments"][0]
    for printed, value in ((eta, f["eta"]), (mu, f["mu"]), (lam, f.Lambda[0])):  # printed to 4 significant digits
        assert abs(printed - value) <= 5e-4 * abs(value), (printed, value)
    rms = out["rms_residual_by_profile"]["azimuthal"]["particle_diameters"]
    assert abs(rms_d - rms) <= 5e-4 + 1e-12, (rms_d, rms)  # printed to 3 decimals


def test_dem_validation_errors_are_scaled(dem10_fit):
    """dem_validation.ipynb (issue 21 item 2): every single-case fit prints its standard errors scaled by
    max(1, sqrt(chi2/dof)) with the unscaled ones, the scale and the goodness-of-fit p beside them. The
    10 % fit is refitted here; for every case the printed p is recomputed from the printed chi2 and dof
    (scipy's chi2 survival function, independent of the fitting code), the printed scale from the
    printed chi2/dof, and the printed errors from the unscaled ones times the scale. At least one case
    (fill 0.35 at 30 and 60 %) has chi2/dof > 1, so unscaled errors printed as the errors fail here.
    (Fails on an output printed before the Birge scaling: re-execute the notebook,
    ``notebooks/build_dem_validation.py``.)"""
    from scipy import stats

    text = _printed("dem_validation", "fits[name] = fitting.fit(calibration([name]))")
    f = dem10_fit
    _, eta_se, _, mu_se, _, p = _find(
        text,
        rf"fill35_crit10: eta = {NUM} \+- {NUM} Pa s, mu = {NUM} \+- {NUM}, chi2/dof = {NUM}, goodness-of-fit p = {NUM}",
    )
    block = text.split("fill35_crit10: eta")[1]
    scale, eta_u, mu_u = _find(
        block,
        rf"standard errors scaled by sqrt\(chi2/dof\) = {NUM}; unscaled \(stated sigmas\): eta \+- {NUM} Pa s, mu \+- {NUM}",
    )
    out = f.as_dict()
    assert abs(f.stderr_scale - max(1.0, np.sqrt(out["chi2"] / out["dof"]))) <= 1e-12 * f.stderr_scale
    assert abs(f.chi2_p_value - stats.chi2.sf(out["chi2"], out["dof"])) <= 1e-9 + 1e-6 * f.chi2_p_value
    for printed, value in (
        (eta_se, f.stderr_of("eta")),
        (mu_se, f.stderr_of("mu")),
        (scale, f.stderr_scale),
        (eta_u, f.stderr_unscaled[0]),
        (mu_u, f.stderr_unscaled[1]),
        (p, f.chi2_p_value),
    ):  # printed to 3-4 significant digits
        assert abs(printed - value) <= 5e-3 * abs(value) + 1e-300, (printed, value)
    scaled_cases = 0
    for name in ("fill35_crit10", "fill35_crit30", "fill35_crit60", "fill20_crit30"):
        part = text.split(f"{name}: eta")[1]
        eta_se, ratio, p = _find(
            part, rf"^ = {NUM} \+- {NUM} Pa s, mu = \S+ \+- [^,]+, chi2/dof = {NUM}, goodness-of-fit p = {NUM}"
        )[1:]
        scale, eta_u = _find(
            part, rf"scaled by sqrt\(chi2/dof\) = {NUM}; unscaled \(stated sigmas\): eta \+- {NUM} Pa s"
        )
        chi2, dof = _find(part, rf"chi\^2 = {NUM} for {NUM} degrees of freedom")
        assert abs(ratio - chi2 / dof) <= 5e-3 * ratio, (name, ratio, chi2 / dof)
        h = 5e-4 * chi2  # chi2 printed to 4 significant digits, p to 4
        lo, hi = stats.chi2.sf(chi2 + h, dof), stats.chi2.sf(chi2 - h, dof)
        assert lo * (1 - 5e-3) <= p <= hi * (1 + 5e-3), (name, p, lo, hi)
        assert abs(scale - max(1.0, np.sqrt(chi2 / dof))) <= 5e-3 * scale, (name, scale, chi2 / dof)
        assert abs(eta_se - eta_u * scale) <= 5e-3 * eta_se, (name, eta_se, eta_u, scale)
        scaled_cases += scale > 1.0
    assert scaled_cases >= 1


def _models_batch():
    """The batch of models.ipynb (same cases, same order, same size N = 80), built here independently."""
    base = jaxdrum.Inputs()
    R0, L0 = float(base.radius), float(base.length)
    omega_c = float(jaxdrum.critical_speed(R0))
    speeds = np.unique(np.round(np.r_[np.geomspace(0.01, 0.95, 27), 0.4, 0.6, 0.85], 6))
    lengths = np.round(np.linspace(0.5, 4.0, 15), 6)
    fills = np.round(np.linspace(0.05, 0.95, 19), 6)
    z = np.linspace(0.0, L0 / 2, 11)
    t_m, t_w, xi = (
        np.arctan(float(base.friction)),
        np.radians(float(base.wall_repose_angle)),
        float(base.wall_decay_length),
    )
    theta = t_m + (t_w - t_m) * np.cosh((z - L0 / 2) / xi) / np.cosh(L0 / (2 * xi))
    blocks = [
        {},
        {"speed": speeds * omega_c},
        {"length": lengths * R0},
        {"fill": fills},
        {"friction": np.tan(theta), "wall_repose_angle": np.degrees(theta)},
    ]
    cols = {f: [] for f in jaxdrum.INPUT_FIELDS}
    for b in blocks:
        k = max([np.size(v) for v in b.values()] + [1])
        for f in jaxdrum.INPUT_FIELDS:
            cols[f].append(np.broadcast_to(np.asarray(b.get(f, getattr(base, f)), float), (k,)))
    n = sum(len(c) for c in cols["fill"])
    x = jaxdrum.Inputs(**{f: np.concatenate(c + [np.full(80 - n, float(getattr(base, f)))]) for f, c in cols.items()})
    return x, n, speeds, lengths, fills, omega_c


def test_models_notebook_rajchenbach_and_chord():
    """models.ipynb: the rajchenbach / parabola pair's printed Table I row, V_disp against speed (with the
    refused, overturning lanes), length and fill, recomputed with one compiled program of the notebook's
    batch shape; the overturn speed against its closed form; and the chord rows against an independent
    closed-form solve of the segment area (no jaxdrum involved)."""
    from scipy.optimize import brentq

    x, n_cases, speeds, lengths, fills, omega_c = _models_batch()
    (n_printed,) = _find(_printed("models", "padded to N = "), rf"batch: {NUM} cases padded to N = 80")
    assert n_printed == n_cases
    models = jaxdrum.Models(jaxdrum.Rajchenbach(), jaxdrum.Parabola())
    sim = jaxdrum.compiled_simulator(("azimuthal", "axial"), (), jaxdrum.SolverSettings(), 101, True, models)
    out = jax.tree_util.tree_map(np.asarray, jax.device_get(sim(x)))
    az, V, yc = out["azimuthal"], out["axial"]["V_disp"], out["axial"]["y_center"]
    sp = slice(1, 1 + len(speeds))  # the blocks: Table I, speeds, lengths, fills, end-wall sections
    ln = slice(sp.stop, sp.stop + len(lengths))
    fl = slice(ln.stop, ln.stop + len(fills))

    def close(printed: str, value: float, what):
        assert abs(float(printed) - value) <= _decimals(printed) + 1e-12, (what, printed, value)

    # Table I row
    text = _printed("models", "paper (Zik + Eq. [2])")
    row = re.search(r"rajchenbach / parabola" + rf"\s+{NUM}" * 7 + r"\s+ok", text)
    assert row, text
    values = (
        out["Lambda"][0],
        *(az[k][0] * 100 for k in ("x_mid", "y_mid", "y_end", "y_start")),
        V[0] * 100,
        yc[0] * 100,
    )
    for g, v in zip(row.groups(), values):
        close(g, v, "Table I")
    # speed: V_disp at 1, 40, 60, 85 % and the refused lane at 95 %
    text = _printed("models", "omega_max = 2 * C")
    (pct,) = _find(text, rf"= {NUM} % of critical")
    C, nexp, mu = 0.15, 0.5, 0.4
    omega_max = 2 * C * (np.pi / 2 - np.arctan(mu)) ** nexp / 0.238**2  # Lambda_R = (pi/2 - atan mu)^(-n)
    assert abs(pct - 100 * omega_max / omega_c) <= 5e-3, (pct, omega_max / omega_c)
    row = re.search(r"\nrajchenbach / parabola" + rf"\s+{NUM}" * 4 + r"\s+refused", text)
    assert row, text
    for f, g in zip((0.01, 0.4, 0.6, 0.85), row.groups()):
        close(g, V[sp][np.isclose(speeds, f)][0] * 100, f"speed {f}")
    refused = speeds * omega_c >= omega_max
    assert np.all(np.isnan(V[sp][refused]))
    assert {jaxdrum.STATUS_NAMES[int(s)] for s in out["status"][sp][refused]} == {"invalid_input"}
    assert np.all(out["status"][sp][~refused] == 0) and refused.sum() == 1  # only 95 % of critical
    # length: V_disp at L = R, 2R, 4R and the ratios (exactly 2 for Eq. [2])
    text = _printed("models", "PAPER_L = (1.0, 2.0, 4.0)")
    row = re.search(r"rajchenbach / parabola" + rf"\s+{NUM}" * 5, text)
    v = np.array([V[ln][np.isclose(lengths, m)][0] for m in (1.0, 2.0, 4.0)]) * 100
    for g, value in zip(row.groups(), (*v, v[1] / v[0], v[2] / v[1])):
        close(g, value, "length")
    # fill: V_disp and y_center at 0.1, 0.2, 0.4, 0.8
    text = _printed("models", "PAPER_F = (0.1, 0.2, 0.4, 0.8)")
    for label, arr in (("V_disp (cm) against fill", V), ("y_center (cm) against fill", yc)):
        block = text.split(label)[1]
        row = re.search(r"rajchenbach / parabola" + rf"\s+{NUM}" * 4, block)
        for f, g in zip((0.1, 0.2, 0.4, 0.8), row.groups()):
            close(g, arr[fl][np.isclose(fills, f)][0] * 100, f"{label} {f}")
    # chord: the segment below a chord at distance d from the axis has area (arccos(-d) + d sqrt(1-d^2)) R^2
    text = _printed("models", "paper (Zik + Eq. [2])")
    R, L, alpha = 0.238, 0.476, 0.4
    d = brentq(lambda d: (np.arccos(-d) + d * np.sqrt(1 - d * d)) / np.pi - alpha, -1 + 1e-12, 1 - 1e-12, xtol=1e-15)
    th, h = np.arctan(mu), np.sqrt(1 - d * d)
    y_mid, y_end = d * np.cos(th) * R, (d * np.cos(th) + h * np.sin(th)) * R
    row = re.search(r"chord / parabola\s+inf" + rf"\s+{NUM}" * 6 + r"\s+ok", text)
    assert row, text
    ref = (
        -d * np.sin(th) * R,
        y_mid,
        y_end,
        (d * np.cos(th) - h * np.sin(th)) * R,
        (y_end - y_mid) * L / (8 * np.pi * R),
        y_mid + R,
    )
    for g, value in zip(row.groups(), ref):
        close(g, value * 100, "chord")


def test_readme_dem_table_matches_the_notebook():
    """The "What the DEM says" table of docs/dem.md (once the README's): every row's eta, its error, mu, Lambda, RMS residual, chi2/dof,
    goodness-of-fit p and the two V_disp columns equal the numbers dem_validation.ipynb prints (to the
    page's rounding), so a row left stale by a re-execution fails here; the notebook's own
    numbers are checked against the code above (the 10 % fit) and for their scaling and p."""
    readme = (NOTEBOOKS.parent / "docs" / "dem.md").read_text()
    fits = _printed("dem_validation", "fits[name] = fitting.fit(calibration([name]))")
    axial = _printed("dem_validation", "V_disp Eq.[2] (mm)")
    rows = {
        "fill35_crit10": "fill 0.35, 10 %",
        "fill35_crit30": "fill 0.35, 30 %",
        "fill35_crit60": "fill 0.35, 60 %",
        "fill20_crit30": "fill 0.20, 30 %",
    }
    for name, label in rows.items():
        m = re.search(rf"^\| {re.escape(label)} \|(.*)\|$", readme, re.M)
        assert m, f"docs/dem.md: no DEM table row {label!r}"
        cells = [c.strip() for c in m.group(1).split("|")]
        nums = [re.findall(NUM, c) for c in cells]
        part = fits.split(f"{name}: eta")[1]
        eta, eta_se, mu, ratio, p = _find(
            part, rf"^ = {NUM} \+- {NUM} Pa s, mu = {NUM} \+- [^,]+, chi2/dof = {NUM}, goodness-of-fit p = {NUM}"
        )
        lam, rms = _find(part, rf"{name}\s+Lambda = {NUM} .*?= {NUM} d")
        v_model, v_dem, v_se = _find(axial, rf"{name}\s+{NUM}\s+{NUM} \+- {NUM}")
        pairs = [(nums[0][0], eta), (nums[0][1], eta_se), (nums[2][0], lam), (nums[3][0], rms)]
        pairs += [(nums[4][0], ratio), (nums[6][0], v_model), (nums[7][0], v_dem), (nums[7][1], v_se)]
        if "ran to 0" in cells[1]:
            assert mu < 1e-6, (label, mu)
        else:
            pairs.append((nums[1][0], mu))
        for text, value in pairs:
            assert abs(float(text) - value) <= _decimals(text) + 1e-12, (label, text, value)
        p_text = nums[5][0]  # p to 2 significant digits, or "1"
        assert abs(float(p_text) - p) <= max(_decimals(p_text), 0.05 * p), (label, p_text, p)


def test_flowing_layer_notebook_dem_layer_thickness():
    """flowing_layer.ipynb (issue 19): the DEM's flowing-layer thickness at the middle of the fill 0.35,
    60 % of critical cross-section, recomputed by ``jaxdrum.extract_flowing_layer`` from the committed
    dump and the extracted surface's measured (not continued) points; printed to 2 decimals (in d)."""
    if not (NOTEBOOKS / "flowing_layer.ipynb").exists():
        pytest.skip("flowing_layer.ipynb not committed")
    text = _printed("flowing_layer", "CPU time of this notebook")
    printed = _find(text, rf"layer fill35_crit60 \(separate fit\): h at mid DEM {NUM} d")[0]
    case = NOTEBOOKS.parent / "fitting" / "data" / "dem" / "cascading" / "fill35_crit60"
    rows = [ln for ln in (case / "azimuthal_profile.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    cols = rows[0].split(",")
    table = np.array([[float(c) for c in r.split(",")] for r in rows[1:]])
    keep = table[:, cols.index("continued")] == 0
    scene = jaxdrum.load_scene(case / "scene.toml")
    p = jaxdrum.extract_flowing_layer(
        case / "dump.drum.gz", scene, (table[keep, cols.index("x")], table[keep, cols.index("y")])
    )
    d = float(scene.values["material.particle_diameter"])
    value = p.h[int(np.nanargmin(np.abs(p.xi)))] / d
    assert abs(printed - value) <= 0.005 + 1e-9, (printed, value)


def test_flowing_layer_notebook_layer_fit_h_chi2():
    """flowing_layer.ipynb section 5 (issue 19): the layer part of the 30 % cross-section + layer fit,
    chi^2 / n of h, recomputed from the printed parameters (6 significant figures) with
    ``jaxdrum.layer_profile`` and the committed layer_profile.csv, the model's h interpolated with NumPy
    along the chord joining its surface's ends (not the fitting package's objective)."""
    if not (NOTEBOOKS / "flowing_layer.ipynb").exists():
        pytest.skip("flowing_layer.ipynb not committed")
    text = _printed("flowing_layer", "CPU time of this notebook")
    if "cross-section + layer fill35_crit30:" not in text:
        pytest.skip("flowing_layer.ipynb predates the cross-section + layer fits")
    chi, mu_w, printed = _find(
        text, rf"cross-section \+ layer fill35_crit30: chi = {NUM}, mu_w = {NUM};.*?layer h chi2/n {NUM}"
    )
    import json
    import tomllib

    case = NOTEBOOKS.parent / "fitting" / "data" / "dem" / "cascading" / "fill35_crit30"
    sc = tomllib.loads((case / "scene.toml").read_text())
    fill = json.loads((case / "surface.json").read_text())["fill"]["value"]
    phi = json.loads((case / "provenance.json").read_text())["bed_solids_fraction"]["value"]
    scene = jaxdrum.parse_scene(
        {
            "drum": sc["drum"],
            "material": {**sc["material"], "friction": 0.0, "solids_fraction": phi},
            "operation": {"critical_speed_fraction": sc["operation"]["critical_speed_fraction"], "fill": fill},
            "model": {
                "azimuthal": "flowing_layer",
                "flowing_layer": {"rheology_coefficient": chi, "end_wall_friction": mu_w},
            },
        }
    )
    x = jax.tree_util.tree_map(lambda v: v[0], scene.inputs())
    # tier 1's scheme (Tsit5, 72 fixed steps) as the primary, no fallback: this drum's lanes are all
    # solved there with the defaults (benchmarks/results/model_cost.md), and the adaptive tier is most
    # of the compile; status 0 says the error estimate met 1e-8 R without it
    settings = jaxdrum.SolverSettings(n_steps=72, fallback=None)
    lp = jax.jit(lambda x: {k: v for k, v in jaxdrum.layer_profile(x, settings).items() if k != "surface"})(x)
    assert int(lp["status"]) == 0
    P = np.c_[np.asarray(lp["x"]), np.asarray(lp["y"])]
    c = P[-1] - P[0]
    xi_m = (P - 0.5 * (P[0] + P[-1])) @ (c / np.hypot(*c))
    rows = [ln for ln in (case / "layer_profile.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    cols = rows[0].split(",")
    t = np.array([[float(v) for v in r.split(",")] for r in rows[1:]])
    xi, h, s = (t[:, cols.index(k)] for k in ("xi", "h", "sigma_h"))
    ok = np.isfinite(h) & np.isfinite(s)
    value = float(np.mean(((np.interp(xi[ok], xi_m, np.asarray(lp["h"])) - h[ok]) / s[ok]) ** 2))
    assert abs(printed - value) <= 0.01 * value + _decimals(str(printed)), (printed, value)


def test_axial_validation_notebook_base_case_v_disp():
    """axial_validation.ipynb (issue 20): the base long drum's DEM V_disp (mm) and its error, the
    Chou & Lee parabola y = y_c + alpha/2 (z - L/2)^2 fitted here by weighted least squares (SciPy's
    curve_fit, written separately from fitting/data/dem/long_analysis.py) to the committed
    axial_profile.csv, V = alpha L^2 / 8, the error scaled by sqrt(chi^2/dof) where it exceeds 1."""
    import json

    from scipy.optimize import curve_fit

    if not (NOTEBOOKS / "axial_validation.ipynb").exists():
        pytest.skip("axial_validation.ipynb not committed")
    case = NOTEBOOKS.parent / "fitting" / "data" / "dem" / "long" / "case000"
    if not (case / "axial_profile.csv").exists():
        pytest.skip("the campaign's base case is not committed")
    text = _printed("axial_validation", "V_eq2 (mm)")
    v, sv = _find(text, rf"case000\s+base\s+{NUM} \+- {NUM}")
    rows = [ln for ln in (case / "axial_profile.csv").read_text().splitlines() if ln and not ln.startswith("#")]
    cols = rows[0].split(",")
    t = np.array([[float(c) for c in r.split(",")] for r in rows[1:]])
    z, y, s = t[:, cols.index("z")], t[:, cols.index("y")], t[:, cols.index("sigma")]
    L = json.loads((case / "provenance.json").read_text())["drum"]["length_m"]
    p, cov = curve_fit(lambda z, yc, a: yc + 0.5 * a * (z - L / 2) ** 2, z, y, sigma=s, absolute_sigma=True)
    chi2 = float(np.sum(((y - p[0] - 0.5 * p[1] * (z - L / 2) ** 2) / s) ** 2))
    k = max(1.0, math.sqrt(chi2 / (len(z) - 2)))
    value, err = p[1] * L**2 / 8 * 1e3, math.sqrt(cov[1, 1]) * k * L**2 / 8 * 1e3
    assert abs(v - value) <= 0.0005 + 1e-9 and abs(sv - err) <= 0.0005 + 1e-9, ((v, sv), (value, err))
