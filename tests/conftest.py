"""Test configuration: float64 (jaxdrum enables it on import) and the persistent XLA compilation
cache, so a second run of the suite skips most compiles. Entry points are jitted once per session
through module- or session-scoped fixtures with float64 array arguments (no retraces)."""

import os
import sys
from pathlib import Path

import pytest

# the helpers in tests/ (reference: the independent SciPy solver; ishigami; catalogue: the model
# catalogue) import by name from every subfolder, and so does the stress grid of solve/test_stress.py
# (execution/test_batch.py reuses it): test basenames are unique across tests/ (rootdir-relative
# "prepend" imports, no __init__.py in the subfolders)
sys.path[:0] = [str(Path(__file__).parent), str(Path(__file__).parent / "solve")]

import jaxdrum  # noqa: E402

jaxdrum.enable_compilation_cache(
    os.environ.get("JAXDRUM_CACHE_DIR") or Path(__file__).resolve().parents[1] / ".jax-cache"
)


@pytest.fixture(scope="session")
def table1():
    """Table I of the paper as float64 arrays."""
    return jaxdrum.Inputs().as_arrays()


@pytest.fixture
def no_compile(monkeypatch):
    """Fail loudly if anything reaches the compiled simulator; check that nothing was traced."""

    def refuse(*args, **kwargs):
        raise AssertionError("compiled_simulator reached: validation did not stop the run")

    for module in (jaxdrum, jaxdrum._simulate.simulator):
        monkeypatch.setattr(module, "compiled_simulator", refuse)
    for module in (jaxdrum, jaxdrum._execution.batch, jaxdrum._scene.run):
        monkeypatch.setattr(module, "batched_simulator", refuse)
    from jaxdrum._trace import TRACE_COUNTS as _TRACE_COUNTS

    before = dict(_TRACE_COUNTS)
    yield
    assert dict(_TRACE_COUNTS) == before


# The suite runs in two pytest-xdist workers, one file at a time each (`--dist loadfile`), files
# handed out in collection order. A long file collected last leaves one worker idle while the other
# finishes it, so the heaviest files (CPU seconds on a 2-core machine, cold compilation cache,
# rounded from `--durations` runs) go first: longest-processing-time-first scheduling. Files not
# listed keep their alphabetical order after these.
HEAVIEST_FIRST = (
    "test_stress.py",  # ~700 s: the stress grid with sensitivities, its finite differences, SciPy at 1e-12
    "test_fitting.py",  # ~450 s
    "test_fitting_ensembles.py",  # ~450 s
    "test_solver_internals.py",  # ~400 s
    "test_models.py",  # ~350 s: every model pair's programs
    "test_sensitivity.py",  # ~350 s
    "test_dem.py",  # ~300 s: LAMMPS pre-runs and a short drum
    "test_fitting_azimuthal.py",  # ~250 s
    "test_notebooks.py",  # ~200 s
    "test_fitting_models.py",  # ~200 s
    "test_flowing_layer.py",  # ~150 s
    "test_notebook_numbers.py",  # ~150 s
)


def pytest_collection_modifyitems(items):
    rank = {name: i for i, name in enumerate(HEAVIEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: order within a file kept
