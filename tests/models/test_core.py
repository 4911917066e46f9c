"""Core forward model: the paper's numbers, derivatives, symmetries, effects gating, retracing."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdrum
from jaxdrum._trace import TRACE_COUNTS as _TRACE_COUNTS

R_TABLE1 = 0.238


#: forward-mode sensitivities of the Table I run (jacfwd inside ``simulate``): checked against finite
#: differences (eta, mu, omega) and against reverse mode (all six)
SENS_FIELDS = ("eta", "mu", "omega", "fill", "radius", "length")


@pytest.fixture(scope="module")
def table1_result(table1):
    fn = jaxdrum.compiled_simulator(sensitivities=SENS_FIELDS, batched=False)
    return jax.device_get(fn(table1))


def test_lambda_table1(table1):
    # Eq. [4] with the bulk density rho_b = phi rho = 1450 kg/m^3
    P0 = 1450.0 * 9.81 * 1.3 * 0.003 * np.cos(np.deg2rad(40.0))
    omega = 0.6 * np.sqrt(9.81 / 0.238)
    expected = 2 * P0**3 / (3 * 0.006 * omega * 1450.0**2 * 9.81**2 * 0.238**2)
    assert float(jaxdrum.Lambda(table1)) == pytest.approx(expected, rel=1e-14)
    assert float(jaxdrum.Lambda(table1)) == pytest.approx(0.1932, abs=1e-4)
    assert float(jaxdrum.froude(table1)) == pytest.approx(0.36, rel=1e-12)


def test_table1_numbers(table1_result):
    """Paper: y_mid = -1.92 cm, y_end = 16.34 cm; with the bulk density in Eq. [4] we get
    -1.908 and 16.72 cm (paper-reading note, section 4: within the paper's own numerics)."""
    az = table1_result["azimuthal"]
    assert az["y_mid"] * 100 == pytest.approx(-1.908, abs=5e-4)
    assert az["y_end"] * 100 == pytest.approx(16.72, abs=5e-3)
    assert abs(az["y_mid"] * 100 - -1.92) < 0.02  # paper's value, 0.6 % off
    assert abs(az["y_end"] * 100 - 16.34) / 16.34 < 0.025  # paper's value, 2.3 % off
    assert (
        abs(az["fill_residual"]) < 1e-12 and az["fill_residual"] == az["fill"] - 0.4
    )  # measured on the returned curve
    assert table1_result["status"] == 0
    # V_disp = (y_end - y_mid) L / (8 pi R), A = 2 pi R L
    L = 2 * R_TABLE1
    assert table1_result["axial"]["V_disp"] == pytest.approx(
        (az["y_end"] - az["y_mid"]) * L / (8 * np.pi * R_TABLE1), rel=1e-13
    )


def test_chou_lee_fit_is_exact_parabola(table1_result):
    """Eq. [2] is itself a parabola in z, so the least-squares Eq. [1] fit recovers it exactly."""
    az, cl = table1_result["azimuthal"], table1_result["chou_lee"]
    A = 2 * np.pi * R_TABLE1 * 2 * R_TABLE1
    assert cl["y_c"] == pytest.approx(az["y_mid"] + R_TABLE1, rel=1e-12)
    assert cl["alpha_z"] == pytest.approx(2 * (az["y_end"] - az["y_mid"]) / A, rel=1e-10)


def test_chou_lee_fit_noisy_profile():
    rng = np.random.default_rng(1)
    z = np.linspace(0, 0.5, 41)
    y = 0.2 + 0.5 * 0.7 * (z - 0.25) ** 2 + rng.normal(0, 1e-4, z.size)
    y_c, a_z = jaxdrum.fit_chou_lee(jnp.asarray(z), jnp.asarray(y), 0.5)
    coef = np.polynomial.polynomial.polyfit((z - 0.25) ** 2 / 2, y, 1)
    assert float(y_c) == pytest.approx(coef[0], rel=1e-12)
    assert float(a_z) == pytest.approx(coef[1], rel=1e-10)


def _fd(f, x0, rel=1e-6):
    h = rel * x0
    return (f(x0 + h) - f(x0 - h)) / (2 * h)


@pytest.mark.parametrize("name, field", [("eta", "granular_viscosity"), ("mu", "friction"), ("omega", "speed")])
def test_sensitivities_match_finite_differences(table1, table1_result, name, field):
    fwd = jaxdrum.compiled_simulator(effects=("azimuthal", "axial"), batched=False)

    def vdisp(v):
        return float(fwd(table1.replace(**{field: jnp.asarray(v)}))["axial"]["V_disp"])

    fd = _fd(vdisp, float(getattr(table1, field)))
    ad = table1_result["sensitivities"]["V_disp"][name]
    assert ad == pytest.approx(fd, rel=1e-6)


def test_reverse_mode_equals_forward_mode(table1, table1_result):
    """jax.grad of V_disp through ``simulate`` against the jax.jacfwd of the Table I fixture (the
    sensitivities ``simulate`` traces by forward mode)."""

    def vdisp(x):
        return jaxdrum.simulate(x, effects=("azimuthal", "axial"))["axial"]["V_disp"]

    g = jax.jit(jax.grad(vdisp))(table1)
    jf = table1_result["sensitivities"]["V_disp"]
    for name, f in zip(SENS_FIELDS, ("granular_viscosity", "friction", "speed", "fill", "radius", "length")):
        assert float(getattr(g, f)) == pytest.approx(float(jf[name]), rel=1e-9, abs=1e-15), f
    # eta and omega enter only through Lambda ~ 1 / (eta omega): equal elasticities
    e_eta = float(g.granular_viscosity) * float(table1.granular_viscosity)
    e_om = float(g.speed) * float(table1.speed)
    assert e_eta == pytest.approx(e_om, rel=1e-10)


# vmap of grad against a loop of single grads: test_solver_internals.py::test_jacfwd_equals_grad_and_vmap_matches_single


def test_fill_symmetry_point_mirror():
    """(x, y) -> (-x, -y) maps the surface for fill alpha onto the one for 1 - alpha."""
    f = jax.jit(jax.vmap(jaxdrum.solve_surface))
    lam = jnp.array([0.1, 0.5, 3.0])
    mu = jnp.array([0.3, 0.6, 0.8])
    a = jnp.array([0.15, 0.3, 0.45])
    s1, s2 = f(lam, mu, a), f(lam, mu, 1 - a)
    np.testing.assert_allclose(s2.y_mid, -s1.y_mid, atol=1e-12)
    np.testing.assert_allclose(s2.x_mid, -s1.x_mid, atol=1e-12)
    np.testing.assert_allclose(s2.y_end, -s1.y_start, atol=1e-12)
    np.testing.assert_allclose(s2.x_start, -s1.x_end, atol=1e-12)


def test_scale_invariance_in_radius(table1):
    """At fixed Lambda, mu and fill every length scales with R."""
    fn = jaxdrum.compiled_simulator(effects=("azimuthal", "axial"), batched=False)
    base = fn(table1)
    k = 7.5
    # same fraction of critical speed (omega / sqrt(k)); Lambda ~ 1 / (eta omega R^2) held fixed by eta / k^1.5
    big = table1.replace(
        radius=table1.radius * k,
        length=table1.length * k,
        speed=table1.speed / k**0.5,
        granular_viscosity=table1.granular_viscosity / k**1.5,
    )
    out = fn(big)
    assert float(out["Lambda"]) == pytest.approx(float(base["Lambda"]), rel=1e-13)
    for key in ("y_mid", "y_end", "x_start"):
        assert float(out["azimuthal"][key]) == pytest.approx(k * float(base["azimuthal"][key]), rel=1e-11)
    assert float(out["axial"]["V_disp"]) == pytest.approx(k * float(base["axial"]["V_disp"]), rel=1e-11)


def test_vdisp_proportional_to_length(table1):
    fn = jaxdrum.compiled_simulator(effects=("azimuthal", "axial"), batched=False)
    v = [float(fn(table1.replace(length=jnp.asarray(m * 0.238)))["axial"]["V_disp"]) for m in (1.0, 2.0, 4.0)]
    assert v[1] == pytest.approx(2 * v[0], rel=1e-12)
    assert v[2] == pytest.approx(2 * v[1], rel=1e-12)


def test_large_lambda_is_flat_chord():
    """Slow drum: a straight surface at slope mu, cutting off the fill fraction."""
    s = jax.jit(jaxdrum.solve_surface)(1e6, 0.4, 0.4)
    slope = (s.y_end - s.y_start) / (s.x_end - s.x_start)
    assert float(slope) == pytest.approx(0.4, rel=1e-5)
    d = float(jaxdrum.chord_distance(0.4))
    assert float(s.inflection_distance) == pytest.approx(d, abs=1e-5)


def test_only_requested_effects_are_traced(table1):
    before = dict(_TRACE_COUNTS)
    fn = jaxdrum.compiled_simulator(effects=("azimuthal",), batched=False, n_z=17)
    out = fn(table1)
    after = dict(_TRACE_COUNTS)
    assert after.get("azimuthal", 0) == before.get("azimuthal", 0) + 1
    for stage in ("axial", "chou_lee", "sensitivities", "layer"):  # layer: Zik has no flowing layer
        assert after.get(stage, 0) == before.get(stage, 0), f"{stage} was traced for an azimuthal-only scene"
    assert set(out) == {"Lambda", "omega", "froude", "status", "azimuthal"}
    # and its jaxpr holds no linear solve of the Chou-Lee fit nor any Jacobian
    assert "sensitivities" not in out


def test_single_trace_for_new_values(table1):
    fn = jaxdrum.compiled_simulator(effects=("azimuthal",), batched=True, n_z=19)
    batch = jax.tree_util.tree_map(lambda v: jnp.full((4,), v), table1)
    fn(batch)
    n = _TRACE_COUNTS["azimuthal"]
    fn(batch.replace(fill=jnp.linspace(0.2, 0.6, 4), granular_viscosity=jnp.linspace(0.003, 0.01, 4)))
    fn(batch.replace(friction=jnp.linspace(0.2, 0.6, 4)))
    assert _TRACE_COUNTS["azimuthal"] == n
    assert fn._cache_size() == 1
