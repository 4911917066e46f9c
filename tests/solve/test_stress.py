"""Stress suite (issue 5): hard cases over the whole physical range, in float64, and batches that
survive bad lanes.

The grid spans Lambda from 1e-5 (a nearly vertical middle) to 1e4 (flat), speeds from 0.1 % to
99 % of critical, granular viscosity from ~1e-5 to ~10 Pa s, fill fractions 0.001 to 0.999, mu from
0 to 1.732 (5e-5 below sqrt(3)), R from 1 mm to 10 m and L/R from 0.1 to 20. Each case is built
from physical inputs (Table I material; R, L, speed and eta chosen to hit the target Lambda), and
the whole grid is ONE vmapped compiled batch of fixed shape (plus two invalid lanes), evaluated
once per module. Every case is held to: status ok, finite outputs, fill residual of the returned curve
(re-integrated here) < 1e-11,
agreement with the independent SciPy reference (tests/reference.py) to 1e-8 R, and forward-mode
sensitivities that agree with finite differences.

Cases the solver does not handle yet are listed in ``KNOWN_HARD`` and marked xfail(strict=False)
per check, with the measured failure as the reason; the tolerances are the issue's, not loosened.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import reference_features

import jaxdrum
from jaxdrum import INPUT_FIELDS, STATUS_NAMES, Inputs, SolverSettings

G = 9.81
MU_TOP = 1.732  # 5.1e-5 below sqrt(3)
LAMBDAS = (1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 1e2, 1e3, 1e4)
MU_FILL = (
    (0.0, 0.001),
    (0.0, 0.5),
    (0.4, 0.4),
    (1.0, 0.1),
    (1.5, 0.9),
    (MU_TOP, 0.999),
    (0.8, 0.999),
    (MU_TOP, 0.001),
    (0.2, 0.7),
    (0.6, 0.25),
)
RADII = (1e-3, 1e-2, 0.1, 0.238, 1.0, 10.0)  # m
ASPECTS = (0.1, 0.5, 2.0, 5.0, 20.0)  # L / R
FRACTIONS = (0.001, 0.01, 0.1, 0.3, 0.6, 0.9, 0.99)  # of the critical speed sqrt(g / R)
ETA_RANGE = (1e-5, 10.0)  # Pa s
TABLE1 = Inputs()
FEATURES = ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")
SENS = ("eta", "mu", "alpha", "R")
SENS_OUTPUTS = ("y_mid", "y_end", "V_disp")
SETTINGS = SolverSettings()  # the defaults: what a user gets


def _lambda_coefficient(R):
    """K(R) with Lambda = K / (f eta), f = omega / omega_c: Eq. [4] with the bulk density, written
    out here independently of jaxdrum (Table I material)."""
    rho_b = float(TABLE1.particle_density) * float(TABLE1.solids_fraction)
    P0 = (
        rho_b
        * G
        * float(TABLE1.layer_depth)
        * float(TABLE1.particle_diameter)
        * math.cos(math.radians(float(TABLE1.repose_angle)))
    )
    return 2 * P0**3 / (3 * math.sqrt(G / R) * rho_b**2 * G**2 * R**2)


#: (Lambda, mu, fill) found by hypothesis (test_properties.py) at the edge of the solver's range
EXTRA = ((1e-2, 0.0, 0.25), (1e-2, 0.0, 0.75))


def _cases() -> list[dict]:
    cases = []
    for lam, mu, fill in [(lam, mu, fill) for lam in LAMBDAS for mu, fill in MU_FILL] + list(EXTRA):
        i = len(cases)
        choice = None
        for dr in range(len(RADII)):  # cycle R and the speed; take the first with eta in range
            R = RADII[(i + dr) % len(RADII)]
            for df in range(len(FRACTIONS)):
                f = FRACTIONS[(i + df) % len(FRACTIONS)]
                eta = _lambda_coefficient(R) / (f * lam)
                if ETA_RANGE[0] <= eta <= ETA_RANGE[1]:
                    choice = (R, f, eta)
                    break
            if choice:
                break
        R, f, eta = choice
        cases.append(dict(Lambda=lam, mu=mu, fill=fill, R=R, L=R * ASPECTS[i % len(ASPECTS)], frac=f, eta=eta))
    return cases


CASES = _cases()
N_GRID = len(CASES)
IDS = [f"L{c['Lambda']:g}-mu{c['mu']:g}-a{c['fill']:g}-R{c['R']:g}" for c in CASES]
#: two invalid lanes ride along in the same batch (see the bad-lane tests)
INVALID_LANES = {"fill=1.5": dict(fill=1.5), "speed=nan": dict(speed=math.nan)}
N = N_GRID + len(INVALID_LANES)

# Measured with the default SolverSettings (dopri8, 48 fixed steps, Newton on (d, S+, S-)) when
# this suite was written; all at small Lambda, where the surface is nearly vertical in the
# middle and hugs the shell in an O(Lambda) layer. "ok-but-wrong" cases report status ok.
_NC = "solver does not converge (status {}), Newton hits max_newton"
KNOWN_HARD: dict[str, dict[str, str]] = {}


def _known(case_id: str, reason: str, checks=("converged", "finite", "fill", "reference", "gradient")):
    KNOWN_HARD.setdefault(case_id, {}).update({c: reason for c in checks})


# Empty since the solver rewrite (scalar Newton on d, lambda = rho + ell theta, error estimate,
# fallback tiers): the 21 cases once listed here (Lambda <= 1e-2 with mu = 0, mu -> sqrt(3) or
# extreme fills, six of them "ok but wrong") now pass every check. Add a case with
# _known(case_id, reason, checks) if a change breaks one, with the measured failure as the reason.
assert set(KNOWN_HARD) <= set(IDS), set(KNOWN_HARD) - set(IDS)


def _params(check: str):
    out = []
    for i, cid in enumerate(IDS):
        reason = KNOWN_HARD.get(cid, {}).get(check)
        marks = [pytest.mark.xfail(strict=False, reason=reason)] if reason else []
        out.append(pytest.param(i, id=cid, marks=marks))
    return out


def _physical_inputs() -> Inputs:
    col = lambda k: np.array([c[k] for c in CASES], float)  # noqa: E731
    R = col("R")
    fields = {f: np.full(N_GRID, float(getattr(TABLE1, f))) for f in INPUT_FIELDS}
    fields.update(
        radius=R,
        length=col("L"),
        granular_viscosity=col("eta"),
        friction=col("mu"),
        fill=col("fill"),
        speed=col("frac") * np.sqrt(G / R),
    )
    for changes in INVALID_LANES.values():  # appended lanes: Table I with one bad field
        for f in INPUT_FIELDS:
            fields[f] = np.append(fields[f], changes.get(f, float(getattr(TABLE1, f))))
    return Inputs(**fields)


def _replace_lanes(x: Inputs, lanes, source: Inputs) -> Inputs:
    """``x`` with the given lanes taken from ``source`` (Inputs of scalars or (N,) arrays)."""
    mask = np.zeros(N, bool)
    mask[list(lanes)] = True
    return Inputs(**{f: np.where(mask, np.broadcast_to(getattr(source, f), (N,)), getattr(x, f)) for f in INPUT_FIELDS})


@pytest.fixture(scope="module")
def inputs():
    return _physical_inputs()


@pytest.fixture(scope="module")
def sens_fn():
    return jaxdrum.compiled_simulator(("azimuthal", "axial"), SENS, SETTINGS, 101, True)


@pytest.fixture(scope="module")
def fwd_fn():
    return jaxdrum.compiled_simulator(("azimuthal", "axial"), (), SETTINGS, 101, True)


@pytest.fixture(scope="module")
def solved(inputs, sens_fn):
    """The whole grid (and the two invalid lanes), one compiled vmapped call with sensitivities."""
    return jax.device_get(sens_fn(inputs))


@pytest.fixture(scope="module")
def reference():
    """Reference features (m) at rtol 1e-12, with Lambda from this file's own Eq. [4]."""
    out = []
    for c in CASES:
        lam = _lambda_coefficient(c["R"]) / (c["frac"] * c["eta"])
        try:
            out.append(reference_features(c["R"], c["L"], lam, c["mu"], c["fill"], rtol=1e-12))
        except Exception as err:  # reported by the test of that case
            out.append(err)
    return out


@pytest.fixture(scope="module")
def benign(inputs, solved):
    """The grid with every lane that did not converge (and the invalid lanes, and the known-hard
    gradient cases) replaced by Table I, so that lockstep Newton iterations stay few (a vmapped
    Newton runs every lane until the slowest stops); the base of the finite differences and the
    bad-lane tests. Returns (inputs, replaced lanes)."""
    hard = [IDS.index(cid) for cid, checks in KNOWN_HARD.items() if "gradient" in checks]
    bad = np.union1d(np.nonzero(solved["status"] != 0)[0], hard).astype(int)
    return _replace_lanes(inputs, bad, TABLE1), bad


@pytest.fixture(scope="module")
def benign_forward(benign, fwd_fn):
    return jax.device_get(fwd_fn(benign[0]))


def _values(out) -> np.ndarray:
    return np.stack([out["azimuthal"]["y_mid"], out["azimuthal"]["y_end"], out["axial"]["V_disp"]])


def _by_tier(fn, grids: list[Inputs], tier: np.ndarray) -> list[dict]:
    """``fn`` on each of ``grids`` ((N,) Inputs), evaluated as lanes sorted by ``tier`` (the tier
    that solved each lane of the base grid) and re-chunked to N lanes: calls of the shape ``fn``
    was compiled for, and only the last chunks hold the lanes that need the fallback tiers (a
    batch pays a tier only where some lane needs it; lanes do not interact, see the bad-lane tests
    below). Returns one output per grid, lanes in their own order."""
    order = np.argsort(np.tile(tier, len(grids)), kind="stable")  # ascending: run_batched pads with lane 0
    stacked = {f: np.concatenate([np.asarray(getattr(g, f)) for g in grids])[order] for f in INPUT_FIELDS}
    out = jaxdrum.run_batched(fn, Inputs(**stacked), chunk_size=N, progress=False)
    back = np.empty_like(order)
    back[order] = np.arange(order.size)
    return [
        jax.tree_util.tree_map(lambda a, k=k: np.asarray(a)[back][k * N : (k + 1) * N], out) for k in range(len(grids))
    ]


@pytest.fixture(scope="module")
def finite_differences(benign, benign_forward, fwd_fn):
    """Scaled derivatives s_p d(y_mid, y_end, V_disp)/dp by finite differences, per input p.

    Steps: eta and R relative 1e-4 (scale s = p); alpha 1e-4 min(alpha, 1 - alpha) (s = min(alpha,
    1 - alpha)); central differences then err by ~h^2 |f'''| / 6 + (solve noise ~1e-12 R) / h,
    about 1e-9 R. mu (s = 1): a fourth-order central stencil with h = 1e-4 (at small Lambda y_end
    curves too much in mu for second order at h = 1e-4, and h = 1e-5 turns 4e-12 R of solve noise
    into 2e-7 R, measured at L0.001-mu0.2-a0.7-R1); h = 1e-5 within 4e-4 of sqrt(3) (the edge
    of the valid range) and below 2e-4, one-sided second order where mu < 2e-5. The ten perturbed
    grids are evaluated together, grouped by solver tier (``_by_tier``).
    """
    x, _ = benign
    y0 = _values(benign_forward)
    steps, grids = {}, {}
    for name, field in (("eta", "granular_viscosity"), ("mu", "friction"), ("alpha", "fill"), ("R", "radius")):
        p = np.asarray(getattr(x, field))
        if name == "mu":
            # h = 1e-5 near mu = 0 and near sqrt(3), where mu + 2e-4 would leave the valid range
            scale, h = np.ones(N), np.where((p < 2e-4) | (p + 4e-4 > math.sqrt(3)), 1e-5, 1e-4)
        elif name == "alpha":
            scale = np.minimum(p, 1 - p)
            h = 1e-4 * scale
        else:
            scale, h = p, 1e-4 * p
        one_sided = p - 2 * h < 0
        steps[name] = (scale, h, one_sided)
        grids[name, "plus"] = x.replace(**{field: p + h})
        grids[name, "minus"] = x.replace(**{field: np.where(one_sided, p + 2 * h, p - h)})
        if name == "mu":
            grids[name, "plus2"] = x.replace(**{field: p + 2 * h})
            grids[name, "minus2"] = x.replace(**{field: np.where(one_sided, p + 2 * h, p - 2 * h)})
    tier = benign_forward["azimuthal"]["solver_tier"]
    solved_grids = dict(zip(grids, _by_tier(fwd_fn, list(grids.values()), tier)))
    out = {}
    for name, (scale, h, one_sided) in steps.items():
        plus, minus = solved_grids[name, "plus"], solved_grids[name, "minus"]
        yp, ym = _values(plus), _values(minus)
        fd = np.where(one_sided, (-3 * y0 + 4 * yp - ym) / (2 * h), (yp - ym) / (2 * h))
        converged = (plus["status"] == 0) & (minus["status"] == 0)
        if name == "mu":
            plus2, minus2 = solved_grids[name, "plus2"], solved_grids[name, "minus2"]
            yp2, ym2 = _values(plus2), _values(minus2)
            fd = np.where(one_sided, fd, (8 * (yp - ym) - (yp2 - ym2)) / (12 * h))
            converged &= (plus2["status"] == 0) & (minus2["status"] == 0)
        out[name] = (fd * scale, scale, converged)
    return out


# --------------------------------------------------------------------------- the grid itself
def test_grid_spans_the_issue_ranges():
    c = {k: np.array([case[k] for case in CASES]) for k in CASES[0]}
    lam = np.array([_lambda_coefficient(R) / (f * e) for R, f, e in zip(c["R"], c["frac"], c["eta"])])
    np.testing.assert_allclose(lam, c["Lambda"], rtol=1e-12)
    assert lam.min() <= 1e-5 and lam.max() >= 1e4
    assert c["frac"].min() <= 0.001 and c["frac"].max() >= 0.99 and c["frac"].max() < 1
    assert (
        c["eta"].min() < 3e-5
        and c["eta"].max() > 8
        and ETA_RANGE[0] <= c["eta"].min() <= c["eta"].max() <= ETA_RANGE[1]
    )
    assert c["fill"].min() == 0.001 and c["fill"].max() == 0.999
    assert c["mu"].min() == 0 and math.sqrt(3) - 1e-4 < c["mu"].max() < math.sqrt(3)
    assert c["R"].min() == 1e-3 and c["R"].max() == 10.0
    aspect = c["L"] / c["R"]
    assert aspect.min() == pytest.approx(0.1) and aspect.max() == pytest.approx(20.0)
    assert 60 <= N_GRID <= 150


def test_lambda_matches_eq4(solved):
    np.testing.assert_allclose(solved["Lambda"][:N_GRID], [c["Lambda"] for c in CASES], rtol=1e-13)


@pytest.mark.parametrize("i", _params("converged"))
def test_converged(solved, i):
    s = int(solved["status"][i])
    assert s == 0, f"status {STATUS_NAMES.get(s, s)} after {solved['azimuthal']['newton_steps'][i]} Newton steps"


@pytest.mark.parametrize("i", _params("finite"))
def test_outputs_finite(solved, i):
    leaves = jax.tree_util.tree_leaves({k: v for k, v in solved.items() if k != "status"})
    bad = [float(np.asarray(leaf)[i]) for leaf in leaves if not np.isfinite(np.asarray(leaf)[i])]
    assert not bad, f"{len(bad)} non-finite outputs"


@pytest.fixture(scope="module")
def refilled(solved):
    """The fill of each returned curve, integrated again here from its reported inflection
    distance with the scheme of the tier that solved it (one vmapped call per tier): what the
    solver reports as ``fill`` must be this measurement, not the root find's extrapolation."""
    from jaxdrum._solve import schemes, shoot

    az = solved["azimuthal"]
    d = az["inflection_distance"][:N_GRID] / np.array([c["R"] for c in CASES])
    lam, mu = solved["Lambda"][:N_GRID], np.array([c["mu"] for c in CASES])
    tier = az["solver_tier"][:N_GRID]
    out = np.full(N_GRID, np.nan)
    for t, scheme in enumerate(schemes.tier_schemes(SETTINGS, jaxdrum.Zik())):
        lanes = np.nonzero(tier == t)[0]
        if lanes.size:
            fill = jax.jit(jax.vmap(lambda d, L, m: shoot.features(d, L, m, jnp.zeros((0,)), scheme)[0][shoot.FILL]))
            out[lanes] = np.asarray(fill(jnp.asarray(d[lanes]), jnp.asarray(lam[lanes]), jnp.asarray(mu[lanes])))
    return out


@pytest.mark.parametrize("i", _params("fill"))
def test_fill_residual(solved, refilled, i):
    """The reported fill is the re-integrated fill of the returned curve, fill_residual is it minus
    the target, and it is below 1e-11 (measured: 2.5e-12 at L0.1-mu0-a0.001, the thinnest bed)."""
    az = solved["azimuthal"]
    # (bit-identical for fixed steps; the adaptive tier in another program moves the last bits)
    assert abs(az["fill"][i] - refilled[i]) <= 1e-14, (
        f"reported fill {az['fill'][i]!r}, returned curve's {refilled[i]!r}"
    )
    assert az["fill_residual"][i] == az["fill"][i] - CASES[i]["fill"]
    assert abs(az["fill_residual"][i]) < 1e-11, f"fill residual {az['fill_residual'][i]:.2e}"


@pytest.mark.parametrize("i", _params("reference"))
def test_matches_reference(solved, reference, i):
    ref = reference[i]
    if isinstance(ref, Exception):
        pytest.fail(f"reference failed: {ref!r}")
    R = CASES[i]["R"]
    errors = {k: abs(solved["azimuthal"][k][i] - ref[k]) / R for k in FEATURES}
    errors["V_disp"] = abs(solved["axial"]["V_disp"][i] - ref["V_disp"]) / R
    worst = max(errors, key=lambda k: errors[k] if np.isfinite(errors[k]) else np.inf)
    assert all(e < 1e-8 for e in errors.values()), f"{worst} off by {errors[worst]:.2e} R"


@pytest.mark.slow
@pytest.mark.parametrize("i", _params("gradient"))
def test_gradients_match_finite_differences(solved, benign, finite_differences, i):
    assert i not in benign[1], "not converged or known hard: finite differences not evaluated"
    R = CASES[i]["R"]
    for name, (fd, scale, converged) in finite_differences.items():
        assert converged[i], f"the solve at {name} +- h did not converge: no finite difference"
        for j, o in enumerate(SENS_OUTPUTS):
            ad = solved["sensitivities"][o][name][i] * scale[i]
            assert np.isfinite(ad), f"d {o} / d {name} is not finite"
            err = abs(ad - fd[j, i])
            assert err <= 1e-7 * R + 1e-6 * abs(ad), f"d {o} / d {name}: AD {ad:.10g}, FD {fd[j, i]:.10g} (scaled, m)"


def test_error_estimate_bounds_the_error(solved, reference):
    """The reported solver_error is at least the actual error against the reference, on every
    lane of the grid, whatever tier solved it (tier 2 included: its estimate is the difference
    from a tighter adaptive solve)."""
    az = solved["azimuthal"]
    short = []
    for i in range(N_GRID):
        err = max(abs(az[k][i] - reference[i][k]) for k in FEATURES)
        # floor 5e-11 R: below it the reference's own error and the solve noise of the thinnest
        # beds compete (measured: 3.8e-11 R against an estimate of 3.6e-11 R at L1-mu0-a0.001, tier 0)
        if err > max(az["solver_error"][i], 5e-11 * CASES[i]["R"]):
            short.append(
                f"{IDS[i]} (tier {az['solver_tier'][i]}): error {err / CASES[i]['R']:.2e} R > estimate "
                f"{az['solver_error'][i] / CASES[i]['R']:.2e} R"
            )
    tiers = np.bincount(az["solver_tier"][:N_GRID], minlength=3)
    print(f"\nstress grid lanes per tier {tiers.tolist()}; estimate below the error: {len(short)}")
    assert tiers[2] > 0 and not short, short


def test_worst_case_over_the_handled_grid(solved, reference, refilled):
    """The numbers the issue's closing note asks for (printed with -s), over the cases not in KNOWN_HARD."""
    ok = [i for i, cid in enumerate(IDS) if "reference" not in KNOWN_HARD.get(cid, {})]
    err = [max(abs(solved["azimuthal"][k][i] - reference[i][k]) / CASES[i]["R"] for k in FEATURES) for i in ok]
    fill_ok = [i for i, cid in enumerate(IDS) if "fill" not in KNOWN_HARD.get(cid, {})]
    res = [abs(refilled[i] - CASES[i]["fill"]) for i in fill_ok]  # measured on the returned curves
    print(
        f"\nstress grid: {N_GRID} cases, {len(KNOWN_HARD)} known hard; over the rest: worst error vs reference "
        f"{max(err):.2e} R ({IDS[ok[int(np.argmax(err))]]}), worst fill residual {max(res):.2e}"
    )
    assert max(err) < 1e-8 and max(res) < 1e-11


# --------------------------------------------------------------------------- bad lanes
def test_invalid_lanes_report_status(solved):
    for k, name in enumerate(INVALID_LANES):
        lane = N_GRID + k
        assert STATUS_NAMES[int(solved["status"][lane])] == "invalid_input", name
        assert np.isnan(solved["azimuthal"]["y_end"][lane]) and np.isnan(solved["axial"]["V_disp"][lane]), name


def _lane_of(case_id: str) -> int:
    return IDS.index(case_id)


#: one lane each (one batch, see ``with_bad_lanes``); ``xfail`` where the model itself (not the solver) does not flag it yet
BAD_LANES = {
    "fill_above_one": dict(fill=1.5),
    "fill_zero": dict(fill=0.0),
    "friction_sqrt3": dict(friction=math.sqrt(3.0)),
    "negative_viscosity": dict(granular_viscosity=-0.006),
    "nan_speed": dict(speed=math.nan),
    "infinite_length": dict(length=math.inf),
    "negative_radius": dict(radius=-0.238),
    "above_critical_speed": dict(radius=0.238, speed=1.5 * math.sqrt(G / 0.238)),
    "zero_solids_fraction": dict(solids_fraction=0.0),
}
#: bad lanes whose Lambda stays positive and finite, so that the solve runs and reports ``ok``
GOOD_LANE = "L0.1-mu0.4-a0.4-R0.01"  # converges in the clean batch; a bad value replaces it


def _bit_identical_except(a, b, lanes) -> list[str]:
    """Output paths where ``a`` and ``b`` differ in any lane but ``lanes`` (NaN == NaN)."""
    keep = np.ones(N, bool)
    keep[lanes] = False
    diffs = []
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves(b)):
        if not np.array_equal(np.asarray(x)[keep], np.asarray(y)[keep], equal_nan=True):
            diffs.append(jax.tree_util.keystr(path))
    return diffs


@pytest.fixture(scope="module")
def with_bad_lanes(benign, benign_forward, fwd_fn):
    """The benign grid with each kind of BAD_LANES in a lane of its own (GOOD_LANE and the next
    grid lanes the clean batch solved in tier 0), all in ONE call of the compiled batch: every
    bad value rides with every hard lane of the grid (only tier-0 lanes are replaced), as a
    single bad lane would. Returns ({kind: lane}, outputs)."""
    x, bad = benign
    tier = benign_forward["azimuthal"]["solver_tier"]
    lanes = sorted((i for i in range(N_GRID) if tier[i] == 0 and i not in bad), key=lambda i: i != _lane_of(GOOD_LANE))
    lanes = lanes[: len(BAD_LANES)]
    lane_of = dict(zip(BAD_LANES, lanes))
    y = x
    for name, lane in lane_of.items():
        y = _replace_lanes(y, [lane], Inputs(**{f: BAD_LANES[name].get(f, getattr(x, f)[lane]) for f in INPUT_FIELDS}))
    return lane_of, jax.device_get(fwd_fn(y))


@pytest.mark.parametrize("name", BAD_LANES)
def test_invalid_lanes_leave_the_others_bit_identical(benign_forward, with_bad_lanes, name):
    """Each kind of invalid input is flagged in its own lane, and every other lane of the batch
    (the hard lanes included) is bit-identical to the clean batch."""
    lane_of, out = with_bad_lanes
    assert len(set(lane_of.values())) == len(BAD_LANES)
    assert not _bit_identical_except(out, benign_forward, list(lane_of.values()))
    lane = lane_of[name]
    assert STATUS_NAMES[int(out["status"][lane])] == "invalid_input"
    assert np.isnan(out["azimuthal"]["y_end"][lane])


class _MistypedZik(jaxdrum.AbstractFluxLaw):
    """Zik's law F(s) = (s - mu)(1 + s^2) written by a user whose own F' (``dflux``) is off by the
    factor 1 + k, k = flux_exponent - 1/2 (an Inputs field Zik's law does not read): exact in every
    lane at the default 1/2, wrong in a lane given another value. With the wrong F' the curve's
    slope does not follow its law and its branches do not end on the shell: no shot from any d is a
    solution, whatever the solver does. Measured (k = 1/2, Table I, fill 0.4): the fill is met
    (residual 0 after 3 Newton steps) but the error estimate is 0.39 R (tol 1e-8): ``inaccurate``."""

    name = "mistyped_zik"
    stand_in = (0.0,)

    def lumped(self, inputs):
        return jaxdrum.Lambda(inputs)

    def extra(self, inputs):
        return jnp.reshape(jnp.asarray(inputs.flux_exponent, jnp.float64) - 0.5, (1,))

    def flux(self, s, mu, k):
        return (s - mu) * (1.0 + s * s)

    def slope(self, c, mu, k):
        from jaxdrum._solve.slope import slope_from_rhs

        return slope_from_rhs(c, mu)

    def dflux(self, s, c, mu, k):
        return (3.0 * s * s - 2.0 * mu * s + 1.0) * (1.0 + k[0])


def test_one_nonconverging_lane_leaves_the_others_bit_identical():
    """A lane of a user-written law that cannot be solved (its F' disagrees with its F, see
    ``_MistypedZik``) in a batch of lanes that solve: its status is not ok, ``Results`` withholds
    its features (NaN, ``jaxdrum._scene.run.withhold_unsolved``) while its raw last iterate is finite,
    and every other lane is bit-identical to the batch without it. Primary scheme only (no
    fallback tiers), forward mode: one small compile."""
    from jaxdrum._scene.run import flatten, withhold_unsolved

    fn = jaxdrum.compiled_simulator(
        ("azimuthal", "axial"), (), SolverSettings(fallback=False), 11, True, jaxdrum.Models(_MistypedZik())
    )
    lanes = dict(fill=np.array([0.4, 0.2, 0.4, 0.7]), friction=np.array([0.4, 0.9, 0.4, 0.1]))
    table1 = {f: np.full(4, float(getattr(TABLE1, f))) for f in INPUT_FIELDS}
    clean = Inputs(**{**table1, **lanes, "flux_exponent": np.full(4, 0.5)})
    bad_lane = 2
    broken = clean.replace(flux_exponent=np.where(np.arange(4) == bad_lane, 1.0, 0.5))  # F' 1.5 times too large
    a, b = jax.device_get(fn(clean)), jax.device_get(fn(broken))
    names = lambda out: np.array([STATUS_NAMES[int(s)] for s in out["status"]], dtype=object)  # noqa: E731
    assert list(names(a)) == ["ok"] * 4
    status = names(b)
    assert status[bad_lane] in ("not_converged", "inaccurate", "integration_failed"), status
    assert list(np.delete(status, bad_lane)) == ["ok"] * 3
    az = b["azimuthal"]
    print(
        f"\nunsolvable lane: {status[bad_lane]}, error estimate {az['solver_error'][bad_lane] / TABLE1.radius:.2e} R "
        f"(tol {SolverSettings().tol:g}), fill residual {az['fill_residual'][bad_lane]:.1e}, "
        f"{az['newton_steps'][bad_lane]} Newton steps"
    )
    raw = flatten({k: v for k, v in b.items() if k != "status"})
    shown = withhold_unsolved(raw, status)
    for key in ("azimuthal.y_mid", "azimuthal.y_end", "azimuthal.x_end", "axial.V_disp", "axial.y_center"):
        assert np.isfinite(raw[key][bad_lane]) and np.isnan(shown[key][bad_lane]), key
        assert np.array_equal(np.delete(shown[key], bad_lane), np.delete(raw[key], bad_lane)), key
    keep = np.arange(4) != bad_lane
    for (path, x), y in zip(jax.tree_util.tree_leaves_with_path(a), jax.tree_util.tree_leaves(b)):
        x, y = np.asarray(x), np.asarray(y)
        if x.ndim and x.shape[0] == 4:
            assert np.array_equal(x[keep], y[keep], equal_nan=True), jax.tree_util.keystr(path)


@pytest.mark.slow
def test_bad_lanes_leave_good_lanes_and_their_gradients_unchanged(solved, benign, sens_fn):
    """``solved`` holds the raw grid (with whatever lanes do not converge) and two invalid lanes;
    ``benign`` has them all replaced by Table I. Every other lane, sensitivities included, must be
    bit-identical, and the sensitivities of good lanes finite."""
    x, bad = benign
    clean = jax.device_get(sens_fn(x))
    keep = np.ones(N, bool)
    keep[bad] = False
    for (path, a), b in zip(jax.tree_util.tree_leaves_with_path(solved), jax.tree_util.tree_leaves(clean)):
        assert np.array_equal(np.asarray(a)[keep], np.asarray(b)[keep], equal_nan=True), jax.tree_util.keystr(path)
    for o in SENS_OUTPUTS:
        for p in SENS:
            assert np.all(np.isfinite(solved["sensitivities"][o][p][keep])), (o, p)
    assert len(bad) >= len(INVALID_LANES)


@pytest.mark.slow
def test_reverse_mode_through_a_batch_with_bad_lanes():
    """jax.grad of a masked batch loss: the bad lanes' NaNs do not reach the good lanes' gradients."""

    def loss(fill, mu):
        x = Inputs(fill=fill, friction=mu)
        s = jax.vmap(lambda xi: jaxdrum.azimuthal(xi))(
            jax.tree_util.tree_map(lambda v: jnp.broadcast_to(jnp.asarray(v, jnp.float64), fill.shape), x)
        )
        return jnp.sum(jnp.where(s.status == 0, s.y_end, 0.0))

    grad = jax.jit(jax.grad(loss, argnums=(0, 1)))
    good_fill, good_mu = np.array([0.4, 0.2, 0.3, 0.7]), np.array([0.4, 0.9, 0.5, 0.1])
    g_fill, g_mu = grad(good_fill, good_mu)
    b_fill, b_mu = grad(np.array([0.4, 1.5, 0.3, np.nan]), np.array([0.4, 0.9, 2.0, 0.1]))
    for g, b in ((g_fill, b_fill), (g_mu, b_mu)):
        assert np.all(np.isfinite(g))
        assert np.array_equal(np.asarray(b)[[0]], np.asarray(g)[[0]])  # lane 0 is good in both
        assert np.all(np.isfinite(np.asarray(b)[[0]]))
