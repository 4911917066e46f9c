"""Test configuration: float64 (jaxdrum enables it on import) and the persistent XLA compilation
cache, so a second run of the suite skips most compiles. Entry points are jitted once per session
through module- or session-scoped fixtures with float64 array arguments (no retraces)."""

import os
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # for `reference` (the independent SciPy solver)

import jaxdrum  # noqa: E402

jaxdrum.enable_compilation_cache(
    os.environ.get("JAXDRUM_CACHE_DIR") or Path(__file__).resolve().parents[1] / ".jax-cache"
)


@pytest.fixture(scope="session")
def table1():
    """Table I of the paper as float64 arrays."""
    return jaxdrum.Inputs().as_arrays()
