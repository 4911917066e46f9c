"""Loading LAMMPS from the ``[dem]`` extra (``lammps`` and ``mpich`` wheels), with no environment set by hand.

The ``lammps`` wheel (PyPI ``lammps==2025.7.22.4.0``, GRANULAR and OPENMP packages) links against
``libmpi.so.12``, which the ``mpich`` wheel installs into the environment's ``lib/`` folder
(``sys.prefix/lib``), a folder the dynamic loader does not search. We load that library once with
``ctypes`` and ``RTLD_GLOBAL`` before ``import lammps``, so that ``liblammps.so`` finds its MPI
symbols already resolved. For several MPI ranks, ``mpirun`` and the ``lmp`` executable (both in the
wheels) run in a child process whose ``LD_LIBRARY_PATH`` we extend with the same folder.

OpenMP: the wheel's OPENMP package starts OpenMP threads in the library; ``pair_style granular``
and ``fix wall/gran/region`` have no ``/omp`` variants, so extra threads only compete for the
cores the MPI ranks use (the committed logs spent 39-62 % of the loop in "Other", with the
instance created in one thread and run in another, OMP_NUM_THREADS unset). ``OMP_NUM_THREADS=1``
is therefore set (unless the user set it) before the library loads, in this process and in the
``mpirun`` child, and ``run_lammps`` creates the instance in the thread that runs it.
"""

from __future__ import annotations

import ctypes
import os
import shutil
import sys
from functools import cache
from importlib import metadata
from pathlib import Path

INSTALL_HINT = 'the DEM needs the [dem] extra: pip install -e ".[dem]" (lammps and mpich wheels)'


def mpi_library_dir() -> Path | None:
    """The folder that holds the mpich wheel's ``libmpi.so.12`` (None if it cannot be found)."""
    candidates = []
    try:
        for f in metadata.files("mpich") or ():
            if f.name == "libmpi.so.12":
                candidates.append(Path(f.locate()).resolve().parent)
    except metadata.PackageNotFoundError:
        pass
    candidates += [Path(sys.prefix) / "lib", Path(sys.base_prefix) / "lib"]
    for d in candidates:
        if (d / "libmpi.so.12").exists():
            return d
    return None


@cache
def load_lammps():
    """Import and return the ``lammps`` Python module, after loading the wheel's MPI library.

    Raises ``ImportError`` (with the install command) when the ``[dem]`` extra is missing.
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")  # read by the OpenMP runtime when the library loads
    d = mpi_library_dir()
    if d is not None:
        ctypes.CDLL(str(d / "libmpi.so.12"), mode=ctypes.RTLD_GLOBAL)
    try:
        import lammps
    except ImportError as err:  # the package or its shared library is missing
        raise ImportError(f"cannot import lammps ({err}); {INSTALL_HINT}") from None
    return lammps


def lammps_available() -> tuple[bool, str]:
    """(True, version text) if the LAMMPS library loads, else (False, the reason)."""
    try:
        lammps = load_lammps()
        lmp = lammps.lammps(cmdargs=["-log", "none", "-screen", "none", "-nocite"])
        try:
            return True, str(lmp.version())
        finally:
            lmp.close()
    except Exception as err:  # noqa: BLE001 (any failure to load means: not available)
        return False, str(err)


def mpirun_command(ranks: int) -> tuple[list[str], dict[str, str]]:
    """``[mpirun, -np, ranks, lmp]`` from the wheels and the environment for the child process
    (``LD_LIBRARY_PATH`` extended with the MPI library folder)."""
    bindir = Path(sys.prefix) / "bin"
    mpirun = shutil.which("mpirun", path=str(bindir)) or shutil.which("mpirun")
    lmp = shutil.which("lmp", path=str(bindir)) or shutil.which("lmp")
    if mpirun is None or lmp is None:
        raise ImportError(f"mpirun or lmp not found; {INSTALL_HINT}")
    env = dict(os.environ)
    d = mpi_library_dir()
    if d is not None:
        env["LD_LIBRARY_PATH"] = os.pathsep.join(p for p in (str(d), env.get("LD_LIBRARY_PATH", "")) if p)
    env.setdefault("OMP_NUM_THREADS", "1")
    return [mpirun, "-np", str(ranks), lmp], env


def default_ranks() -> int:
    """MPI ranks of a DEM run without ``dem.ranks``: the cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)
