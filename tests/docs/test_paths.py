"""The documentation's map of the code is true: every repository path it names exists.

The pages read are the site's (docs/**/*.md, and benchmarks/results/*.md, which docs/speed.md includes), the
README files and the notebooks' markdown cells. What counts as a path: a word starting with one of the
repository's folders (``jaxdrum/``, ``fitting/``, ``tests/``, ``benchmarks/``, ``notebooks/``, ``docs/``), with
``*`` globs and ``{a,b}`` alternatives, optionally followed by ``::test_name`` or ``::Class::method`` (that
function must be defined in that file); a dotted private module name (``jaxdrum._dem.slip``, optionally with a
name it defines); and a bare test file name (``test_core.py``: some file of that name under tests/). Nothing
is imported or built, so this costs well under a second. `mkdocs build --strict` (test_docs.py) checks the
links between pages and the API reference, not text like this.

The layout table of docs/index.md is checked against the import graph that tests/test_api.py reads: every
subpackage and top-level module of jaxdrum/ has a row, a row's "may import" names only rows above it (so
the order is a layering), and every import of a subpackage is one its row names.
"""

import ast
import functools
import json
import re
from pathlib import Path

import pytest
from test_api import _import_graph  # tests/ is on sys.path (conftest.py)

ROOT = Path(__file__).resolve().parents[2]
FOLDERS = ("jaxdrum", "fitting", "tests", "benchmarks", "notebooks", "docs")

_PATH = re.compile(
    rf"(?<![\w./~$-])((?:{'|'.join(FOLDERS)})/[\w./*{{}},-]*)((?:::\w+)*)"
)  # e.g. tests/solve/test_stress.py::test_x
_MODULE = re.compile(r"(?<![\w./])((?:jaxdrum|fitting)(?:\.\w+)+)")  # e.g. jaxdrum._dem.slip
_TEST_FILE = re.compile(r"(?<![\w./-])(test_\w+\.py)\b")


def _pages() -> dict[str, str]:
    """Each page's markdown text, by its path relative to the repository."""
    files = sorted({*ROOT.glob("*.md"), *ROOT.glob("docs/**/*.md"), *ROOT.glob("benchmarks/**/*.md")})
    files += sorted(ROOT.glob("fitting/**/*.md"))
    pages = {p.relative_to(ROOT).as_posix(): p.read_text() for p in files}
    for nb in sorted(ROOT.glob("notebooks/*.ipynb")):
        cells = json.loads(nb.read_text())["cells"]
        for i, cell in enumerate(cells):
            if cell["cell_type"] == "markdown":
                source = cell["source"]
                pages[f"{nb.relative_to(ROOT).as_posix()} (cell {i})"] = (
                    "".join(source) if isinstance(source, list) else source
                )
    return pages


def _expand(path: str) -> list[str]:
    """``a.{png,md}`` -> ``a.png``, ``a.md``."""
    m = re.search(r"\{([^{}]*)\}", path)
    if not m:
        return [path]
    return [q for alt in m.group(1).split(",") for q in _expand(path[: m.start()] + alt + path[m.end() :])]


def _defined(source: str, names: list[str]) -> bool:
    """Whether ``names`` (``test_x`` or ``Class``, ``method``) is defined in the module's source."""
    body = ast.parse(source).body
    for name in names:
        found = [
            n for n in body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)) and n.name == name
        ]
        if not found:
            return False
        body = getattr(found[0], "body", [])
    return True


def path_problem(path: str, names: list[str]) -> str | None:
    """Why ``path`` (plus ``::names``) does not name something in the repository, or None."""
    for p in _expand(path.rstrip(".,;:")):
        matches = sorted(ROOT.glob(p.rstrip("/"))) if "*" in p else [ROOT / p.rstrip("/")]
        if not matches or not all(m.exists() for m in matches):
            return "no such file or folder"
        if p.endswith("/") and not matches[0].is_dir():
            return "not a folder"
        if names:
            if not (matches[0].suffix == ".py" and _defined(matches[0].read_text(), names)):
                return f"{'::'.join(names)} is not defined in it"
    return None


def module_problem(dotted: str) -> str | None:
    """Why a dotted name (``jaxdrum._dem.slip``, ``jaxdrum._solve.curve.curve_distance``) names nothing."""
    parts = dotted.rstrip(".").split(".")
    here, rest = ROOT / parts[0], parts[1:]
    while rest and ((here / rest[0]).is_dir() or (here / f"{rest[0]}.py").exists()):
        here = here / rest[0]
        rest = rest[1:]
    if not any(p.startswith("_") and not p.startswith("__") for p in parts[1:]):
        return None  # a public name (jaxdrum.solve_surface): the API reference checks those
    module = here / "__init__.py" if here.is_dir() else here.with_suffix(".py")
    if len(rest) > 1 or not module.exists():
        return "no such module"
    if rest and not re.search(rf"^(?:def |class |async def )?{rest[0]}\b", module.read_text(), re.M):
        return f"{rest[0]} is not defined in {module.relative_to(ROOT).as_posix()}"
    return None


def stale(pages: dict[str, str]) -> list[str]:
    """``page: quoted path (why)`` for every quoted path that names nothing in the repository."""
    tests = {p.name for p in (ROOT / "tests").rglob("test_*.py")}
    out = []
    for page, text in pages.items():
        for m in _PATH.finditer(text):
            why = path_problem(m.group(1), [n for n in m.group(2).split("::") if n])
            if why:
                out.append(f"{page}: {m.group(0)} ({why})")
        for m in _MODULE.finditer(text):
            why = module_problem(m.group(1))
            if why:
                out.append(f"{page}: {m.group(1)} ({why})")
        for m in _TEST_FILE.finditer(text):
            if m.group(1) not in tests:
                out.append(f"{page}: {m.group(1)} (no test file of that name under tests/)")
    return out


def test_every_quoted_path_exists():
    pages = _pages()
    assert "docs/index.md" in pages and any(p.startswith("notebooks/") for p in pages)
    problems = stale(pages)
    assert not problems, "stale paths in the documentation:\n" + "\n".join(problems)


@pytest.mark.parametrize(
    "text",
    [
        "the solve in `jaxdrum/_surface.py`",
        "(`tests/test_models.py`)",
        "`tests/fitting/test_fitting_models.py::test_no_such_test`",
        "`benchmarks/results/*.nope`",
        "`benchmarks/results/work_precision.{png,gif}`",
        "`jaxdrum._slip`",
        "`jaxdrum._solve.curve.no_such_function`",
        "checked by `test_no_such_file.py`",
        "`tests/test_api.py/`",
    ],
)
def test_a_stale_path_is_caught(text):
    assert stale({"page": text}), text


def test_current_paths_pass():
    text = (
        "`jaxdrum/_azimuthal/`, `jaxdrum/_solve/`, `tests/test_api.py`, `benchmarks/results/*.md`, "
        "`benchmarks/results/work_precision.{png,md,csv}`, python fitting/data/dem/make_dem.py --surfaces, "
        "`tests/solve/test_stress.py`. `jaxdrum._dem.slip`, `jaxdrum._errors.InputError`, `jaxdrum.solve_surface`, "
        "`tests/docs/test_paths.py::test_current_paths_pass`, `test_api.py`, https://github.com/x/jaxdrum/y.py"
    )
    assert stale({"page": text}) == []


# ---- the layout table of docs/index.md ----------------------------------------------------------------------


def _group(module: str) -> str:
    """The row a module belongs to: ``jaxdrum._solve.curve`` -> ``_solve``, ``jaxdrum`` -> ``jaxdrum``."""
    parts = module.split(".")
    return "fitting" if parts[0] == "fitting" else (parts[1] if len(parts) > 1 else "jaxdrum")


def _row_name(path: str) -> str:
    if path in ("fitting/", "jaxdrum/__init__.py"):
        return path.split("/")[0]
    return path.removeprefix("jaxdrum/").removesuffix("/").removesuffix(".py")


def layout_rows(page: str) -> dict[str, set[str]]:
    """The table's rows in order: row name -> the names its "may import" column allows."""
    rows: dict[str, set[str]] = {}
    for line in page.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4 and re.fullmatch(r"`(jaxdrum|fitting)/[^`]*`", cells[0]):
            allowed = set(re.findall(r"`([\w.]+)`", cells[3]))
            if cells[3] == "every subpackage above":
                allowed = set(rows)
            rows[_row_name(cells[0].strip("`"))] = allowed
    return rows


def layout_problems(page: str, edges: dict[str, set[str]]) -> list[str]:
    rows = layout_rows(page)
    out = []
    entries = {
        p.stem if p.suffix else p.name
        for p in (ROOT / "jaxdrum").iterdir()
        if p.suffix == ".py" or (p / "__init__.py").exists()
    }
    entries = {"jaxdrum" if e == "__init__" else e for e in entries} | {"fitting"}
    out += [f"no row for {e}" for e in sorted(entries - set(rows))]
    out += [f"a row for {r}, which is not in the tree" for r in sorted(set(rows) - entries)]
    order = list(rows)
    for name, allowed in rows.items():
        out += [
            f"{name} may import {a}, which is not a row above it"
            for a in sorted(allowed)
            if a not in order[: order.index(name)]
        ]
    for module, targets in sorted(edges.items()):
        a = _group(module)
        for b in sorted({_group(t) for t in targets} - {a}):
            if a in rows and b not in rows[a]:
                out.append(f"{module} imports {b}, which the row of {a} does not name")
    return out


@functools.cache
def _edges() -> dict[str, set[str]]:
    return _import_graph(ROOT)[0]


def test_the_layout_table_is_the_import_graph():
    page = (ROOT / "docs" / "index.md").read_text()
    assert len(layout_rows(page)) >= 15
    problems = layout_problems(page, _edges())
    assert not problems, "docs/index.md's layout table is out of date:\n" + "\n".join(problems)


def test_a_stale_layout_table_is_caught():
    page = (ROOT / "docs" / "index.md").read_text()
    edges = _edges()
    row = next(line for line in page.splitlines() if line.startswith("| `jaxdrum/_axial/`"))
    assert layout_problems(page.replace(row, row.replace("`_errors`, `_azimuthal`", "`_errors`")), edges)
    assert layout_problems(page.replace(row + "\n", ""), edges)  # a subpackage without a row
    assert layout_problems(page.replace(row, row.replace("`_errors`, `_azimuthal`", "`_errors`, `_simulate`")), edges)
