"""Work-precision benchmark of the jaxdrum surface solve (issue 4), side by side with SciPy.

Run from the repository root (one command; ~10 min on a 2-core machine, ~2 min with --quick):

    python benchmarks/work_precision.py            # full run
    python benchmarks/work_precision.py --quick    # short run (fewer cases, repeats, batch sizes)

It prints the machine and writes ``benchmarks/results/work_precision.png`` (the diagrams),
``work_precision.md`` (all tables) and ``work_precision.csv`` (one row per scheme and setting).

What it measures, all on the same cases (Table I material; speed 1-85 % of critical, fill
0.1-0.8, mu 0.05-0.9, i.e. Lambda 0.13-12; L = 2R, lengths in units of R):

1. **Reference**: the jaxdrum solve with adaptive Dopri8 at rtol 1e-13, cross-checked against the
   independent SciPy reference (``tests/reference.py``: solve_ivp DOP853 + brentq) at rtol 1e-13.
2. **Diagram**: for Tsit5, Dopri5, Dopri8 (fixed steps and adaptive rtol 1e-3..1e-12), Bosh3 and
   Heun (low-order, fixed steps): the worst error in y_mid, y_end, V_disp and the fill residual
   (re-evaluated at the returned d) against the reference, versus the time per solve (compiled,
   warm): single, vmapped, and the gradient of V_disp w.r.t. (eta, mu, omega) (jax.grad).
   These runs switch the fallback off and accept every error estimate, to time the scheme itself.
3. **SciPy baseline** (``reference_surface``) over rtol 1e-5..1e-12 on the same cases, and its
   finite-difference gradient; "matched accuracy" is the cheapest SciPy rtol whose worst V_disp,
   y_mid and y_end errors are below 1e-8 R.
4. **Targets** at the default settings (fallback on): the 10,000-case vmapped sweep, the single
   compiled solve and the gradient, as ratios to SciPy; the same sweep sharded over two XLA host
   devices (a subprocess with ``--xla_force_host_platform_device_count=2``).
5. **Scaling** of the per-case cost and memory with the batch size (1 to 100,000) and
   6. the cold and warm wall time of ``jaxdrum run`` (fresh and filled compilation cache).

Timings are medians of repeats; other processes share the cores, so the load average is
printed with the machine.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))  # the independent SciPy reference

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxdrum  # noqa: E402
from jaxdrum import (  # noqa: E402
    SolverSettings,
    solve_surface,
)
from jaxdrum._solve.schemes import primary  # noqa: E402  (internal: re-evaluate the fill at the returned d)
from jaxdrum._solve.shoot import FILL, features  # noqa: E402

try:
    import reference as scipy_reference  # tests/reference.py (written independently of jaxdrum)
except ImportError:  # pragma: no cover - a checkout without tests/
    scipy_reference = None

RESULTS = ROOT / "benchmarks" / "results"
L_OVER_R = 2.0  # Table I: L = 2 R
TARGET = 1e-8  # accuracy target, units of R
REFERENCE = SolverSettings(solver="dopri8", n_steps=None, rtol=1e-13, atol=1e-15, fallback=False, tol=0.5)
DEFAULTS = SolverSettings()
#: the default solve, vmapped and jitted once (jit caches one program per batch shape)
SOLVE_DEFAULTS = jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, DEFAULTS)))


# --------------------------------------------------------------------------- helpers
def machine() -> dict:
    cpu = platform.processor() or "?"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    import diffrax
    import optimistix

    return dict(
        cpu=cpu,
        cores=os.cpu_count(),
        platform=platform.platform(),
        python=platform.python_version(),
        jax=jax.__version__,
        diffrax=diffrax.__version__,
        optimistix=optimistix.__version__,
        devices=str(jax.devices()),
        load_average=" ".join(f"{x:.2f}" for x in os.getloadavg()),
    )


def block(x):
    return jax.block_until_ready(x)


def median_time(fn, *args, repeats=5, min_time=0.0):
    """Median wall time of fn(*args) (s) after one warm-up call; repeats at least ``repeats`` times
    and until ``min_time`` seconds have passed."""
    block(fn(*args))
    times = []
    t_start = time.perf_counter()
    while len(times) < repeats or time.perf_counter() - t_start < min_time:
        t = time.perf_counter()
        block(fn(*args))
        times.append(time.perf_counter() - t)
        if len(times) > 200:
            break
    return float(np.median(times))


def cases(n: int, seed: int = 0) -> jaxdrum.Inputs:
    """n physical cases: Table I material, speed 1-85 % of critical (log-uniform), fill 0.1-0.8,
    mu 0.05-0.9 (float64 arrays of shape (n,))."""
    rng = np.random.default_rng(seed)
    base = jaxdrum.Inputs()
    omega_c = np.sqrt(float(base.gravity) / float(base.radius))
    frac = np.exp(rng.uniform(np.log(0.01), np.log(0.85), n))
    arrays = {f: np.full(n, float(getattr(base, f))) for f in jaxdrum.INPUT_FIELDS}
    arrays.update(speed=frac * omega_c, friction=rng.uniform(0.05, 0.9, n), fill=rng.uniform(0.1, 0.8, n))
    return jaxdrum.Inputs(**{k: jnp.asarray(v) for k, v in arrays.items()})


def dimensionless(inputs: jaxdrum.Inputs):
    return jaxdrum.Lambda(inputs), jnp.asarray(inputs.friction), jnp.asarray(inputs.fill)


def _features(s):
    """(y_mid, y_end, V_disp / R) of an AzimuthalSurface (units of R, L = 2R)."""
    y_mid, y_end = np.asarray(s.y_mid), np.asarray(s.y_end)
    return np.stack([y_mid, y_end, (y_end - y_mid) * L_OVER_R / (8 * np.pi)], axis=-1)


def vdisp_of(settings):
    """V_disp (m) as a function of x = (eta, mu, omega) for a case ``base``."""

    def f(x, base):
        inp = base.replace(granular_viscosity=x[0], friction=x[1], speed=x[2])
        s = solve_surface(jaxdrum.Lambda(inp), inp.friction, inp.fill, settings)
        return jaxdrum.V_disp(s.y_mid * inp.radius, s.y_end * inp.radius, inp.radius, inp.length)

    return f


def xs_of(inputs):
    return jnp.stack(
        [jnp.asarray(inputs.granular_viscosity), jnp.asarray(inputs.friction), jnp.asarray(inputs.speed)], axis=-1
    )


def take(inputs, idx):
    return jax.tree_util.tree_map(lambda a: jnp.asarray(a)[idx], inputs)


def fill_residual(settings, Lam, mu, alpha, d):
    """|fill - alpha| of the curve shot from the returned d with the scheme the lane used (the
    primary one: these runs have no fallback), re-evaluated rather than taken from the solve."""
    scheme = primary(settings, jaxdrum.Zik())
    k = jnp.zeros((0,))
    G = jax.jit(jax.vmap(lambda d, L, m: features(d, L, m, k, scheme)[0]))(d, Lam, mu)
    return np.abs(np.asarray(G[:, FILL]) - np.asarray(alpha))


# --------------------------------------------------------------------------- measurements
class Bench:
    def __init__(self, quick: bool):
        self.quick = quick
        self.n_cases = 24 if quick else 64
        self.n_single = 6 if quick else 16
        self.repeats = 3 if quick else 5
        self.inputs = cases(self.n_cases)
        self.dimless = dimensionless(self.inputs)
        self.rows: list[dict] = []
        self.tables: dict[str, list] = {}

    # reference --------------------------------------------------------------
    def reference(self):
        t = time.perf_counter()
        f = jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, REFERENCE)))
        s = block(f(*self.dimless))
        self.ref = _features(s)
        self.ref_d = np.asarray(s.inflection_distance)
        g = jax.jit(jax.vmap(jax.grad(vdisp_of(REFERENCE))))
        self.ref_grad = np.asarray(g(xs_of(self.inputs), self.inputs))
        out = dict(seconds=time.perf_counter() - t, status=np.bincount(np.asarray(s.status), minlength=5).tolist())
        if scipy_reference is not None:
            Lam, mu, a = (np.asarray(v) for v in self.dimless)
            sci = np.array(
                [
                    [scipy_reference.reference_surface(Lam[i], mu[i], a[i], rtol=1e-13)[k] for k in ("y_mid", "y_end")]
                    for i in range(self.n_cases)
                ]
            )
            diff = np.abs(sci - self.ref[:, :2]).max()
            out["scipy_1e-13_vs_jax_1e-13"] = float(diff)
        self.reference_check = out
        print(
            f"reference: jax dopri8 rtol 1e-13 vs SciPy DOP853 rtol 1e-13: max |dy| = {out.get('scipy_1e-13_vs_jax_1e-13', float('nan')):.2e} R"
        )

    # one point of the diagram ----------------------------------------------
    def point(self, label, settings, single=True, grad=True):
        Lam, mu, a = self.dimless
        fwd = jax.jit(jax.vmap(lambda L, m, al: solve_surface(L, m, al, settings)))
        t0 = time.perf_counter()
        s = block(fwd(Lam, mu, a))
        compile_s = time.perf_counter() - t0
        feats = _features(s)
        err = np.abs(feats - self.ref).max(axis=0)
        fres = fill_residual(settings, Lam, mu, a, s.inflection_distance).max()
        status = np.asarray(s.status)
        t_vmap = median_time(fwd, Lam, mu, a, repeats=self.repeats, min_time=0.3) / self.n_cases
        row = dict(
            series=label.split(" ")[0],
            label=label,
            solver=settings.solver,
            n_steps=settings.n_steps or "",
            rtol=settings.rtol if settings.n_steps is None else "",
            err_y_mid=err[0],
            err_y_end=err[1],
            err_V_disp=err[2],
            fill_residual=fres,
            not_converged=int((status == 1).sum() + (status == 3).sum()),
            newton_max=int(np.asarray(s.newton_steps).max()),
            compile_s=compile_s,
            t_vmap=t_vmap,
        )
        if single:
            one = jax.jit(lambda L, m, al: solve_surface(L, m, al, settings))
            block(one(Lam[0], mu[0], a[0]))
            row["t_single"] = float(
                np.median([median_time(one, Lam[i], mu[i], a[i], repeats=self.repeats) for i in range(self.n_single)])
            )
        if grad:
            gfun = jax.jit(jax.vmap(jax.grad(vdisp_of(settings))))
            xs = xs_of(self.inputs)
            g = np.asarray(block(gfun(xs, self.inputs)))
            scale = np.abs(self.ref_grad)
            row["err_grad_rel"] = float(np.nanmax(np.abs(g - self.ref_grad) / scale))
            row["t_grad_vmap"] = median_time(gfun, xs, self.inputs, repeats=self.repeats, min_time=0.3) / self.n_cases
            vfun = jax.jit(jax.vmap(vdisp_of(settings)))
            row["t_fwd_phys_vmap"] = (
                median_time(vfun, xs, self.inputs, repeats=self.repeats, min_time=0.3) / self.n_cases
            )
            if single:
                g1 = jax.jit(jax.grad(vdisp_of(settings)))
                one_in = [take(self.inputs, i) for i in range(self.n_single)]
                row["t_grad_single"] = float(
                    np.median([median_time(g1, xs[i], one_in[i], repeats=self.repeats) for i in range(self.n_single)])
                )
        self.rows.append(row)
        print(
            f"  {label:<22} err V_disp {err[2]:.1e} y {max(err[:2]):.1e} fill {fres:.1e}  "
            f"vmap {t_vmap * 1e6:8.1f} us  single {row.get('t_single', float('nan')) * 1e3:7.3f} ms  "
            f"grad/vmap {row.get('t_grad_vmap', float('nan')) * 1e6:8.1f} us  (compile {compile_s:.1f} s)"
        )
        return row

    def diagram(self):
        quick = self.quick
        fixed = {
            "dopri8": [3, 4, 6, 9, 12, 18] if not quick else [4, 9],
            "tsit5": [6, 12, 18, 24, 36] if not quick else [12, 24],
            "dopri5": [12, 24] if not quick else [12],
            "bosh3": [48] if not quick else [],
            "heun": [96, 384] if not quick else [96],
        }
        print("diagram (fallback off; every lane's error estimate accepted):")
        for solver, ns in fixed.items():
            for n in ns:
                st = SolverSettings(solver=solver, n_steps=n, fallback=False, tol=0.5)
                full = solver in ("dopri8", "tsit5")
                self.point(f"{solver} n={n}", st, single=full, grad=full)
        rtols = [1e-5, 1e-8, 1e-11] if not quick else [1e-8]
        for solver in ("dopri8", "tsit5") if not quick else ("dopri8",):
            for r in rtols:
                st = SolverSettings(solver=solver, n_steps=None, rtol=r, atol=r * 1e-2, fallback=False, tol=0.5)
                self.point(f"{solver}-adaptive rtol={r:g}", st, single=True, grad=False)

    def presets(self):
        """The scene presets (``[simulate] accuracy``, ``jaxdrum run --accuracy``) as users get
        them: fallback on, their own error-estimate tolerance."""
        from jaxdrum._scene.scene import ACCURACY

        print("accuracy presets (fallback on):")
        for name, st in ACCURACY.items():
            self.point(f"preset-{name} ({st.solver} n={st.n_steps} tol={st.tol:g})", st, single=True, grad=True)

    # SciPy ---------------------------------------------------------------------
    def scipy(self):
        if scipy_reference is None:
            print("SciPy reference (tests/reference.py) not found: baseline skipped")
            self.scipy_rows = []
            return
        Lam, mu, a = (np.asarray(v) for v in self.dimless)
        n = min(self.n_cases, 16 if self.quick else 32)
        rows = []
        print("SciPy baseline (solve_ivp DOP853 + brentq):")
        for rtol in [1e-5, 1e-7, 1e-8, 1e-9, 1e-10, 1e-12] if not self.quick else [1e-6, 1e-8, 1e-9, 1e-10]:
            feats, times = [], []
            for i in range(n):
                ts = []
                for _ in range(1 if self.quick else 2):
                    t = time.perf_counter()
                    r = scipy_reference.reference_surface(Lam[i], mu[i], a[i], rtol=rtol)
                    ts.append(time.perf_counter() - t)
                times.append(min(ts))
                feats.append(
                    [r["y_mid"], r["y_end"], (r["y_end"] - r["y_mid"]) * L_OVER_R / (8 * np.pi), abs(r["fill"] - a[i])]
                )
            feats = np.array(feats)
            err = np.abs(feats[:, :3] - self.ref[:n]).max(axis=0)
            row = dict(
                rtol=rtol,
                err_y_mid=err[0],
                err_y_end=err[1],
                err_V_disp=err[2],
                fill_residual=feats[:, 3].max(),
                t_single=float(np.median(times)),
            )
            rows.append(row)
            print(
                f"  rtol {rtol:g}: err V_disp {err[2]:.1e} y {max(err[:2]):.1e}  {row['t_single'] * 1e3:.2f} ms/solve"
            )
        self.scipy_rows = rows
        ok = [r for r in rows if max(r["err_y_mid"], r["err_y_end"], r["err_V_disp"]) <= TARGET]
        self.scipy_matched = min(ok, key=lambda r: r["t_single"]) if ok else rows[-1]
        # finite-difference gradient of V_disp at the matched tolerance (central differences in
        # log eta, mu, log omega: 6 solves + 1; SciPy has no derivatives)
        r0 = self.scipy_matched["rtol"]
        m = min(n, 4 if self.quick else 8)
        t = time.perf_counter()
        for i in range(m):
            for k in range(7):
                scipy_reference.reference_surface(
                    Lam[i] * (1 + 1e-4 * (k % 2)), mu[i] + 1e-5 * (k // 2 % 2), a[i], rtol=r0
                )
        self.scipy_grad_time = (time.perf_counter() - t) / m
        print(
            f"  matched accuracy (<= {TARGET:g} R): rtol {r0:g}, {self.scipy_matched['t_single'] * 1e3:.2f} ms/solve; "
            f"FD gradient (7 solves) {self.scipy_grad_time * 1e3:.1f} ms"
        )

    # targets -------------------------------------------------------------------
    def targets(self):
        st = DEFAULTS  # fallback on
        N = 2_000 if self.quick else 10_000
        big = cases(N, seed=1)
        Lam, mu, a = dimensionless(big)
        f = SOLVE_DEFAULTS
        t0 = time.perf_counter()
        s = block(f(Lam, mu, a))
        compile_s = time.perf_counter() - t0
        status = np.asarray(s.status)
        t_sweep = median_time(f, Lam, mu, a, repeats=3) / N
        # the same cases in chunks of 1024 (the scene default) and 256
        chunked = {}
        for chunk in (256, 1024):

            def run_chunks(L, m, al, chunk=chunk):
                return [
                    f(L[i : i + chunk], m[i : i + chunk], al[i : i + chunk]) for i in range(0, N - N % chunk, chunk)
                ]

            chunked[chunk] = median_time(run_chunks, Lam, mu, a, repeats=3) / (N - N % chunk)
        one = jax.jit(lambda L, m, al: solve_surface(L, m, al, st))
        t_single = float(
            np.median([median_time(one, Lam[i], mu[i], a[i], repeats=self.repeats) for i in range(self.n_single)])
        )
        fwd = jax.jit(jax.vmap(vdisp_of(st)))
        grad = jax.jit(jax.vmap(jax.grad(vdisp_of(st))))
        xs = xs_of(big)
        t_fwd = median_time(fwd, xs, big, repeats=3) / N
        t_grad = median_time(grad, xs, big, repeats=3) / N
        one_f = jax.jit(vdisp_of(st))
        one_g = jax.jit(jax.grad(vdisp_of(st)))
        singles = [take(big, i) for i in range(self.n_single)]
        t_fwd1 = float(
            np.median([median_time(one_f, xs[i], singles[i], repeats=self.repeats) for i in range(self.n_single)])
        )
        t_grad1 = float(
            np.median([median_time(one_g, xs[i], singles[i], repeats=self.repeats) for i in range(self.n_single)])
        )
        two = self.two_devices(N)
        sci = self.scipy_matched["t_single"] if self.scipy_rows else float("nan")
        self.target = dict(
            N=N,
            compile_s=compile_s,
            status=np.bincount(status, minlength=5).tolist(),
            fallback=int(np.asarray(s.fallback).sum()),
            t_sweep=t_sweep,
            t_chunk256=chunked[256],
            t_chunk1024=chunked[1024],
            t_single=t_single,
            t_fwd_vmap=t_fwd,
            t_grad_vmap=t_grad,
            t_fwd_single=t_fwd1,
            t_grad_single=t_grad1,
            two_devices=two,
            scipy=sci,
            scipy_rtol=self.scipy_matched["rtol"] if self.scipy_rows else None,
            scipy_grad=getattr(self, "scipy_grad_time", float("nan")),
        )
        best_sweep = min([t_sweep, chunked[256], chunked[1024]] + ([two["t_2dev"]] if two else []))
        self.target["best_sweep"] = best_sweep
        print(
            f"targets ({N} cases, defaults): sweep {t_sweep * 1e6:.1f} us/case (chunks 256: {chunked[256] * 1e6:.1f}, "
            f"1024: {chunked[1024] * 1e6:.1f}; 2 devices: {two.get('t_2dev', float('nan')) * 1e6:.1f}), single {t_single * 1e3:.3f} ms, "
            f"grad/fwd vmapped {t_grad / t_fwd:.2f}, single {t_grad1 / t_fwd1:.2f}; SciPy {sci * 1e3:.2f} ms"
        )

    def two_devices(self, N):
        code = f"""
import os, sys, time, json
os.environ["XLA_FLAGS"] = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
sys.path.insert(0, {str(ROOT / "benchmarks")!r})
import jax, numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
import work_precision as wp
from jaxdrum import SolverSettings, solve_surface
st = SolverSettings()
L, m, a = wp.dimensionless(wp.cases({N}, seed=1))
mesh = Mesh(np.array(jax.devices()[:2]), ("b",))
sh = NamedSharding(mesh, P("b"))
f = jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, st)), in_shardings=(sh, sh, sh))
args = [jax.device_put(x, sh) for x in (L, m, a)]
t2 = wp.median_time(f, *args, repeats=3) / {N}
g = jax.jit(jax.vmap(lambda L, m, a: solve_surface(L, m, a, st)))
one = [jax.device_put(x, jax.devices()[0]) for x in (L, m, a)]
t1 = wp.median_time(g, *one, repeats=3) / {N}
print(json.dumps(dict(devices=len(jax.devices()), t_1dev=t1, t_2dev=t2)))
"""
        try:
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=900, cwd=ROOT)
            return json.loads(out.stdout.strip().splitlines()[-1])
        except Exception as err:  # pragma: no cover - reported, not fatal
            print(f"  two-device run failed: {err}")
            return {}

    # scaling -------------------------------------------------------------------
    def scaling(self):
        sizes = [1, 100, 1_000, 10_000] + ([] if self.quick else [100_000])
        rows = []
        print("scaling with the batch size (defaults):")
        pool = dimensionless(cases(max(sizes), seed=3))
        for n in sizes:
            args = tuple(x[:n] for x in pool)
            compiled = SOLVE_DEFAULTS.lower(*args).compile()
            mem = compiled.memory_analysis()
            temp = getattr(mem, "temp_size_in_bytes", float("nan")) if mem is not None else float("nan")
            rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            t = median_time(compiled, *args, repeats=1 if n >= 100_000 else 3) / n
            rss1 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
            rows.append(dict(batch=n, t_case=t, temp_MiB=temp / 2**20, peak_rss_MiB=max(rss0, rss1) / 1024))
            print(
                f"  batch {n:>7}: {t * 1e6:9.1f} us/case, XLA temp {temp / 2**20:9.1f} MiB, peak RSS {max(rss0, rss1) / 1024:8.0f} MiB"
            )
        self.scaling_rows = rows

    # CLI -----------------------------------------------------------------------
    def cli(self):
        exe = [sys.executable, "-m", "jaxdrum.cli", "run", "--quiet"]
        out = {}
        with tempfile.TemporaryDirectory() as tmp:
            env = dict(os.environ, JAXDRUM_CACHE_DIR=str(Path(tmp) / "cache"))
            for name in ("cold", "warm"):
                t = time.perf_counter()
                proc = subprocess.run(
                    exe + ["--out", str(Path(tmp) / name)], capture_output=True, text=True, env=env, cwd=ROOT
                )
                out[name] = time.perf_counter() - t
                if proc.returncode != 0:
                    out[name + "_error"] = proc.stderr.strip().splitlines()[-1:] or ["?"]
            t = time.perf_counter()
            subprocess.run([sys.executable, "-c", "import jaxdrum"], env=env, cwd=ROOT)
            out["import"] = time.perf_counter() - t
        self.cli_times = out
        print(
            f"jaxdrum run (Table I, figures on): cold {out['cold']:.1f} s, warm {out['warm']:.1f} s (python + import jaxdrum {out['import']:.1f} s)"
        )

    # speed that reaches the user (issue 12) ---------------------------------------
    def speed(self):
        """The batched driver on every core, and ``jaxdrum run`` end to end.

        A child process splits the CPU into one XLA host device per core
        (``jaxdrum.use_host_devices``, as ``jaxdrum run`` does) and times the path of
        ``run_scene``: ``run_batched(batched_simulator(...))`` with the scene's default chunk (256
        cases per device), azimuthal effect (the solve SciPy does), over 10^3 to 10^6 cases, with
        no hard lane and with 1 % hard lanes (granular viscosity 2 Pa s, Lambda ~ 1e-3: the
        primary tier cannot solve them, the fallback tiers do) at random places; and the lockstep
        program (``compiled_simulator``, every tier in every chunk that needs one) for comparison.
        Then the CLI: ``jaxdrum run`` (Table I with figures) cold and warm against
        ``python -c "import jaxdrum"``, and a zipped sweep through ``jaxdrum run`` net of a 2-case
        run of the same scene (both warm; case 1 of both needs the fallback tiers, so both load
        both programs)."""
        sizes = [1_000, 10_000, 100_000] + ([] if self.quick else [1_000_000])
        code = [sys.executable, str(Path(__file__).resolve()), "--speed-child", ",".join(map(str, sizes))]
        proc = subprocess.run(code, capture_output=True, text=True, cwd=ROOT, timeout=3600)
        rows = [json.loads(line) for line in proc.stdout.splitlines() if line.startswith("{")]
        if proc.returncode != 0:
            print(f"  speed child failed: {proc.stderr.strip().splitlines()[-3:]}")
        self.speed_rows = rows
        for r in rows:
            print(f"  {r}")
        self.cli_sweep = self._cli_sweep(10_000 if self.quick else 100_000)

    def _cli_sweep(self, n):
        rng = np.random.default_rng(5)
        frac, fill, mu = (rng.uniform(lo, hi, n) for lo, hi in ((0.01, 0.85), (0.1, 0.8), (0.05, 0.9)))
        # case 1 needs the fallback tiers in both scenes, so that both load both programs: what is
        # left after subtracting the 2-case run is the cost per case
        eta = np.full(n, 0.006)
        eta[1] = 2.0

        def scene(k):
            lines = [
                '[simulate]\neffects = ["azimuthal"]\n[sweep]\nmode = "zip"',
                f'"operation.critical_speed_fraction" = [{", ".join(f"{v:.17g}" for v in frac[:k])}]',
                f'"operation.fill" = [{", ".join(f"{v:.17g}" for v in fill[:k])}]',
                f'"material.friction" = [{", ".join(f"{v:.17g}" for v in mu[:k])}]',
                f'"material.granular_viscosity" = [{", ".join(f"{v:.17g}" for v in eta[:k])}]',
            ]
            return "\n".join(lines) + "\n"

        exe = [sys.executable, "-m", "jaxdrum.cli", "run", "--quiet"]
        out = {"n": n}
        with tempfile.TemporaryDirectory() as tmp:
            for k in (2, n):
                path = Path(tmp) / f"sweep{k}.toml"
                path.write_text(scene(k))
                times = []
                for rep in range(2):  # the first fills the caches; the second is timed
                    t = time.perf_counter()
                    proc = subprocess.run(
                        exe + [str(path), "--out", str(Path(tmp) / f"out{k}-{rep}")],
                        capture_output=True,
                        text=True,
                        cwd=ROOT,
                    )
                    times.append(time.perf_counter() - t)
                    if proc.returncode != 0:
                        out["error"] = proc.stderr.strip().splitlines()[-1:]
                out[f"t_{k}"] = times[-1]
        out["t_case"] = (out[f"t_{n}"] - out["t_2"]) / (n - 2)
        print(f"  jaxdrum run, {n}-case zipped sweep net of a 2-case run: {out['t_case'] * 1e6:.1f} us per case")
        return out

    # outputs -------------------------------------------------------------------
    def write(self, info, wall):
        RESULTS.mkdir(parents=True, exist_ok=True)
        keys = sorted(
            {k for r in self.rows for k in r}, key=lambda k: list(self.rows[0]).index(k) if k in self.rows[0] else 99
        )
        with open(RESULTS / "work_precision.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=keys)
            w.writeheader()
            w.writerows(self.rows)
        self.figure()
        (RESULTS / "work_precision.md").write_text(self.markdown(info, wall))

    def figure(self):
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(2, 2, figsize=(12, 9.5))
        panels = [
            ("t_vmap", "err_V_disp", "forward, vmapped: time per case (s)", "worst V_disp error (R)"),
            ("t_single", "err_V_disp", "forward, single compiled call: time per solve (s)", "worst V_disp error (R)"),
            (
                "t_grad_vmap",
                "err_grad_rel",
                "gradient of V_disp (eta, mu, omega), vmapped: time per case (s)",
                "worst relative gradient error",
            ),
        ]
        series = sorted({r["series"] for r in self.rows})
        colors = dict(zip(series, plt.cm.tab10.colors))
        for ax, (tx, ey, xl, yl) in zip(axes.flat, panels):
            for srs in series:
                pts = [(r[tx], max(r[ey], 1e-16)) for r in self.rows if r["series"] == srs and tx in r and ey in r]
                if pts:
                    x, y = zip(*pts)
                    ax.loglog(x, y, "o-", color=colors[srs], label=srs, ms=4)
            if tx == "t_single" and self.scipy_rows:
                ax.loglog(
                    [r["t_single"] for r in self.scipy_rows],
                    [r["err_V_disp"] for r in self.scipy_rows],
                    "ks--",
                    label="SciPy DOP853 + brentq",
                    ms=4,
                )
            if tx == "t_grad_vmap" and self.scipy_rows:
                ax.axvline(self.scipy_grad_time, color="k", ls="--", lw=1, label="SciPy FD gradient (7 solves)")
            ax.axhline(TARGET if ey != "err_grad_rel" else 1e-6, color="0.6", lw=0.8, ls=":")
            if tx != "t_grad_vmap" and hasattr(self, "target"):
                ref_t = self.target["t_sweep"] if tx == "t_vmap" else self.target["t_single"]
                ax.axvline(ref_t, color="crimson", lw=0.8, ls=":", label="defaults, fallback on")
            ax.set_xlabel(xl)
            ax.set_ylabel(yl)
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7)
        ax = axes.flat[3]
        if getattr(self, "scaling_rows", None):
            b = [r["batch"] for r in self.scaling_rows]
            ax.loglog(b, [r["t_case"] for r in self.scaling_rows], "o-", color="C0", label="time per case (s)")
            if self.scipy_rows:
                ax.axhline(
                    self.scipy_matched["t_single"] / 1000,
                    color="k",
                    ls="--",
                    lw=1,
                    label="SciPy per solve / 1000 (target)",
                )
            ax.set_xlabel("batch size (vmapped cases per call)")
            ax.set_ylabel("time per case (s)")
            ax.set_title("scaling with the batch size (defaults)")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend(fontsize=7, loc="upper center")
            ax2 = ax.twinx()
            ax2.loglog(
                b,
                [max(r["temp_MiB"], 1e-3) for r in self.scaling_rows],
                "s--",
                color="C1",
                label="XLA temp buffers (MiB)",
            )
            ax2.set_ylabel("XLA temp buffers of one call (MiB)", color="C1")
            ax2.legend(fontsize=7, loc="upper right")
        fig.suptitle(
            "jaxdrum work-precision (errors vs adaptive Dopri8 rtol 1e-13; Lambda 0.13-12, fill 0.1-0.8, mu 0.05-0.9)"
        )
        fig.tight_layout()
        fig.savefig(RESULTS / "work_precision.png", dpi=110)
        plt.close(fig)

    def markdown(self, info, wall) -> str:
        L = [
            "# Work-precision benchmark",
            "",
            f"Generated by `python benchmarks/work_precision.py{' --quick' if self.quick else ''}` in {wall / 60:.1f} min.",
            "",
            "## Machine",
            "",
            "| | |",
            "| --- | --- |",
        ]
        L += [f"| {k} | {v} |" for k, v in info.items()]
        rc = self.reference_check
        L += [
            "",
            f"Reference: jaxdrum, adaptive Dopri8, rtol 1e-13 ({self.n_cases} cases; status counts {rc['status']}); "
            f"against the SciPy reference at rtol 1e-13: max |dy| = {rc.get('scipy_1e-13_vs_jax_1e-13', float('nan')):.1e} R.",
            "",
        ]
        if hasattr(self, "target"):
            T = self.target
            sci = T["scipy"]
            two = T["two_devices"].get("t_2dev", float("nan"))
            L += [
                "## Targets (issue 4)",
                "",
                f"Defaults `SolverSettings()` (fallback on); {T['N']} cases; SciPy at matched accuracy: rtol {T['scipy_rtol']} "
                f"(worst error <= {TARGET:g} R), {sci * 1e3:.2f} ms per solve.",
                "",
                "| target | measured | ratio | goal | met |",
                "| --- | --- | --- | --- | --- |",
            ]

            def line(name, t, goal, better_is="ratio>="):
                ratio = sci / t
                L.append(
                    f"| {name} | {t * 1e6:.1f} us | {ratio:.0f}x below SciPy | >= {goal}x | {'yes' if ratio >= goal else 'no (' + f'{goal / ratio:.1f}x short' + ')'} |"
                )

            line(f"vmapped sweep, one call of {T['N']}", T["t_sweep"], 1000)
            line("vmapped sweep, chunks of 1024", T["t_chunk1024"], 1000)
            line("vmapped sweep, chunks of 256", T["t_chunk256"], 1000)
            if np.isfinite(two):
                line("vmapped sweep, 2 XLA host devices", two, 1000)
            line("single compiled solve", T["t_single"], 100)
            gv, gs = T["t_grad_vmap"] / T["t_fwd_vmap"], T["t_grad_single"] / T["t_fwd_single"]
            L += [
                f"| gradient / forward, vmapped | {T['t_grad_vmap'] * 1e6:.1f} / {T['t_fwd_vmap'] * 1e6:.1f} us | {gv:.2f} | <= 3 | {'yes' if gv <= 3 else 'no'} |",
                f"| gradient / forward, single | {T['t_grad_single'] * 1e3:.3f} / {T['t_fwd_single'] * 1e3:.3f} ms | {gs:.2f} | <= 3 | {'yes' if gs <= 3 else 'no'} |",
                f"| gradient vs SciPy FD gradient | {T['t_grad_single'] * 1e3:.3f} ms vs {T['scipy_grad'] * 1e3:.1f} ms | {T['scipy_grad'] / T['t_grad_single']:.0f}x | | |",
                "",
                f"Sweep status counts (ok, not converged, invalid, non-finite, inaccurate): {T['status']}; lanes re-solved by the fallback: {T['fallback']}. "
                f"First call (compile + run): {T['compile_s']:.1f} s.",
                "",
            ]
        L += [
            "## Diagram",
            "",
            "Fallback off, every error estimate accepted; errors are the worst over the cases (units of R; "
            "gradient: relative); times per solve (compiled, warm, median).",
            "",
            "| scheme | err y_mid | err y_end | err V_disp | fill residual | grad rel err | vmapped (us) | single (ms) | grad vmapped (us) | grad single (ms) | Newton max | compile (s) |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        ]
        fmt = lambda r, k, s=1.0, f="{:.2e}": f.format(r[k] * s) if k in r and r[k] != "" else ""
        for r in self.rows:
            L.append(
                f"| {r['label']} | {fmt(r, 'err_y_mid')} | {fmt(r, 'err_y_end')} | {fmt(r, 'err_V_disp')} | {fmt(r, 'fill_residual')} | "
                f"{fmt(r, 'err_grad_rel')} | {fmt(r, 't_vmap', 1e6, '{:.1f}')} | {fmt(r, 't_single', 1e3, '{:.3f}')} | "
                f"{fmt(r, 't_grad_vmap', 1e6, '{:.1f}')} | {fmt(r, 't_grad_single', 1e3, '{:.3f}')} | {r['newton_max']} | {r['compile_s']:.1f} |"
            )
        if self.scipy_rows:
            L += [
                "",
                "## SciPy baseline (tests/reference.py: solve_ivp DOP853 + brentq)",
                "",
                "| rtol | err y_mid | err y_end | err V_disp | fill residual | time per solve (ms) |",
                "| --- | --- | --- | --- | --- | --- |",
            ]
            L += [
                f"| {r['rtol']:g} | {r['err_y_mid']:.2e} | {r['err_y_end']:.2e} | {r['err_V_disp']:.2e} | {r['fill_residual']:.1e} | {r['t_single'] * 1e3:.2f} |"
                for r in self.scipy_rows
            ]
        if getattr(self, "scaling_rows", None):
            L += [
                "",
                "## Scaling with the batch size (defaults, one vmapped call)",
                "",
                "| batch | time per case (us) | XLA temp buffers (MiB) | peak RSS of the process (MiB) |",
                "| --- | --- | --- | --- |",
            ]
            L += [
                f"| {r['batch']} | {r['t_case'] * 1e6:.1f} | {r['temp_MiB']:.1f} | {r['peak_rss_MiB']:.0f} |"
                for r in self.scaling_rows
            ]
        if getattr(self, "cli_times", None):
            c = self.cli_times
            L += [
                "",
                "## `jaxdrum run` wall time (Table I scene, figures written)",
                "",
                f"- cold (empty compilation cache): {c['cold']:.1f} s",
                f"- warm (persistent cache filled by the cold run): {c['warm']:.1f} s",
                f"- of which starting Python and `import jaxdrum`: {c['import']:.1f} s",
                "",
            ]
        if getattr(self, "speed_rows", None):
            sci = self.scipy_matched["t_single"] if self.scipy_rows else float("nan")
            L += [
                "",
                "## Speed that reaches the user (issue 12)",
                "",
                f"SciPy at matched accuracy in this run: {sci * 1e3:.2f} ms per solve. The driver rows are the path of "
                "`run_scene` (`run_batched(batched_simulator(...))`, primary tier on every chunk, hard lanes gathered "
                "for the fallback tiers, each program sharded over one XLA host device per core); the lockstep rows are "
                "the pure vmapped program (`compiled_simulator`) in the same chunks. Hard lanes: 1 % of the cases at "
                "granular viscosity 2 Pa s, at random places.",
                "",
                "| path | devices | chunk | hard lanes | cases | us per case | x below SciPy | tiers (0, 1, 2) | full-program calls |",
                "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            ]
            for r in self.speed_rows:
                L.append(
                    f"| {r['path']} | {r['devices']} | {r['chunk']} | {r['hard']:.0%} | {r['n']} | {r['t_case'] * 1e6:.1f} | "
                    f"{sci / r['t_case']:.0f}x | {r.get('tiers', '')} | {r.get('full_calls', '')} |"
                )
            for hard in (0.0, 0.01):
                t = [r["t_case"] for r in self.speed_rows if r["path"] == "driver" and r["hard"] == hard]
                if len(t) > 1:
                    L.append(
                        f"\nDriver, {hard:.0%} hard lanes: cost per case max / min over the sizes = {max(t) / min(t):.2f} (goal <= 1.3)."
                    )
            c = getattr(self, "cli_sweep", None)
            if c and "t_case" in c:
                L += [
                    "",
                    f"`jaxdrum run`, a {c['n']}-case zipped sweep (azimuthal), warm, net of a 2-case run of the same scene: "
                    f"{c['t_case'] * 1e6:.1f} us per case ({sci / c['t_case']:.0f}x below SciPy; goal >= 1000x); "
                    f"wall {c['t_' + str(c['n'])]:.1f} s against {c['t_2']:.1f} s for 2 cases.",
                ]
            if getattr(self, "cli_times", None):
                ct = self.cli_times
                L += [
                    "",
                    f"`jaxdrum run` (Table I, figures): warm {ct['warm']:.1f} s = {ct['warm'] / ct['import']:.1f}x "
                    f'`python -c "import jaxdrum"` ({ct["import"]:.1f} s; goal <= 2x); cold {ct["cold"]:.1f} s (goal <= 10 s).',
                ]
        return "\n".join(L) + "\n"


def _speed_child(sizes: list[int]) -> None:
    """``--speed-child``: the measurements of ``Bench.speed`` in a process with one XLA host
    device per core; one JSON line per row."""
    n_dev = jaxdrum.use_host_devices()
    jaxdrum.enable_compilation_cache()
    from jaxdrum._execution.batch import CALLS
    from jaxdrum._scene.parsed import CHUNK_PER_DEVICE

    chunk = CHUNK_PER_DEVICE * n_dev
    effects = ("azimuthal",)
    driver = jaxdrum.batched_simulator(effects, (), DEFAULTS, 101, True)
    lockstep = jaxdrum.compiled_simulator(effects, (), DEFAULTS, 101, True)

    def inputs(n, hard):
        x = cases(n, seed=11)
        a = {f: np.array(np.broadcast_to(np.asarray(getattr(x, f), np.float64), (n,))) for f in jaxdrum.INPUT_FIELDS}
        if hard:
            idx = np.random.default_rng(12).choice(n, max(1, round(hard * n)), replace=False)
            a["granular_viscosity"][idx] = 2.0
        return jaxdrum.Inputs(**a)

    def timed(fn, x, repeats):
        # warm-up: two chunks with hard lanes, so that every program is compiled before timing;
        w = {f: np.array(np.asarray(getattr(x, f))[: 2 * chunk]) for f in jaxdrum.INPUT_FIELDS}
        # three hard lanes: two run sharded (one per device), the third alone, so that both shapes
        # of the fallback program are compiled too
        w["granular_viscosity"][:3] = 2.0
        jaxdrum.run_batched(fn, jaxdrum.Inputs(**w), chunk, progress=False)
        ts, out = [], None
        for _ in range(repeats):
            t = time.perf_counter()
            out = jaxdrum.run_batched(fn, x, chunk, progress=False)
            ts.append(time.perf_counter() - t)
        return float(np.median(ts)), out

    for hard in (0.0, 0.01):
        for n in sizes:
            x = inputs(n, hard)
            CALLS.clear()
            t, out = timed(driver, x, 3 if n <= 10_000 else 1)
            tiers = np.bincount(np.asarray(out["azimuthal"]["solver_tier"]), minlength=3).tolist()
            ok = int((np.asarray(out["status"]) == 0).sum())
            row = dict(path="driver", devices=n_dev, chunk=chunk, hard=hard, n=n, t_case=t / n, tiers=tiers, ok=ok)
            row["full_calls"] = sum(v for k, v in CALLS.items() if k[0] == "full")
            print(json.dumps(row), flush=True)
    for hard, n in ((0.0, 10_000), (0.01, 1_000)):  # lockstep: every chunk with a hard lane runs its tiers
        x = inputs(n, hard)
        t, out = timed(lockstep, x, 1)
        print(json.dumps(dict(path="lockstep", devices=1, chunk=chunk, hard=hard, n=n, t_case=t / n)), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run: fewer cases, repeats and batch sizes")
    ap.add_argument(
        "--skip", default="", help="comma-separated sections to skip: diagram,presets,scipy,targets,scaling,cli,speed"
    )
    ap.add_argument("--no-cache", action="store_true", help="do not use jaxdrum's persistent compilation cache")
    ap.add_argument("--speed-child", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.speed_child:
        _speed_child([int(v) for v in args.speed_child.split(",")])
        return
    skip = set(filter(None, args.skip.split(",")))
    if not args.no_cache:
        print(f"compilation cache: {jaxdrum.enable_compilation_cache()}")
    t0 = time.perf_counter()
    info = machine()
    print("machine: " + "; ".join(f"{k} = {v}" for k, v in info.items()))
    bench = Bench(args.quick)
    bench.reference()
    if "diagram" not in skip:
        bench.diagram()
    if "presets" not in skip:
        bench.presets()
    bench.scipy_rows = []
    if "scipy" not in skip:
        bench.scipy()
    if "targets" not in skip:
        bench.targets()
    if "scaling" not in skip:
        bench.scaling()
    if "cli" not in skip:
        bench.cli()
    if "speed" not in skip:
        bench.speed()
    info["load_average_end"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    wall = time.perf_counter() - t0
    bench.write(info, wall)
    print(f"wrote {RESULTS / 'work_precision.png'}, .md, .csv in {wall / 60:.1f} min")


if __name__ == "__main__":
    main()
