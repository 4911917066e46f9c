"""The straight-line primary program (issue 23, item 1): each lever measured against the current
(while-loop) program in ONE run, timings interleaved, medians and ratios within the run.

Levers (``jaxdrum._solve.schemes.PROGRAM``, read at trace time; ``solver_for``'s cache is cleared
between variants so that each traces afresh):

- ``scan``: the fixed steps as a ``lax.scan`` of the diffrax solver's ``step`` instead of
  ``diffeqsolve``'s while loop;
- ``fixed_newton``: the root find as fixed-count scans masked per lane, the re-evaluation at the
  final d folded into the chord stage's last iteration, instead of optimistix's while loops;
- ``fused_check``: the error estimate's check integration (a quarter fewer steps) in the same
  scan as the final evaluation at the returned d;
- step count / order: Tsit5 at 18 steps, Dopri8 at 6 and 9, on the straight-line program.

Per variant: time per case of the 256-lane vmapped primary program (``fallback=False``, random
core-range cases, one device; and 512 lanes sharded over 2 host devices with ``shard_map``, the
driver's path), the single compiled solve of Table I (full settings), trace+lower and compile
time, the stress grid of tests/solve/test_stress.py (dimensionless cases, full settings, one
vmapped call): max error against the SciPy reference (tests/reference.py, rtol 1e-12), status and
tier counts, the error estimate against the actual error, and the lanes the primary tier alone
leaves to the fallback; and max |delta| of every output against the current program.

Run: ``nice -n 10 python benchmarks/primary_program.py`` (writes benchmarks/results/primary_program.md).
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import sys
import time
from pathlib import Path

import jaxdrum

jaxdrum.use_host_devices(2)

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, PartitionSpec  # noqa: E402

from jaxdrum import SolverSettings, solve_surface  # noqa: E402
from jaxdrum._solve import adjoint, schemes  # noqa: E402

jax.config.update("jax_enable_compilation_cache", False)

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "tests" / "solve"))

OLD = {"scan": False, "fixed_newton": False, "fused_check": False}
ALL = {"scan": True, "fixed_newton": True, "fused_check": True}
VARIANTS = {
    "while loops (current)": (OLD, {}),
    "scan": ({**OLD, "scan": True}, {}),
    "fixed Newton": ({**OLD, "fixed_newton": True}, {}),
    "scan + fixed Newton": ({**OLD, "scan": True, "fixed_newton": True}, {}),
    "scan + fixed Newton + fused check": (ALL, {}),
    "all three, tsit5 n=18": (ALL, {"n_steps": 18}),
    "all three, dopri8 n=6": (ALL, {"solver": "dopri8", "n_steps": 6}),
    "all three, dopri8 n=9": (ALL, {"solver": "dopri8", "n_steps": 9}),
}
#: variants whose full program (fallback tiers) is also compiled: the stress grid's accuracy and
#: the single solve with the settings a user gets
FULL = ("while loops (current)", "scan + fixed Newton + fused check")
LANES = 256
TABLE1 = (0.19315, 0.4, 0.4)  # Lambda, mu, fill of Table I
OUT_KEYS = ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start", "fill", "inflection_distance")
POINTS = OUT_KEYS[:6]


def block(x):
    return jax.block_until_ready(x)


def random_cases(n, seed=0):
    """n core-range cases (Table I material, speed 1-85 % of critical, fill 0.1-0.8, mu 0.05-0.9),
    dimensionless (Lambda, mu, fill), as benchmarks/work_precision.py draws them."""
    rng = np.random.default_rng(seed)
    base = jaxdrum.Inputs()
    omega_c = np.sqrt(float(base.gravity) / float(base.radius))
    frac = np.exp(rng.uniform(np.log(0.01), np.log(0.85), n))
    inp = base.replace(
        speed=jnp.asarray(frac * omega_c),
        friction=jnp.asarray(rng.uniform(0.05, 0.9, n)),
        fill=jnp.asarray(rng.uniform(0.1, 0.8, n)),
    )
    return tuple(np.asarray(v, float) for v in (jaxdrum.Lambda(inp), inp.friction, inp.fill))


def stress_cases():
    import test_stress as ts

    return [(c["Lambda"], c["mu"], c["fill"]) for c in ts.CASES]


def scipy_reference(cases, path):
    from reference import reference_surface

    if path.exists():
        data = json.loads(path.read_text())
        if data["cases"] == [list(c) for c in cases]:
            return np.array(data["ref"])
    ref = []
    for c in cases:
        try:
            r = reference_surface(*c, rtol=1e-12)
            ref.append([r[k] for k in POINTS])
        except Exception:
            ref.append([np.nan] * 6)
    path.write_text(json.dumps({"cases": [list(c) for c in cases], "ref": ref}))
    return np.array(ref)


def stress_row(out, ref, prefix):
    """Accuracy of a stress-grid solve ``out`` against the SciPy reference ``ref`` (ok lanes)."""
    status = np.asarray(out.status)
    ok = status == 0
    err = np.abs(fields(out)[:, :6] - ref)
    actual = np.nanmax(err, axis=1)
    est = np.asarray(out.error)
    row = dict(
        err=float(np.nanmax(actual[ok])) if ok.any() else float("nan"),
        err_ymid=float(np.nanmax(err[ok, 1])),
        status=np.bincount(status, minlength=5).tolist(),
        tiers=np.bincount(np.asarray(out.fallback), minlength=3).tolist(),
        fill_res=float(np.nanmax(np.abs(np.asarray(out.fill_residual)[ok]))),
        est_over_err=float(np.nanmin(est[ok] / np.maximum(actual[ok], 1e-300))),
    )
    return {prefix + k: v for k, v in row.items()}


def fields(s):
    return np.stack([np.asarray(getattr(s, k)) for k in OUT_KEYS], axis=-1)


class Variant:
    def __init__(self, name, program, changes):
        self.name, self.program = name, program
        self.settings = dataclasses.replace(SolverSettings(), **changes) if changes else SolverSettings()
        self.primary_settings = dataclasses.replace(self.settings, fallback=False)

    def build(self, fn_of_settings, *args):
        """Trace, lower and compile ``fn_of_settings`` under this variant's switches; returns the
        compiled function and (trace + lower, compile) seconds."""
        schemes.PROGRAM.update(self.program)
        adjoint.solver_for.cache_clear()
        t0 = time.perf_counter()
        lowered = jax.jit(fn_of_settings).lower(*args)
        t1 = time.perf_counter()
        compiled = lowered.compile()
        t2 = time.perf_counter()
        return compiled, (t1 - t0, t2 - t1)


def main():
    quick = "--quick" in sys.argv
    rounds = 5 if quick else 15
    t_start = time.perf_counter()
    load0 = os.getloadavg()
    X = tuple(jnp.asarray(v) for v in random_cases(LANES))
    X2 = tuple(jnp.asarray(v) for v in random_cases(2 * LANES, seed=1))
    stress = stress_cases()
    S = tuple(jnp.asarray(np.array(stress)[:, i]) for i in range(3))
    ref = scipy_reference(stress, Path("/tmp") / "primary_program_stress_ref.json")
    devices = jax.devices()
    mesh = Mesh(np.array(devices[:2]), ("b",))

    rows, progs = {}, {}
    for name, (program, changes) in VARIANTS.items():
        v = Variant(name, program, changes)
        prim = lambda L, m, a, st=v.primary_settings: jax.vmap(lambda L, m, a: solve_surface(L, m, a, st))(L, m, a)  # noqa: E731
        fwd, (tr, co) = v.build(prim, *X)
        # the driver's path (jaxdrum._execution.batch): the one-device program exported, then
        # shard_map-ped over the host devices, 256 lanes each
        schemes.PROGRAM.update(v.program)
        adjoint.solver_for.cache_clear()
        exported = jax.export.export(jax.jit(prim))(*X)
        spec = PartitionSpec("b")
        fwd2 = jax.jit(jax.shard_map(exported.call, mesh=mesh, in_specs=(spec,) * 3, out_specs=spec, check_vma=False))
        block(fwd2(*X2))
        L1 = tuple(map(jnp.asarray, TABLE1))
        single, (tr1, co1) = v.build(lambda L, m, a, st=v.primary_settings: solve_surface(L, m, a, st), *L1)
        stress_prim, _ = v.build(prim, *S)
        out_sp = jax.device_get(stress_prim(*S))
        out_r = jax.device_get(fwd(*X))
        out_1 = jax.device_get(single(*L1))
        rows[name] = dict(
            settings=f"{v.settings.solver} n={v.settings.n_steps}",
            trace_s=tr,
            compile_s=co,
            trace_single_s=tr1,
            compile_single_s=co1,
            **stress_row(out_sp, ref, "primary_"),
            random_not_ok=int((np.asarray(out_r.status) != 0).sum()),
            newton_max=int(np.asarray(out_r.newton_steps).max()),
            random_err_est_max=float(np.nanmax(np.asarray(out_r.error))),
        )
        out_s = None
        if name in FULL:  # the full program (fallback tiers) on the stress grid, and its single solve
            full = lambda L, m, a, st=v.settings: jax.vmap(lambda L, m, a: solve_surface(L, m, a, st))(L, m, a)  # noqa: E731
            stress_fn, (trs, cos_) = v.build(full, *S)
            out_s = jax.device_get(stress_fn(*S))
            single_full, (trf, cof) = v.build(lambda L, m, a, st=v.settings: solve_surface(L, m, a, st), *L1)
            rows[name].update(stress_row(out_s, ref, "full_"), trace_stress_s=trs, compile_stress_s=cos_)
            rows[name].update(trace_single_full_s=trf, compile_single_full_s=cof)
            progs[name] = dict(single_full=single_full, out_s=fields(out_s))
        progs.setdefault(name, {}).update(
            fwd=fwd,
            fwd2=fwd2,
            single=single,
            out_sp=fields(out_sp),
            status_sp=np.asarray(out_sp.status),
            out_r=fields(out_r),
            out_1=fields(out_1),
        )
        print(name, json.dumps(rows[name]), flush=True)

    # interleaved timings: each round times every variant once (median of 5 calls each)
    t = {name: {"vmap": [], "vmap2": [], "single": [], "single_full": []} for name in VARIANTS}
    L1 = tuple(map(jnp.asarray, TABLE1))

    def med(fn, args, k=5):
        ts = []
        for _ in range(k):
            t0 = time.perf_counter()
            block(fn(*args))
            ts.append(time.perf_counter() - t0)
        return float(np.median(ts))

    for r in range(rounds):
        order = list(VARIANTS) if r % 2 == 0 else list(reversed(VARIANTS))
        for name in order:
            p = progs[name]
            t[name]["vmap"].append(med(p["fwd"], X) / LANES)
            t[name]["vmap2"].append(med(p["fwd2"], X2) / (2 * LANES))
            t[name]["single"].append(med(p["single"], L1, 9))
            if name in FULL:
                t[name]["single_full"].append(med(p["single_full"], L1, 9))
    base = "while loops (current)"
    for name in VARIANTS:
        row = rows[name]
        for k in ("vmap", "vmap2", "single") + (("single_full",) if name in FULL else ()):
            row[k] = float(np.median(t[name][k]))
            # ratio per round, then the median: the rounds see the same machine load
            row[k + "_ratio"] = float(np.median(np.array(t[name][k]) / np.array(t[base][k])))
        both = (progs[name]["status_sp"] == 0) & (progs[base]["status_sp"] == 0)  # lanes ok in both
        dsp = np.abs(progs[name]["out_sp"] - progs[base]["out_sp"])[both]
        row["delta_stress_primary"] = float(np.nanmax(dsp))
        row["delta_stress_primary_ymid"] = float(np.nanmax(dsp[:, 1]))
        if name in FULL:
            ds = np.abs(progs[name]["out_s"] - progs[base]["out_s"])
            row["delta_stress"] = float(np.nanmax(ds))
            row["delta_stress_ymid"] = float(np.nanmax(ds[:, 1]))
        row["delta_random"] = float(np.nanmax(np.abs(progs[name]["out_r"] - progs[base]["out_r"])))
        row["delta_table1"] = float(np.nanmax(np.abs(progs[name]["out_1"] - progs[base]["out_1"])))
    info = dict(
        cpu=platform.processor() or platform.machine(),
        jax=jax.__version__,
        devices=str(jax.devices()),
        load=load0,
        load_end=os.getloadavg(),
        rounds=rounds,
        wall_min=(time.perf_counter() - t_start) / 60,
        stress_cases=len(stress),
    )
    write(rows, info)


def write(rows, info):
    out = ROOT / "benchmarks" / "results" / "primary_program.md"
    (ROOT / "benchmarks" / "results" / "primary_program.json").write_text(
        json.dumps({"info": info, "rows": rows}, indent=1) + "\n"
    )
    lines = [
        "# The straight-line primary program (issue 23, item 1)",
        "",
        f"Generated by `python benchmarks/primary_program.py` in {info['wall_min']:.1f} min on {info['cpu']}, "
        f"jax {info['jax']}, {info['devices']}; load average {info['load'][0]:.2f} at the start, "
        f"{info['load_end'][0]:.2f} at the end. The machine is shared (2 cores): compare the ratios, each the "
        f"median over {info['rounds']} interleaved rounds of the per-round ratio to the current program, "
        "not the times.",
        "",
        "Times: per case of the 256-lane vmapped primary program (`fallback=False`, random core-range cases), "
        "per case of 512 lanes sharded over 2 host devices (`shard_map`, 256 per device: the driver's path), "
        "the single compiled solve of Table I with the primary program and with the full settings (fallback "
        "tiers gated in: what `jaxdrum.solve_surface` runs). Compile: trace+lower / XLA compile, seconds.",
        "",
        "| variant | scheme | 256 lanes (us/case) | ratio | 2 devices (us/case) | ratio | single (us) | ratio "
        "| single, full (us) | ratio | trace+lower / compile, 256 lanes (s) | single (s) | single, full (s) "
        "| Newton max |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        full = f"{r['single_full'] * 1e6:.0f} | {r['single_full_ratio']:.2f}" if "single_full" in r else " | "
        full_c = f"{r['trace_single_full_s']:.1f} / {r['compile_single_full_s']:.1f}" if "single_full" in r else ""
        lines.append(
            f"| {name} | {r['settings']} | {r['vmap'] * 1e6:.1f} | {r['vmap_ratio']:.2f} | {r['vmap2'] * 1e6:.1f} | "
            f"{r['vmap2_ratio']:.2f} | {r['single'] * 1e6:.0f} | {r['single_ratio']:.2f} | {full} | "
            f"{r['trace_s']:.1f} / {r['compile_s']:.1f} | {r['trace_single_s']:.1f} / {r['compile_single_s']:.1f} | "
            f"{full_c} | {r['newton_max']} |"
        )
    lines += [
        "",
        f"## Accuracy on the stress grid ({info['stress_cases']} cases of tests/solve/test_stress.py, "
        "dimensionless, one vmapped call) against the SciPy reference (tests/reference.py, rtol 1e-12)",
        "",
        "Error: max over the ok lanes of the worst point coordinate (units of R). estimate / error: the smallest "
        "ratio over the ok lanes of the error estimate to the actual error (>= 1: the estimate bounds the error). "
        "Delta: max |difference| of every output (six points, fill, d; units of R) from the current program, "
        "over the lanes ok in both. Random not ok: of the 256 random lanes, those the primary program leaves "
        "to the fallback.",
        "",
        "Primary program alone (`fallback=False`): its ok lanes are what the driver keeps; the others are re-solved "
        "by the full program.",
        "",
        "| variant | max error (R) | error y_mid | fill residual | estimate / error | status (ok, nc, inv, nf, inacc) "
        "| random not ok | delta stress | delta y_mid | delta random (256) | delta Table I |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['primary_err']:.2e} | {r['primary_err_ymid']:.2e} | {r['primary_fill_res']:.1e} | "
            f"{r['primary_est_over_err']:.2f} | {r['primary_status']} | {r['random_not_ok']} | "
            f"{r['delta_stress_primary']:.1e} | {r['delta_stress_primary_ymid']:.1e} | {r['delta_random']:.1e} | "
            f"{r['delta_table1']:.1e} |"
        )
    lines += [
        "",
        "Full program (fallback tiers), the settings a user gets:",
        "",
        "| variant | max error (R) | error y_mid | fill residual | estimate / error | status | tiers (0, 1, 2) "
        "| delta stress | delta y_mid | trace+lower / compile (s) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        if "full_err" not in r:
            continue
        lines.append(
            f"| {name} | {r['full_err']:.2e} | {r['full_err_ymid']:.2e} | {r['full_fill_res']:.1e} | "
            f"{r['full_est_over_err']:.2f} | {r['full_status']} | {r['full_tiers']} | {r['delta_stress']:.1e} | "
            f"{r['delta_stress_ymid']:.1e} | {r['trace_stress_s']:.1f} / {r['compile_stress_s']:.1f} |"
        )
    out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
