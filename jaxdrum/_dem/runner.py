"""Running a LAMMPS input: the library in this process (one rank) or an ``mpirun lmp`` job (more),
with a progress bar over simulated revolutions, and stopping either cleanly on an interrupt (the
library run by ``force_timeout``, the ``mpirun`` job by signals to its process group and every
process below it)."""

from __future__ import annotations

import os
import re
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

from .script import DEM_INPUT
from .setup import DemSetup, shell_count


def _progress_bar(setup: DemSetup, enabled: bool | None):
    from tqdm.auto import tqdm

    total = sum(setup.revolutions)
    return tqdm(
        total=round(total, 3),
        unit="rev",
        desc="jaxdrum dem",
        disable=(enabled is False),
        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} rev [{elapsed}<{remaining}{postfix}]",
    )


_THERMO = re.compile(r"^\s*(\d+)\s+[-+0-9.eE]+\s+\d+\s+")


def _last_step_in_log(log: Path) -> int | None:
    try:
        with open(log, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            fh.seek(max(0, size - 4096))
            tail = fh.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return None
    for line in reversed(tail):
        m = _THERMO.match(line)
        if m:
            return int(m.group(1))
    return None


def _descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (Linux /proc; empty elsewhere)."""
    children: dict[int, list[int]] = {}
    for q in Path("/proc").glob("[0-9]*"):
        try:
            ppid = int((q / "stat").read_text().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(q.name))
    out, todo = set(), [pid]
    while todo:
        for c in children.get(todo.pop(), ()):
            if c not in out:
                out.add(c)
                todo.append(c)
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


def _stop_process_group(proc: subprocess.Popen, grace: float = 5.0) -> None:
    """Stop an ``mpirun`` job: SIGTERM to mpirun's process group and to every process below it
    (hydra puts each proxy and rank in a session of its own, and the wheel's ``lmp`` is a
    wrapper around the real executable), SIGKILL to what is left after ``grace`` s; return once
    none of them is left."""
    import signal

    procs = _descendants(proc.pid)
    for sig in (signal.SIGTERM, signal.SIGKILL):
        for target in (proc.pid, *procs):
            try:
                os.kill(target, sig)
            except (ProcessLookupError, PermissionError):
                pass
        t_end = time.monotonic() + grace
        while time.monotonic() < t_end:
            proc.poll()  # reap mpirun itself
            procs = {q for q in procs | _descendants(proc.pid) if _alive(q)}
            if proc.returncode is not None and not procs:
                return
            time.sleep(0.05)
    proc.wait()


def _absolute_dump(text: str, workdir: Path) -> str:
    """in.drum with its dump file named by absolute path (the library run never changes directory)."""
    out = []
    for line in text.splitlines():
        w = line.split()
        if len(w) > 5 and w[0] == "dump" and w[3] == "custom":
            w[5] = '"' + str(workdir / w[5]) + '"'
            line = " ".join(w)
        out.append(line)
    return "\n".join(out) + "\n"


def run_lammps(setup: DemSetup, workdir: Path, progress: bool | None = None) -> dict:
    """Run ``in.drum`` in ``workdir`` (library in this process for one rank, ``mpirun lmp`` for more),
    showing a tqdm bar over simulated revolutions.

    The library run creates the LAMMPS instance in the thread that runs it (OpenMP state is per
    thread; ``load_lammps`` sets OMP_NUM_THREADS=1 first) and names the dump by absolute path, so
    the calling process's working directory is never changed. An interrupt (KeyboardInterrupt,
    SIGTERM turned into one by ``jaxdrum dem``) stops LAMMPS before it propagates: the library
    run through ``lammps_force_timeout`` (the current and every later ``run`` end at once), the
    ``mpirun`` job by SIGTERM (then SIGKILL) to its own process group, so that no rank outlives
    the caller and the output directory can be removed.

    Args:
        setup: the run (its ``dem.ranks`` picks the library or ``mpirun``).
        workdir: the directory holding ``in.drum``; ``log.lammps`` and the dump are written there.
        progress: show the bar (False: never; None: tqdm's default).

    Returns:
        ``{"version", "atoms", "wall_time_s"}``: the LAMMPS version, the atoms at the end and the
        wall time (s).

    Raises:
        RuntimeError: LAMMPS failed (the last ERROR line of its log) or ``mpirun`` exited non-zero.
    """
    from .lammps import load_lammps, mpirun_command

    ranks = int(setup.dem["ranks"])
    workdir = Path(workdir).resolve()
    infile, log = workdir / DEM_INPUT, workdir / "log.lammps"
    state: dict[str, Any] = {}
    bar = _progress_bar(setup, progress)
    steps_per_rev = setup.frames_per_revolution * setup.steps_per_frame
    t0 = time.perf_counter()
    if ranks == 1:
        lammps = load_lammps()
        text = _absolute_dump(infile.read_text(), workdir)
        ready = threading.Event()

        def work():
            try:
                lmp = lammps.lammps(cmdargs=["-log", str(log), "-screen", "none", "-nocite"])
                state["lmp"] = lmp
                state["version"] = lmp.version()
                ready.set()
                if not state.get("stop"):
                    lmp.commands_string(text)
                state["atoms"] = lmp.get_natoms()
                lmp.close()
            except Exception as err:  # noqa: BLE001 (reported in the main thread)
                state["error"] = err
            finally:
                ready.set()

        thread = threading.Thread(target=work, daemon=True, name="jaxdrum-lammps")
        thread.start()
        try:
            ready.wait()
            while thread.is_alive():
                thread.join(0.5)
                lmp = state.get("lmp")
                if lmp is not None and thread.is_alive():
                    step = lmp.extract_global("ntimestep") or 0
                    bar.n = round(min(step / steps_per_rev, bar.total), 3)
                    bar.refresh()
        except BaseException:  # interrupted: stop the run, let the thread finish, then re-raise
            state["stop"] = True
            lmp = state.get("lmp")
            if lmp is not None:
                lmp.force_timeout()
            thread.join(30.0)
            bar.close()
            raise
    else:
        cmd, env = mpirun_command(ranks)
        proc = subprocess.Popen(
            cmd + ["-in", DEM_INPUT, "-log", "log.lammps", "-screen", "none", "-nocite"],
            cwd=workdir,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,  # its own process group: stopped as a whole, not by the terminal's Ctrl-C
        )
        try:
            while proc.poll() is None:
                time.sleep(0.5)
                step = _last_step_in_log(log)
                if step is not None:
                    bar.n = round(min(step / steps_per_rev, bar.total), 3)
                    bar.refresh()
        finally:
            if proc.poll() is None:  # interrupted: stop the MPI job before the directory is removed
                _stop_process_group(proc)
                bar.close()
        out = proc.stdout.read() if proc.stdout else ""
        if proc.returncode != 0:
            state["error"] = RuntimeError(f"mpirun lmp exited with status {proc.returncode}: {out.strip()[-500:]}")
        m = re.search(r"LAMMPS \((.*?)\)", log.read_text(errors="replace")) if log.exists() else None
        state["version"] = m.group(1) if m else "unknown"
        state["atoms"] = setup.n_particles + shell_count(setup)
    wall = time.perf_counter() - t0
    bar.n = bar.total
    bar.close()
    if "error" in state:
        msg = str(state["error"]).strip().splitlines()
        tail = ""
        if log.exists():
            errs = [ln for ln in log.read_text(errors="replace").splitlines() if "ERROR" in ln]
            tail = errs[-1] if errs else ""
        raise RuntimeError(f"LAMMPS failed: {tail or (msg[-1] if msg else 'unknown error')}")
    state["wall_time_s"] = wall
    state.pop("lmp", None)
    return state
