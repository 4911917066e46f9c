"""Internals of the shooting solve (jaxdrum/_solve/): the two-stage root find, the error
estimate, the fallback tiers and their gating, lane isolation under vmap, the implicit-function
derivatives, and the sampled curve.

One vmapped batch of fixed shape (regular lanes, hard lanes that need each fallback tier, and an
invalid lane) is compiled once per module with the default settings and shared by the tests.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import reference_surface

import jaxdrum
from jaxdrum import SolverSettings, solve_surface
from jaxdrum._solve import adjoint, root, schemes, shoot
from jaxdrum._solve.status import STATUS_INVALID_INPUT, STATUS_NAMES, STATUS_OK

ZIK = jaxdrum.Zik()

DEFAULT = SolverSettings()
POINTS = ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")
# (Lambda, mu, fill): regular lanes (tier 0), lanes the tiers were built for, and an invalid lane
REGULAR = [(0.19315, 0.4, 0.4), (0.5, 0.3, 0.5), (12.0, 0.9, 0.8), (1.0, 0.6, 0.25), (3.0, 0.2, 0.7)]
HARD = [(1e-5, 0.3, 0.3), (1e-4, 0.0, 0.999), (0.13, 0.05, 0.1), (1e-3, 1.7, 0.001), (1e-2, 0.3, 0.01), (1e4, 1.2, 0.5)]
INVALID = [(0.2, 1.8, 0.4)]
CASES = REGULAR + HARD + INVALID
N_VALID = len(REGULAR) + len(HARD)


def _batch(cases):
    P = np.array(cases, float)
    return tuple(jnp.asarray(P[:, i]) for i in range(3))


@pytest.fixture(scope="module")
def batched():
    return jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, DEFAULT)))


@pytest.fixture(scope="module")
def result(batched):
    return jax.device_get(batched(*_batch(CASES)))


@pytest.fixture(scope="module")
def reference():
    return [reference_surface(*c, rtol=1e-12) for c in REGULAR + HARD]


def test_all_valid_lanes_ok_and_accurate(result, reference):
    status = np.asarray(result.status)
    assert (status[:N_VALID] == STATUS_OK).all(), status
    for i, ref in enumerate(reference):
        for k in POINTS:
            assert abs(float(getattr(result, k)[i]) - ref[k]) < 1e-8, (CASES[i], k)
        assert abs(float(result.fill_residual[i])) < 1e-12


def test_error_estimate_bounds_the_error(result, reference):
    """The reported estimate is at least the actual error of the returned points, on every tier
    (the adaptive tier 2 included: the hard lanes here are solved by it)."""
    assert {int(t) for t in result.fallback[:N_VALID]} == {0, 1, 2}
    for i, ref in enumerate(reference):
        err = max(abs(float(getattr(result, k)[i]) - ref[k]) for k in POINTS)
        assert err <= max(float(result.error[i]), 1e-11), CASES[i]


def test_tiers(result):
    tier = np.asarray(result.fallback)
    assert (tier[: len(REGULAR)] == 0).all()
    # the hug along the shell at Lambda <= 1e-4 needs the implicit adaptive tier
    assert tier[len(REGULAR)] == 2 and tier[len(REGULAR) + 1] == 2
    # the edge of the regular range (speed 85 % of critical, mu 0.05, fill 0.1): three times the steps
    assert tier[len(REGULAR) + 2] == 1
    assert tier[-2] == 0  # Lambda = 1e4: a flat chord


def test_fill_residual_reevaluated(result):
    """The fill is re-evaluated at the returned d with the scheme the lane was solved with."""
    for i in range(N_VALID):
        tier = int(result.fallback[i])
        scheme = [
            schemes.primary(DEFAULT, ZIK),
            schemes.fixed(DEFAULT, schemes.refined_steps(DEFAULT), ZIK),
            schemes.fallback_scheme(DEFAULT, ZIK),
        ][tier]
        G, ok = shoot.features(
            jnp.asarray(result.inflection_distance[i]),
            jnp.asarray(CASES[i][0]),
            jnp.asarray(CASES[i][1]),
            jnp.zeros((0,)),
            scheme,
        )
        assert bool(ok)
        # the reported fill is that of the returned curve (not extrapolated), and so is the residual
        assert abs(float(G[shoot.FILL]) - float(result.fill[i])) <= 1e-15, CASES[i]
        assert float(result.fill_residual[i]) == float(result.fill[i]) - CASES[i][2]
        assert abs(float(result.fill_residual[i])) < 1e-12, CASES[i]


def test_invalid_lane_reported_not_poisoning(result, batched):
    assert int(result.status[-1]) == STATUS_INVALID_INPUT
    assert np.isnan(result.y_end[-1])
    # the regular lanes alone, in a batch of the same shape, give identical numbers
    alone = jax.device_get(batched(*_batch(REGULAR + [REGULAR[0]] * (len(CASES) - len(REGULAR)))))
    for i in range(len(REGULAR)):
        for k in POINTS:
            assert float(getattr(alone, k)[i]) == float(getattr(result, k)[i]), k


def test_two_stage_matches_newton():
    p = jnp.array([0.5, 0.3, 0.3])
    d0 = root.chord_distance(p[2])
    d1, G1, *_ = jax.jit(lambda p, d0: root.newton(p, d0, schemes.primary(DEFAULT, ZIK), DEFAULT, 20, atol=1e-12))(
        p, d0
    )
    d2, G2, dG2, n2, ok2, _ = jax.jit(lambda p, d0: root.two_stage(p, d0, DEFAULT, ZIK))(p, d0)
    assert bool(ok2)
    assert abs(float(d1 - d2)) < 1e-12
    np.testing.assert_allclose(np.asarray(G2[:7]), np.asarray(G1[:7]), atol=1e-12)


def _height(L, m, a):
    """y_end - y_mid of one solve: a function of all three inputs and of two of the features."""
    s = solve_surface(L, m, a, DEFAULT)
    return s.y_end - s.y_mid


@pytest.fixture(scope="module")
def batched_grad():
    """jax.grad of ``_height`` (reverse mode through the custom_jvp), vmapped: one program of
    batch 3 for the finite-difference and the single-case checks."""
    return jax.jit(jax.vmap(jax.grad(_height, argnums=(0, 1, 2))))


def test_gradients_match_finite_differences(batched, batched_grad):
    """IFT derivatives (jax.grad through the custom_jvp) against central differences, on a regular
    lane and on lanes solved by tiers 1 and 2. The 18 perturbed solves run in the module's batch
    program (12 lanes): the tier-2 lane's six in one call with the tier-1 lane's, the regular
    lane's in a call that needs no fallback tier."""
    cases = [(0.19315, 0.4, 0.4), (1e-2, 0.3, 0.01), (1e-4, 0.8, 0.7)]
    P = np.array(cases)
    g = np.stack([np.asarray(x) for x in batched_grad(*_batch(cases))], 1)
    h = np.stack([1e-5 * P[:, 0], np.full(len(P), 1e-5), np.full(len(P), 1e-5)], 1)  # (case, input)
    lanes = []  # (case, input, sign)
    for c in (2, 1, 0):  # the tier-2 case first: its solves and the tier-1 case's fill the first call
        for k in range(3):
            for sign in (1, -1):
                lanes.append((c, k, sign))
    pts = np.array([P[c] + sign * h[c, k] * np.eye(3)[k] for c, k, sign in lanes])
    n = len(CASES)
    pts = np.concatenate([pts, np.repeat(P[:1], -len(pts) % n, axis=0)])  # pad with the regular case
    vals = np.concatenate([np.asarray(_height_of(batched(*_batch(pts[i : i + n])))) for i in range(0, len(pts), n)])
    fd = np.zeros((len(P), 3))
    for (c, k, sign), v in zip(lanes, vals):
        fd[c, k] += sign * v / (2 * h[c, k])
    for k in range(3):
        np.testing.assert_allclose(g[:, k], fd[:, k], rtol=2e-4, atol=1e-6)


def _height_of(s):
    return s.y_end - s.y_mid


def test_jacfwd_equals_grad_and_vmap_matches_single(batched_grad):
    """Forward mode equals reverse mode, and jax.vmap of jax.grad equals jax.grad case by case
    (a loop of single calls), at Lambda 0.5, 0.05 and 5."""
    f = lambda x: _height(x[0], x[1], x[2])
    X = np.array([[0.5, 0.45, 0.35], [0.05, 0.4, 0.3], [5.0, 0.4, 0.3]])
    grad, jac = jax.jit(jax.grad(f)), jax.jit(jax.jacfwd(f))
    gv = np.stack([np.asarray(c) for c in batched_grad(*_batch(X))], 1)
    for i, x in enumerate(X):
        g = np.asarray(grad(jnp.asarray(x)))
        np.testing.assert_allclose(g, np.asarray(jac(jnp.asarray(x))), rtol=1e-12)
        np.testing.assert_allclose(gv[i], g, rtol=1e-12 if i == 0 else 1e-10)


def test_failed_lane_has_zero_tangent_not_nan():
    """A lane that cannot be solved (primary only, hard case) reports its status, and its
    derivative is zero instead of NaN, so a loss summed over lanes stays finite."""
    st = SolverSettings(fallback=False)
    f = lambda L: jnp.sum(jax.vmap(lambda l: solve_surface(l, 0.0, 0.001, st).y_end)(L))
    L = jnp.array([1e-5, 0.2])
    g = jax.jit(jax.grad(f))(L)
    s = jax.jit(jax.vmap(lambda l: solve_surface(l, 0.0, 0.001, st)))(L)
    assert int(s.status[0]) != STATUS_OK and int(s.status[1]) == STATUS_OK
    assert np.isfinite(np.asarray(g)).all() and float(g[0]) == 0.0
    # the good lane is bit-identical (value and derivative) beside a lane that solves
    benign = jnp.array([0.3, 0.2])
    s2, g2 = (
        jax.device_get(jax.jit(jax.vmap(lambda l: solve_surface(l, 0.0, 0.001, st)))(benign)),
        jax.jit(jax.grad(f))(benign),
    )
    for k in POINTS + ("fill",):
        assert float(getattr(s2, k)[1]) == float(getattr(s, k)[1]), k
    assert float(g2[1]) == float(g[1])


def test_surface_curve_matches_features(result):
    L, mu, a = CASES[0]
    assert (L, mu, a) == (0.19315, 0.4, 0.4)
    pts = np.asarray(jax.jit(lambda: jaxdrum.surface_curve(L, mu, a, n_points=101))())
    s = jax.tree_util.tree_map(lambda v: np.asarray(v)[0], result)  # its solve: lane 0 of the module's batch
    assert pts.shape == (101, 2)
    # the curve re-integrated from the solved inflection point (what the figures use) is the same
    at = np.asarray(
        jax.jit(lambda d: jaxdrum.surface_curve_at(d, L, mu, int(s.fallback), n_points=101))(s.inflection_distance)
    )
    np.testing.assert_allclose(at, pts, rtol=0, atol=1e-14)
    np.testing.assert_allclose(pts[0], [float(s.x_start), float(s.y_start)], atol=1e-9)
    np.testing.assert_allclose(pts[-1], [float(s.x_end), float(s.y_end)], atol=1e-9)
    r = np.hypot(pts[:, 0], pts[:, 1])
    assert r.min() == pytest.approx(abs(float(s.inflection_distance)), abs=1e-3)
    assert (r <= 1 + 1e-9).all()
    # the slope along the sampled curve is Eq. [3]'s
    mid = (pts[1:] + pts[:-1]) / 2
    chord = np.arctan2(np.diff(pts[:, 1]), np.diff(pts[:, 0]))
    eq3 = np.arctan(np.asarray(jaxdrum.surface_slope(mid[:, 0], mid[:, 1], L, mu)))
    np.testing.assert_allclose(chord, eq3, atol=2e-3)


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(solver="rk45"), "solver"),
        (dict(n_steps=1), "n_steps"),
        (dict(tol=0.0), "tol"),
        (dict(fallback_solver="foo"), "fallback_solver"),
        (dict(arc_fraction=0.7), "arc_fraction"),
    ],
)
def test_settings_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        SolverSettings(**kw)


def test_hard_lanes_do_not_depend_on_their_neighbours(result, batched):
    """Lanes solved by the adaptive tier step out of sync with each other (rejected steps); their
    results must still be bit-identical whatever the other lanes of the batch are (diffrax's
    first-same-as-last reuse is switched off for adaptive solves: see ``LaneIsolatedTerm``)."""
    n_reg = len(REGULAR)
    alone = REGULAR + [HARD[0]] + [REGULAR[1]] * (len(HARD) - 1) + INVALID  # one hard lane only
    swapped = REGULAR + HARD[::-1] + INVALID  # the hard lanes in reverse order
    a = jax.device_get(batched(*_batch(alone)))
    b = jax.device_get(batched(*_batch(swapped)))
    for k in POINTS + ("fill", "error"):
        assert float(getattr(a, k)[n_reg]) == float(getattr(result, k)[n_reg]), k
        for j in range(len(HARD)):
            assert float(getattr(b, k)[n_reg + len(HARD) - 1 - j]) == float(getattr(result, k)[n_reg + j]), (HARD[j], k)


def test_compiled_programs_hold_no_host_callback():
    """JAX does not write programs with host callbacks to the persistent compilation cache; lineax
    puts one (an equinox error_if) into forward mode through the implicit tier unless the solve is
    traced with runtime errors as NaN (``adjoint.runtime_errors_as_nan``)."""
    import equinox._errors as eqx_errors

    programs = {
        "solve": jax.jit(solve_surface).lower(0.19, 0.4, 0.4),
        "grad": jax.jit(jax.grad(lambda L: solve_surface(L, 0.4, 0.4).y_end)).lower(0.19),
        "curve": jax.jit(lambda L: jaxdrum.surface_curve(L, 0.4, 0.4, n_points=21)).lower(0.19),
    }
    for name, lowered in programs.items():
        assert "python_cpu_callback" not in lowered.as_text(), name
    assert eqx_errors.EQX_ON_ERROR == "raise"  # restored after tracing


def test_branch_cut_off_at_max_steps_is_not_ok():
    """diffrax's success flag is kept: with adaptive steps capped at 3 per segment no branch can
    reach the shell at rtol 1e-10 (the primary adaptive solve and the adaptive tier 2 alike), so
    every lane must say integration_failed, however small its end-point residual happens to be."""
    st = SolverSettings(n_steps=None, max_steps=3)
    lanes = REGULAR + HARD[:2]
    s = jax.device_get(jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, st)))(*_batch(lanes)))
    names = [STATUS_NAMES[int(c)] for c in s.status]
    assert names == ["integration_failed"] * len(lanes), names
    # and diffrax's flag itself, on one shot: cut off vs finished
    args = (jnp.asarray(-0.158), jnp.asarray(0.19315), jnp.asarray(0.4), jnp.zeros((0,)))
    assert not bool(jax.jit(lambda *a: shoot.features(*a, schemes.fallback_scheme(st, ZIK))[1])(*args))
    assert bool(jax.jit(lambda *a: shoot.features(*a, schemes.fallback_scheme(DEFAULT, ZIK))[1])(*args))


@pytest.fixture
def poisoned_jacobian(monkeypatch):
    """The solver with the Jacobian of every lane with mu > 0.5 replaced by NaN (an injected
    failure of the derivative of a lane that solves); the solver cache is cleared around it."""
    real = adjoint._jacobian

    def poisoned(d, p, settings, tier, law):
        J = real(d, p, settings, tier, law)
        return jnp.where(p[1] > 0.5, jnp.nan, J)

    monkeypatch.setattr(adjoint, "_jacobian", poisoned)
    adjoint.solver_for.cache_clear()
    jaxdrum.compiled_simulator.cache_clear()
    yield
    adjoint.solver_for.cache_clear()
    jaxdrum.compiled_simulator.cache_clear()


def test_ok_lane_with_non_finite_jacobian_says_so(poisoned_jacobian):
    """A lane that solves (status ok) but whose Jacobian is not finite reports
    derivative_non_finite wherever derivatives are traced (grad / vjp, as fits use them, and
    simulate's sensitivities, which are NaN for it), instead of a silent zero derivative."""
    st = SolverSettings(fallback=False)  # the primary tier only: a short compile
    L, m, a = jnp.array([0.3, 0.3]), jnp.array([0.4, 0.6]), jnp.array([0.4, 0.4])
    f = jax.vmap(lambda L, m, a: solve_surface(L, m, a, st))
    primal = jax.device_get(jax.jit(f)(L, m, a))
    assert [STATUS_NAMES[int(c)] for c in primal.status] == ["ok", "ok"]  # nothing traced: no derivative asked

    def y_end(L):
        s = f(L, m, a)
        return s.y_end, s.status

    status, grad = jax.jit(
        lambda L: (lambda y, pull, st: (st, pull(jnp.ones_like(y))[0]))(*jax.vjp(y_end, L, has_aux=True))
    )(L)
    assert float(grad[0]) != 0.0 and float(grad[1]) == 0.0  # finite loss, the failed lane flagged
    assert [STATUS_NAMES[int(c)] for c in status] == ["ok", "derivative_non_finite"]
    x = jaxdrum.Inputs(friction=jnp.array([0.4, 0.6]), fill=jnp.array([0.4, 0.4])).as_arrays()
    x = jax.tree_util.tree_map(lambda v: jnp.broadcast_to(jnp.asarray(v, jnp.float64), (2,)), x)
    out = jax.device_get(jaxdrum.compiled_simulator(("azimuthal",), ("eta",), st, 101, True)(x))
    assert [STATUS_NAMES[int(c)] for c in out["status"]] == ["ok", "derivative_non_finite"]
    sens = out["sensitivities"]["y_end"]["eta"]
    assert np.isfinite(sens[0]) and sens[0] != 0 and np.isnan(sens[1])


def test_scan_program_matches_diffeqsolve():
    """The straight-line program's fixed steps (a ``lax.scan`` of the diffrax solver's ``step``,
    ``schemes.fixed_steps``) give the end state of ``diffeqsolve`` with ``ConstantStepSize`` to
    rounding, and the fused pair (``fixed_steps_pair``, 24 and 18 steps in one scan) gives each
    integration's own result, on both segments of a Table I shot."""
    from jaxdrum._solve.fields import TERM_ARC, TERM_LAMBDA

    d, Lam, mu, k = jnp.asarray(-0.158), jnp.asarray(0.19315), jnp.asarray(0.4), jnp.zeros((0,))
    _, y0, half = shoot.shot_start(ZIK, d, Lam, mu, k)
    args_a = (ZIK, Lam, mu, k, 0.4 * half)
    args_b = (ZIK, Lam, mu, k, d * d, jnp.array([0.5, 0.6]), 1.0)
    solver = DEFAULT.primary.solver

    def old(term, y, args, n):
        return schemes.integrate(term, y, args, solver, n, 1e-10, 1e-12, n, saveat=None)

    saved = dict(schemes.PROGRAM)

    @jax.jit
    def run():  # the switch is read at trace time
        schemes.PROGRAM["scan"] = False
        ref = [old(TERM_ARC, y0, args_a, 8)[0], old(TERM_LAMBDA, y0, args_b, 16)[0]]
        ref += [old(TERM_ARC, y0, args_a, 6)[0]]
        schemes.PROGRAM.update(saved)
        new = [schemes.fixed_steps(TERM_ARC, y0, args_a, solver, 8)[0]]
        new += [schemes.fixed_steps(TERM_LAMBDA, y0, args_b, solver, 16)[0]]
        (p8, ok8), (p6, ok6) = schemes.fixed_steps_pair(TERM_ARC, (y0, y0), (args_a, args_a), solver, (8, 6))
        return ref, new, (p8, p6), ok8 & ok6

    try:
        ref, new, pair, ok = jax.device_get(run())
    finally:
        schemes.PROGRAM.update(saved)
    assert bool(ok)
    for a, b in zip(ref[:2], new):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-14)
    np.testing.assert_allclose(pair[0], new[0], rtol=0, atol=1e-15)
    np.testing.assert_allclose(pair[1], ref[2], rtol=0, atol=1e-14)
