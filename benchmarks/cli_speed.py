"""The speed that reaches a `jaxdrum run` user (issue 23, items 2 and 3), every ratio measured in one run.

Run from the repository root:

    python benchmarks/cli_speed.py            # ~10-15 min on 2 cores
    python benchmarks/cli_speed.py --quick    # 10^4 cases, fewer repeats

It prints the machine, then:

1. **SciPy baseline**, as ``benchmarks/work_precision.py`` measures it: ``tests/reference.py``'s
   ``reference_surface`` (solve_ivp DOP853 + brentq) at rtol 1e-9 (the matched accuracy of the
   committed work-precision run) on the first 32 of its cases (``work_precision.cases``, seed 0,
   repeated here as ``_cases``),
   the best of 2 per case, the median over cases.
2. **A case-table sweep through ``jaxdrum run``**: 10^5 zipped cases (speed 1-85 % of critical,
   fill 0.1-0.8, mu 0.05-0.9; case 1 at granular viscosity 2 Pa s, so that it needs the fallback
   tiers and both runs load both programs), as ``[sweep] cases = "cases.csv"``, net of a 2-case
   run of the same scene; both warm (one untimed run of each first), the median of the repeats,
   interleaved. Then the same sweep as TOML lists (one warm, one timed run), for comparison.
3. **Cold start**: ``jaxdrum run`` (Table I, figures) with an empty compilation cache and program
   store, warm, and the first run after ``jaxdrum warm``, against ``python -c "import jaxdrum"``
   (the median of 3).

Timings on a shared machine vary by up to 2x between runs: compare the ratios, which are taken
within this run. Writes ``benchmarks/results/cli_speed.{json,md}``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
EXE = [sys.executable, "-m", "jaxdrum.cli"]
KEYS = ("operation.critical_speed_fraction", "operation.fill", "material.friction", "material.granular_viscosity")


def _cases(n: int):
    """``work_precision.cases`` (seed 0) as dimensionless (Lambda, mu, fill) arrays."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import work_precision as wp

    return tuple(np.asarray(v) for v in wp.dimensionless(wp.cases(n)))


def scipy_baseline(n: int = 32) -> float:
    sys.path.insert(0, str(ROOT / "tests"))
    import reference  # tests/reference.py, written independently of jaxdrum

    Lam, mu, a = _cases(64)
    times = []
    for i in range(n):
        ts = []
        for _ in range(2):
            t = time.perf_counter()
            reference.reference_surface(Lam[i], mu[i], a[i], rtol=1e-9)
            ts.append(time.perf_counter() - t)
        times.append(min(ts))
    return float(np.median(times))


def columns(n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    frac, fill, mu = (rng.uniform(lo, hi, n) for lo, hi in ((0.01, 0.85), (0.1, 0.8), (0.05, 0.9)))
    eta = np.full(n, 0.006)
    eta[1] = 2.0
    return [frac, fill, mu, eta]


def write_table_scene(tmp: Path, n: int) -> Path:
    cols = columns(n)
    with open(tmp / f"cases{n}.csv", "w") as fh:
        fh.write(",".join(KEYS) + "\n")
        fh.write("\n".join(",".join(f"{v:.17g}" for v in row) for row in zip(*cols)) + "\n")
    path = tmp / f"table{n}.toml"
    path.write_text(f'[simulate]\neffects = ["azimuthal"]\n[sweep]\ncases = "cases{n}.csv"\n')
    return path


def write_toml_scene(tmp: Path, n: int) -> Path:
    lines = ['[simulate]\neffects = ["azimuthal"]\n[sweep]\nmode = "zip"']
    for k, c in zip(KEYS, columns(n)):
        lines.append(f'"{k}" = [{", ".join(f"{v:.17g}" for v in c)}]')
    path = tmp / f"lists{n}.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def timed(args: list[str], env=None) -> float:
    t = time.perf_counter()
    proc = subprocess.run(EXE + args, capture_output=True, text=True, cwd=ROOT, env=env)
    dt = time.perf_counter() - t
    if proc.returncode != 0:
        raise RuntimeError(f"jaxdrum {' '.join(args)}: {proc.stderr.strip().splitlines()[-1:]}")
    return dt


def sweep_rows(n: int, repeats: int, toml: bool) -> dict:
    out: dict = {"n": n}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        small, big = write_table_scene(tmp, 2), write_table_scene(tmp, n)
        for s in (small, big):  # fill the caches
            timed(["run", str(s), "--quiet", "--out", str(tmp / "warmup")])
        t2, tn = [], []
        for _ in range(repeats):
            t2.append(timed(["run", str(small), "--quiet", "--out", str(tmp / "o2")]))
            tn.append(timed(["run", str(big), "--quiet", "--out", str(tmp / "on")]))
        out.update(t_2=t2, t_n=tn, t_case=(np.median(tn) - np.median(t2)) / (n - 2))
        print(f"  case table: 2 cases {np.round(t2, 2)} s, {n} cases {np.round(tn, 2)} s", flush=True)
        if toml:
            lists = write_toml_scene(tmp, n)
            timed(["run", str(lists), "--quiet", "--out", str(tmp / "warmup")])
            out["t_n_toml"] = timed(["run", str(lists), "--quiet", "--out", str(tmp / "ol")])
            out["t_case_toml"] = (out["t_n_toml"] - np.median(t2)) / (n - 2)
            print(f"  TOML lists: {n} cases {out['t_n_toml']:.2f} s", flush=True)
    return out


def cold_rows() -> dict:
    out: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        env_a = dict(os.environ, JAXDRUM_CACHE_DIR=str(tmp / "a" / "xla"))
        env_b = dict(os.environ, JAXDRUM_CACHE_DIR=str(tmp / "b" / "xla"))
        imports = []
        for _ in range(3):
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import jaxdrum"], cwd=ROOT, env=env_a, check=True)
            imports.append(time.perf_counter() - t)
        out["import"] = float(np.median(imports))
        out["cold"] = timed(["run", "--quiet", "--out", str(tmp / "cold")], env_a)
        out["warm"] = float(np.median([timed(["run", "--quiet", "--out", str(tmp / "w")], env_a) for _ in range(2)]))
        out["warm_command"] = timed(["warm", "--quiet"], env_b)
        out["after_warm"] = timed(["run", "--quiet", "--out", str(tmp / "aw")], env_b)
        print(f"  {out}", flush=True)
    return out


def markdown(info: dict, r: dict) -> str:
    sci, sw, c = r["scipy"], r["sweep"], r["cold"]
    lines = [
        "# `jaxdrum run` speed (benchmarks/cli_speed.py)",
        "",
        f"Machine: {info['machine']}; load average at start {info['load']}. Every ratio is taken within this run.",
        "",
        "| what | measured | ratio | goal |",
        "| --- | --- | --- | --- |",
        f"| SciPy baseline (reference_surface, rtol 1e-9, median of 32 cases) | {sci * 1e3:.1f} ms per solve | | |",
        f"| `jaxdrum run`, {sw['n']}-case table (`[sweep] cases`), net of a 2-case run, warm | "
        f"{sw['t_case'] * 1e6:.1f} us per case | {sci / sw['t_case']:.0f}x SciPy | 1000x: "
        f"{'met' if sci / sw['t_case'] >= 1000 else 'missed'} |",
    ]
    if "t_case_toml" in sw:
        lines.append(
            f"| the same sweep as TOML lists | {sw['t_case_toml'] * 1e6:.1f} us per case | "
            f"{sci / sw['t_case_toml']:.0f}x SciPy | |"
        )
    lines += [
        f'| `python -c "import jaxdrum"` | {c["import"]:.2f} s | | |',
        f"| cold `jaxdrum run` (Table I, figures; empty caches) | {c['cold']:.1f} s | {c['cold'] / c['import']:.1f}x the import | at most 4x: "
        f"{'met' if c['cold'] <= 4 * c['import'] else 'missed'} |",
        f"| warm `jaxdrum run` | {c['warm']:.2f} s | {c['warm'] / c['import']:.2f}x the import | at most 1.5x: "
        f"{'met' if c['warm'] <= 1.5 * c['import'] else 'missed'} |",
        f"| `jaxdrum warm` (empty caches) | {c['warm_command']:.1f} s | {c['warm_command'] / c['cold']:.2f}x the cold run | |",
        f"| first `jaxdrum run` after `jaxdrum warm` | {c['after_warm']:.2f} s | {c['after_warm'] / c['import']:.2f}x the import | |",
        "",
        f"Raw times: 2-case runs {np.round(sw['t_2'], 2).tolist()} s, {sw['n']}-case runs {np.round(sw['t_n'], 2).tolist()} s.",
    ]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--skip", default="", help="comma-separated: sweep,toml,cold")
    args = ap.parse_args(argv)
    skip = set(filter(None, args.skip.split(",")))
    cpu = (
        next(
            (
                ln.split(":", 1)[1].strip()
                for ln in Path("/proc/cpuinfo").read_text().splitlines()
                if ln.startswith("model name")
            ),
            None,
        )
        if Path("/proc/cpuinfo").exists()
        else None
    )
    info = {
        "machine": f"{cpu or platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "load": os.getloadavg()[0],
    }
    print(info, flush=True)
    r = {"scipy": scipy_baseline(16 if args.quick else 32)}
    print(f"SciPy baseline: {r['scipy'] * 1e3:.2f} ms per solve", flush=True)
    if "sweep" not in skip:
        r["sweep"] = sweep_rows(10_000 if args.quick else 100_000, 2 if args.quick else 3, "toml" not in skip)
        print(f"  net {r['sweep']['t_case'] * 1e6:.1f} us per case: {r['scipy'] / r['sweep']['t_case']:.0f}x SciPy")
    if "cold" not in skip:
        r["cold"] = cold_rows()
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "cli_speed.json").write_text(json.dumps({"info": info, **r}, indent=2, default=float) + "\n")
    if {"sweep", "cold"} <= set(r):
        text = markdown(info, r)
        (RESULTS / "cli_speed.md").write_text(text)
        print(text)


if __name__ == "__main__":
    main()
