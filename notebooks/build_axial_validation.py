"""Builds notebooks/axial_validation.ipynb (Eq. [2], the Chou-Lee fit and the end-wall law against the
long-drum DEM campaign, and the semi-empirical closure; issue 20 items 4 and 5) and executes it in place.

Run: python notebooks/build_axial_validation.py
"""

from pathlib import Path

import nbformat as nbf
from nbclient import NotebookClient

md, code = nbf.v4.new_markdown_cell, nbf.v4.new_code_cell
cells = [
    md("""# The axial profile of long DEM drums: Eq. [2], Chou & Lee, the end-wall law, and a semi-empirical closure

The data are **DEM output** (LAMMPS simulations made by `jaxdrum dem`), **not measurements**.

**How the data were made.** `fitting/data/dem/long.toml` is a campaign scene: a `[sweep]` (mode
`zip`) of nine drums, one factor at a time about a base drum (R = 13 d, L = 40 d, target fill 0.30,
30 % of critical speed, end-wall friction 0.6), each factor at the far end of issue 20's range, in
this order: end-wall friction 0.2, 60 % of critical, fill 0.20, L = 30 d, L = 70 d, R = 20 d, fill
0.45 and 10 % of critical (the cheapest first after the first two, so that the evening's CPU budget
covers as many factors as it can; the campaign is resumable and the rest follow). 3 mm spheres of 2500 kg/m^3, soft Hertz-Mindlin contacts (E = 0.5 MPa, as the
cascading drums), particle friction 0.4, **shell friction 1.0** (rougher than the cascading drums'
0.6; the shell's grip is checked below), restitution 0.6; 1 revolution of settling then 2 averaged
(8 frames per revolution; 0.75 + 1.5 at 10 %). It was run with
`cd fitting/data/dem && nice -n 19 python make_dem.py --campaign long.toml --workers 2` (one MPI rank
per case, two cases at a time on a local Dask cluster, `--resume`): each `long/caseNNN/` holds
`in.drum`, `log.lammps`, `provenance.json` (versions, particle count, measured fill, shell slip),
`scene.toml` and the surfaces `jaxdrum surface` extracted from the dump (`azimuthal_profile.csv`,
`axial_profile.csv`, `axial_features.csv`, `surface.json`, figures). The dumps are not committed
(tens of MB; `make_dem.py --campaign long.toml` regenerates them). The particle count is set from
phi = 0.56 without fill pre-runs, so every number below uses the **measured** fill.

**What is tested.**
* Eq. [2] predicts the axial profile from the mid-length cross-section alone: a parabola from the
  inflection height y_mid at L/2 to the shoulder height y_end at the end walls, V_disp = (y_end -
  y_mid) L / (8 pi R). The DEM's own V_disp and curvature come from the Chou & Lee (2009) Eq. [1] fit
  of its axial profile (height at the inflection abscissa per slab along z).
* The end-wall law (jaxdrum's `EndWall` model: theta(z) = theta_m + (theta_w - theta_m) cosh((z -
  L/2)/xi) / cosh(L/(2 xi))) fitted to the local dynamic angle per slab, and its decay length xi
  against d, R and the end-wall friction; how long a drum must be before its middle is free of the
  end walls.
* A semi-empirical closure for V_disp, shoulder, toe and dynamic angle (`jaxdrum predict`).

**Statistics.** Weighted least squares with the extraction's sigmas; errors multiplied by
sqrt(chi^2/dof) where that exceeds 1; a model is *rejected* where its chi^2/dof has p < 0.01.
The code is `fitting/data/dem/long_analysis.py`; this notebook calls it and prints its numbers."""),
    code("""import math, os, sys, time
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

DEM = Path("..") / "fitting" / "data" / "dem"
sys.path.insert(0, str(DEM))
import long_analysis as la

T_START = time.process_time()
ROOT = Path(os.environ.get("AXIAL_VALIDATION_ROOT", str(la.LONG)))  # (the campaign's folder; another only to debug)
planned = la.planned_cases()
done = la.finished_cases(ROOT)
print(f"planned cases: {len(planned)}; finished when this notebook was executed: {len(done)}")
print("not (yet) run:", ", ".join(n for n, _ in planned if n not in done) or "none")
rows = la.case_table(done, ROOT)
smooth = la.case_table(root=la.HERE / "long_smooth")
byname = {r["case"]["name"]: r for r in rows}
LABEL = {"case000": "base", "case001": "mu_w 0.2", "case002": "60 %", "case003": "fill 0.2", "case004": "L 30 d",
         "case005": "L 70 d", "case006": "R 20 d", "case007": "fill 0.45", "case008": "10 %"}
print(f"{'case':8s} {'':9s} {'R/d':>5s} {'L/d':>5s} {'N':>6s} {'frames':>6s} {'omega/omega_c':>13s} {'fill':>6s} {'mu_w':>5s} {'slip ratio':>10s} {'angle (deg)':>11s}")
for r in rows:
    c = r["case"]; p = c["prov"]
    print(f"{c['name']:8s} {LABEL[c['name']]:9s} {c['R'] / c['d']:5.1f} {c['L'] / c['d']:5.1f} {p['particles']:6d} {p['frames']:6d} "
          f"{c['speed_fraction']:13.3f} {c['features']['fill'][0]:6.3f} {c['end_wall_friction']:5.2f} "
          f"{c['slip'].get('slip_ratio', float('nan')):10.3f} {c['features']['angle'][0]:11.2f}")"""),
    md("""## 0. Does the shell drive the bed?

`jaxdrum._dem.slip.shell_slip` (in every provenance.json): the mean tangential velocity of the
particles within a band of the shell (1 d on a smooth shell; 2 d on the rough one, whose first bed
layer lies on the fixed spheres) over the middle half of the arc the bed covers, over omega r. 1 is no slip; the issue's warning was a long drum whose middle slipped on a smooth shell.
The first run of the base case and the mu_w = 0.2 case had a smooth shell (Coulomb friction 1.0, no
fixed spheres; `fitting/data/dem/long_smooth/`, made with long.toml as of commit bf6bd5b: target fill
0.30, dt = 0.15 t_R, 1 + 2 turns): their beds slipped, and the campaign was re-run on a rough shell
(`[dem] shell_particles = 1`: fixed spheres on 40 % of the shell, turning with it)."""),
    code("""for r in smooth:
    c = r["case"]; s = c["slip"]; a = r["wall"]
    print(f"smooth shell {c['name']} ({LABEL[c['name']]}): slip ratio {s['slip_ratio']:.3f} +- {s['slip_ratio_sem']:.3f}, "
          f"mid-length angle {c['features']['angle'][0]:.2f} deg, local angle {a['theta'].min():.1f} - {a['theta'].max():.1f} deg along z")
for r in rows:
    s = r["case"]["slip"]
    print(f"{r['case']['name']} ({LABEL[r['case']['name']]}): slip ratio {s['slip_ratio']:.3f} +- {s['slip_ratio_sem']:.3f} "
          f"({s['n']} particle-frames, band {s['band_diameters']:g} d), shell ratio {s['shell_ratio']:.3f}")
worst = min(rows, key=lambda r: r["case"]["slip"]["slip_ratio"])
print(f"lowest slip ratio: {worst['case']['slip']['slip_ratio']:.3f} ({worst['case']['name']}): "
      + ("the shell drives the bed (lag below 5 %)" if worst["case"]["slip"]["slip_ratio"] > 0.95 else "the bed lags the shell by more than 5 %"))"""),
    md("""## 1. Eq. [2] against the DEM's axial profile

Per case: the DEM's V_disp and curvature alpha_z from the Chou-Lee parabola fitted to the axial
profile (errors scaled where chi^2/dof > 1), against Eq. [2]'s from the mid-length cross-section
(y_mid, y_end of `surface.json`, the central half of the length); z = (V_DEM - V_eq2) / sqrt(s_DEM^2
+ s_eq2^2). The parabola's own chi^2/dof says whether the DEM profile is a parabola at all."""),
    code("""print(f"{'case':8s} {'':9s} {'V_DEM (mm)':>16s} {'V_eq2 (mm)':>16s} {'ratio':>6s} {'z':>6s} {'alpha_DEM (1/m)':>17s} {'alpha_eq2 (1/m)':>16s} {'parabola chi2/dof':>17s} {'p':>8s}")
for r in rows:
    c, e, f = r["case"], r["eq2"], r["chou_lee"]
    zs = (f["V"] - e["V"]) / math.hypot(f["sV"], e["sV"])
    print(f"{c['name']:8s} {LABEL[c['name']]:9s} {f['V'] * 1e3:7.3f} +- {f['sV'] * 1e3:5.3f} {e['V'] * 1e3:7.3f} +- {e['sV'] * 1e3:5.3f} "
          f"{f['V'] / e['V']:6.2f} {zs:6.1f} {f['alpha']:8.3f} +- {f['salpha']:5.3f} {e['alpha']:8.3f} +- {e['salpha']:5.3f} "
          f"{f['chi2'] / max(f['dof'], 1):10.2f} ({f['dof']:2d}) {f['p']:8.2g}")
zall = np.array([(r["chou_lee"]["V"] - r["eq2"]["V"]) / math.hypot(r["chou_lee"]["sV"], r["eq2"]["sV"]) for r in rows])
ratio = np.array([r["chou_lee"]["V"] / r["eq2"]["V"] for r in rows])
from scipy import stats
chi2_eq2 = float(np.sum(zall ** 2))
print(f"Eq. [2]'s V_disp against the DEM's over {len(rows)} cases: chi^2 = {chi2_eq2:.1f} for {len(rows)} cases, "
      f"p = {stats.chi2.sf(chi2_eq2, len(rows)):.2g}; V_DEM / V_eq2 from {ratio.min():.2f} to {ratio.max():.2f} (median {np.median(ratio):.2f})")
rej = [r["case"]["name"] for r in rows if r["chou_lee"]["p"] < 0.01]
print(f"the Chou-Lee parabola is rejected (p < 0.01) in {len(rej)} of {len(rows)} cases" + (f": {', '.join(rej)}" if rej else ""))"""),
    code("""n = len(rows)
fig, axs = plt.subplots(2, n, figsize=(2.6 * n, 5), sharex=False, gridspec_kw={"height_ratios": [3, 1]}, squeeze=False)
for j, r in enumerate(rows):
    c, e, f = r["case"], r["eq2"], r["chou_lee"]
    R, L, d = c["R"], c["L"], c["d"]
    z, y, s = f["z"], f["y"], f["s"]
    zz = np.linspace(0, L, 200)
    ax = axs[0, j]
    ax.errorbar(z / d, (y - f["y_c"]) / d, s / d, fmt="o", ms=3, label="DEM")
    ax.plot(zz / d, 0.5 * f["alpha"] * (zz - L / 2) ** 2 / d, label="Chou-Lee fit")
    ax.plot(zz / d, e["alpha"] / 2 * (zz - L / 2) ** 2 / d, "--", label="Eq. [2]")
    ax.set_title(f"{c['name']} {LABEL[c['name']]}", fontsize=8)
    if j == 0:
        ax.set_ylabel("y - y_c (d)"); ax.legend(fontsize=6)
    axs[1, j].errorbar(z / d, (y - f["y_c"] - 0.5 * f["alpha"] * (z - L / 2) ** 2) / s, 1, fmt="o", ms=3)
    axs[1, j].axhline(0, color="k", lw=0.5); axs[1, j].set_xlabel("z (d)")
    if j == 0:
        axs[1, j].set_ylabel("resid / sigma")
fig.tight_layout(); plt.show()"""),
    md("""## 2. The end-wall law

The local dynamic angle per axial slab (`axial_features.csv`, slabs of max(4 d, L/40)) fitted with
the end-wall law (theta_m, theta_w, xi; xi bounded to [d/4, 2 L]) against a constant angle (one
parameter): the improvement Delta chi^2 has 2 degrees of freedom. The same cosh shape fitted to the
height profile, y = y_c + b (cosh((z - L/2)/xi) - 1), against the Chou-Lee parabola (one more
parameter)."""),
    code("""print(f"{'case':8s} {'':9s} {'theta_m':>14s} {'theta_w':>14s} {'xi (d)':>14s} {'chi2/dof':>10s} {'p':>8s} {'const chi2/dof':>14s} {'const p':>8s} {'p(improve)':>10s}")
for r in rows:
    c, w = r["case"], r["wall"]
    if w is None:
        print(f"{c['name']}: fewer than 4 slabs"); continue
    flag = (" (xi at its bound)" if w["xi_at_bound"] else "") + (" (theta_m at its bound 0: xi and theta_m not separable)" if w["theta_m_at_bound"] else "")
    print(f"{c['name']:8s} {LABEL[c['name']]:9s} {w['theta_m']:6.2f} +- {w['s_theta_m']:4.2f} {w['theta_w']:6.2f} +- {w['s_theta_w']:4.2f} "
          f"{w['xi'] / c['d']:6.2f} +- {w['s_xi'] / c['d']:4.2f} {w['chi2'] / max(w['dof'], 1):10.2f} {w['p']:8.2g} "
          f"{w['const_chi2'] / max(w['const_dof'], 1):14.2f} {w['const_p']:8.2g} {w['p_improvement']:10.2g}{flag}")
print("height profile: cosh shape against the parabola")
for r in rows:
    c, h, f = r["case"], r["cosh"], r["chou_lee"]
    dchi = f["chi2"] - h["chi2"]
    print(f"{c['name']} ({LABEL[c['name']]}): cosh chi2/dof = {h['chi2']:.1f}/{h['dof']} (p = {h['p']:.2g}), xi = {h['xi'] / c['d']:.2f} d; "
          f"parabola {f['chi2']:.1f}/{f['dof']}; Delta chi^2 = {dchi:.1f} (p = {stats.chi2.sf(max(dchi, 0), 1):.2g})")"""),
    code("""fig, axs = plt.subplots(2, n, figsize=(2.6 * n, 5), gridspec_kw={"height_ratios": [3, 1]}, squeeze=False)
for j, r in enumerate(rows):
    c, w = r["case"], r["wall"]
    if w is None:
        continue
    d = c["d"]
    axs[0, j].errorbar(w["z"] / d, w["theta"], w["s"], fmt="o", ms=3, label="DEM slabs")
    zz = np.linspace(0, c["L"], 200)
    axs[0, j].plot(zz / d, w["theta_m"] + (w["theta_w"] - w["theta_m"]) * la._cosh_w(zz, c["L"], w["xi"]), label="end-wall law")
    axs[0, j].axhline(w["const_theta"], ls="--", color="gray", label="constant")
    axs[0, j].set_title(f"{c['name']} {LABEL[c['name']]}", fontsize=8)
    axs[1, j].errorbar(w["z"] / d, w["resid"] / w["s"], 1, fmt="o", ms=3); axs[1, j].axhline(0, color="k", lw=0.5)
    axs[1, j].set_xlabel("z (d)")
    if j == 0:
        axs[0, j].set_ylabel("local dynamic angle (deg)"); axs[0, j].legend(fontsize=6); axs[1, j].set_ylabel("resid / sigma")
fig.tight_layout(); plt.show()"""),
    md("""## 3. How the decay length scales, and how long a drum must be

One factor at a time: xi against d (at fixed d = 3 mm, xi / d compared across R / d and L / d),
against R (R = 13 d and 20 d), against the end-wall friction (0.2 and 0.6). The free length is
the drum length whose midpoint angle exceeds theta_m by less than 0.5 degree under the fitted law,
L_free = 2 xi arccosh((theta_w - theta_m) / 0.5 deg)."""),
    code("""def identified(w):
    return w is not None and not w["xi_at_bound"] and not w["theta_m_at_bound"]

def xi_of(name):
    r = byname.get(name)
    if r is None or not identified(r["wall"]):
        return None
    return r["wall"]["xi"] / r["case"]["d"], r["wall"]["s_xi"] / r["case"]["d"]

def compare(a, b, what):
    xa, xb = xi_of(a), xi_of(b)
    if xa is None or xb is None:
        why = [n for n in (a, b) if n not in byname]
        print(f"{what}: " + (f"not finished: {', '.join(why)}" if why else "xi not identified in " + ", ".join(n for n in (a, b) if xi_of(n) is None)
              + " (the law runs to its bound: no end-wall excess resolved)")); return
    z = (xb[0] - xa[0]) / math.hypot(xa[1], xb[1])
    print(f"{what}: xi = {xa[0]:.2f} +- {xa[1]:.2f} d ({a}) -> {xb[0]:.2f} +- {xb[1]:.2f} d ({b}), difference {z:+.1f} sigma")

compare("case000", "case001", "end-wall friction 0.6 -> 0.2")
compare("case000", "case006", "R = 13 d -> 20 d")
compare("case004", "case000", "L = 30 d -> 40 d")
compare("case000", "case005", "L = 40 d -> 70 d")
xs = [xi_of(r["case"]["name"]) for r in rows if xi_of(r["case"]["name"]) is not None]
if xs:
    v = np.array([x[0] for x in xs]); s = np.array([x[1] for x in xs])
    wm = np.sum(v / s**2) / np.sum(1 / s**2); chi = float(np.sum(((v - wm) / s) ** 2))
    k = max(1.0, math.sqrt(chi / max(len(v) - 1, 1)))
    print(f"one xi for every case: {wm:.2f} +- {k / math.sqrt(np.sum(1 / s**2)):.2f} d (chi^2 = {chi:.1f} for {len(v) - 1} dof, "
          f"p = {stats.chi2.sf(chi, max(len(v) - 1, 1)):.2g})")
print(f"{'case':8s} {'':9s} {'theta_w - theta_m (deg)':>24s} {'L_free (d)':>10s} {'L/d':>5s} {'middle free?':>12s}")
for r in rows:
    c, w = r["case"], r["wall"]
    if w is None:
        continue
    if not identified(w):
        print(f"{c['name']:8s} {LABEL[c['name']]:9s} {'not identified':>24s} {'-':>10s} {c['L'] / c['d']:5.1f} "
              f"{'(constant angle: chi2/dof ' + format(w['const_chi2'] / w['const_dof'], '.2f') + ', p = ' + format(w['const_p'], '.2g') + ')':>12s}")
        continue
    lf = la.free_length(w["theta_m"], w["theta_w"], w["xi"]) / c["d"]
    print(f"{c['name']:8s} {LABEL[c['name']]:9s} {w['theta_w'] - w['theta_m']:24.2f} {lf:10.1f} {c['L'] / c['d']:5.1f} {'yes' if c['L'] / c['d'] >= lf else 'no':>12s}")"""),
    md("""## 4. The semi-empirical closure

Every output linear in (1, omega/omega_c, fill, R/L, d/R, mu_w) (the form and why:
`jaxdrum/_axial/closure.py`), weighted least squares over the finished cases; a coefficient no
finished case varies is fixed at 0. Leave-one-case-out: each case predicted by the closure refitted
without it; where it is the only case off the base in some input (end-wall friction, R/d), that
coefficient is fixed at 0 in the refit, so its LOO error is the error of a closure that does not
know that input: an honest, not flattering, measure. `fitting/data/dem/long_analysis.py --write`
writes these coefficients into `jaxdrum/_axial/closure.json`, which `jaxdrum predict` reads."""),
    code("""cl = la.fit_closure(rows) if len(rows) >= 2 else None
if cl is None:
    print("fewer than 2 finished cases: no closure")
else:
    print("cases supporting each coefficient (off the base in that input):",
          ", ".join(f"{t}: {len(v)}" for t, v in cl["support"].items()))
    print("validity range:", ", ".join(f"{k} [{lo:.3g}, {hi:.3g}]" for k, (lo, hi) in cl["range"].items()))
    for q in la.OUTPUTS:
        o = cl["outputs"][q]
        unit = "deg" if q == "angle" else "R"
        print(f"{q} ({unit}): " + ", ".join(f"{t} {c:+.4g} +- {e:.2g}" for t, c, e in zip(la.TERMS, o["coef"], o["err"]) if e > 0 or c != 0)
              + f"; chi^2/dof = {o['chi2']:.2f}/{o['dof']} (p = {o['p']:.2g}); LOO RMS {o['loo_rms']:.4g} {unit}")
    print("leave-one-case-out errors (DEM - closure):")
    for i, r in enumerate(rows):
        print(f"  {r['case']['name']} ({LABEL[r['case']['name']]}): " + ", ".join(
            f"{q} {cl['outputs'][q]['loo'][i]:+.4f} ({cl['outputs'][q]['loo'][i] / cl['outputs'][q]['sigma'][i]:+.1f} sigma)" for q in la.OUTPUTS))"""),
    code("""if cl is not None:
    fig, axs = plt.subplots(1, len(la.OUTPUTS), figsize=(2.6 * len(la.OUTPUTS), 2.8))
    for ax, q in zip(axs, la.OUTPUTS):
        o = cl["outputs"][q]
        y = np.array(o["values"]); s = np.array(o["sigma"]); loo = np.array(o["loo"])
        ax.errorbar(y, y - loo, s, fmt="o", ms=3)
        lo, hi = min(y.min(), (y - loo).min()), max(y.max(), (y - loo).max())
        ax.plot([lo, hi], [lo, hi], "k-", lw=0.5)
        ax.set_xlabel(f"DEM {q}"); ax.set_ylabel("closure, case left out")
    fig.tight_layout(); plt.show()"""),
    md("""## 5. Verdict

The lines below are printed from the numbers above (so they follow the data when more cases are
finished and the notebook is re-executed)."""),
    code("""if rows:
    print(f"cases: {len(rows)} of {len(planned)} finished")
    print(f"Eq. [2]: V_DEM / V_eq2 = {ratio.min():.2f} - {ratio.max():.2f} (median {np.median(ratio):.2f}); chi^2 = {chi2_eq2:.1f} "
          f"for {len(rows)} cases (p = {stats.chi2.sf(chi2_eq2, len(rows)):.2g}): "
          + ("rejected" if stats.chi2.sf(chi2_eq2, len(rows)) < 0.01 else "not rejected"))
    ws = [r for r in rows if r["wall"] is not None]
    better = sum(r["wall"]["p_improvement"] < 0.01 for r in ws)
    rejw = sum(r["wall"]["p"] < 0.01 for r in ws)
    print(f"end-wall law on the local angle: better than a constant (p < 0.01) in {better} of {len(ws)} cases; itself rejected in {rejw}")
    if cl is not None:
        print("closure LOO RMS: " + ", ".join(f"{q} {cl['outputs'][q]['loo_rms']:.3g}" for q in la.OUTPUTS) + " (R; angle in deg)")
print(f"process time {time.process_time() - T_START:.0f} s")"""),
]

cells.append(
    md("""## Reading (5 of the 9 cases: base, mu_w 0.2, 60 %, fill 0.2, L = 30 d; the others to come)

* **The shell.** On a smooth shell (friction 1.0) the long bed slipped (slip ratio 0.50-0.52, its
  middle at 14 degrees); on the rough shell it is driven (0.946-0.986).
* **Eq. [2] over-predicts V_disp.** The DEM's V_disp (Chou-Lee) is 0.22-0.52 of Eq. [2]'s from the
  mid-length cross-section in every case (z = -1.2 to -2.6; chi^2 = 18.2 for 5 cases, p = 0.0027:
  rejected). The DEM's axial profile is consistent with a parabola (chi^2/dof 0.11-0.24, the
  extraction's sigmas are generous), but with a curvature 2-5 times below Eq. [2]'s; the cosh shape
  does not fit it better (Delta chi^2 <= 1.0).
* **The end-wall law fits the local angle**, better than a constant in 3 of 5 cases (p < 0.01), rejected
  in none: an excess of 2-5 degrees at the walls over theta_m decaying over xi = 4.9 +- 6.2 d (base),
  6.5 +- 8.4 d (fill 0.2), 6.5 +- 53 d (60 %); pooled 5.5 +- 5.0 d. At end-wall friction 0.2 no excess
  is resolved (a constant angle fits, p = 0.76): the excess grows with the end-wall friction; its
  scaling with R (and so with d at fixed R / d) waits for the R = 20 d case. At L = 30 d xi and
  theta_m are not separable.
* **Free middle.** With these xi the midpoint angle is within 0.5 degree of theta_m for L >= 28-39 d,
  so the 40 d drums' middles are (just) free of the end walls; the 70 d case will test it.
* **The closure** has as many coefficients as cases (0 dof), each slope supported by one case; its
  leave-one-case-out RMS errors are 0.014 R for V_disp (as large as V_disp itself), 0.05-0.15 R for the
  shoulder and toe, 5.2 degrees for the angle: a closure for interpolation inside the finished
  cases' range only, which `jaxdrum predict` enforces."""),
)

nb = nbf.v4.new_notebook()
nb["cells"] = cells
nb["metadata"]["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
here = Path(__file__).resolve().parent
NotebookClient(nb, timeout=1800, kernel_name="python3", resources={"metadata": {"path": str(here)}}).execute()
nbf.write(nb, here / "axial_validation.ipynb")
print("wrote", here / "axial_validation.ipynb")
