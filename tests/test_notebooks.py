"""The reproduction notebook runs end to end in a fresh kernel (its outputs are committed)."""

from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"


@pytest.mark.slow
def test_reproduction_notebook_executes():
    nb = nbformat.read(NOTEBOOKS / "reproduction.ipynb", as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)
    assert "-1.908 cm" in text and "16.72 cm" in text
    assert "Error" not in text
