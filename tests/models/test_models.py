"""The model catalogue (issue 11): every azimuthal model (Zik, Rajchenbach, Chord) and both axial
models (Parabola, EndWall) pass the same checks, in the manner of optimistix's tests over a list of
solvers:

* the fill constraint, re-evaluated on the returned curve (the solver's measured residual, and the
  SciPy reference's area of the curve shot from the solver's inflection distance);
* the mirror symmetry alpha <-> 1 - alpha (point mirror of the cross-section; V_disp changes sign
  for the end-wall law) where the model has it (``mirror_symmetric``);
* the limit to ``Chord`` as Lambda -> infinity, at the order the law predicts (1/Lambda for Zik and
  Rajchenbach n = 1, 1/Lambda^2 for n = 1/2);
* derivatives (``simulate`` sensitivities, jacfwd through the implicit-function JVP) against
  central differences taken from lanes of the same batch;
* vmap lane isolation: bad lanes swapped into the batch leave every other lane bit-identical;
* a small stress grid of the model's own parameter range: every lane ``ok``;
* agreement with the independent SciPy references (tests/reference.py, written from the equations,
  not from jaxdrum) to 1e-8 R over the core range;
* bad input through a scene: an unknown model name, a parameter table of another model, a
  parameter of another model, an out-of-range parameter: one line naming it and the valid choices,
  ``jaxdrum run`` exit status 2, nothing compiled.

Cost: ONE compiled, vmapped program per model pair (module-scoped fixture, every case of every
check in one fixed-shape batch, run twice: as built and with the bad lanes swapped in). The pairs
are (zik, end_wall), (rajchenbach, parabola), (chord, parabola): every model of each kind is in
one. The Zik program runs without the fallback tiers (they triple its compile time, and
test_stress covers them), on lanes its primary scheme solves to ``tol``. Rajchenbach's runs with
adaptive steps (``n_steps=None``, PID Tsit5 at rtol 1e-12: at 1e-10 the step control's noise,
~1e-11 R, made the central differences at n = 0.8 1.6e-5 relative off the reference's derivative
in C) and no tiers: its fixed-step scheme misses ``tol`` over most of its range (measured before
the graded lambda segment: at Table I, 1.4e-4 R with 24 steps, 1.6e-6 R with 96; for n = 3/4 the
error falls only as the first power of the step, c^(1/n) being singular at the shell), so the
default settings solve it in tier 1 or 2, whose compile (with the derivatives) would cost about
four times as much.

``flowing_layer`` and ``taberlet`` (issue 19) are not in this catalogue: their surfaces need the
fallback tiers (the adaptive implicit tier at Table I's drum), so a pair program here, with the
derivatives and the axial solve, would cost minutes of compile; models/test_flowing_layer.py runs
the same checks (SciPy reference to 1e-8 R with a bounding error estimate, derivatives against
central differences, the hard cases, bad scene input) in one program of its own.
The pairs, their lanes, settings and references come from the catalogue (tests/catalogue.py, the
one table built from the registries, which names each model's program); a new model fails there
until it has an entry. ``test_every_registered_model_is_checked`` keeps it honest against the
registries, and the bad-parameter scene checks below run every parameter of every model in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import catalogue
import jax
import numpy as np
import pytest
from catalogue import BASE, H_FD, MODELS, WC, Batch, R, _overturn_C
from reference import (
    rajchenbach_valid,
    reference_chord,
    reference_lambda_rajchenbach,
    reference_rajchenbach_exponent_derivative,
)

import jaxdrum
from jaxdrum import Models, Parabola, Zik
from jaxdrum.cli import main

OMEGA0 = float(BASE.speed)  # Table I: 60 % of critical
FEATURES = ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")
TOL_REF = 1e-8  # agreement with the SciPy references, units of R


@dataclass(frozen=True)
class Spec:
    models: Models
    sens: tuple
    build: object
    bad: tuple  # (core lane number, fields) swapped in for the lane-isolation run
    settings: jaxdrum.SolverSettings


#: the pair programs, from the catalogue (tests/catalogue.py): every azimuthal model of its "pairs"
#: program once, each with its partner, every axial model at least once
SPECS = {
    pid: Spec(models, MODELS[name].sens, MODELS[name].build, MODELS[name].bad, MODELS[name].settings)
    for (pid, models), name in zip(catalogue.pairs().items(), catalogue.names("pairs", "azimuthal"))
}


def test_every_registered_model_is_checked():
    """Every model of both registries is in a pair of ``SPECS`` or in another program of the
    catalogue whose test file exists (a new model cannot slip past the catalogue), and the
    catalogue's check refuses a registered model it has no entry for."""
    from pathlib import Path

    from jaxdrum._axial import AXIAL_MODELS
    from jaxdrum._azimuthal import AZIMUTHAL_MODELS

    in_specs = {n for spec in SPECS.values() for n in spec.models.names}
    for name in (*AZIMUTHAL_MODELS, *AXIAL_MODELS):
        if MODELS[name].program != "pairs":
            assert name not in in_specs, name
            assert (Path(__file__).resolve().parents[1] / catalogue.PROGRAM_FILES[MODELS[name].program]).exists(), name
        else:
            assert name in in_specs, f"{name}: registered but in no catalogue pair"
    assert set(catalogue.names("layer")) == {"flowing_layer", "taberlet"}  # the laws test_flowing_layer runs

    class Unlisted(Zik):
        name = "unlisted"

    with pytest.raises(LookupError, match="'unlisted' is registered but has no entry"):
        catalogue.check({**AZIMUTHAL_MODELS, "unlisted": Unlisted}, AXIAL_MODELS)
    with pytest.raises(LookupError, match="the partner of no pair"):
        catalogue.check(
            AZIMUTHAL_MODELS, {**AXIAL_MODELS, "unlisted": Parabola}, {**MODELS, "unlisted": MODELS["parabola"]}
        )
    with pytest.raises(LookupError, match="out_of_range"):
        catalogue.check(AZIMUTHAL_MODELS, AXIAL_MODELS, {**MODELS, "rajchenbach": catalogue.Entry("layer", inertia=1)})


@dataclass
class Run:
    id: str
    spec: Spec
    batch: Batch
    out: dict
    swapped: dict
    bad: list

    @property
    def azimuthal(self):
        return self.spec.models.azimuthal.name

    @property
    def axial(self):
        return self.spec.models.axial.name

    def lanes(self, tag):
        return self.batch.tags.get(tag, [])

    def feature(self, key, i):
        return float(self.out["azimuthal"][key][i])


@pytest.fixture(scope="module", params=list(SPECS))
def run(request):
    """One compiled, vmapped ``simulate`` per model pair: every lane of every check, run as built
    and with the bad lanes swapped in (same shape, same program)."""
    spec = SPECS[request.param]
    b = Batch()
    spec.build(b)
    fn = jaxdrum.compiled_simulator(
        effects=("azimuthal", "axial"),
        sensitivities=spec.sens,
        settings=spec.settings,
        batched=True,
        models=spec.models,
    )
    out = jax.device_get(fn(b.inputs()))
    rows = [dict(r) for r in b.rows]
    bad = [b.tags["core"][k] for k, _ in spec.bad]
    for (_, fields), i in zip(spec.bad, bad):
        rows[i].update(fields)
    swapped = jax.device_get(fn(b.inputs(rows)))
    return Run(request.param, spec, b, out, swapped, bad)


# ------------------------------------------------------------------------------ SciPy references
def _value(run, i):
    return lambda f: run.batch.value(i, f)


def _lambda_ref(run, i):
    """The model's lumped parameter from the physical inputs, by the reference's own formulas."""
    return MODELS[run.azimuthal].lambda_ref(_value(run, i))


def _surface_ref(run, i):
    """The reference's features (units of R) of lane i."""
    return MODELS[run.azimuthal].surface_ref(_value(run, i), _lambda_ref(run, i))


def _fill_ref(run, i, d):
    """The reference's fill of the curve of lane i's law shot from inflection distance d (units of R)."""
    return MODELS[run.azimuthal].fill_ref(_value(run, i), _lambda_ref(run, i), d)


def _axial_ref(run, i, surface):
    """(V_disp, y_center) (m) of lane i by the axial model's reference: Eq. [2] from the reference's
    features, or the end-wall law from the reference's sections."""
    return MODELS[run.axial].axial_ref(_value(run, i), surface, _lambda_ref(run, i), run.azimuthal)


def _v_disp_chord(run, i):
    """V_disp (m) of the axial model on chord sections (the Lambda -> infinity limit), closed form:
    a chord's centre-line height is d / cos(theta)."""
    return MODELS[run.axial].v_disp_chord(_value(run, i))


# ------------------------------------------------------------------------------ checks
def test_every_lane_ok_including_the_stress_grid(run):
    """Every lane but the swapped-in bad ones solves (status 0), the stress grid of the model's own
    parameter range included."""
    status = np.asarray(run.out["status"])
    bad = np.flatnonzero(status != 0)
    assert bad.size == 0, [(int(i), int(status[i]), run.batch.rows[i]) for i in bad]
    assert len(run.lanes("stress")) >= 9


def test_lumped_parameter(run):
    """``Lambda`` in the output is the azimuthal model's lumped parameter (Eq. [4] for Zik,
    2 C / (omega R^2) for Rajchenbach, infinite for the chord), against the reference's formulas."""
    ref = np.array([_lambda_ref(run, i) for i in range(len(run.batch.rows))])
    np.testing.assert_allclose(np.asarray(run.out["Lambda"]), ref, rtol=1e-13)


def test_fill_constraint_on_the_returned_curve(run):
    """The fill the solver measures on its returned curve meets the target to 1e-11, and the SciPy
    reference's area of the curve shot from the solver's inflection distance agrees to 1e-10."""
    az = run.out["azimuthal"]
    fills = np.array([run.batch.value(i, "fill") for i in range(len(run.batch.rows))])
    assert np.abs(az["fill_residual"]).max() < 1e-11
    np.testing.assert_allclose(az["fill"] - fills, az["fill_residual"], atol=1e-15)
    for i in run.lanes("core"):
        d = float(az["inflection_distance"][i]) / run.batch.value(i, "radius")
        assert abs(_fill_ref(run, i, d) - fills[i]) < 1e-10, run.batch.rows[i]


def _reference_differences(run):
    """Worst differences (units of R) of the core lanes from the references: the features, and the
    axial outputs V_disp and y_center."""
    worst = {"azimuthal": 0.0, "axial": 0.0}
    for i in run.lanes("core"):
        Ri = run.batch.value(i, "radius")
        ref = _surface_ref(run, i)
        for k in FEATURES:
            worst["azimuthal"] = max(worst["azimuthal"], abs(run.feature(k, i) / Ri - ref[k]))
        v_ref, yc_ref = _axial_ref(run, i, ref)
        worst["axial"] = max(
            worst["axial"],
            abs(float(run.out["axial"]["V_disp"][i]) - v_ref) / Ri,
            abs(float(run.out["axial"]["y_center"][i]) - yc_ref) / Ri,
        )
    print(f"{run.id}: worst difference from the SciPy reference {worst} (units of R)")
    return worst


@pytest.fixture(scope="module")
def differences(run):
    return _reference_differences(run)


def test_agreement_with_the_scipy_reference(run, differences):
    """Features (units of R) and the axial outputs V_disp, y_center against the references: 1e-8 R
    (the end-wall law's axial outputs: see the next test)."""
    assert differences["azimuthal"] < TOL_REF
    if run.axial == "end_wall":
        assert differences["axial"] < 1e-6  # gross errors; 1e-8 R is the next test's (a known defect)
    else:
        assert differences["axial"] < TOL_REF


def test_end_wall_axial_outputs_to_1e8_R(run, differences):
    if run.axial != "end_wall":
        pytest.skip("not an end-wall pair")
    assert differences["axial"] < TOL_REF


def test_mirror_symmetry(run):
    """alpha <-> 1 - alpha is the point mirror (x, y) -> (-x, -y) of the cross-section (toe <->
    shoulder); the end-wall law's centre-line heights mirror too, so its V_disp changes sign."""
    assert run.spec.models.azimuthal.mirror_symmetric
    pairs = {}
    for i in run.lanes("mirror"):
        pairs.setdefault(run.batch.info[i]["pair"], []).append(i)
    assert pairs
    for lo, hi in pairs.values():
        assert run.batch.value(lo, "fill") + run.batch.value(hi, "fill") == 1.0
        Ri = run.batch.value(lo, "radius")
        for a, b in (("x_mid", "x_mid"), ("y_mid", "y_mid"), ("x_end", "x_start"), ("y_end", "y_start")):
            assert abs(run.feature(a, lo) + run.feature(b, hi)) / Ri < 1e-9, (a, b)
        if run.axial == "end_wall":
            v = run.out["axial"]["V_disp"]
            assert abs(float(v[lo]) + float(v[hi])) / Ri < 1e-9


def test_limit_to_the_chord(run):
    """Lambda -> infinity: the flux laws tend to the chord at slope mu as 1/Lambda (Zik, Rajchenbach
    n = 1) or 1/Lambda^2 (Rajchenbach n = 1/2): the distance falls 10 (100) times per decade, for
    the features and for the axial model's V_disp on chord sections (closed form). The chord model
    itself is exact. The end-wall profile is flat when theta_w = theta_m."""
    if run.azimuthal == "chord":
        for i in run.lanes("core") + run.lanes("mirror") + run.lanes("stress"):
            ref = reference_chord(run.batch.value(i, "friction"), run.batch.value(i, "fill"))
            for k in FEATURES:
                assert abs(run.feature(k, i) / R - ref[k]) < 1e-14
            assert abs(float(run.out["axial"]["V_disp"][i]) - _v_disp_chord(run, i)) < 1e-15
        return
    for i in run.lanes("flat"):
        assert abs(float(run.out["axial"]["V_disp"][i])) < 1e-12
    groups = {}
    for i in run.lanes("limit"):
        groups.setdefault((run.batch.value(i, "friction"), run.batch.info[i]["order"]), []).append(i)
    assert groups
    for (mu, order), (i, j) in groups.items():
        assert run.batch.info[j]["Lambda"] == 10 * run.batch.info[i]["Lambda"]
        chord = reference_chord(mu, run.batch.value(i, "fill"))
        e_az = [max(abs(run.feature(k, m) / R - chord[k]) for k in FEATURES) for m in (i, j)]
        e_ax = [abs(float(run.out["axial"]["V_disp"][m]) - _v_disp_chord(run, m)) / R for m in (i, j)]
        for e in (e_az, e_ax):
            assert 0.8 * 10**order < e[0] / e[1] < 1.2 * 10**order, (mu, order, e_az, e_ax)


def test_derivatives_against_central_differences(run):
    """``simulate``'s sensitivities (jacfwd through the implicit-function JVP) of y_mid, y_end and
    V_disp against central differences of lanes of the same batch (relative step 1e-4)."""
    sens, out = run.out["sensitivities"], run.out
    fd_lanes = {run.batch.info[i]["fd"]: i for i in run.lanes("fd_fd")}
    values = {"y_mid": out["azimuthal"]["y_mid"], "y_end": out["azimuthal"]["y_end"], "V_disp": out["axial"]["V_disp"]}
    worst = 0.0
    assert run.lanes("fd")
    for base in run.lanes("fd"):
        for f in run.spec.sens:
            x0 = run.batch.value(base, f)
            p, m = fd_lanes[(base, f, 1.0)], fd_lanes[(base, f, -1.0)]
            for o, v in values.items():
                # d output / d ln input (m): the effect of a unit relative change of the input
                fd = (float(v[p]) - float(v[m])) / (2 * H_FD)
                ad = float(sens[o][f][base]) * x0
                worst = max(worst, abs(ad - fd) / max(abs(fd), 1e-6))
                assert abs(ad - fd) <= 1e-5 * abs(fd) + 1e-10, (o, f, ad, fd)
    print(f"{run.id}: worst relative difference jacfwd vs central differences {worst:.2e}")


def test_rajchenbach_exponent_derivative(run):
    """d (y_mid, y_end, V_disp) / d flux_exponent from the sensitivities against the independent
    SciPy reference's derivative (Richardson central differences of rtol-1e-13 solves,
    ``reference_rajchenbach_exponent_derivative``), at Table I (n = 1/2) and at n = 0.8, to 1e-6
    relative. The n-tangent has a c^(1/n) ln c term at the shell, which steps uniform in lambda
    did not resolve: d y_end / d n was 1.8e-5 relative off with these adaptive settings (3.3e-4
    with the default ones); the graded lambda segment (``shell_grading``) measures 7e-9 (both)."""
    if "flux_exponent" not in run.spec.sens:
        pytest.skip("no flux_exponent in this pair")
    sens, out = run.out["sensitivities"], run.out
    values = {"y_mid": out["azimuthal"]["y_mid"], "y_end": out["azimuthal"]["y_end"], "V_disp": out["axial"]["V_disp"]}
    assert len(run.lanes("fd")) == 2
    for base in run.lanes("fd"):
        n, Ri, Li = (run.batch.value(base, f) for f in ("flux_exponent", "radius", "length"))
        mu, fill = run.batch.value(base, "friction"), run.batch.value(base, "fill")
        ref = reference_rajchenbach_exponent_derivative(_lambda_ref(run, base), mu, fill, n=n)
        want = {
            "y_mid": ref["y_mid"] * Ri,
            "y_end": ref["y_end"] * Ri,
            "V_disp": (ref["y_end"] - ref["y_mid"]) * Li / (8 * math.pi),  # Eq. [2]: dY L / (8 pi) in units of R
        }
        for o in values:
            ad = float(sens[o]["flux_exponent"][base])
            assert abs(ad - want[o]) <= 1e-6 * abs(want[o]), (n, o, ad, want[o], ad / want[o] - 1)


def test_lane_isolation(run):
    """Bad lanes swapped into the batch (unknown values, out-of-range or overturning parameters)
    report invalid_input with NaN outputs and leave every other lane bit-identical."""
    a, b = run.out, run.swapped
    good = np.setdiff1d(np.arange(len(run.batch.rows)), run.bad)
    assert (np.asarray(b["status"])[run.bad] == 2).all(), np.asarray(b["status"])[run.bad]
    for k in FEATURES:
        assert np.isnan(np.asarray(b["azimuthal"][k])[run.bad]).all()
    leaves_a, tree_a = jax.tree_util.tree_flatten(a)
    leaves_b, tree_b = jax.tree_util.tree_flatten(b)
    assert tree_a == tree_b
    for la, lb in zip(leaves_a, leaves_b):
        la, lb = np.asarray(la), np.asarray(lb)
        assert np.array_equal(la[good], lb[good], equal_nan=True)


# ------------------------------------------------------------------------------ bad input through a scene
BAD_SCENES = [
    ("unknown_azimuthal", '[model]\nazimuthal = "zick"\n', ["model.azimuthal", "zick", ", ".join(catalogue.AZIMUTHAL)]),
    ("unknown_axial", '[model]\naxial = "endwall"\n', ["model.axial", "endwall", ", ".join(catalogue.AXIAL)]),
    (
        "table_of_unselected_model",
        '[model]\nazimuthal = "zik"\n[model.rajchenbach]\nflux_coefficient = 0.2\n',
        ["model.rajchenbach", "does not select", "zik"],
    ),
    (
        "parameter_of_another_model",
        '[model]\nazimuthal = "rajchenbach"\n[model.rajchenbach]\nwall_decay_length = 0.1\n',
        ["model.rajchenbach.wall_decay_length", "end_wall", "flux_coefficient, flux_exponent"],
    ),
    (
        "exponent_out_of_range",
        '[model]\nazimuthal = "rajchenbach"\n[model.rajchenbach]\nflux_exponent = 1.5\n',
        ["model.rajchenbach.flux_exponent = 1.5", "(0, 1]"],
    ),
    (
        "rajchenbach_overturns",
        '[model]\nazimuthal = "rajchenbach"\n[model.rajchenbach]\nflux_coefficient = 0.01\n',
        ["model.rajchenbach.flux_coefficient = 0.01", "overturn"],
    ),
    (
        "wall_angle_out_of_range",
        '[model]\naxial = "end_wall"\n[model.end_wall]\nwall_repose_angle = 95.0\n',
        ["model.end_wall.wall_repose_angle = 95", "90"],
    ),
    (
        "decay_length_out_of_range",
        '[model]\naxial = "end_wall"\n[model.end_wall]\nwall_decay_length = -0.1\n',
        ["model.end_wall.wall_decay_length = -0.1", "valid range"],
    ),
]


@pytest.mark.parametrize("scene, expected", [pytest.param(s, e, id=i) for i, s, e in BAD_SCENES])
def test_bad_model_input_through_a_scene(tmp_path, capsys, no_compile, scene, expected):
    path = tmp_path / "scene.toml"
    path.write_text(scene)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2
    assert not out.exists() and captured.out == ""
    assert "Traceback" not in captured.err
    lines = captured.err.strip("\n").split("\n")
    assert len(lines) == 1, captured.err
    line = lines[0]
    assert line.startswith("jaxdrum run: error: ") and str(path) in line
    for text in expected:
        assert text in line, f"{text!r} not in {line!r}"


def _model_scene(name, table):
    """A scene selecting model ``name`` (the other kind at its default) with ``[model.<name>]`` ``table``."""
    lines = [f"{k} = {v!r}" for k, v in table.items()]
    return "\n".join(["[model]", f'{catalogue.kind_of(name)} = "{name}"', f"[model.{name}]", *lines, ""])


@pytest.mark.parametrize(
    "name, field, value, text", [pytest.param(*c, id=f"{c[0]}.{c[1]}") for c in catalogue.out_of_range_cases()]
)
def test_every_model_parameter_out_of_range_through_a_scene(tmp_path, capsys, no_compile, name, field, value, text):
    """Every parameter of every catalogued model, out of its range in the model's own scene table:
    one line naming the key and the value, exit status 2, nothing written or compiled."""
    test_bad_model_input_through_a_scene(
        tmp_path, capsys, no_compile, _model_scene(name, {field: value}), [f"model.{name}.{field} = {value:g}", text]
    )


@pytest.mark.parametrize("name", [n for n in catalogue.REGISTERED if MODELS[n].out_of_range])
def test_every_model_table_of_an_unselected_model_is_refused(tmp_path, capsys, no_compile, name):
    """A ``[model.<name>]`` table (its first parameter at the default) in a scene that selects
    another model of its kind: one line naming the table, "does not select" and the selected model."""
    kind = catalogue.kind_of(name)
    other = next(n for n in (catalogue.AZIMUTHAL if kind == "azimuthal" else catalogue.AXIAL) if n != name)
    f = next(iter(MODELS[name].out_of_range))
    scene = f'[model]\n{kind} = "{other}"\n[model.{name}]\n{f} = {float(getattr(BASE, f))!r}\n'
    test_bad_model_input_through_a_scene(
        tmp_path, capsys, no_compile, scene, [f"model.{name}", "does not select", other]
    )


def test_rajchenbach_overturning_bound_matches_the_reference():
    """jaxdrum's overturning bound on C (the scene check), omega R^2 / (2 (pi/2 - atan mu)^n), is
    the reference's validity condition (1/Lambda_R)^(1/n) < pi/2 - atan mu, Lambda_R = 2 C / (omega R^2)."""
    from jaxdrum._azimuthal import overturn_coefficient

    for frac, mu, n in ((0.6, 0.4, 0.5), (0.85, 0.9, 1.0), (0.2, 0.0, 0.3)):
        omega = frac * WC
        c = float(overturn_coefficient(omega, R, mu, n))
        assert c == pytest.approx(_overturn_C(frac, mu, n), rel=1e-14)
        assert not rajchenbach_valid(reference_lambda_rajchenbach(c * (1 - 1e-9), omega, R), mu, n)
        assert rajchenbach_valid(reference_lambda_rajchenbach(c * (1 + 1e-9), omega, R), mu, n)
