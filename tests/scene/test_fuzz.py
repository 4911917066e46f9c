"""Fuzz test of scene and calibration files (hypothesis).

Generated files: a valid scene (Table I as docs/scenes.md writes it) or calibration
(fitting/data/example_calibration.toml) with some of its values replaced by wrong types, NaN and
inf, huge and empty arrays, huge integers, nested tables, dates and strings; unknown, misspelt and
deleted keys and tables; and at the byte level, non-UTF-8 bytes, duplicated lines (hence duplicated
keys and tables) and arrays, inline tables and table headers nested thousands deep.

The property: reading and validating a file (``jaxdrum.load_scene``, ``fitting.load_calibration``)
either gives a scene / calibration whose numbers are all finite, or raises ``InputError`` whose
message is one line. Any other exception (a traceback for the user) fails. Validation compiles
nothing, so the hypothesis tests take seconds. A few CLI runs of invalid files check the end the
user sees: exit status 2, one line on stderr, no traceback, no output directory.
"""

from __future__ import annotations

import copy
import datetime
import json
import math
import shutil
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fitting
import jaxdrum
from jaxdrum import InputError
from jaxdrum.cli import main

ROOT = Path(__file__).resolve().parents[2]
DATA = ROOT / "fitting" / "data"

_SCENES = (ROOT / "docs" / "scenes.md").read_text()
SCENE_TEXT = "[drum]" + _SCENES.split("```toml\n[drum]", 1)[1].split("```", 1)[0]
SCENE = tomllib.loads(SCENE_TEXT)
SENSITIVITY = {k: v for k, v in SCENE.items() if k != "sweep"} | {
    "operation": {"fill": 0.4, "critical_speed_fraction": 0.6},
    "simulate": {"effects": ["azimuthal", "axial"], "accuracy": "fast"},
    "ranges": {"eta": [0.004, 0.008], "operation.critical_speed_fraction": [0.3, 0.6], "drum.length": [0.45, 0.5]},
    "sobol": {"samples": 128, "outputs": ["y_end", "V_disp"], "resamples": 200, "seed": 1, "conf_level": 0.9},
}
CALIBRATION_TEXT = (DATA / "example_calibration.toml").read_text()
CALIBRATION = tomllib.loads(CALIBRATION_TEXT)

FUZZ = settings(
    max_examples=120,
    deadline=None,
    database=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.function_scoped_fixture],
)


# --------------------------------------------------------------------------- TOML writing
def _key(k) -> str:
    return json.dumps(str(k))  # a basic string; lone surrogates come out as escapes TOML rejects


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, _ManyDigits):
        return "1" + "0" * 5000  # over Python's 4300-digit limit of int(str)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, (datetime.date, datetime.time)):
        return v.isoformat()
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(doc: dict) -> str:
    """A dict as TOML: top-level values first, then tables, then arrays of tables."""
    top = [f"{_key(k)} = {_value(v)}" for k, v in doc.items() if not isinstance(v, dict) and not _tables(v)]
    out = top[:]
    for k, v in doc.items():
        if isinstance(v, dict):
            out.append(f"[{_key(k)}]")
            out += [f"{_key(kk)} = {_value(vv)}" for kk, vv in v.items()]
    for k, v in doc.items():
        if _tables(v):
            for t in v:
                out.append(f"[[{_key(k)}]]")
                out += [f"{_key(kk)} = {_value(vv)}" for kk, vv in t.items()]
    return "\n".join(out) + "\n"


def _tables(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(t, dict) for t in v)


# --------------------------------------------------------------------------- strategies
class _ManyDigits:
    """An integer literal of 5001 digits (Python's int() refuses more than 4300)."""

    def __repr__(self) -> str:
        return "<5001-digit integer>"


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, -1, 10**400, -(10**400), _ManyDigits()]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, 5e-324, 0.5, 0.9999999]),
    st.text(max_size=12),
    st.sampled_from(["all", "eta", "axial", "adaptive", "grid", "zip", "tsit5", "0.2", ""]),
    st.dates(),
)
values = st.one_of(
    scalars,
    st.recursive(
        scalars,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
        max_leaves=8,
    ),
    st.builds(list),  # a fresh empty list / table per draw: st.just({}) returns one shared dict, which a later
    st.builds(dict),  # mutation step can insert into itself (a cycle the TOML writer recurses on forever)
    st.lists(st.floats(0.01, 0.9), min_size=1, max_size=6),  # a plausible sweep list
    st.lists(  # a [lower, upper] pair for [ranges], sometimes with a huge integer or NaN / inf in it
        st.one_of(st.floats(0.001, 0.9), st.sampled_from([10**400, -(10**400), math.nan, math.inf, 0, 1])),
        min_size=2,
        max_size=2,
    ),
    st.sampled_from([[0.3] * 100_000, [float("nan")] * 1000, list(range(20_000))]),  # huge arrays
)
some_keys = st.one_of(
    st.text(max_size=10),
    st.sampled_from(
        ["radius", "eta", "mu", "speed", "critical_speed_fraction", "fill", "effects", "sensitivities", "accuracy"]
        + ["solver", "n_steps", "rtol", "tol", "chunk_size", "axial_points", "settings", "mode", "profile", "name"]
        + ["drum.radius", "operation.critical_speed_fraction", "material.friction", "parameters", "sigma"]
        + ["operation.speed", "environment.gravity", "bounds", "start", "drum", "sweep", "experiment"]
    ),
)


@st.composite
def mutated(draw, base: dict) -> dict:
    """``base`` with 1-4 values replaced, keys added or deleted, in its tables or at the top."""
    doc = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 4))):
        tables = list(doc) + ["sweep", "simulate", "fit", "experiment", "ranges", "sobol"]
        tname = draw(st.one_of(st.sampled_from(tables), st.text(max_size=8)))
        table = doc.get(tname)
        if _tables(table):
            table = draw(st.sampled_from(table))
        if not isinstance(table, dict) or draw(st.integers(0, 9)) == 0:
            action = draw(st.sampled_from(["set", "delete"]))
            if action == "delete":
                doc.pop(tname, None)
            else:
                doc[tname] = draw(values)
            continue
        key = draw(st.one_of(st.sampled_from(sorted(table) or ["x"]), some_keys))
        if draw(st.integers(0, 5)) == 0:
            table.pop(key, None)
        else:
            table[key] = draw(values)
    return doc


@st.composite
def mangled(draw, text: str) -> bytes:
    """``text`` with bytes inserted (often not UTF-8), a line duplicated, or a deep nest added."""
    data = text.encode()
    kind = draw(st.sampled_from(["bytes", "duplicate", "deep_array", "deep_inline", "deep_header"]))
    if kind == "bytes":
        for _ in range(draw(st.integers(1, 3))):
            i = draw(st.integers(0, len(data)))
            data = data[:i] + draw(st.binary(min_size=1, max_size=6)) + data[i:]
        return data
    lines = data.split(b"\n")
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "duplicate":
        return b"\n".join(lines[: i + 1] + [lines[i]] + lines[i + 1 :])
    n = draw(st.integers(1, 5000))
    nest = {
        "deep_array": b"x = " + b"[" * n + b"1" + b"]" * n,
        "deep_inline": b"x = " + b"{a = " * n + b"1" + b"}" * n,
        "deep_header": b"[" + b".".join([b"a"] * n) + b"]",
    }[kind]
    return b"\n".join(lines[:i] + [nest] + lines[i:])


# --------------------------------------------------------------------------- the property
def _read(loader, path: Path):
    """``loader(path)``; None if it raised ``InputError`` with a one-line message."""
    try:
        return loader(path)
    except InputError as err:
        msg = str(err)
        assert msg and len(msg.splitlines()) == 1, repr(msg)
        assert "Traceback" not in msg
        return None


def _check_scene(scene) -> None:
    if scene is None:
        return
    for key, v in scene.values.items():
        assert np.all(np.isfinite(np.asarray(v, np.float64))), (key, v)
    for key, v in (scene.sweep or {}).items():
        assert np.all(np.isfinite(np.asarray(v, np.float64))), key


def _check_calibration(cal) -> None:
    if cal is None:
        return
    assert cal.experiments
    for e in cal.experiments:
        for f in jaxdrum.INPUT_FIELDS:
            assert math.isfinite(float(getattr(e.inputs, f))), f


@pytest.fixture(scope="module")
def cal_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("cal")
    for p in DATA.glob("synthetic_*.csv"):
        shutil.copy(p, d / p.name)
    return d


def test_the_bases_are_valid(tmp_path, cal_dir):
    """The unmutated files read (so the fuzzed cases differ from a valid file by the mutations)."""
    (tmp_path / "s.toml").write_text(to_toml(SCENE))
    assert jaxdrum.load_scene(tmp_path / "s.toml").sweep
    (tmp_path / "sens.toml").write_text(to_toml(SENSITIVITY))
    assert len(jaxdrum.load_sensitivity_scene(tmp_path / "sens.toml")[1]) == 3
    (cal_dir / "c.toml").write_text(to_toml(CALIBRATION))
    assert len(fitting.load_calibration(cal_dir / "c.toml").experiments) == 2


@FUZZ
@given(doc=mutated(SCENE))
def test_fuzzed_scene_is_read_or_rejected_in_one_line(tmp_path, doc):
    p = tmp_path / "scene.toml"
    p.write_text(to_toml(doc), encoding="utf-8", errors="surrogatepass")
    _check_scene(_read(jaxdrum.load_scene, p))
    # the same dict as a JSON scene (NaN and inf as JSON's NaN / Infinity; dates as strings)
    q = tmp_path / "scene.json"
    q.write_text(json.dumps(doc, default=str), encoding="utf-8", errors="surrogatepass")
    _check_scene(_read(jaxdrum.load_scene, q))


range_keys = st.sampled_from(["eta", "mu", "operation.critical_speed_fraction", "drum.radius", "operation.speed", "x"])


@FUZZ
@given(
    doc=st.one_of(
        mutated(SENSITIVITY),
        st.dictionaries(range_keys, values, min_size=1, max_size=3).map(
            lambda ranges: SENSITIVITY | {"ranges": ranges}
        ),
    )
)
def test_fuzzed_sensitivity_scene_is_read_or_rejected_in_one_line(tmp_path, doc):
    """``jaxdrum sensitivity``'s scene: [ranges] and [sobol] besides the scene's tables."""
    p = tmp_path / "sensitivity.toml"
    p.write_text(to_toml(doc), encoding="utf-8", errors="surrogatepass")
    got = _read(jaxdrum.load_sensitivity_scene, p)
    if got is not None:
        scene, ranges, _ = got
        _check_scene(scene)
        assert all(math.isfinite(lo) and math.isfinite(hi) and lo < hi for lo, hi in ranges.values()), ranges


@FUZZ
@given(data=mangled(SCENE_TEXT))
def test_mangled_scene_bytes_are_read_or_rejected_in_one_line(tmp_path, data):
    p = tmp_path / "scene.toml"
    p.write_bytes(data)
    _check_scene(_read(jaxdrum.load_scene, p))


@FUZZ
@given(doc=mutated(CALIBRATION))
def test_fuzzed_calibration_is_read_or_rejected_in_one_line(cal_dir, doc):
    p = cal_dir / "fuzz.toml"
    p.write_text(to_toml(doc), encoding="utf-8", errors="surrogatepass")
    _check_calibration(_read(fitting.load_calibration, p))


@FUZZ
@given(data=mangled(CALIBRATION_TEXT))
def test_mangled_calibration_bytes_are_read_or_rejected_in_one_line(cal_dir, data):
    p = cal_dir / "fuzz.toml"
    p.write_bytes(data)
    _check_calibration(_read(fitting.load_calibration, p))


@FUZZ
@given(
    rows=st.lists(
        st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.text(max_size=5)), max_size=4),
        max_size=8,
    ),
    junk=st.binary(max_size=4),
)
def test_fuzzed_profile_csv_is_read_or_rejected_in_one_line(cal_dir, rows, junk):
    """The profile CSV a calibration names: numbers, NaN, inf, text, ragged rows, non-UTF-8 bytes."""
    (cal_dir / "fuzz.csv").write_bytes(
        b"z,y,sigma\n" + "\n".join(",".join(r) for r in rows).encode("utf-8", "surrogatepass") + junk
    )
    doc = json.loads(json.dumps(CALIBRATION))
    doc["experiment"][0]["profile"] = "fuzz.csv"
    (cal_dir / "fuzz.toml").write_text(to_toml(doc))
    _check_calibration(_read(fitting.load_calibration, cal_dir / "fuzz.toml"))


# --------------------------------------------------------------------------- the CLI's end
BAD_SCENES = {
    "nan": SCENE_TEXT.replace("radius = 0.238", "radius = nan"),
    "wrong_type": SCENE_TEXT.replace("fill = 0.4", 'fill = "0.4"'),
    "huge_integer": SCENE_TEXT.replace("radius = 0.238", "radius = 1" + "0" * 400),
    "too_many_digits": SCENE_TEXT.replace("radius = 0.238", "radius = 1" + "0" * 5000),
    "duplicated_key": SCENE_TEXT.replace("fill = 0.4", "fill = 0.4\nfill = 0.3"),
    "unknown_key": SCENE_TEXT.replace("fill = 0.4", "fil = 0.4"),
    "empty_sweep": SCENE_TEXT.replace("[0.01, 0.4, 0.85]", "[]"),
    "deep_nesting": SCENE_TEXT + "[simulate.x]\ny = " + "[" * 3000 + "]" * 3000 + "\n",
}


@pytest.mark.parametrize("command", ["run", "sensitivity"])
@pytest.mark.parametrize("case", [*BAD_SCENES, "not_utf8"])
def test_cli_rejects_bad_scene_in_one_line_and_writes_nothing(tmp_path, capsys, command, case):
    p = tmp_path / "scene.toml"
    if case == "not_utf8":
        p.write_bytes(SCENE_TEXT.encode().replace(b"# R, m", b"# R, \xb5m"))
    else:
        p.write_text(BAD_SCENES[case])
    out = tmp_path / "out"
    assert main([command, str(p), "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"jaxdrum {command}: error: {p}"), err
    assert not out.exists() and sorted(x.name for x in tmp_path.iterdir()) == ["scene.toml"]


@pytest.mark.parametrize(
    "edit",
    [
        ("radius = 0.15", "radius = inf"),
        ('parameters = ["granular_viscosity", "friction"]', "parameters = [[1]]"),
        ('profile = "synthetic_30pct.csv"', "profile = 3"),
        ("[[experiment]]", "[[experiment]]\n[[experiment]]"),
        ("radius = 0.15", "radius = " + "{a = " * 3000 + "1" + "}" * 3000),
    ],
)
def test_cli_rejects_bad_calibration_in_one_line_and_writes_nothing(cal_dir, tmp_path, capsys, edit):
    p = cal_dir / "cli.toml"
    p.write_text(CALIBRATION_TEXT.replace(*edit))
    out = tmp_path / "out"
    assert main(["fit", str(p), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("jaxdrum fit: error: "), err
    assert not out.exists()
