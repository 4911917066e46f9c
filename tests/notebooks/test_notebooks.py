"""Notebooks that CI executes end to end in a fresh kernel, compared with their committed outputs.

Each executed notebook's printed numbers must equal those of the committed copy (timings aside), so
that a committed output left stale by a change of the code fails here. The heavy notebooks that CI
does not execute are checked number by number in ``test_notebook_numbers.py``.
"""

import copy
import re
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[2] / "notebooks"
_NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")
_TIMING = re.compile(r"\d(?:\.\d+)? ?(?:s|ms|us|min)\b|per case|per sample|seconds")


def printed_numbers(nb) -> list[tuple[int, str, list[str]]]:
    """(cell index, line, numbers in it) for every printed line, lines that report timings left out."""
    rows = []
    for i, c in enumerate(nb.cells):
        if c.cell_type != "code":
            continue
        text = "".join(o.get("text", "") for o in c.outputs if o.get("output_type") == "stream")
        for line in text.splitlines():
            if _TIMING.search(line):
                continue
            nums = _NUMBER.findall(line)
            if nums:
                rows.append((i, line, nums))
    return rows


def execute(name: str):
    stored = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    nb = copy.deepcopy(stored)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    return stored, nb


def assert_same_numbers(stored, executed, name: str) -> None:
    old, new = printed_numbers(stored), printed_numbers(executed)
    assert old, f"{name}.ipynb: the committed notebook has no printed numbers (not executed?)"
    assert len(old) == len(new), f"{name}.ipynb: {len(old)} printed lines committed, {len(new)} now"
    for (i, line_old, a), (_, line_new, b) in zip(old, new):
        assert a == b, f"{name}.ipynb cell {i}: committed {line_old!r}, now {line_new!r}: re-execute the notebook"


@pytest.mark.slow
def test_reproduction_notebook_executes():
    stored, nb = execute("reproduction")
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "-1.908 cm" in text and "16.72 cm" in text
    assert "Error" not in text
    assert_same_numbers(stored, nb, "reproduction")


def test_stale_output_is_detected():
    """The comparison fails when a committed number differs from the executed one."""
    nb = nbformat.read(NOTEBOOKS / "reproduction.ipynb", as_version=4)
    stale = copy.deepcopy(nb)
    for c in stale.cells:
        for o in getattr(c, "outputs", []):
            if o.get("output_type") == "stream" and "16.72 cm" in o["text"]:
                o["text"] = o["text"].replace("16.72 cm", "16.73 cm")
    assert_same_numbers(nb, nb, "reproduction")
    with pytest.raises(AssertionError, match="re-execute"):
        assert_same_numbers(stale, nb, "reproduction")


@pytest.mark.parametrize("name", sorted(p.stem for p in NOTEBOOKS.glob("*.ipynb")))
def test_notebook_code_uses_the_current_api(name):
    """Every notebook's code parses, and every ``jaxdrum.X`` / ``fitting.X`` it uses exists, so a renamed or
    removed public name fails here even for the notebooks CI does not execute."""
    import ast

    import fitting
    import jaxdrum

    nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
    missing = []
    for i, c in enumerate(nb.cells):
        if c.cell_type != "code":
            continue
        tree = ast.parse(c.source)  # a syntax error fails the test
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name):
                module = {"jaxdrum": jaxdrum, "fitting": fitting}.get(node.value.id)
                if module is not None and not hasattr(module, node.attr):
                    missing.append(f"cell {i}: {node.value.id}.{node.attr}")
    assert not missing, f"{name}.ipynb uses names that no longer exist: {missing}"
