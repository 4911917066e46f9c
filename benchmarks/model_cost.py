"""Cost per case of each azimuthal model against Zik's (issue 19), and a 10^4-case ``flowing_layer`` sweep.

Run from the repository root (~5-15 min on a loaded 2-core machine):

    python benchmarks/model_cost.py            # 256 lanes per model and drum, then the 10^4 sweep
    python benchmarks/model_cost.py --quick    # 64 lanes, a 10^3 sweep

It writes ``benchmarks/results/model_cost.md`` and ``model_cost.json``.

1. **Per case.** For each azimuthal model of the catalogue (``jaxdrum.AZIMUTHAL_MODELS``) the
   compiled, vmapped forward model (``jaxdrum.compiled_simulator(("azimuthal",), models=...)``,
   default settings with their fallback tiers; for the layer models it includes the ``layer``
   outputs) on the same lanes: Table I's drum (R = 0.238 m, L = 2 R) and the cascading DEM drum of
   notebooks/flowing_layer.ipynb (R = 6 cm = 20 d, L = 2 cm = 6.7 d, mu_w 0.6, chi 2.7, mu0 0), fill
   0.2-0.6 and 10-75 % of critical speed. Warm (compiled first), the median of 3 calls; the time per
   case and its ratio to Zik's on the same lanes, with the share of lanes each fallback tier solved.
2. **The sweep.** ``jaxdrum.run_scene`` of a ``[sweep]`` of 100 fills x 100 speeds (10^4 cases) with
   ``[model] azimuthal = "flowing_layer"`` in the DEM drum, as ``jaxdrum run`` runs it: wall time
   (compilation included) and the status counts.

Other processes share the cores; the load average is printed with the results.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import jaxdrum

OUT = Path(__file__).resolve().parent / "results"
G = 9.81
DRUMS = {
    "Table I (R = 0.238 m, L = 2 R)": dict(radius=0.238, length=0.476),
    "DEM drum (R = 20 d, L = 6.7 d)": dict(
        radius=0.06, length=0.02, particle_diameter=0.003, end_wall_friction=0.6, rheology_coefficient=2.7
    ),
}


def _lanes(drum: dict, n: int, model: str) -> jaxdrum.Inputs:
    rng = np.random.default_rng(0)
    base = {f: float(getattr(jaxdrum.Inputs(), f)) for f in jaxdrum.INPUT_FIELDS} | drum
    if model in ("flowing_layer", "taberlet") and "particle_diameter" in drum:
        base["friction"] = 0.0
    fill = rng.uniform(0.2, 0.6, n)
    frac = rng.uniform(0.1, 0.75, n)
    cols = {f: np.full(n, v) for f, v in base.items()}
    cols["fill"] = fill
    cols["speed"] = frac * np.sqrt(G / base["radius"])
    return jaxdrum.Inputs(**cols)


def per_case(n: int) -> list[dict]:
    rows = []
    for drum_name, drum in DRUMS.items():
        zik_t = None
        for name in jaxdrum.AZIMUTHAL_MODELS:
            models = jaxdrum.models_from_names(name, "parabola")
            sim = jaxdrum.compiled_simulator(("azimuthal",), (), jaxdrum.SolverSettings(), 101, True, models=models)
            x = _lanes(drum, n, name)
            t0 = time.perf_counter()
            out = sim(x)
            out["status"].block_until_ready()
            compile_s = time.perf_counter() - t0
            ts = []
            for _ in range(3):
                t0 = time.perf_counter()
                out = sim(x)
                out["status"].block_until_ready()
                ts.append(time.perf_counter() - t0)
            t = float(np.median(ts)) / n
            zik_t = t if name == "zik" else zik_t
            st = np.asarray(out["status"])
            tier = np.asarray(out["azimuthal"]["solver_tier"])
            rows.append(
                {
                    "drum": drum_name,
                    "model": name,
                    "lanes": n,
                    "s_per_case": t,
                    "ratio_to_zik": t / zik_t,
                    "first_call_s": compile_s,
                    "ok": int(np.sum(st == 0)),
                    "tiers": [int(np.sum(tier == k)) for k in range(3)],
                    "layer_outputs": "layer" in out,
                }
            )
            print(
                f"{drum_name:32s} {name:14s} {t * 1e3:9.3f} ms/case  x{t / zik_t:7.1f}  ok {rows[-1]['ok']}/{n}",
                flush=True,
            )
    return rows


def sweep(side: int) -> dict:
    scene = jaxdrum.parse_scene(
        {
            "drum": {"radius": 0.06, "length": 0.02},
            "material": {"particle_diameter": 0.003, "friction": 0.0},
            "model": {
                "azimuthal": "flowing_layer",
                "flowing_layer": {"end_wall_friction": 0.6, "rheology_coefficient": 2.7},
            },
            "sweep": {
                "mode": "grid",
                "operation.fill": np.linspace(0.2, 0.6, side).tolist(),
                "operation.critical_speed_fraction": np.linspace(0.1, 0.75, side).tolist(),
            },
        }
    )
    t0 = time.perf_counter()
    res = jaxdrum.run_scene(scene)
    wall = time.perf_counter() - t0
    names, counts = np.unique(np.asarray(res.status, dtype=object).astype(str), return_counts=True)
    h = res.outputs["layer.h_4"]
    return {
        "cases": int(res.n_cases),
        "wall_s": wall,
        "status": dict(zip(names.tolist(), counts.tolist())),
        "h_mid_range_m": [float(np.nanmin(h)), float(np.nanmax(h))],
    }


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    jaxdrum.enable_compilation_cache()
    machine = f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}"
    print(machine, flush=True)
    rows = per_case(64 if quick else 256)
    sw = sweep(32 if quick else 100)
    print(f"sweep: {sw}", flush=True)
    OUT.mkdir(exist_ok=True)
    (OUT / "model_cost.json").write_text(json.dumps({"machine": machine, "per_case": rows, "sweep": sw}, indent=2))
    lines = [
        "### Cost per case of each azimuthal model (`python benchmarks/model_cost.py`)",
        "",
        f"Machine: {machine} (load at the start). Compiled vmapped `simulate(effects=('azimuthal',))`, default "
        f"settings (fallback tiers on), {rows[0]['lanes']} lanes of fill 0.2-0.6 and 10-75 % of critical, warm, median of 3.",
        "",
        "| drum | model | time per case | vs Zik | lanes ok | tier 0 / 1 / 2 |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['drum']} | `{r['model']}` | {r['s_per_case'] * 1e3:.3f} ms | {r['ratio_to_zik']:.1f}x | "
            f"{r['ok']}/{r['lanes']} | {' / '.join(map(str, r['tiers']))} |"
        )
    st = ", ".join(f"{k} {v}" for k, v in sw["status"].items())
    lines += [
        "",
        f"`flowing_layer` sweep through `jaxdrum.run_scene` (as `jaxdrum run`), DEM drum, {sw['cases']} cases "
        f"(fill 0.2-0.6 x 10-75 % of critical): {sw['wall_s']:.1f} s wall including compilation; status: {st}; "
        f"layer thickness at mid-chord {sw['h_mid_range_m'][0] * 1e3:.2f}-{sw['h_mid_range_m'][1] * 1e3:.2f} mm.",
        "",
    ]
    (OUT / "model_cost.md").write_text("\n".join(lines))
    print("wrote", OUT / "model_cost.md")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
