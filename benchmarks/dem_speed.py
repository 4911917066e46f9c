"""DEM speed (issue 20): ``jaxdrum dem`` against the wheel's ``lmp`` run by hand on the same ``in.drum``.

Run from the repository root (a few minutes on a loaded 2-core machine):

    python benchmarks/dem_speed.py                  # 2 alternating repetitions, ranks 1 and 2
    python benchmarks/dem_speed.py --reps 3 --revolutions 0.5

For each repetition and rank count, ``jaxdrum dem`` runs the committed scene
``fitting/data/dem/fill20_crit30.toml`` (1,920 spheres at the scene's phi, no pre-run, no
extraction, ``--revolutions`` turns in all), then the wheel's ``lmp`` runs the ``in.drum`` that
``jaxdrum dem`` wrote, by hand, in a directory of its own (``OMP_NUM_THREADS=1``; ``mpirun -np 2
lmp`` for two ranks), alternately, so that both see the same load. Particle-steps per second are
N x steps / the LAMMPS loop time of each ``log.lammps`` (the sum of its "Loop time of" lines:
what LAMMPS itself spends, without the start-up of Python or MPI); the wall times, start-up
included, are reported too. The walls: the same input with the end walls at the shell's friction,
for which ``jaxdrum dem`` writes one closed rotating region instead of three, run by hand; the
"Modify" share of the loop is the walls' (with gravity and the integrator, a few per cent).

It prints a table and writes ``benchmarks/results/dem_speed.md``. The machine's load average is
printed beside each row: other processes share the cores.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = ROOT / "fitting" / "data" / "dem" / "fill20_crit30.toml"


def loop_stats(log: Path) -> dict:
    """Loop time (s), steps, atoms and the Modify / Pair / Other shares (% of the last loop) of a log."""
    text = log.read_text(errors="replace")
    loops = re.findall(r"Loop time of ([0-9.eE+-]+) on \d+ procs for (\d+) steps with (\d+) atoms", text)
    out = {
        "loop_s": sum(float(t) for t, _, _ in loops),
        "steps": sum(int(s) for _, s, _ in loops),
        "atoms": int(loops[-1][2]),
    }
    for sec in ("Pair", "Modify", "Other"):
        m = re.findall(rf"^{sec}\s*\|.*\|\s*([0-9.]+)\s*$", text, re.M)
        out[sec] = float(m[-1]) if m else float("nan")
    return out


def scene_text(revolutions: float, ranks: int, same_friction: bool) -> str:
    text = SCENE.read_text()
    half = revolutions / 2
    text = re.sub(r"settle_revolutions = [0-9.]+", f"settle_revolutions = {half}", text)
    text = re.sub(r"average_revolutions = [0-9.]+", f"average_revolutions = {half}", text)
    text += f"fill_prerun_revolutions = 0\nranks = {ranks}\n"
    if same_friction:
        text = re.sub(r"end_wall_friction = [0-9.]+", "end_wall_friction = 0.6", text)
    return text


def write_input(work: Path, revolutions: float, ranks: int, same_friction: bool = False) -> Path:
    """The in.drum ``jaxdrum dem`` writes for this scene (``lammps_input`` of its ``dem_setup``)."""
    sys.path.insert(0, str(ROOT))
    from jaxdrum import load_scene
    from jaxdrum._dem.script import lammps_input
    from jaxdrum._dem.setup import dem_setup

    scene = work / "scene.toml"
    scene.write_text(scene_text(revolutions, ranks, same_friction))
    path = work / "in.drum"
    path.write_text(lammps_input(dem_setup(load_scene(scene))))
    return path


def run_jaxdrum(work: Path, revolutions: float, ranks: int, same_friction: bool = False) -> tuple[dict, float, Path]:
    scene = work / "scene.toml"
    scene.write_text(scene_text(revolutions, ranks, same_friction))
    out = work / "jaxdrum"
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "jaxdrum.cli", "dem", str(scene), "--out", str(out), "-q", "--no-extract"]
    subprocess.run(cmd, check=True, env=env)
    return loop_stats(out / "log.lammps"), time.perf_counter() - t0, out / "in.drum"


def run_lmp(work: Path, infile: Path, ranks: int) -> tuple[dict, float]:
    sys.path.insert(0, str(ROOT))
    from jaxdrum._dem.lammps import mpirun_command

    d = work / "lmp"
    d.mkdir()
    shutil.copy(infile, d / "in.drum")
    cmd, env = mpirun_command(ranks)
    env["OMP_NUM_THREADS"] = "1"
    if ranks == 1:
        cmd = cmd[3:]  # the executable alone
    t0 = time.perf_counter()
    subprocess.run(
        cmd + ["-in", "in.drum", "-log", "log.lammps", "-screen", "none", "-nocite"], cwd=d, env=env, check=True
    )
    return loop_stats(d / "log.lammps"), time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2)
    ap.add_argument("--revolutions", type=float, default=0.5, help="turns per run (settle + average)")
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results" / "dem_speed.md"))
    args = ap.parse_args(argv)
    rows, ratios = [], {r: [] for r in args.ranks}
    for rep in range(args.reps):
        for ranks in args.ranks:
            with tempfile.TemporaryDirectory() as tmp:
                work = Path(tmp)
                infile = write_input(work, args.revolutions, ranks)  # the in.drum jaxdrum dem writes
                order = ("jaxdrum", "lmp") if rep % 2 == 0 else ("lmp", "jaxdrum")  # alternate who goes first
                res = {}
                for who in order:
                    load = os.getloadavg()[0]
                    if who == "jaxdrum":
                        st, wall, written = run_jaxdrum(work, args.revolutions, ranks)
                        assert written.read_text() == infile.read_text()
                    else:
                        st, wall = run_lmp(work, infile, ranks)
                    res[who] = (st, wall, load)
                for who in ("jaxdrum", "lmp"):
                    st, wall, load = res[who]
                    rate = st["atoms"] * st["steps"] / st["loop_s"]
                    rows.append(
                        (
                            rep,
                            ranks,
                            who,
                            st["atoms"],
                            st["steps"],
                            rate,
                            st["loop_s"],
                            wall,
                            st["Modify"],
                            st["Other"],
                            load,
                        )
                    )
                rj = res["jaxdrum"][0]["loop_s"]
                rl = res["lmp"][0]["loop_s"]
                ratios[ranks].append(rl / rj)
                print(f"rep {rep} ranks {ranks}: jaxdrum/lmp particle-steps/s = {rl / rj:.3f}", flush=True)
    # the walls: three region walls against one closed region (same friction everywhere), by hand
    walls = []
    for same in (False, True):
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp)
            infile = write_input(work, args.revolutions, 1, same_friction=same)
            st, wall = run_lmp(work, infile, 1)
            n_fix = sum(ln.startswith("fix w") for ln in infile.read_text().splitlines())
            walls.append(
                (n_fix, st["atoms"] * st["steps"] / st["loop_s"], st["Modify"], st["Pair"], os.getloadavg()[0])
            )
    lines = [
        "# DEM speed: `jaxdrum dem` against the wheel's `lmp` by hand on the same in.drum",
        "",
        f"Scene: `{SCENE.relative_to(ROOT)}`, {args.revolutions:g} turns per run, no pre-run, no extraction; "
        f"{os.cpu_count()} cores; `python benchmarks/dem_speed.py --reps {args.reps} --revolutions {args.revolutions:g}`.",
        "Particle-steps/s from the LAMMPS loop time of each log.lammps; wall time includes start-up.",
        "",
        "| rep | ranks | run | particles | steps | particle-steps/s | loop (s) | wall (s) | Modify % | Other % | load |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for rep, ranks, who, n, steps, rate, loop, wall, mod, oth, load in rows:
        lines.append(
            f"| {rep} | {ranks} | {'`jaxdrum dem`' if who == 'jaxdrum' else '`lmp` by hand'} | {n} | {steps} | "
            f"{rate:.3g} | {loop:.1f} | {wall:.1f} | {mod:.1f} | {oth:.1f} | {load:.1f} |"
        )
    lines += ["", "| ranks | jaxdrum / lmp (particle-steps/s) | mean | min - max |", "|---|---|---|---|"]
    for r, v in ratios.items():
        lines.append(
            f"| {r} | {', '.join(f'{x:.3f}' for x in v)} | {statistics.mean(v):.3f} | {min(v):.3f} - {max(v):.3f} |"
        )
    lines += [
        "",
        "Walls (one rank, `lmp` by hand; the second input has the end walls at the shell's friction, 0.6):",
        "",
        "| wall fixes | particle-steps/s | Modify % | Pair % | load |",
        "|---|---|---|---|---|",
    ]
    for n_fix, rate, mod, pair, load in walls:
        lines.append(f"| {n_fix} | {rate:.3g} | {mod:.1f} | {pair:.1f} | {load:.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    Path(args.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
