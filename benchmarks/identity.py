"""Bit-identity check of jaxdrum's outputs across a refactor (issue 22, "Done when").

Six workloads run through the public command line only (``python -m jaxdrum.cli ...``, ``fit``
through the ``jaxdrum fit`` plug-in), so the script runs unchanged on the old and the new layout:

1. ``table1``: ``jaxdrum run`` of the default scene (the paper's Table I), with figures.
2. ``sweep``: ``jaxdrum run`` of a 10^4-case grid sweep (100 speeds x 100 fills, all three
   effects), with figures.
3. ``sobol``: ``jaxdrum sensitivity`` of the cheapest Sobol study the tests use
   (tests/test_cluster.py: 8 samples, 2 ranges, the azimuthal effect), with the bar chart.
4. ``fit``: ``jaxdrum fit`` of the committed example ``fitting/data/example_calibration.toml``
   (copied with its two CSVs into the workload's folder), with figures.
5. ``dem``: ``jaxdrum dem`` of the small drum of tests/test_dem.py (about 400 particles, 2.5
   revolutions, ``ranks = 1``), then ``jaxdrum surface`` on its ``dump.drum.gz``.
6. ``cluster``: ``jaxdrum run --workers 2`` (a local Dask cluster of two worker processes) of the
   24-case sweep of tests/test_cluster.py.

Each workload runs in its own folder ``OUT/<workload>/`` as the working directory, with the scene
files written there and given by relative paths, so the outputs that name their inputs name them
alike in any ``OUT``. The manifest (``--manifest``) holds the sha256 of every file under ``OUT``
(relative path -> digest; PNG, gzip and netCDF files byte for byte, as written), each workload's
wall time, the commit and the versions. ``--compare OTHER`` prints same / different / missing
per file and exits 1 on any difference; ``--hash-only`` hashes an ``OUT`` already written.

Normalised before hashing: text files only, each field by a regular expression that replaces
its value with ``<normalised>``; everything else in the file is hashed as written. Found by
running this script twice on the same commit and diffing the two output folders; nothing else
differed (the PNG figures, the netCDF files and the gzip dump, whose header has mtime 0, are
identical run to run):

- ``fit/out/fit.json`` ``"elapsed_s"``: the fit's wall time.
- ``sobol/out/sobol.json`` ``"seconds"``: the wall times of sampling, evaluation and analysis.
- ``dem/out/provenance.json`` ``"wall_time_s"`` and ``"particle_steps_per_s"``: LAMMPS's wall
  time and the rate computed from it.
- ``dem/out/log.lammps`` and ``dem/out/prerun*/log.lammps``: LAMMPS's timing report, namely
  ``create_atoms CPU = T seconds``, ``Loop time of T on ...``, ``P% CPU use with ...``, the rows
  of the MPI task timing breakdown (``Pair | ...``, ``Neigh``, ``Comm``, ``Output``, ``Modify``,
  ``Other``), ``Total wall time:`` (and ``Performance:``, which LAMMPS prints in other units).
- absolute paths: the ``dump`` command echoed in ``log.lammps`` names the dump file by its
  absolute path, under ``OUT``; ``OUT``'s absolute path is replaced by ``<OUT>`` in every text
  file.
- the staging folder's random name ``.out.tmp-XXXXXXXX`` (``tempfile.mkdtemp``: jaxdrum dem
  writes into it and renames it to ``out`` at the end): in ``log.lammps``'s ``dump`` line, the
  ``# source:`` line of ``dem/out/*_profile.csv`` and ``"source"`` in ``dem/out/surface.json``.

No output holds a timestamp or a hostname. The DEM dump is reproducible run to run (checked
twice on one commit) with the scene's explicit ``ranks = 1`` (the LAMMPS library in-process, one
domain) and the [dem] default seed; ranks are fixed so the trajectory does not depend on the
machine's core count (the default ``ranks`` is the cores, and another domain decomposition is
another trajectory: tests/test_dem.py).

Run from the repository root (about 3-5 min on a loaded 2-core machine):

    PYTHONPATH=$PWD python benchmarks/identity.py --out /tmp/id-a --manifest /tmp/id-a.json
    PYTHONPATH=$PWD python benchmarks/identity.py --out /tmp/id-b --manifest /tmp/id-b.json \\
        --compare /tmp/id-a.json
    python benchmarks/identity.py --hash-only --out /tmp/id-b --compare /tmp/id-a.json   # no run
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import platform
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
N = "<normalised>"

TABLE1_ARGS = ["run", "--out", "out", "-q"]

SWEEP = """\
# 10^4 cases: 100 speeds x 100 fills on a grid, all three effects (the default), Table I otherwise
[sweep]
mode = "grid"
"operation.critical_speed_fraction" = {speeds}
"operation.fill" = {fills}
"""

SOBOL = """\
[simulate]
effects = ["azimuthal"]
chunk_size = 8
[ranges]
eta = [0.004, 0.008]
"operation.fill" = [0.25, 0.45]
[sobol]
samples = 8
outputs = ["y_end", "y_mid"]
resamples = 50
"""

DEM = """\
[drum]
radius = 0.025
length = 0.015
[material]
particle_diameter = 0.003
particle_density = 2500.0
solids_fraction = 0.6
[operation]
fill = 0.35
critical_speed_fraction = 0.5
[dem]
youngs_modulus = 5.0e5
wall_friction = 0.6
end_wall_friction = 0.3
settle_revolutions = 1.0
average_revolutions = 1.5
frames_per_revolution = 8
ranks = 1
"""

CLUSTER = """\
[simulate]
effects = ["azimuthal"]
chunk_size = 8
[sweep]
mode = "grid"
"operation.critical_speed_fraction" = [0.05, 0.2, 0.35, 0.5, 0.65, 0.8]
"operation.fill" = [0.25, 0.35, 0.45, 0.55]
"""

FIT_FILES = ["example_calibration.toml", "synthetic_30pct.csv", "synthetic_55pct.csv"]


def _grid(lo: float, hi: float, n: int) -> list[float]:
    return [round(lo + (hi - lo) * i / (n - 1), 12) for i in range(n)]


def _workloads() -> list[tuple[str, dict[str, str], list[list[str]]]]:
    """(name, files to write into its folder, commands) for each workload."""
    fit_dir = ROOT / "fitting" / "data"
    fit_inputs = {name: (fit_dir / name).read_text() for name in FIT_FILES}
    sweep = SWEEP.format(speeds=_grid(0.01, 0.85, 100), fills=_grid(0.1, 0.8, 100))
    origin = "DEM output (LAMMPS simulation), not a measurement"
    return [
        ("table1", {}, [TABLE1_ARGS]),
        ("sweep", {"sweep.toml": sweep}, [["run", "sweep.toml", "--out", "out", "-q"]]),
        ("sobol", {"sobol.toml": SOBOL}, [["sensitivity", "sobol.toml", "--out", "out", "-q"]]),
        ("fit", fit_inputs, [["fit", "example_calibration.toml", "--out", "out", "-q"]]),
        (
            "dem",
            {"small.toml": DEM},
            [
                ["dem", "small.toml", "--out", "out", "-q"],
                ["surface", "out/dump.drum.gz", "--drum", "small.toml", "--out", "surface", "-q", "--origin", origin],
            ],
        ),
        ("cluster", {"sweep.toml": CLUSTER}, [["run", "sweep.toml", "--workers", "2", "--out", "out", "-q"]]),
    ]


# (file name pattern, regular expression, replacement); applied in order to text files
_NUM = r"-?[0-9.]+(?:[eE][-+]?[0-9]+)?"
RULES: list[tuple[str, str, str]] = [
    # wall times of the Sobol study (sampling, evaluation, analysis) and of the fit
    (r"sobol\.json$", r'("seconds": )\{[^}]*\}', rf'\1"{N}"'),
    (r"fit\.json$", rf'("elapsed_s": ){_NUM}', rf'\1"{N}"'),
    # LAMMPS wall time and the rate from it
    (r"provenance\.json$", rf'("(?:wall_time_s|particle_steps_per_s)": ){_NUM}', rf'\1"{N}"'),
    # LAMMPS timing report
    (r"log\.lammps$", rf"^(  create_atoms CPU = ){_NUM}( seconds)$", rf"\1{N}\2"),
    (r"log\.lammps$", rf"^(Loop time of ){_NUM}( on .*)$", rf"\1{N}\2"),
    (r"log\.lammps$", r"^(Performance: ).*$", rf"\1{N}"),
    (r"log\.lammps$", rf"^{_NUM}(% CPU use with .*)$", rf"{N}\1"),
    (r"log\.lammps$", r"^((?:Pair|Bond|Kspace|Neigh|Comm|Output|Modify|Other)\s*\|).*$", rf"\1{N}"),
    (r"log\.lammps$", r"^(Total wall time: ).*$", rf"\1{N}"),
    # the staging folder's random name
    (r".*", r"\.out\.tmp-[A-Za-z0-9_]+", f".out.tmp-{N}"),
]
TEXT_SUFFIXES = {".json", ".csv", ".toml", ".txt", ".md", ".lammps", ".drum", ""}


def _is_text(path: Path) -> bool:
    return path.suffix in TEXT_SUFFIXES or path.name.startswith("log.")


def normalise(rel: str, data: bytes, out: Path) -> tuple[bytes, list[str]]:
    """The bytes to hash and the rules that changed something (OUT's absolute path -> <OUT>)."""
    if not _is_text(Path(rel)):
        return data, []
    try:
        text = data.decode()
    except UnicodeDecodeError:
        return data, []
    used = []
    if str(out) in text:
        text, used = text.replace(str(out), "<OUT>"), ["absolute path of OUT"]
    for name, pattern, repl in RULES:
        if re.search(name, Path(rel).name):
            new = re.sub(pattern, repl, text, flags=re.M)
            if new != text:
                used.append(pattern)
            text = new
    return text.encode(), used


def run_workloads(out: Path) -> dict[str, float]:
    if out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    times = {}
    for name, files, commands in _workloads():
        here = out / name
        here.mkdir()
        for fname, text in files.items():
            (here / fname).write_text(text)
        t0 = time.perf_counter()
        for args in commands:
            cmd = [sys.executable, "-m", "jaxdrum.cli", *args]
            print(f"[{name}] {' '.join(args)}", flush=True)
            proc = subprocess.run(cmd, cwd=here, env=env, capture_output=True, text=True)
            if proc.returncode != 0:
                sys.exit(f"{name}: {' '.join(args)} exited {proc.returncode}:\n{proc.stdout}\n{proc.stderr}")
        times[name] = time.perf_counter() - t0
        print(f"[{name}] {times[name]:.1f} s", flush=True)
    return times


def manifest(out: Path, times: dict[str, float]) -> dict:
    files, normalised = {}, {}
    for path in sorted(p for p in out.rglob("*") if p.is_file()):
        rel = path.relative_to(out).as_posix()
        data, used = normalise(rel, path.read_bytes(), out)
        files[rel] = hashlib.sha256(data).hexdigest()
        if used:
            normalised[rel] = used
    git = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    return {
        "files": files,
        "normalised": normalised,
        "wall_time_s": times,
        "commit": git,
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
    }


def compare(mine: dict, other: dict) -> int:
    a, b = mine["files"], other["files"]
    bad = 0
    for rel in sorted(set(a) | set(b)):
        if rel not in a or rel not in b:
            state = "missing here" if rel not in a else "missing there"
        else:
            state = "same" if a[rel] == b[rel] else "different"
        bad += state != "same"
        print(f"{state:13s} {rel}")
    print(
        f"{len(set(a) | set(b)) - bad} same, {bad} different or missing (commits {mine['commit']} / {other['commit']})"
    )
    return 1 if bad else 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, required=True, help="output folder (replaced unless --hash-only)")
    p.add_argument("--manifest", type=Path, help="manifest JSON to write (default: OUT.json beside OUT)")
    p.add_argument(
        "--compare", type=Path, metavar="OTHER_MANIFEST", help="compare with this manifest; exit 1 if any file differs"
    )
    p.add_argument("--hash-only", action="store_true", help="run nothing: hash the outputs already in OUT")
    args = p.parse_args(argv)
    out = args.out.resolve()
    path = args.manifest or out.with_suffix(".json")
    if args.hash_only:
        times = json.loads(path.read_text())["wall_time_s"] if path.exists() else {}
    else:
        times = run_workloads(out)
    m = manifest(out, times)
    path.write_text(json.dumps(m, indent=2) + "\n")
    print(f"wrote {path}: {len(m['files'])} files, {sum(times.values()):.0f} s of workloads")
    if args.compare:
        return compare(m, json.loads(args.compare.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
