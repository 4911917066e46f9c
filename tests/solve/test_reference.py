"""The JAX solve against the independent SciPy reference (tests/reference.py, solve_ivp + brentq,
sharing no code with jaxdrum) over the core operating range at the default settings."""

import itertools
import math

import jax
import numpy as np
import pytest
from reference import TABLE1, reference_features, reference_fill_at, reference_lambda, reference_surface

import jaxdrum

R, L = 0.238, 0.476
SPEEDS = (0.01, 0.2, 0.4, 0.6, 0.85)  # fraction of critical
FILLS = (0.1, 0.25, 0.4, 0.6, 0.8)
FRICTIONS = (0.05, 0.4, 0.9)
CASES = list(itertools.product(SPEEDS, FILLS, FRICTIONS))


@pytest.fixture(scope="module")
def grid():
    frac, fill, mu = (np.array(c, float) for c in zip(*CASES))
    base = jaxdrum.Inputs()
    n = len(CASES)
    x = jaxdrum.Inputs(**{f: np.full(n, float(getattr(base, f))) for f in jaxdrum.INPUT_FIELDS}).replace(
        speed=frac * np.sqrt(9.81 / R), fill=fill, friction=mu
    )
    out = jax.device_get(jaxdrum.compiled_simulator(effects=("azimuthal", "axial"), batched=True)(x))
    return out


def _reference_lambda(frac):
    return reference_lambda(R, frac * math.sqrt(TABLE1["g"] / R))  # Table I material, speed as given


@pytest.fixture(scope="module")
def reference():
    """The reference's features, with Lambda from the physical inputs by the reference's own Eq. [4]."""
    return [reference_features(R, L, _reference_lambda(frac), mu, fill, rtol=1e-12) for frac, fill, mu in CASES]


def test_lambda_from_the_physical_inputs(grid):
    """jaxdrum's Lambda against Eq. [4] written out in the reference (and Table I's 0.19315)."""
    np.testing.assert_allclose(grid["Lambda"], [_reference_lambda(c[0]) for c in CASES], rtol=1e-13)
    assert _reference_lambda(0.6) == pytest.approx(0.19315, rel=1e-4)


def test_reference_reproduces_table1():
    r = reference_surface(_reference_lambda(0.6), 0.4, 0.4)
    assert r["y_mid"] * R * 100 == pytest.approx(-1.908, abs=5e-4)
    assert r["y_end"] * R * 100 == pytest.approx(16.72, abs=5e-3)


@pytest.mark.parametrize("key", ["y_mid", "y_end", "x_mid", "x_end", "x_start", "y_start"])
def test_features_agree_to_1e8_R(grid, reference, key):
    ours = grid["azimuthal"][key]
    ref = np.array([r[key] for r in reference])
    err = np.abs(ours - ref) / R
    assert np.all(grid["status"] == 0)
    assert err.max() < 1e-8, f"worst {err.max():.2e} R at case {CASES[int(err.argmax())]}"


def test_V_disp_agrees_to_1e8_R(grid, reference):
    err = np.abs(grid["axial"]["V_disp"] - np.array([r["V_disp"] for r in reference])) / R
    assert err.max() < 1e-8, f"worst {err.max():.2e} R"


def test_fill_constraint_residual(grid, reference):
    """The fill residual the solver measures on its returned curve is below 1e-12; the SciPy
    reference's area of a curve shot from jaxdrum's inflection distance agrees with it."""
    fills = np.array([c[1] for c in CASES])
    az = grid["azimuthal"]
    assert np.abs(az["fill_residual"]).max() < 1e-12
    np.testing.assert_array_equal(az["fill_residual"], az["fill"] - fills)
    ref = np.array(
        [reference_fill_at(_reference_lambda(c[0]), c[2], d / R) for c, d in zip(CASES, az["inflection_distance"])]
    )
    assert np.abs(ref - fills).max() < 1e-10  # the discretisation error of the returned curve
