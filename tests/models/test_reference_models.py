"""The issue-11 SciPy references (tests/reference.py: generic flux laws, Rajchenbach, the chord, the
end-wall axial law) checked against each other and against the Zik reference: limits, symmetries,
orders of convergence and two parametrisations. No jaxdrum call, no JAX compile: about 12 s of CPU."""

import itertools
import math

import numpy as np
import pytest
from reference import (
    _chord_distance,
    chord_distance,
    chord_fill,
    end_wall_angle,
    rajchenbach_flux,
    rajchenbach_slope,
    rajchenbach_valid,
    reference_centreline_height,
    reference_chord,
    reference_end_wall,
    reference_flux_surface,
    reference_lambda,
    reference_rajchenbach_surface,
    reference_surface,
    slope_root,
    zik_flux,
    zik_slope,
)

R, L = 0.238, 0.476
KEYS = ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start", "d")
MUS = (0.05, 0.4, 0.9)


def _diff(a, b):
    return max(abs(a[k] - b[k]) for k in KEYS)


def _zik_lambda(frac):
    return reference_lambda(R, frac * math.sqrt(9.81 / R))  # Table I material


# ---------------------------------------------------------------- the generic flux-law routine


@pytest.mark.parametrize("frac", [0.01, 0.4, 0.85])
def test_generic_routine_with_zik_law_reproduces_zik_reference(frac):
    """Two independent integrations of Eq. [3] (the generic arc-length one with Zik's F, the Zik
    reference's Cartesian/polar one with Cardano's root) agree to 1e-10 R over the core range."""
    lam = _zik_lambda(frac)
    worst = 0.0
    for fill, mu in itertools.product((0.1, 0.4, 0.8), MUS):
        a = reference_surface(lam, mu, fill)
        b = reference_flux_surface(zik_flux, zik_slope, lam, mu, fill)
        worst = max(worst, _diff(a, b))
        assert abs(b["fill"] - fill) < 1e-12
    assert worst < 1e-10, worst


def test_generic_routine_rejects_a_slope_that_does_not_invert_the_flux():
    with pytest.raises(ValueError, match="inverse"):
        reference_flux_surface(zik_flux, lambda c, mu: mu + c, 1.0, 0.4, 0.4)


# ---------------------------------------------------------------- Rajchenbach

RAJ_CASES = [(lam, n) for lam, n in ((1.0, 0.5), (1.5, 0.5), (5.0, 0.5), (2.0, 1.0), (20.0, 1.0), (3.0, 0.7))]


def test_rajchenbach_law_and_inverse():
    for mu, n, c in itertools.product(MUS, (0.5, 0.7, 1.0), (0.0, 0.1, 0.5)):
        s = rajchenbach_slope(c, mu, n)
        assert rajchenbach_flux(s, mu, n) == pytest.approx(c, abs=1e-14)
    assert rajchenbach_flux(0.4, 0.4) == 0.0  # F(mu) = 0: the surface meets the shell at slope mu


def test_rajchenbach_validity_is_refused():
    """(1/Lambda)^(1/n) >= pi/2 - atan(mu): the tangent would pass 90 degrees; the reference refuses."""
    assert rajchenbach_valid(1.0, 0.4, 0.5) and not rajchenbach_valid(0.9, 0.4, 0.5)
    with pytest.raises(ValueError, match="overturns"):
        reference_rajchenbach_surface(0.9, 0.4, 0.4)


@pytest.mark.parametrize("lam,n", RAJ_CASES)
def test_rajchenbach_mirror_symmetry_and_fill(lam, n):
    """fill 1 - alpha is the point mirror (x, Y) -> (-x, -Y) of fill alpha; the measured fill of
    the returned curve meets the target."""
    for mu, a in itertools.product(MUS, (0.1, 0.3)):
        if not rajchenbach_valid(lam, mu, n):
            continue
        p = reference_rajchenbach_surface(lam, mu, a, n=n)
        q = reference_rajchenbach_surface(lam, mu, 1.0 - a, n=n)
        assert abs(p["fill"] - a) < 1e-12 and abs(q["fill"] - (1.0 - a)) < 1e-12
        e = max(
            abs(p["x_mid"] + q["x_mid"]),
            abs(p["y_mid"] + q["y_mid"]),
            abs(p["d"] + q["d"]),
            abs(p["x_end"] + q["x_start"]),
            abs(p["y_end"] + q["y_start"]),
            abs(p["x_start"] + q["x_end"]),
            abs(p["y_start"] + q["y_end"]),
        )
        assert e < 1e-12, (mu, a, e)


@pytest.mark.parametrize("lam,n", RAJ_CASES)
def test_rajchenbach_accuracy_two_tolerances_and_two_parametrisations(lam, n):
    """The solve at rtol 1e-12 against rtol 1e-13 (self-convergence), and the arc-length branches'
    ends against Y(x) integrated in x from the inflection point (a second parametrisation): 1e-10."""
    for mu, a in itertools.product(MUS, (0.1, 0.4, 0.8)):
        if not rajchenbach_valid(lam, mu, n):
            continue
        p = reference_rajchenbach_surface(lam, mu, a, n=n)
        q = reference_rajchenbach_surface(lam, mu, a, n=n, rtol=1e-13)
        assert _diff(p, q) < 1e-10
        slope = lambda c, mu=mu: rajchenbach_slope(c, mu, n)  # noqa: E731
        for x, y in ((p["x_end"], p["y_end"]), (p["x_start"], p["y_start"])):
            assert abs(reference_centreline_height(slope, lam, p["d"], x_target=x) - y) < 1e-10
        assert (p["x_end"] ** 2 + p["y_end"] ** 2 - 1.0) == pytest.approx(0.0, abs=1e-14)


def test_zik_and_rajchenbach_n1_agree_to_second_order():
    """Near theta_c, Zik's F = (1 + mu^2)^2 (theta - theta_c) + O(theta - theta_c)^2, so Zik at
    Lambda and Rajchenbach (n = 1) at Lambda (1 + mu^2)^2 differ by O(1/Lambda^2) while each
    differs from the chord by O(1/Lambda): the difference falls 100-fold per decade of Lambda."""
    for mu in MUS:
        e = []
        for lam in (100.0, 1000.0):
            z = reference_surface(lam, mu, 0.3)
            r = reference_rajchenbach_surface(lam * (1.0 + mu * mu) ** 2, mu, 0.3, n=1.0)
            e.append(_diff(z, r))
        assert 80.0 < e[0] / e[1] < 120.0, (mu, e)


# ---------------------------------------------------------------- the chord and the limit to it


def test_chord_closed_form():
    for a in (0.05, 0.3, 0.5, 0.7, 0.95):
        d = chord_distance(a)
        assert chord_fill(d) == pytest.approx(a, abs=1e-15)
        assert d == pytest.approx(_chord_distance(a), abs=1e-14)  # the Zik reference's own helper
        for mu in MUS:
            c, m = reference_chord(mu, a), reference_chord(mu, 1.0 - a)
            for k in ("end", "start"):
                assert c[f"x_{k}"] ** 2 + c[f"y_{k}"] ** 2 == pytest.approx(1.0, abs=1e-15)
            assert (c["y_end"] - c["y_start"]) / (c["x_end"] - c["x_start"]) == pytest.approx(mu, rel=1e-13)
            assert c["x_end"] == pytest.approx(-m["x_start"], abs=1e-15)  # mirror
    assert chord_fill(0.0) == 0.5 and reference_chord(0.4, 0.5)["y_mid"] == 0.0


@pytest.mark.parametrize("mu", MUS)
def test_large_lambda_limit_is_the_chord(mu):
    """Zik (generic routine) and Rajchenbach n = 1 tend to the chord as 1/Lambda, Rajchenbach n = 1/2
    as 1/Lambda^2 ((theta - theta_c) = c^2): the distance falls 10 (100) times per decade."""
    chord = reference_chord(mu, 0.3)
    laws = {
        "zik": (lambda lam: reference_flux_surface(zik_flux, zik_slope, lam, mu, 0.3), 10.0),
        "raj1": (lambda lam: reference_rajchenbach_surface(lam, mu, 0.3, n=1.0), 10.0),
        "raj05": (lambda lam: reference_rajchenbach_surface(lam, mu, 0.3, n=0.5), 100.0),
    }
    for name, (solve, ratio) in laws.items():
        e1, e2 = (_diff(solve(lam), chord) for lam in (1e3, 1e4))
        assert 0.8 * ratio < e1 / e2 < 1.2 * ratio, (name, e1, e2)
        assert e2 < 1e-4


# ---------------------------------------------------------------- the end-wall axial law


def test_end_wall_angle():
    tm, tw = math.atan(0.4), math.radians(30.0)
    for xi in (0.01, 0.05, 0.3):
        assert end_wall_angle(0.0, tm, tw, xi, L) == pytest.approx(tw, abs=1e-15)
        assert end_wall_angle(L, tm, tw, xi, L) == pytest.approx(tw, abs=1e-15)
        for z in (0.1, 0.2, 0.238):  # the overflow-free form against cosh
            direct = tm + (tw - tm) * math.cosh((z - L / 2) / xi) / math.cosh(L / (2 * xi))
            assert end_wall_angle(z, tm, tw, xi, L) == pytest.approx(direct, abs=1e-15)
    assert end_wall_angle(L / 2, tm, tw, 1e-4, L) == tm  # no overflow; the midsection at theta_m
    assert end_wall_angle(0.1, tm, tw, 1e6, L) == pytest.approx(tw, abs=1e-10)  # xi -> inf: theta_w


def test_end_wall_reference():
    """Symmetric about L/2; flat (V_disp = 0) when theta_w = theta_m; the Zik sections' centre-line
    heights tend to the chord's closed form R (d / cos theta(z) + 1) as 1/Lambda; the centre-line
    integration (Y in x) lands on the Zik reference's shoulder when run to the shoulder's x."""
    z = np.linspace(0.0, L, 7)
    r = reference_end_wall(0.19315, 0.4, 0.4, 30.0, 0.05, L, R, z)
    np.testing.assert_allclose(r["y"], r["y"][::-1], atol=1e-13)
    assert r["V_disp"] == pytest.approx(
        r["y"][0] - reference_end_wall(0.19315, 0.4, 0.4, 30.0, 0.05, L, R, [L / 2])["y"][0], abs=1e-15
    )
    flat = reference_end_wall(0.19315, 0.4, 0.4, math.degrees(math.atan(0.4)), 0.05, L, R, z)
    assert np.ptp(flat["y"]) < 1e-15 and flat["V_disp"] == 0.0
    e = []
    for lam in (1e3, 1e4):
        c = reference_end_wall(lam, 0.4, 0.3, 30.0, 0.05, L, R, z, model="chord")
        np.testing.assert_allclose(c["y"], R * (chord_distance(0.3) / np.cos(c["theta"]) + 1.0), atol=1e-15)
        e.append(np.abs(reference_end_wall(lam, 0.4, 0.3, 30.0, 0.05, L, R, z)["y"] - c["y"]).max())
    assert 8.0 < e[0] / e[1] < 12.0, e
    for mu, a, lam in itertools.product(MUS, (0.1, 0.8), (0.136, 11.6)):
        s = reference_surface(lam, mu, a)
        y = reference_centreline_height(lambda c, mu=mu: slope_root(c, mu), lam, s["d"], x_target=s["x_end"])
        assert abs(y - s["y_end"]) < 1e-10
