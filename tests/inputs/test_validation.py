"""Bad input gets a clear error, before any compile, and nothing is written (issue 5).

Every invalid scene below goes through the CLI (``jaxdrum.cli.main``): exit code 2, exactly one
line on stderr that names the key, the value and the valid range, no traceback, no output
directory, nothing traced or compiled. The API path (``jaxdrum.validate_inputs``) raises
``InputError`` with the same message. Outputs appear whole or not at all. Regimes and validity
warnings reach the results.
"""

from __future__ import annotations

import csv
import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxdrum
import jaxdrum._outputs.plots
import jaxdrum._outputs.results
from jaxdrum import InputError, Inputs, validate_inputs
from jaxdrum._inputs.params import REGIME_BOUNDS, WARNINGS, validity_warnings
from jaxdrum._inputs.validate import RANGES, inputs_in_range
from jaxdrum.cli import main

WC = math.sqrt(9.81 / 0.238)  # critical speed of Table I, rad/s
SQRT3 = repr(math.sqrt(3.0))


def _run_cli(tmp_path, capsys, scene_text: str | bytes | None, *, name="scene.toml"):
    """Run ``jaxdrum run`` on a scene; return (exit code, stderr); check that nothing was written."""
    scene = tmp_path / name
    if isinstance(scene_text, bytes):
        scene.write_bytes(scene_text)
    elif scene_text is not None:
        scene.write_text(scene_text)
    before = sorted(p.name for p in tmp_path.iterdir())
    out = tmp_path / "out"
    rc = main(["run", str(scene), "--out", str(out)])
    captured = capsys.readouterr()
    assert not out.exists(), "an output directory was written"
    assert sorted(p.name for p in tmp_path.iterdir()) == before, "a file or temporary directory was left behind"
    assert captured.out == ""
    return rc, captured.err


def _one_line(err: str) -> str:
    assert "Traceback" not in err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith("jaxdrum run: error: ")
    return lines[0]


# (id, scene, substrings the message must contain)
INVALID_SCENES = [
    (
        "mu_sqrt3",
        f"[material]\nfriction = {SQRT3}\n",
        ["material.friction = " + SQRT3, "[0, sqrt(3)", "three real roots"],
    ),
    ("mu_2", "[material]\nfriction = 2.0\n", ["material.friction = 2.0", "valid range is [0, sqrt(3) = 1.7320508)"]),
    ("mu_negative", "[material]\nfriction = -0.1\n", ["material.friction = -0.1", "[0, sqrt(3)"]),
    ("fill_zero", "[operation]\nfill = 0\n", ["operation.fill = 0", "valid range is (0, 1)"]),
    ("fill_one", "[operation]\nfill = 1.0\n", ["operation.fill = 1.0", "valid range is (0, 1)"]),
    ("fill_negative", "[operation]\nfill = -0.2\n", ["operation.fill = -0.2", "(0, 1)"]),
    ("fill_above", "[operation]\nfill = 1.5\n", ["operation.fill = 1.5", "(0, 1)"]),
    ("radius_zero", "[drum]\nradius = 0.0\n", ["drum.radius = 0.0 m", "must be > 0", "(0, inf) m"]),
    ("radius_negative", "[drum]\nradius = -0.238\n", ["drum.radius = -0.238 m", "must be > 0"]),
    ("length_zero", "[drum]\nlength = 0\n", ["drum.length = 0 m", "must be > 0"]),
    (
        "viscosity_zero",
        "[material]\ngranular_viscosity = 0.0\n",
        ["material.granular_viscosity = 0.0 Pa s", "must be > 0", "(0, inf) Pa s"],
    ),
    (
        "viscosity_negative",
        "[material]\ngranular_viscosity = -0.006\n",
        ["material.granular_viscosity = -0.006 Pa s", "must be > 0"],
    ),
    ("density_zero", "[material]\nparticle_density = 0\n", ["material.particle_density = 0 kg/m^3", "must be > 0"]),
    (
        "density_negative",
        "[material]\nparticle_density = -2500.0\n",
        ["material.particle_density = -2500.0 kg/m^3", "must be > 0"],
    ),
    ("diameter_zero", "[material]\nparticle_diameter = 0.0\n", ["material.particle_diameter = 0.0 m", "must be > 0"]),
    (
        "layer_depth_negative",
        "[material]\nlayer_depth = -1.3\n",
        ["material.layer_depth = -1.3 particle diameters", "must be > 0"],
    ),
    (
        "solids_fraction_zero",
        "[material]\nsolids_fraction = 0.0\n",
        ["material.solids_fraction = 0.0", "valid range is (0, 1]"],
    ),
    (
        "solids_fraction_above",
        "[material]\nsolids_fraction = 1.2\n",
        ["material.solids_fraction = 1.2", "valid range is (0, 1]"],
    ),
    (
        "repose_angle_90",
        "[material]\nrepose_angle = 90.0\n",
        ["material.repose_angle = 90.0 degrees", "[0, 90) degrees"],
    ),
    ("gravity_zero", "[environment]\ngravity = 0.0\n", ["environment.gravity = 0.0 m/s^2", "must be > 0"]),
    (
        "speed_at_critical",
        f"[operation]\nspeed = {WC!r}\n",
        [
            f"operation.speed = {WC!r} rad/s",
            "at or above the critical speed",
            "centrifuges",
            "valid range is (0, 6.42016) rad/s",
        ],
    ),
    (
        "speed_above_critical",
        "[operation]\nspeed = 10.0\n",
        ["operation.speed = 10.0 rad/s", "critical speed sqrt(g/R) = 6.42016 rad/s"],
    ),
    ("speed_zero", "[operation]\nspeed = 0.0\n", ["operation.speed = 0.0 rad/s", "must be > 0"]),
    (
        "fraction_one",
        "[operation]\ncritical_speed_fraction = 1.0\n",
        ["operation.critical_speed_fraction = 1.0", "valid range is (0, 1)", "centrifuges"],
    ),
    (
        "fraction_above",
        "[operation]\ncritical_speed_fraction = 1.3\n",
        ["operation.critical_speed_fraction = 1.3", "(0, 1)"],
    ),
    (
        "fraction_zero",
        "[operation]\ncritical_speed_fraction = 0\n",
        ["operation.critical_speed_fraction = 0", "(0, 1)"],
    ),
    (
        "speed_and_fraction",
        "[operation]\nspeed = 2.0\ncritical_speed_fraction = 0.5\n",
        ["exactly one of speed (rad/s) and critical_speed_fraction", "speed = 2.0", "critical_speed_fraction = 0.5"],
    ),
    (
        "speed_and_swept_fraction",
        '[operation]\nspeed = 2.0\n[sweep]\n"operation.critical_speed_fraction" = [0.2, 0.4]\n',
        ["exactly one of speed", "operation.critical_speed_fraction swept"],
    ),
    ("both_swept", '[sweep]\n"operation.speed" = [1.0]\n"operation.critical_speed_fraction" = [0.2]\n', ["not both"]),
    ("nan", "[operation]\nfill = nan\n", ["operation.fill = nan", "must be a finite number", "(0, 1)"]),
    ("inf", "[drum]\nradius = inf\n", ["drum.radius = inf m", "must be a finite number"]),
    # unknown or misspelt tables and keys: the closest valid name
    (
        "table_misspelt",
        "[operaton]\nfill = 0.3\n",
        ["[operaton]: unknown table", "did you mean 'operation'?", "valid tables: drum, material"],
    ),
    ("table_unknown", "[physics]\ng = 9.81\n", ["[physics]: unknown table", "valid tables"]),
    (
        "key_misspelt",
        "[operation]\nfil = 0.3\n",
        ["operation.fil: unknown key", "did you mean 'fill'?", "valid keys of [operation]"],
    ),
    (
        "key_misspelt_2",
        "[material]\nparticle_densty = 2500\n",
        ["material.particle_densty: unknown key", "did you mean 'particle_density'?"],
    ),
    ("key_alias", "[material]\nmu = 0.4\n", ["material.mu: unknown key", "did you mean 'friction'?"]),
    ("key_partial", "[material]\nviscosity = 0.006\n", ["did you mean 'granular_viscosity'?"]),
    ("key_wrong_table", "[drum]\nfill = 0.3\n", ["drum.fill: unknown key", "fill belongs in [operation]"]),
    ("key_top_level", "fill = 0.3\n", ["fill = 0.3", "not at the top level", "put it in [operation]"]),
    ("simulate_key", '[simulate]\nefects = ["axial"]\n', ["simulate.efects: unknown key", "did you mean 'effects'?"]),
    ("simulate_effect", '[simulate]\neffects = ["axail"]\n', ["unknown effect 'axail'", "did you mean 'axial'?"]),
    (
        "simulate_accuracy",
        '[simulate]\naccuracy = "hihg"\n',
        ["simulate.accuracy = 'hihg'", "fast, default, high", "did you mean 'high'?"],
    ),
    (
        "simulate_sensitivity",
        '[simulate]\nsensitivities = ["eat"]\n',
        ["simulate.sensitivities", "unknown input 'eat'", "did you mean"],
    ),
    (
        "sweep_key",
        '[sweep]\n"operation.fil" = [0.2, 0.3]\n',
        ['sweep."operation.fil": not a sweepable key', "did you mean 'operation.fill'?"],
    ),
    (
        "sweep_short_key",
        "[sweep]\nfill = [0.2, 0.3]\n",
        ['sweep."fill": not a sweepable key', "did you mean 'operation.fill'?"],
    ),
    # wrong types
    (
        "string_for_number",
        '[operation]\nfill = "0.3"\n',
        ["operation.fill = '0.3'", "must be a number, got a string", "without quotes"],
    ),
    ("word_for_number", '[drum]\nradius = "big"\n', ["drum.radius = 'big'", "must be a number, got a string"]),
    ("list_for_scalar", "[operation]\nfill = [0.2, 0.3]\n", ["operation.fill = [0.2, 0.3]", "got a list", "[sweep]"]),
    ("table_for_number", "[drum.radius]\nvalue = 0.2\n", ["drum.radius", "must be a number, got a table"]),
    ("bool_for_number", "[operation]\nfill = true\n", ["operation.fill = True", "got a boolean"]),
    ("date_for_number", "[drum]\nradius = 2024-01-01\n", ["drum.radius", "must be a number, got date"]),
    ("scalar_for_table", "drum = 0.238\n", ["drum = 0.238", "must be a table [drum]"]),
    (
        "sweep_not_list",
        '[sweep]\n"operation.fill" = 0.3\n',
        ['sweep."operation.fill" = 0.3', "non-empty list of numbers"],
    ),
    ("sweep_empty", '[sweep]\n"operation.fill" = []\n', ["non-empty list"]),
    (
        "sweep_string",
        '[sweep]\n"operation.fill" = [0.2, "0.3"]\n',
        ["sweep.\"operation.fill\"[1] = '0.3'", "must be a number"],
    ),
    (
        "sweep_mode",
        '[sweep]\nmode = "product"\n"operation.fill" = [0.2]\n',
        ["sweep.mode = 'product'", '"grid" or "zip"'],
    ),
    ("n_steps_type", '[simulate]\nn_steps = "many"\n', ["simulate.n_steps = 'many'", "integer in [2, 100000]"]),
    ("n_steps_one", "[simulate]\nn_steps = 1\n", ["simulate.n_steps = 1", "integer in [2, 100000]"]),
    ("n_steps_float", "[simulate]\nn_steps = 48.0\n", ["simulate.n_steps = 48.0", "integer"]),
    (
        "accuracy_list",
        '[simulate]\naccuracy = ["high"]\n',
        ["simulate.accuracy = ['high']", "must be one of fast, default, high"],
    ),
    (
        "axial_points_unused",
        '[simulate]\neffects = ["azimuthal", "axial"]\naxial_points = 51\n',
        ["simulate.axial_points = 51", "only the chou_lee effect uses it"],
    ),
    (
        "settings_unknown",
        "[simulate.settings]\ntoll = 1e-6\n",
        ["simulate.settings.toll: unknown key", "did you mean 'tol'?"],
    ),
    ("settings_range", "[simulate.settings]\ntol = 2.0\n", ["simulate.settings: tol = 2.0 must be in (0, 1)"]),
    ("settings_bool", "[simulate.settings]\nfallback = 1\n", ["simulate.settings.fallback = 1", "true or false"]),
    (
        "rtol_with_fixed_steps",
        "[simulate]\nn_steps = 48\nrtol = 1e-8\n",
        ["simulate.rtol = 1e-08", "adaptive steps only"],
    ),
    # values in sweeps, and cases of a sweep
    (
        "sweep_value_range",
        '[sweep]\n"operation.fill" = [0.3, 1.2]\n',
        ['sweep."operation.fill"[1] = 1.2', "valid range is (0, 1)"],
    ),
    (
        "sweep_fraction_range",
        '[sweep]\n"operation.critical_speed_fraction" = [0.5, 1.0]\n',
        ['sweep."operation.critical_speed_fraction"[1] = 1.0', "(0, 1)"],
    ),
    (
        "sweep_case_above_critical",
        '[operation]\nspeed = 5.0\n[sweep]\n"drum.radius" = [0.1, 0.2, 0.5]\n',
        [
            "sweep case 2 (drum.radius = 0.5)",
            "operation.speed = 5.0 rad/s",
            "at or above the critical speed sqrt(g/R) = 4.42945 rad/s",
        ],
    ),
    (
        "sweep_and_base",
        '[operation]\nfill = 0.3\n[sweep]\n"operation.fill" = [0.2, 0.4]\n',
        ["operation.fill = 0.3 is also swept"],
    ),
    (
        "zip_lengths",
        '[sweep]\nmode = "zip"\n"operation.fill" = [0.2, 0.4]\n"material.friction" = [0.4]\n',
        ["equal length", "operation.fill: 2"],
    ),
    (
        "sweep_too_big",
        "[sweep]\n"
        + "".join(
            f'"{k}" = [{", ".join(["0.3"] * 40)}]\n'
            for k in ("operation.fill", "material.friction", "drum.radius", "drum.length", "material.solids_fraction")
        ),
        ["cases", "more than the limit"],
    ),
]


@pytest.mark.parametrize("scene, expected", [pytest.param(s, e, id=i) for i, s, e in INVALID_SCENES])
def test_invalid_scene_fails_cleanly(tmp_path, capsys, no_compile, scene, expected):
    rc, err = _run_cli(tmp_path, capsys, scene)
    assert rc == 2
    line = _one_line(err)
    assert f"{tmp_path / 'scene.toml'}: " in line  # names the file
    for text in expected:
        assert text in line, f"{text!r} not in {line!r}"


@pytest.mark.parametrize(
    "content, expected",
    [
        pytest.param("[operation\nfill = 0.3\n", ["invalid TOML", "line 1"], id="unclosed_table"),
        pytest.param("[operation]\nfill = = 0.3\n", ["invalid TOML", "line 2"], id="bad_value"),
        pytest.param("[operation]\nfill = 0.3\nfill = 0.4\n", ["invalid TOML"], id="duplicate_key"),
        pytest.param(b"[operation]\nfill = 0.3 \xff\xfe\n", ["not a UTF-8 text file"], id="not_utf8"),
    ],
)
def test_unreadable_toml(tmp_path, capsys, no_compile, content, expected):
    rc, err = _run_cli(tmp_path, capsys, content)
    assert rc == 2
    line = _one_line(err)
    for text in expected:
        assert text in line, line


def test_missing_scene_file(tmp_path, capsys, no_compile):
    rc, err = _run_cli(tmp_path, capsys, None, name="missing.toml")
    assert rc == 2
    line = _one_line(err)
    assert "missing.toml: cannot read scene file (No such file or directory)" in line


def test_scene_is_a_directory(tmp_path, capsys, no_compile):
    (tmp_path / "scene.toml").mkdir()
    rc, err = _run_cli(tmp_path, capsys, None)
    assert rc == 2 and "cannot read scene file" in _one_line(err)


# --------------------------------------------------------------------------- API path
API_CASES = [
    ("friction", math.sqrt(3.0), "material.friction = " + SQRT3, f"[material]\nfriction = {SQRT3}\n"),
    ("fill", 1.5, "operation.fill = 1.5", "[operation]\nfill = 1.5\n"),
    ("radius", -0.238, "drum.radius = -0.238", "[drum]\nradius = -0.238\n"),
    ("length", 0.0, "drum.length = 0.0", "[drum]\nlength = 0.0\n"),
    ("granular_viscosity", -0.006, "material.granular_viscosity = -0.006", "[material]\ngranular_viscosity = -0.006\n"),
    ("particle_density", 0.0, "material.particle_density = 0.0", "[material]\nparticle_density = 0.0\n"),
    ("particle_diameter", -0.003, "material.particle_diameter = -0.003", "[material]\nparticle_diameter = -0.003\n"),
    ("layer_depth", 0.0, "material.layer_depth = 0.0", "[material]\nlayer_depth = 0.0\n"),
    ("solids_fraction", 1.01, "material.solids_fraction = 1.01", "[material]\nsolids_fraction = 1.01\n"),
    ("speed", 7.0, "operation.speed = 7.0", "[operation]\nspeed = 7.0\n"),
    ("fill", math.nan, "operation.fill = nan", "[operation]\nfill = nan\n"),
]


@pytest.mark.parametrize("field, value, scene_label, scene", API_CASES, ids=[f"{c[0]}={c[1]}" for c in API_CASES])
def test_api_raises_the_same_message(tmp_path, capsys, no_compile, field, value, scene_label, scene):
    with pytest.raises(InputError) as err:
        validate_inputs(Inputs(**{field: value}))
    api = str(err.value)
    assert "\n" not in api and api.startswith(f"{field} = ")
    rc, cli_err = _run_cli(tmp_path, capsys, scene)
    line = _one_line(cli_err)
    assert rc == 2 and scene_label in line
    # the same message after the name: "<name> = <value> <unit>: <problem>, valid range is ..."
    assert line.split(" = ", 1)[1] == api.split(" = ", 1)[1]


def test_api_names_the_case_of_an_array():
    fills = np.array([0.2, 0.4, 1.0, 0.5])
    with pytest.raises(InputError, match=r"^fill\[2\] = 1\.0: out of range, valid range is \(0, 1\)$"):
        validate_inputs(Inputs(fill=fills))
    with pytest.raises(InputError, match=r"^speed \(case 2\) = 2\.0 rad/s: at or above the critical speed"):
        validate_inputs(Inputs(radius=np.array([0.1, 1.0, 10.0]), speed=2.0))
    with pytest.raises(InputError, match=r"different numbers of cases \(radius: 3, fill: 2\)"):
        validate_inputs(Inputs(radius=np.array([0.1, 1.0, 10.0]), fill=np.array([0.2, 0.3])))


@pytest.mark.parametrize(
    "inputs, expected",
    [
        (Inputs(fill="0.3"), "fill = '0.3': must be a number, got a string (write the number without quotes)"),
        (Inputs(fill=True), "fill = True: must be a number, got a boolean"),
        (
            Inputs(fill=[0.2, "a"]),
            "fill = [0.2, 'a']: must be a number or a 1-D array of numbers, got an array of strings",
        ),
        (Inputs(fill=np.zeros((2, 2))), "fill: must be a number or a 1-D array of cases, got an array of shape (2, 2)"),
        (Inputs(fill=None), "fill = None: must be a number, got nothing"),
        (Inputs(fill=np.array([])), "fill: an empty array, no cases"),
        ({"mu": 0.3}, "mu: unknown input (did you mean 'friction'?)"),
        ({"viscosty": 0.3}, "viscosty: unknown input (did you mean 'granular_viscosity'?)"),
    ],
    ids=["string", "bool", "mixed_list", "2d", "none", "empty", "alias", "misspelt"],
)
def test_api_wrong_types(inputs, expected):
    with pytest.raises(InputError) as err:
        validate_inputs(inputs)
    assert str(err.value).startswith(expected)


def test_api_accepts_valid_inputs():
    validate_inputs(Inputs())
    validate_inputs(Inputs().as_arrays())
    validate_inputs(Inputs(fill=np.linspace(0.001, 0.999, 7), friction=np.linspace(0.0, 1.732, 7)))
    validate_inputs({"fill": 0.2, "radius": 1.0, "speed": 0.99 * math.sqrt(9.81)})
    validate_inputs(Inputs(solids_fraction=1.0, repose_angle=0.0, friction=0.0))


def test_api_refuses_traced_values():
    with pytest.raises(TypeError, match="concrete values"):
        jax.jit(lambda f: validate_inputs(Inputs(fill=f)))(jnp.float64(0.3))


def test_traceable_mask_agrees_with_validation():
    """inputs_in_range (for unvalidated batches) and validate_inputs share one table of ranges."""
    rng = np.random.default_rng(5)
    n = 300
    fields = {f: np.full(n, float(getattr(Inputs(), f))) for f in jaxdrum.INPUT_FIELDS}
    for f in jaxdrum.INPUT_FIELDS:  # a random fifth of the cases get a probe value at or across a bound
        r = RANGES[f]
        hi = r.hi if math.isfinite(r.hi) else 1e3
        probes = [
            r.lo - 1.0,
            r.lo,
            r.lo + 1e-9,
            0.5 * (r.lo + min(hi, r.lo + 1.0)),
            hi - 1e-9,
            hi,
            hi + 1.0,
            np.nan,
            np.inf,
        ]
        rows = rng.random(n) < 0.2
        fields[f][rows] = rng.choice(probes, rows.sum())
    x = Inputs(**fields)
    mask = np.asarray(jax.jit(inputs_in_range)(x))
    for i in range(n):
        try:
            validate_inputs(Inputs(**{f: fields[f][i] for f in jaxdrum.INPUT_FIELDS}))
            valid = True
        except InputError:
            valid = False
        assert mask[i] == valid, {f: fields[f][i] for f in jaxdrum.INPUT_FIELDS}
    assert 0.02 < mask.mean() < 0.5


def test_valid_scenes_are_accepted():
    scene = jaxdrum.parse_scene(
        {
            "drum": {"radius": 1, "length": 2.0},
            "material": {"friction": 1.732},
            "operation": {"fill": 0.999, "critical_speed_fraction": 0.99},
        }
    )
    assert scene.inputs().radius.tolist() == [1.0]
    nested = jaxdrum.parse_scene({"sweep": {"operation": {"fill": [0.2, 0.4]}, "drum": {"radius": [0.1, 1.0]}}})
    assert nested.n_cases == 4 and list(nested.sweep) == ["operation.fill", "drum.radius"]
    assert nested.inputs().radius.tolist() == [0.1, 1.0, 0.1, 1.0]


# --------------------------------------------------------------------------- whole or nothing
def _fake_results(scene=None, n=1):
    """Results as run_scene would return them, without compiling anything."""
    scene = scene or jaxdrum.parse_scene({})
    x = scene.inputs()
    lam, fr = np.asarray(jaxdrum.Lambda(x)), np.asarray(jaxdrum.froude(x))
    outputs = {
        "Lambda": lam,
        "omega": np.asarray(x.speed),
        "froude": fr,
        "azimuthal.y_mid": np.full(n, -0.019),
        "azimuthal.y_end": np.full(n, 0.167),
        "azimuthal.x_start": np.full(n, -0.2),
        "azimuthal.y_start": np.full(n, -0.13),
        "azimuthal.fill": np.asarray(x.fill),
    }
    return jaxdrum.Results(
        scene=scene,
        outputs=outputs,
        varying=scene.swept_values(),
        status=np.array(["ok"] * n, dtype=object),
        regime=jaxdrum.regime(fr),
        warnings=validity_warnings(x),
    )


def _figures_fail(results):
    raise RuntimeError("figure writer failed")


def test_failed_write_leaves_nothing(tmp_path, monkeypatch):
    monkeypatch.setattr(jaxdrum._outputs.plots, "scene_figures", _figures_fail)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="figure writer failed"):
        jaxdrum.write_results(_fake_results(), out)
    assert list(tmp_path.iterdir()) == []  # no output directory, no temporary directory


def test_failed_write_keeps_previous_results(tmp_path, monkeypatch):
    out = tmp_path / "out"
    jaxdrum.write_results(_fake_results(), out, figures=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def disk_full(*args):
        raise OSError("disk full")

    monkeypatch.setattr(jaxdrum._outputs.results, "write_csv", disk_full)
    with pytest.raises(OSError, match="disk full"):
        jaxdrum.write_results(_fake_results(jaxdrum.parse_scene({"operation": {"fill": 0.2}})), out, figures=False)
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_cli_failure_mid_write_leaves_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(jaxdrum, "run_scene", lambda scene, progress=None: _fake_results(scene))
    monkeypatch.setattr(jaxdrum, "enable_compilation_cache", lambda *a: None)
    monkeypatch.setattr(jaxdrum._outputs.plots, "scene_figures", _figures_fail)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="figure writer failed"):
        main(["run", "--out", str(out), "-q"])
    assert list(tmp_path.iterdir()) == []


# --------------------------------------------------------------------------- regimes and warnings
def test_regimes_of_the_paper_speeds():
    """The paper: 1 % of critical rolling, 40 % cascading, 85 % cataracting (Fr = f^2)."""
    fr = np.array([0.005, 0.01, 0.4, 0.85, 1.0]) ** 2
    assert list(jaxdrum.regime(fr)) == ["slumping", "rolling", "cascading", "cataracting", "centrifuging"]
    assert list(jaxdrum.regime([np.nan, -1.0])) == ["undefined", "undefined"]
    assert list(jaxdrum.regime(np.array(REGIME_BOUNDS))) == list(jaxdrum.REGIMES[1:])  # each bound starts the next


def test_validity_warnings_criteria():
    assert validity_warnings(Inputs()) == [()]  # Table I: inside every criterion
    cases = Inputs(
        speed=np.array([0.005, 0.85, 0.6, 0.6, 0.6, 1.2]) * WC,
        fill=np.array([0.4, 0.4, 0.001, 0.9999, 0.4, 0.4]),
        granular_viscosity=np.array([0.006, 0.006, 0.006, 0.006, 1.0, 0.006]),
    )
    assert validity_warnings(cases) == [
        ("slumping",),
        ("cataracting",),
        ("thin_bed",),
        ("full_bed",),
        ("steep_surface",),
        ("centrifuging",),
    ]
    # a 6 cm drum of 3 mm particles: 20 particle diameters across, and a flowing layer
    # (1.3 d = 3.9 mm) thicker than a tenth of the bed
    small = Inputs(radius=0.03, speed=0.6 * math.sqrt(9.81 / 0.03))
    assert validity_warnings(small) == [("thin_bed", "coarse_particles")]
    assert validity_warnings(small.replace(particle_diameter=0.0005)) == [()]
    assert set(WARNINGS) == {
        "slumping",
        "cataracting",
        "centrifuging",
        "thin_bed",
        "full_bed",
        "steep_surface",
        "coarse_particles",
    }


def test_regime_and_warnings_reach_the_results(tmp_path):
    scene = jaxdrum.parse_scene(
        {"sweep": {"operation.critical_speed_fraction": [0.005, 0.4, 0.85], "operation.fill": [0.001, 0.4]}}
    )
    out = tmp_path / "out"
    jaxdrum.write_results(_fake_results(scene, n=6), out, figures=False)
    res = json.loads((out / "results.json").read_text())
    assert res["regime"] == ["slumping", "slumping", "cascading", "cascading", "cataracting", "cataracting"]
    assert res["warnings"] == [
        ["slumping", "thin_bed"],
        ["slumping"],
        ["thin_bed"],
        [],
        ["cataracting", "thin_bed"],
        ["cataracting"],
    ]
    assert set(res["warning_text"]) == {"slumping", "thin_bed", "cataracting"}
    assert res["warning_text"]["cataracting"] == WARNINGS["cataracting"]
    rows = list(csv.DictReader(open(out / "results.csv")))
    assert [r["warnings"] for r in rows] == [
        "slumping;thin_bed",
        "slumping",
        "thin_bed",
        "",
        "cataracting;thin_bed",
        "cataracting",
    ]
    assert [r["regime"] for r in rows] == res["regime"]


def test_run_scene_attaches_regime_and_warnings(monkeypatch):
    """run_scene's own plumbing (with the compiled batch replaced by a stand-in)."""

    def fake_batched(fn, inputs, chunk_size, progress):
        n = np.asarray(inputs.fill).shape[0]
        return {
            "Lambda": np.asarray(jaxdrum.Lambda(inputs)),
            "omega": np.asarray(inputs.speed),
            "froude": np.asarray(jaxdrum.froude(inputs)),
            "status": np.zeros(n, int),
            "azimuthal": {"y_end": np.zeros(n)},
        }

    monkeypatch.setattr(jaxdrum._scene.run, "batched_simulator", lambda *a: None)
    monkeypatch.setattr(jaxdrum._scene.run, "run_batched", fake_batched)
    res = jaxdrum.run_scene(jaxdrum.parse_scene({"sweep": {"operation.critical_speed_fraction": [0.005, 0.85]}}))
    assert list(res.regime) == ["slumping", "cataracting"]
    assert res.warnings == [("slumping",), ("cataracting",)]


def test_earlier_files_do_not_survive_a_new_run(tmp_path):
    """The output directory is swapped in whole: an earlier sweep's results.nc and figures are gone
    after a single-case run into the same directory."""
    out = tmp_path / "out"
    jaxdrum.write_results(_fake_results(), out, figures=False)
    for stale in ("results.nc", "sweep.png", "experiment_a.png"):  # what an earlier run wrote
        (out / stale).write_bytes(b"earlier run")
    files = jaxdrum.write_results(_fake_results(jaxdrum.parse_scene({"operation": {"fill": 0.2}})), out, figures=False)
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == ["results.csv", "results.json"]
    assert sorted(p.name for p in files) == ["results.csv", "results.json"]
    assert json.loads((out / "results.json").read_text())["scene"]["operation"]["fill"] == 0.2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_directory_jaxdrum_did_not_write_is_not_replaced(tmp_path, capsys):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    with pytest.raises(jaxdrum.InputError, match="was not written by jaxdrum"):
        jaxdrum.write_results(_fake_results(), mine, figures=False)
    assert [p.name for p in mine.iterdir()] == ["notes.txt"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["mine"]


_KILLED_WRITER = """
import os, sys, time
sys.path.insert(0, {tests!r})
import jaxdrum, jaxdrum._outputs.results
from test_validation import _fake_results
out, flag, where = sys.argv[1], sys.argv[2], sys.argv[3]
def stall():
    open(flag, "w").close()
    time.sleep(60)  # killed here
real_csv, real_replace = jaxdrum._outputs.results.write_csv, os.replace
def slow_csv(results, path):  # mid-write: half a file written
    real_csv(results, path)
    with open(path, "a") as fh:
        fh.write("half a row")
    stall()
def slow_replace(a, b):  # between two renames of the swap
    real_replace(a, b)
    stall()
if where == "csv":
    jaxdrum._outputs.results.write_csv = slow_csv
else:
    os.replace = slow_replace
jaxdrum.write_results(_fake_results(jaxdrum.parse_scene({{"operation": {{"fill": 0.2}}}})), out, figures=False)
"""


@pytest.mark.parametrize("where", ["csv", "swap"])
def test_run_killed_mid_write_leaves_one_whole_run(tmp_path, where):
    """A writer killed by SIGKILL (a subprocess) while writing a file, or between two renames of
    moving its results into place, leaves the output directory holding exactly the earlier
    results or exactly the new ones: never a half file, never a mixture of two runs."""
    import os
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    out, flag = tmp_path / "out", tmp_path / "writing"
    jaxdrum.write_results(_fake_results(), out, figures=False)
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    script = tmp_path / "writer.py"
    script.write_text(_KILLED_WRITER.format(tests=str(Path(__file__).parent)))
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    proc = subprocess.Popen([sys.executable, str(script), str(out), str(flag), where], env=env)
    try:
        t0 = time.time()
        while not flag.exists() and proc.poll() is None:
            assert time.time() - t0 < 120, "the writer never started writing"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    after = {p.name: p.read_bytes() for p in out.iterdir()}
    if after != before:  # then the new run, whole: its json and csv, from the same run
        assert where == "swap" and not flag.exists(), "killed mid-write, yet the directory changed"
        assert json.loads(after["results.json"])["scene"]["operation"]["fill"] == 0.2
        new = jaxdrum._outputs.results.results_dict(_fake_results(jaxdrum.parse_scene({"operation": {"fill": 0.2}})))
        assert json.loads(after["results.json"]) == json.loads(json.dumps(new))
        assert b"0.2" in after["results.csv"].splitlines()[1]
