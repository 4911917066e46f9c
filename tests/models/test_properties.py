"""Property-based tests (hypothesis) of the forward model: the point-mirror symmetry
alpha <-> 1 - alpha, scale invariance in R at fixed Lambda, and monotone trends (y_end rises with
the speed and with mu).

Every example is one call of ONE compiled vmapped simulator with a fixed batch of five lanes
(base, mirrored fill, scaled drum, faster drum, higher friction), built from physical inputs, so
that no example recompiles. The domain is where the stress suite (test_stress.py) finds the
default solver converged and accurate: Lambda 0.02..1e4, fill 0.01..0.99, mu 0..1.7, R 1 mm..10 m
(at Lambda 0.01, mu 0 and fill 0.25 it does not converge: found here, now a case of the stress grid).
"""

from __future__ import annotations

import math

import jax
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxdrum
from jaxdrum import INPUT_FIELDS, Inputs, SolverSettings

G = 9.81
TABLE1 = Inputs()
LANES = ("base", "mirror", "scaled", "faster", "rougher")
PROPERTY_SETTINGS = settings(
    max_examples=25, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow]
)


def _lambda_coefficient(R):
    """Lambda * f * eta for Table I material in a drum of radius R at fraction f of critical (Eq. [4])."""
    rho_b = float(TABLE1.particle_density) * float(TABLE1.solids_fraction)
    P0 = (
        rho_b
        * G
        * float(TABLE1.layer_depth)
        * float(TABLE1.particle_diameter)
        * math.cos(math.radians(float(TABLE1.repose_angle)))
    )
    return 2 * P0**3 / (3 * math.sqrt(G / R) * rho_b**2 * G**2 * R**2)


log_uniform = lambda lo, hi: st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0**e)  # noqa: E731


@st.composite
def drums(draw):
    """Five lanes of physical inputs: (values per field, the draw)."""
    lam = draw(log_uniform(2e-2, 1e4))
    R = draw(log_uniform(1e-3, 10.0))
    aspect = draw(log_uniform(0.1, 20.0))
    f = draw(log_uniform(1e-3, 0.9))
    fill = draw(st.floats(0.01, 0.99))
    mu = draw(st.floats(0.0, 1.6))
    k = draw(log_uniform(0.01, 100.0))  # drum scale factor
    faster = min(f * draw(st.floats(1.05, 2.0)), 0.99)
    rougher = min(mu + draw(st.floats(0.01, 0.3)), 1.7)
    eta = _lambda_coefficient(R) / (f * lam)
    # Lambda ~ 1 / (eta omega R^2) with omega = f sqrt(g / R): eta k^-1.5 keeps it at R -> k R
    lanes = {
        "base": dict(radius=R, fill=fill, friction=mu, frac=f, eta=eta),
        "mirror": dict(radius=R, fill=1.0 - fill, friction=mu, frac=f, eta=eta),
        "scaled": dict(radius=k * R, fill=fill, friction=mu, frac=f, eta=eta * k**-1.5),
        "faster": dict(radius=R, fill=fill, friction=mu, frac=faster, eta=eta),
        "rougher": dict(radius=R, fill=fill, friction=rougher, frac=f, eta=eta),
    }
    fields = {fname: np.full(len(LANES), float(getattr(TABLE1, fname))) for fname in INPUT_FIELDS}
    for j, name in enumerate(LANES):
        lane = lanes[name]
        fields["radius"][j] = lane["radius"]
        fields["length"][j] = aspect * lane["radius"]
        fields["fill"][j] = lane["fill"]
        fields["friction"][j] = lane["friction"]
        fields["granular_viscosity"][j] = lane["eta"]
        fields["speed"][j] = lane["frac"] * math.sqrt(G / lane["radius"])
    return Inputs(**fields), dict(Lambda=lam, R=R, k=k, fill=fill, mu=mu)


@pytest.fixture(scope="module")
def simulate():
    fn = jaxdrum.compiled_simulator(jaxdrum.EFFECTS, (), SolverSettings(), 101, True)

    def run(x):
        out = jax.device_get(fn(x))
        assert np.all(out["status"] == 0), f"status {out['status']} for Lambda {out['Lambda']}"
        return out

    return run


def _lane(out, name):
    j = LANES.index(name)
    az = out["azimuthal"]
    return {k: float(v[j]) for k, v in az.items()} | {
        "V_disp": float(out["axial"]["V_disp"][j]),
        "alpha_z": float(out["chou_lee"]["alpha_z"][j]),
        "Lambda": float(out["Lambda"][j]),
    }


@PROPERTY_SETTINGS
@given(drums())
def test_point_mirror_symmetry(simulate, drum):
    """Eq. [3] is symmetric under (x, y) -> (-x, -y): fill 1 - alpha is the point mirror of alpha,
    with toe and shoulder exchanged."""
    x, d = drum
    out = simulate(x)
    a, b = _lane(out, "base"), _lane(out, "mirror")
    tol = 1e-10 * d["R"]
    assert b["y_mid"] == pytest.approx(-a["y_mid"], abs=tol)
    assert b["x_mid"] == pytest.approx(-a["x_mid"], abs=tol)
    assert b["y_end"] == pytest.approx(-a["y_start"], abs=tol)
    assert b["x_end"] == pytest.approx(-a["x_start"], abs=tol)
    assert b["y_start"] == pytest.approx(-a["y_end"], abs=tol)
    assert b["x_start"] == pytest.approx(-a["x_end"], abs=tol)
    assert b["fill"] == pytest.approx(1.0 - a["fill"], abs=1e-12)
    assert abs(a["fill_residual"]) < 1e-12 and abs(b["fill_residual"]) < 1e-12  # of the returned curves


@PROPERTY_SETTINGS
@given(drums())
def test_scale_invariance_in_radius(simulate, drum):
    """At fixed Lambda, fill and mu (and L/R), lengths scale with R and alpha_z with 1/R."""
    x, d = drum
    out = simulate(x)
    a, s = _lane(out, "base"), _lane(out, "scaled")
    k = d["k"]
    assert s["Lambda"] == pytest.approx(a["Lambda"], rel=1e-13)
    for key in ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start", "V_disp"):
        assert s[key] / (k * d["R"]) == pytest.approx(a[key] / d["R"], abs=1e-10), key
    assert s["alpha_z"] * k * d["R"] == pytest.approx(a["alpha_z"] * d["R"], rel=1e-9, abs=1e-12)
    assert s["fill"] == pytest.approx(a["fill"], abs=1e-12)


def _shoulder_angle(lane):
    return math.atan2(lane["y_end"], lane["x_end"])


# "y_end rises with speed and with mu" holds while the shoulder is right of the drum's top
# (x_end > 0). Past the top the shoulder keeps moving counter-clockwise and y_end falls: e.g.
# Lambda 1 -> 0.5 at mu 1.5, fill 0.875 gives y_end 0.99142 -> 0.98810 R with x_end -0.131 ->
# -0.154 R, in the SciPy reference too. The angular position of the shoulder rises throughout.
@PROPERTY_SETTINGS
@given(drums())
def test_shoulder_rises_with_speed(simulate, drum):
    """A faster drum (smaller Lambda) lifts the shoulder (paper, Figure 4)."""
    x, d = drum
    out = simulate(x)
    a, f = _lane(out, "base"), _lane(out, "faster")
    assert f["Lambda"] < a["Lambda"]
    assert _shoulder_angle(f) >= _shoulder_angle(a) - 1e-12
    if d["Lambda"] <= 100:  # above, the change is within the solve's noise
        assert _shoulder_angle(f) > _shoulder_angle(a)
    if a["x_end"] > 0 and f["x_end"] > 0:
        assert f["y_end"] >= a["y_end"] - 1e-12 * d["R"]


@PROPERTY_SETTINGS
@given(drums())
def test_shoulder_rises_with_friction(simulate, drum):
    """More friction (a steeper repose slope mu) lifts the shoulder."""
    x, d = drum
    out = simulate(x)
    a, r = _lane(out, "base"), _lane(out, "rougher")
    assert _shoulder_angle(r) > _shoulder_angle(a)
    if a["x_end"] > 0 and r["x_end"] > 0:
        assert r["y_end"] > a["y_end"]
