"""The flowing-layer models (issue 19): ``flowing_layer`` and its inertia-free limit ``taberlet``.

* agreement with the SciPy reference (tests/reference.py: slope from the implicit law by brentq at
  every point, arc-length branches with a shell event, brentq on the fill) to 1e-8 R on y_mid,
  y_end, x_start and on h(x) along the surface, with the error estimate bounding the actual error;
* flowing_layer -> taberlet as omega -> 0, at the order the derivation predicts (J ~ omega);
* hard cases (omega -> 0, fill 0.05 and 0.95, L -> infinity, L = 3 d): finite, status ok, and the
  reported error bounds the reference's;
* derivatives with respect to every input the model reads (chi, mu_w, mu0, omega, fill, R, L, d, g)
  against central differences taken from lanes of the same batch;
* a bad [model.flowing_layer] value: one line, exit 2, nothing written.

Cost: ONE compiled program (module-scoped fixture), vmapped over every lane of every check: the
solve with default settings (its fallback tiers included), forward-mode tangents (``jax.jvp``, one
input direction per lane: the gradient lanes carry a unit tangent, the others zero) and the layer
profile h(x), u(x), q(x) of ``_LayerLaw.profile``. The taberlet lanes are the same program with the
inertia number J = ``FlowingLayer.extra`` multiplied by 0 (Taberlet's law is J = 0: checked
against the ``Taberlet`` class on one compiled shot, ``test_taberlet_class_is_the_zero_inertia_law``).
Measured cold (empty compilation cache, 2 shared cores, user CPU of the whole file): 82 s (76 s the
fixture); before this layout (two vmapped programs, one jacfwd of a single lane and an un-jitted
``jaxdrum.layer_profile``) 155 s, 464 s of wall time on the loaded machine.
"""

from __future__ import annotations

import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reference import layer_groups, reference_layer_surface

from jaxdrum import INPUT_FIELDS, FlowingLayer, Inputs, SolverSettings, Taberlet
from jaxdrum._inputs.validate import inputs_in_range
from jaxdrum._solve.core import solve_surface
from jaxdrum._solve.schemes import primary
from jaxdrum.cli import main

G = 9.81
#: the DEM drum of notebooks/dem_validation (R = 20 d, L = 6.7 d), 30 % of critical, fill 0.35
DEM = dict(radius=0.02, length=0.0067, particle_diameter=0.001, fill=0.35, friction=0.4, gravity=G)
DEM["speed"] = 0.3 * math.sqrt(G / DEM["radius"])
FEATURES = ("y_mid", "y_end", "x_start")
READS = (
    "rheology_coefficient",
    "end_wall_friction",
    "friction",
    "speed",
    "fill",
    "radius",
    "length",
    "particle_diameter",
    "gravity",
)
H_FD = 1e-5
N_PROFILE = 41
LAW = FlowingLayer()
SETTINGS = SolverSettings()

CASES = {
    "dem30": {},
    "dem60": dict(speed=0.6 * math.sqrt(G / 0.02)),
    "chi_mu": dict(rheology_coefficient=0.8, end_wall_friction=0.25, friction=0.6, fill=0.5),
    "slow": dict(speed=1e-4 * math.sqrt(G / 0.02)),
    "fill05": dict(fill=0.05),
    "fill95": dict(fill=0.95),
    "long": dict(length=20.0),
    "thin": dict(length=0.003),
}
LIMIT = {f"limit{e}": dict(speed=10.0**-e * math.sqrt(G / 0.02)) for e in (2, 3)}
BASE = {f: float(getattr(Inputs(), f)) for f in INPUT_FIELDS} | DEM


def _rows():
    """(row of inputs, inertia switch, tangent field or None, tag) of every lane."""
    lanes = []
    for tag, change in {**CASES, **LIMIT}.items():
        lanes.append(({**BASE, **change}, 1.0, None, tag))
    for tag, change in {"dem30": {}, **LIMIT}.items():  # the same inputs with J = 0: taberlet
        lanes.append(({**BASE, **change}, 0.0, None, ("taberlet", tag)))
    for f in READS:
        lanes.append((dict(BASE), 1.0, f, ("tangent", f)))
        for sign in (1, -1):
            row = dict(BASE)
            row[f] = BASE[f] * (1 + sign * H_FD)
            lanes.append((row, 1.0, None, (f, sign)))
    return lanes


def _lane(x, dx, inertia):
    """One lane: the surface of inputs x (vector over INPUT_FIELDS, SI) by the flowing-layer law
    with J scaled by ``inertia``, as ``jaxdrum.azimuthal`` solves it (NaN Lambda out of range),
    features in units of R with their tangents along dx, and the layer profile."""

    def solve(x):
        inputs = Inputs(**{f: x[i] for i, f in enumerate(INPUT_FIELDS)})
        lam = jnp.where(inputs_in_range(inputs), LAW.lumped(inputs), jnp.nan)
        surf = solve_surface(lam, inputs.friction, inputs.fill, SETTINGS, LAW, LAW.extra(inputs) * inertia)
        aux = jnp.stack([surf.status, surf.fallback, surf.error, surf.inflection_distance])
        return jnp.stack([surf.y_mid, surf.y_end, surf.x_start]), jax.lax.stop_gradient(aux.astype(x.dtype))

    (feats, aux), (dfeats, _) = jax.jvp(solve, (x,), (dx,))
    inputs = Inputs(**{f: x[i] for i, f in enumerate(INPUT_FIELDS)})
    tier = jnp.round(aux[1]).astype(jnp.int32)
    prof = LAW.profile(aux[3], inputs, tier, N_PROFILE, SETTINGS)
    return feats, dfeats, aux, prof


@pytest.fixture(scope="module")
def layer():
    """Every lane in one compiled, vmapped program: {tag: dict of the features (units of R), their
    tangents ``d_<feature>``, status, fallback, error (R), d (R) and the profile} and {tag: row}."""
    lanes = _rows()
    x = np.array([[row[f] for f in INPUT_FIELDS] for row, *_ in lanes])
    dx = np.zeros_like(x)
    for i, (_, _, f, _) in enumerate(lanes):
        if f is not None:
            dx[i, INPUT_FIELDS.index(f)] = 1.0
    inertia = np.array([lane[1] for lane in lanes])
    fn = jax.jit(jax.vmap(_lane))
    feats, dfeats, aux, prof = jax.device_get(fn(jnp.asarray(x), jnp.asarray(dx), jnp.asarray(inertia)))
    res, rows = {}, {}
    for i, (row, _, _, tag) in enumerate(lanes):
        out = {k: feats[i, j] for j, k in enumerate(FEATURES)}
        out.update({f"d_{k}": dfeats[i, j] for j, k in enumerate(FEATURES)})
        out.update(status=int(aux[i, 0]), fallback=int(aux[i, 1]), error=aux[i, 2], d=aux[i, 3])
        out["profile"] = {k: v[i] for k, v in prof.items()}
        res[tag], rows[tag] = out, row
    return res, rows


def _groups(row):
    return layer_groups(
        row["radius"],
        row["length"],
        row["particle_diameter"],
        row["gravity"],
        row["speed"],
        row["friction"],
        row["end_wall_friction"],
        row["rheology_coefficient"],
    )


@pytest.fixture(scope="module")
def dem30_reference(layer):
    row = layer[1]["dem30"]
    lam, J = _groups(row)
    return reference_layer_surface(lam, row["friction"], J, row["fill"])


@pytest.mark.parametrize("tag", ["dem30", "dem60", "chi_mu", "fill05", "fill95", "long", "thin", "slow"])
def test_agreement_with_the_scipy_reference_and_true_status(layer, dem30_reference, tag):
    res, rows = layer
    row, got = rows[tag], res[tag]
    assert got["status"] == 0, got
    lam, J = _groups(row)
    ref = dem30_reference if tag == "dem30" else reference_layer_surface(lam, row["friction"], J, row["fill"])
    for k in FEATURES:
        err = abs(got[k] - ref[k])
        assert err < 1e-8, (tag, k, got[k], ref[k])
        assert err <= got["error"] + 1e-12, (tag, k, err, got["error"])  # the estimate bounds it


def test_layer_thickness_along_the_surface_matches_the_reference(layer, dem30_reference):
    res, rows = layer
    row, prof = rows["dem30"], res["dem30"]["profile"]
    lam, _ = _groups(row)
    ref = dem30_reference
    R, L, mw = row["radius"], row["length"], row["end_wall_friction"]
    x, h = prof["x"] / R, prof["h"]
    assert x.shape == (N_PROFILE,) and np.all(np.diff(x) > 0)
    inner = slice(6, -6)  # h ~ c^(2/7) is not Lipschitz at the shell: compare away from it
    for xi, hi in zip(x[inner], h[inner], strict=True):
        yr = ref["y_of_x"](xi)
        h_ref = L * ((1.0 - xi * xi - yr * yr) / lam) ** (2.0 / 7.0) / mw
        assert abs(hi - h_ref) / R < 1e-8, (xi, hi, h_ref)
    # the layer and its velocity: positive inside, zero on the shell; q = h u
    u, q = prof["u"], prof["q"]
    # (on the shell c ~ (r^2 - 1) / Lambda ~ 1e-11 amplifies to h ~ c^(2/7) ~ 1e-3 L / mu_w)
    assert h[0] < 2e-3 * R and h[-1] < 2e-3 * R and np.all(h[1:-1] > h[0])
    np.testing.assert_allclose(h[1:-1] * u[1:-1], q[1:-1], rtol=1e-12)


def test_flowing_layer_tends_to_taberlet_as_omega_vanishes(layer):
    """J ~ omega and the inertia term ~ J c^(3/7) with c ~ 1/omega: the difference falls like
    omega^(10/7), a factor 27 per decade; taberlet itself differs from the chord like omega^(2/7)."""
    a = layer[0]
    diff = {e: abs(a[f"limit{e}"]["y_end"] - a[("taberlet", f"limit{e}")]["y_end"]) for e in (2, 3)}
    assert diff[3] < 2e-3
    ratio = diff[2] / diff[3]
    assert 15 < ratio < 45, (diff, ratio)
    assert a["limit3"]["status"] == 0 and a[("taberlet", "limit3")]["status"] == 0


def test_taberlet_agrees_with_the_reference(layer):
    res, rows = layer
    got, row = res[("taberlet", "dem30")], rows[("taberlet", "dem30")]
    assert got["status"] == 0
    lam, _ = _groups(row)
    ref = reference_layer_surface(lam, row["friction"], 0.0, row["fill"])
    for k in FEATURES:
        assert abs(got[k] - ref[k]) < 1e-8


def test_taberlet_class_is_the_zero_inertia_law(layer):
    """The ``Taberlet`` class (no extra parameters) shoots the same branches as the flowing-layer
    law with J = 0 (the batch's taberlet lanes), on the primary scheme: one small compiled shot."""
    res, rows = layer
    row = rows[("taberlet", "dem30")]
    inputs = Inputs(**row).as_arrays()
    lam, d = Taberlet().lumped(inputs), res[("taberlet", "dem30")]["d"]
    assert float(lam) == pytest.approx(float(LAW.lumped(inputs)), rel=1e-15)
    assert Taberlet().extra(inputs).shape == (0,)

    def shoot(law, k):
        return law.shoot_branches(d, lam, inputs.friction, k, primary(SETTINGS, law))[0]

    both = jax.jit(lambda: (shoot(Taberlet(), jnp.zeros((0,))), shoot(LAW, jnp.zeros((1,)))))()
    np.testing.assert_array_equal(np.asarray(both[0]), np.asarray(both[1]))
    assert np.all(np.isfinite(np.asarray(both[0])))


def test_derivatives_against_central_differences(layer):
    res, _ = layer
    for name in READS:
        plus, minus, tangent = res[(name, 1)], res[(name, -1)], res[("tangent", name)]
        assert tangent["status"] == 0
        step = 2 * H_FD * BASE[name]
        for k in FEATURES:
            fd = (plus[k] - minus[k]) / step
            jmax = max(abs(res[("tangent", n)][f"d_{k}"]) for n in READS)  # the Jacobian's row
            scale = max(abs(fd), 1e-2 * jmax)
            assert abs(tangent[f"d_{k}"] - fd) < 2e-4 * scale, (name, k, tangent[f"d_{k}"], fd)


BAD = [
    (
        '[model]\nazimuthal = "flowing_layer"\n[model.flowing_layer]\nend_wall_friction = -0.1\n',
        ["model.flowing_layer.end_wall_friction = -0.1", "valid range"],
    ),
    (
        '[model]\nazimuthal = "flowing_layer"\n[model.flowing_layer]\nrheology_coefficient = 0.0\n',
        ["model.flowing_layer.rheology_coefficient = 0", "valid range"],
    ),
    ('[model]\nazimuthal = "zik"\n[model.flowing_layer]\nrheology_coefficient = 0.5\n', ["flowing_layer", "zik"]),
]


@pytest.mark.parametrize("scene, expected", BAD)
def test_bad_flowing_layer_value_through_a_scene(tmp_path, capsys, no_compile, scene, expected):
    path = tmp_path / "scene.toml"
    path.write_text(scene)
    out = tmp_path / "out"
    rc = main(["run", str(path), "--out", str(out)])
    captured = capsys.readouterr()
    assert rc == 2 and not out.exists() and captured.out == ""
    lines = captured.err.strip("\n").split("\n")
    assert len(lines) == 1, captured.err
    for text in expected:
        assert text in lines[0], (text, lines[0])


def test_fit_scene_accepts_the_flowing_layer_parameters(tmp_path):
    """``[fit] parameters`` with the flowing layer's mu_w and chi and ``[model] azimuthal =
    "flowing_layer"`` parse into a calibration of those fields from the scene's values (no
    compile); before they were registered as fittable, "cannot be fitted"."""
    import fitting

    xs = (Path(__file__).resolve().parents[2] / "fitting" / "data" / "synthetic_xs_30pct.csv").read_text()
    (tmp_path / "a.csv").write_text(xs)
    (tmp_path / "cal.toml").write_text(
        '[drum]\nradius = 0.15\nlength = 0.30\n[material]\nfriction = 0.3\n[model]\nazimuthal = "flowing_layer"\n'
        "[model.flowing_layer]\nend_wall_friction = 0.3\nrheology_coefficient = 0.7\n[operation]\nfill = 0.35\n"
        '[fit]\nparameters = ["end_wall_friction", "rheology_coefficient", "friction"]\n'
        '[[experiment]]\ncritical_speed_fraction = 0.3\nazimuthal_profile = "a.csv"\n'
    )
    cal = fitting.load_calibration(tmp_path / "cal.toml")
    assert cal.parameters == ("end_wall_friction", "rheology_coefficient", "friction")
    np.testing.assert_allclose(cal.start, [0.3, 0.7, 0.3])
    assert cal.models.names[0] == "flowing_layer"
    assert fitting.DEFAULT_PARAMETERS["flowing_layer"] == cal.parameters
