"""Case tables (``[sweep] cases = "cases.csv"``): parsing, every error, a run equal to the same
sweep as TOML lists, and the rerun of its results.json (issue 23, item 2).

The run uses the 2-lane program of tests/test_outputs_honest.py (the same settings, effects and
chunk), so that it compiles nothing new."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from jaxdrum._errors import InputError
from jaxdrum._scene.cases import CASES_FILE, read_case_table
from jaxdrum._scene.scene import load_scene, parse_scene, resolved_scene
from jaxdrum.cli import main

SETTINGS = """
[simulate.settings]
tol = 7e-10
fallback = false
"""
HEADER = "material.granular_viscosity,material.friction,operation.fill"
ROWS = ["0.006,0.4,0.3", "0.01,0.6,0.5"]


def _table(tmp_path, text: str, name: str = "cases.csv"):
    (tmp_path / name).write_text(text)
    scene = tmp_path / "scene.toml"
    scene.write_text(SETTINGS + f'[sweep]\ncases = "{name}"\n')
    return scene


def _error(tmp_path, text: str, name: str = "cases.csv") -> str:
    with pytest.raises(InputError) as err:
        load_scene(_table(tmp_path, text, name))
    msg = str(err.value)
    assert "\n" not in msg
    return msg


# ------------------------------------------------------------------ parsing
def test_a_table_parses_to_the_sweep_its_lists_give(tmp_path):
    """The table's scene is the zipped sweep of the same numbers written as TOML lists (the same
    Scene.sweep, values, inputs), its path relative to the scene file."""
    (tmp_path / "sub").mkdir()
    table = load_scene(_table(tmp_path / "sub", HEADER + "\n" + "\n".join(ROWS) + "\n"))
    cols = list(zip(*[r.split(",") for r in ROWS]))
    lists = parse_scene(
        {
            "simulate": {"settings": {"tol": 7e-10, "fallback": False}},
            "sweep": {"mode": "zip", **{k: [float(v) for v in c] for k, c in zip(HEADER.split(","), cols)}},
        }
    )
    assert table.sweep_mode == "zip" and table.n_cases == 2
    assert table.sweep == lists.sweep and table.values == lists.values
    assert table.cases.path == str(tmp_path / "sub" / "cases.csv")
    assert resolved_scene(table)["sweep"] == {"mode": "zip", "cases": CASES_FILE}


def test_the_reader_gives_the_numbers_python_reads(tmp_path):
    """Every cell is the float Python's float() makes of its text (17 significant digits, short
    reprs, integers, exponents, spaces after the comma): 2,000 random values, bit for bit."""
    rng = np.random.default_rng(3)
    fill = rng.uniform(0.1, 0.8, 1000)
    texts = [f"{v:.17g}" if i % 3 else repr(float(f"{v:.4g}")) for i, v in enumerate(fill)]
    texts[:4] = ["0.5", "4e-1", " 0.25", "3.0E-1"]
    eta = [f"{v:.6e}" for v in rng.uniform(1e-3, 1.0, 1000)]
    eta[5] = "1"  # an integer
    path = tmp_path / "t.csv"
    path.write_text("operation.fill,material.granular_viscosity\n" + "\n".join(f"{a},{b}" for a, b in zip(texts, eta)))
    _, sweep = read_case_table(str(path))
    assert sweep["operation.fill"] == [float(t) for t in texts]
    assert sweep["material.granular_viscosity"] == [float(t) for t in eta]


@pytest.mark.parametrize(
    "text, expect",
    [
        ("material.frcition\n0.4\n", ['column 1 "material.frcition": not a sweepable key', "material.friction"]),
        ("fill\n0.4\n", ['column 1 "fill": not a sweepable key', "operation.fill"]),
        ("operation.fill,operation.fill\n0.4,0.4\n", ['column "operation.fill" appears twice']),
        (HEADER + "\n0.006,0.4,0.3\n0.01,abc,0.5\n", ['row 2 (case 1), column "material.friction"', "'abc'"]),
        (HEADER + "\n0.006,0.4,0.3\n0.01,0.5,\n", ['row 2 (case 1), column "operation.fill"', "empty cell"]),
        (HEADER + "\n0.006,0.4,nan\n", ['row 1 (case 0), column "operation.fill"', "must be a number"]),
        (HEADER + "\n0.006,0.4,0.3\n0.006,0.4,1.5\n", ['row 2 (case 1), column "operation.fill" = 1.5', "valid range"]),
        (
            HEADER + "\n0.006,0.4,0.3\n0.006,3.0,0.3\n",
            ['row 2 (case 1), column "material.friction" = 3', "valid range"],
        ),
        (HEADER + "\n-1,0.4,0.3\n", ['row 1 (case 0), column "material.granular_viscosity" = -1', "valid range"]),
        ("operation.fill\ninf\n", ['row 1 (case 0), column "operation.fill" = inf', "valid range"]),
        ("operation.fill\ntrue\n", ['row 1 (case 0), column "operation.fill"', "must be a number"]),
        (HEADER + "\n", ["has no rows"]),
        ("", ["is empty"]),
        (HEADER + "\n0.006,0.4,0.3\n0.006,0.4,0.3,7\n", ["Expected 3 fields in line 3, saw 4"]),
        ("operation.speed,operation.critical_speed_fraction\n1,0.5\n", ["not both"]),
        (
            "operation.critical_speed_fraction\n0.5\n1.2\n",
            ['row 2 (case 1), column "operation.critical_speed_fraction"'],
        ),
    ],
)
def test_each_error_is_one_line_naming_column_and_row(tmp_path, text, expect):
    msg = _error(tmp_path, text)
    assert "cases.csv" in msg
    for e in expect:
        assert e in msg, msg


def test_errors_of_the_scene_around_the_table(tmp_path):
    (tmp_path / "cases.csv").write_text(HEADER + "\n" + "\n".join(ROWS) + "\n")
    cases = str(tmp_path / "cases.csv")
    for sweep, expect in [
        ({"cases": cases, "operation.fill": [0.3]}, "either as columns of sweep.cases or as lists"),
        ({"cases": cases, "mode": "grid"}, 'mode "zip"'),
        ({"cases": str(tmp_path / "missing.csv")}, "cannot read"),
        ({"cases": str(tmp_path / "cases.txt")}, "a .csv file"),
        ({"cases": 3}, "must be the path of a CSV file"),
    ]:
        with pytest.raises(InputError, match="sweep") as err:
            parse_scene({"sweep": sweep})
        assert expect in str(err.value)
    with pytest.raises(InputError, match="also swept"):  # a column may not also have a base value
        parse_scene({"operation": {"fill": 0.4}, "sweep": {"cases": cases}})
    with pytest.raises(InputError, match="critical speed"):  # cross-field checks of every case
        parse_scene({"drum": {"radius": 0.1}, "sweep": {"cases": _speed_table(tmp_path)}})


def _speed_table(tmp_path):
    (tmp_path / "speed.csv").write_text("operation.speed\n1.0\n20.0\n")
    return str(tmp_path / "speed.csv")


def test_the_cli_exits_2_with_the_message(tmp_path, capsys):
    scene = _table(tmp_path, HEADER + "\n0.006,0.4,0.3\n0.01,x,0.5\n")
    assert main(["run", str(scene), "-q", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and 'row 2 (case 1), column "material.friction"' in err
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------ runs
@pytest.fixture(scope="module")
def two_runs(tmp_path_factory):
    """The same 2-case sweep as a case table and as TOML lists."""
    d = tmp_path_factory.mktemp("tables")
    _table(d, HEADER + "\n" + "\n".join(ROWS) + "\n")
    cols = list(zip(*[r.split(",") for r in ROWS]))
    lists = "\n".join(f'"{k}" = [{", ".join(c)}]' for k, c in zip(HEADER.split(","), cols))
    (d / "lists.toml").write_text(SETTINGS + '[sweep]\nmode = "zip"\n' + lists + "\n")
    for name in ("scene", "lists"):
        assert main(["run", str(d / f"{name}.toml"), "--no-figures", "-q", "--out", str(d / name)]) == 0
    return d


def test_a_table_run_equals_the_lists_run_bit_for_bit(two_runs):
    a, b = two_runs / "scene", two_runs / "lists"
    assert (a / "results.csv").read_bytes() == (b / "results.csv").read_bytes()
    ja, jb = (json.loads((p / "results.json").read_text()) for p in (a, b))
    assert ja.pop("scene")["sweep"] == {"mode": "zip", "cases": CASES_FILE}
    assert jb.pop("scene")["sweep"]["mode"] == "zip"
    assert ja == jb
    assert ja["swept"]["operation.fill"] == [0.3, 0.5]
    assert (a / CASES_FILE).read_bytes() == (two_runs / "cases.csv").read_bytes()
    assert not (b / CASES_FILE).exists()
    # results.csv is what csv.writer writes for its rows (the joined fast path quotes nothing)
    text = (a / "results.csv").read_bytes().decode()
    again = io.StringIO(newline="")
    csv.writer(again).writerows(csv.reader(io.StringIO(text, newline="")))
    assert again.getvalue() == text and text.count("\r\n") == 3


def test_rerun_of_a_table_runs_results_json(two_runs, tmp_path, monkeypatch):
    """``jaxdrum run OUT/results.json`` (from another working directory, the original table moved
    away) reads OUT's copy of the table and writes the same results."""
    a = two_runs / "scene"
    (two_runs / "cases.csv").rename(two_runs / "moved.csv")
    try:
        monkeypatch.chdir(tmp_path)
        assert main(["run", str(a / "results.json"), "--no-figures", "-q", "--out", "again"]) == 0
    finally:
        (two_runs / "moved.csv").rename(two_runs / "cases.csv")
    for f in ("results.json", "results.csv", CASES_FILE):
        assert (tmp_path / "again" / f).read_bytes() == (a / f).read_bytes(), f
