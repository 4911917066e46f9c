"""Builds notebooks/flowing_layer.ipynb (the flowing_layer model and Zik against the cascading DEM
drums, issue 19) and executes it in place.

Run: python notebooks/build_flowing_layer.py
"""

from pathlib import Path

import nbformat as nbf
from nbclient import NotebookClient

md, code = nbf.v4.new_markdown_cell, nbf.v4.new_code_cell
cells = [
    md("""# A flowing-layer surface for cascading drums: `flowing_layer` and Zik against DEM at several speeds

The data are **DEM output** (LAMMPS simulations made by `jaxdrum dem`), **not measurements**:
one drum (R = 6 cm = 20 d, L = 2 cm = 6.7 d, 3 mm spheres of 2500 kg/m^3, soft Hertz-Mindlin
contacts, particle friction 0.4, shell 0.6, end walls 0.4), target fill 0.35 at 10, 30, 45, 60 and
75 % of critical speed, and one longer drum (L = 4.5 cm = 15 d) at 30 %. The dumps carry the
particles' velocities (`id x y z radius vx vy vz`), 6 frames per revolution over 3 revolutions
after 1 of settling.

**How the data were made** (committed under `fitting/data/dem/cascading/`): each scene file
`fitting/data/dem/cascading/<case>.toml` was run with `jaxdrum dem <case>.toml --out <case>`
(`OMP_NUM_THREADS=1`, one MPI rank), which counts the particles by pre-runs until the fill meets
the target, writes `in.drum` (the LAMMPS input), `log.lammps`, `dump.drum.gz`, `provenance.json`
(versions, particle count, measured bed solids fraction and fill) and `scene.toml` (the drum at the
DEM bed's measured solids fraction and fill), and runs `jaxdrum surface` on the dump:
`azimuthal_profile.csv`, `axial_profile.csv`, `surface.json`. The runs reached a fill of about
0.47, above the 0.35 target (the pre-runs count particles at the scene's phi = 0.6; the beds pack
at about 0.51): each fit uses the case's **measured** fill and bed solids fraction, as
`dem_validation.ipynb` does.

Each cross-section point's sigma is the extraction's total uncertainty (frames' spread, level band,
grid, inflated by sqrt(n / n_eff)); the points continued to the shell are not data and are left
out of every fit. The models:
* **Zik** (eta, mu): the paper's local flux law with Table I's flowing layer (h0 = 1.3 d,
  theta0 = 40 deg in Eq. [4]).
* **flowing_layer** (chi, mu_w, mu0): depth-averaged mass and momentum of the flowing layer with
  Coulomb friction on the end walls (mu_w, `[model.flowing_layer] end_wall_friction`), a linearised
  mu(I) rheology (chi, `rheology_coefficient`) and the basal friction mu0 (`[material] friction`);
  docs/models.md and `jaxdrum/_azimuthal/layer.py` give the equations. It predicts the layer
  thickness h(x) and depth-averaged velocity u(x) (`jaxdrum.layer_profile`), which the DEM
  measures independently (`jaxdrum.extract_flowing_layer`: h is the depth, normal to the surface,
  where the velocity along the surface changes sign)."""),
    code("""import json, math, time, tomllib
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from scipy import stats

import jax
import jaxdrum
import fitting

jaxdrum.enable_compilation_cache()
# the layer profile, compiled once for every call (the inputs' leaves are all float64 arrays)
_lp = jax.jit(lambda x, n: {k: v for k, v in jaxdrum.layer_profile(x, model=jaxdrum.FlowingLayer(), n_points=n).items()
                            if k != "surface"}, static_argnums=1)
def layer_profile(x, n=201):
    return {k: np.asarray(v) for k, v in _lp(x.as_arrays(), n).items()}
T_START = time.process_time()
DEM = Path("..") / "fitting" / "data" / "dem" / "cascading"
PLANNED = ["fill35_crit10", "fill35_crit30", "fill35_crit45", "fill35_crit60", "fill35_crit75", "fill35_crit30_L15"]
AVAILABLE = [n for n in PLANNED if (DEM / n / "dump.drum.gz").exists()]
print("cases available:", ", ".join(AVAILABLE))
print("cases not (yet) run when this notebook was executed:", ", ".join(n for n in PLANNED if n not in AVAILABLE) or "none")
case = {}
for name in AVAILABLE:
    scene = tomllib.loads((DEM / name / "scene.toml").read_text())
    prov = json.loads((DEM / name / "provenance.json").read_text())
    surf = json.loads((DEM / name / "surface.json").read_text())
    case[name] = dict(scene=scene, prov=prov, surf=surf)
SPEEDS = [n for n in AVAILABLE if case[n]["scene"]["drum"]["length"] == 0.02]
LONG = [n for n in AVAILABLE if n not in SPEEDS]
d = case[AVAILABLE[0]]["scene"]["material"]["particle_diameter"]
print(f"LAMMPS {case[AVAILABLE[0]]['prov']['lammps_version']}; d = {d * 1e3:.1f} mm")
print(f"{'case':18s} {'L/d':>5s} {'particles':>9s} {'frames':>6s} {'fill':>6s} {'phi (bed)':>9s} {'angle (deg)':>11s}")
for name, c in case.items():
    p, s = c["prov"], c["surf"]
    print(f"{name:18s} {c['scene']['drum']['length'] / d:5.1f} {p['particles']:9d} {p['frames']:6d} {s['fill']['value']:6.3f} "
          f"{p['bed_solids_fraction']['value']:9.3f} {s['repose_angle']['value']:11.1f}")"""),
    md("""## 1. Each speed alone: `flowing_layer` (chi, mu_w, mu0) and Zik (eta, mu)

One calibration per case and model (the fitting package's public API, as `jaxdrum fit` runs it),
from starting values near the optimum found by a first run (mu_w 1, chi 2.5; Zik eta 0.02 Pa s,
mu 0.3; a Zik mu that runs to its bound 0 is fixed there and the fit repeated, for the same
reason as below), with at most 200 L-BFGS iterations before the Levenberg-Marquardt polish.

**mu0 is fixed at 0, not fitted.** In the first execution of this notebook (30, 60, 75 %, mu0 fitted
from 0.05) mu0 ran to its bound 0 (1e-16) in every separate fit and in the joint fit; a parameter at
its bound leaves the Levenberg-Marquardt polish without a step that lowers the loss, so none of
those fits converged (raising the iteration cap does not change that). With mu0 fixed at the bound
the fit of (chi, mu_w) has the same chi^2 and can converge. Whether mu0 = 0 is still the best basal
friction with the new cases is checked, to first order, after each fit: chi^2 at mu0 = 0.01 with
(chi, mu_w) kept (at an optimum in (chi, mu_w) the first-order change of the re-optimised chi^2 is
that partial change), so a positive increase means mu0 wants to be below 0. The fit output scales each standard error by sqrt(chi^2 / dof) where that exceeds 1 and reports a
parameter at a bound as not identifiable; each fit's line says whether it converged (the numbers of
a fit that did not are not a result). The residual is the signed distance of each DEM point
from the model curve (positive: DEM above the model); "thirds" are the mean residual over the toe,
middle and shoulder thirds of the measured points."""),
    code("""START = {"flowing_layer": {"end_wall_friction": 1.0, "rheology_coefficient": 2.5, "friction": 0.0},  # mu0 fixed at 0
         "zik": {"granular_viscosity": 0.02, "friction": 0.3}}
PARAMS = {"flowing_layer": ["rheology_coefficient", "end_wall_friction"],
          "zik": ["granular_viscosity", "friction"]}
MAX_ITERATIONS = 200

def calibration(names, model, mu_zero=False):
    base = case[names[0]]["scene"]
    st = START[model]
    data = {"drum": dict(base["drum"]), "material": {**base["material"], "friction": 0.0 if mu_zero else st["friction"]},
            "fit": {"parameters": [p for p in PARAMS[model] if not (mu_zero and p == "friction")], "max_iterations": MAX_ITERATIONS},
            "experiment": [
                {"name": n, "critical_speed_fraction": case[n]["scene"]["operation"]["critical_speed_fraction"],
                 "fill": case[n]["surf"]["fill"]["value"],
                 "solids_fraction": case[n]["prov"]["bed_solids_fraction"]["value"],
                 "azimuthal_profile": f"{n}/azimuthal_profile.csv"} for n in names]}
    if model == "zik":
        data["material"]["granular_viscosity"] = st["granular_viscosity"]
    else:
        data["model"] = {"azimuthal": model, model: {k: st[k] for k in ("end_wall_friction", "rheology_coefficient")}}
    return fitting.parse_calibration(data, base_dir=DEM)

SYMBOL = {"flowing_layer": {"rheology_coefficient": "chi", "end_wall_friction": "mu_w", "friction": "mu0"},
          "zik": {"granular_viscosity": "eta", "friction": "mu"}}  # Zik's friction is its mu, not a basal mu0

def model_of(f):
    return "zik" if "granular_viscosity" in f.parameters else "flowing_layer"

def conv(f):
    return "converged" if f.converged else f"NOT converged ({f.message}, {f.iterations} iterations)"

def curve_chi2(x, az):  # chi^2 and residuals (m; + : DEM above) of the flowing_layer curve at inputs x, measured points az
    lp = layer_profile(x)
    r = np.asarray(jaxdrum.curve_distance(np.c_[az.x, az.y], np.c_[np.asarray(lp["x"]), np.asarray(lp["y"])]))
    return float(np.sum((r / az.sigma) ** 2)), r

def mu0_check(f, dmu=0.01):  # chi^2 at mu0 = dmu minus at mu0 = 0, (chi, mu_w) kept: > 0: mu0 = 0 is the constrained optimum
    c0 = c1 = 0.0
    for i, e in enumerate(f.calibration.experiments):
        x = f.inputs(i)
        c0 += curve_chi2(x, e.azimuthal)[0]
        c1 += curve_chi2(x.replace(friction=dmu), e.azimuthal)[0]
    return c0, c1 - c0

def fit_case(names, model):
    # Zik's mu that runs to its bound 0 leaves the polish without a converging step: fixed there and refitted
    f = fitting.fit(calibration(names, model))
    if model == "zik" and not f.converged and f["friction"] < 1e-6:
        print(f"  zik {'+'.join(names)}: mu ran to its bound 0 ({f['friction']:.2g}; {conv(f)}): refitted with mu = 0 fixed")
        f = fitting.fit(calibration(names, model, mu_zero=True))
    return f

def thirds(r):
    k = r.size // 3
    return [float(np.mean(p)) for p in (r[:k], r[k:2 * k], r[2 * k:])]

def report(f, label):
    out = f.as_dict()
    sym = SYMBOL[model_of(f)]
    def pm(name, p):
        s = "not identifiable" if p["stderr"] is None else f"{p['stderr']:.3g}"
        return f"{sym[name]} = {p['value']:.4g} +- {s}"
    print(f"{label}: " + ", ".join(pm(k, p) for k, p in out["parameters"].items())
          + f"; chi2/dof = {out['chi2'] / out['dof']:.3g} (p = {out['chi2_p_value']:.3g}), errors scaled by {out['stderr_scale']:.3g}; {conv(f)}")
    if model_of(f) == "flowing_layer":
        c0, dc = mu0_check(f)
        print(f"    mu0 = 0 (fixed); chi2 recomputed from the curve {c0:.2f} (fit: {2 * f.loss:.2f}); at mu0 = 0.01, (chi, mu_w) kept: {dc:+.2f}")
    for i, e in enumerate(out["experiments"]):
        rms = e["rms_residual_by_profile"]["azimuthal"]["particle_diameters"]
        t = thirds(np.asarray(f.azimuthal_residuals[i]) / d)
        print(f"    {e['name']:16s} RMS residual {rms:.3f} d; mean residual toe / middle / shoulder "
              + " / ".join(f"{v:+.2f}" for v in t) + " d")
    for w in out["warnings"]:
        print("    warning:", w)
    return out

fits = {"flowing_layer": {}, "zik": {}}
t0 = time.process_time()
for name in SPEEDS + LONG:
    for model in ("flowing_layer", "zik"):
        fits[model][name] = fit_case([name], model)
        report(fits[model][name], f"{model:13s} {name}")
print(f"({time.process_time() - t0:.0f} s of CPU for the single-case fits)")"""),
    code("""cols = len(SPEEDS + LONG)
fig, axes = plt.subplots(2, cols, figsize=(4.6 * cols, 7.5), gridspec_kw={"height_ratios": [3, 1.3]}, squeeze=False)
for k, name in enumerate(SPEEDS + LONG):
    e = fits["zik"][name].calibration.experiments[0]
    R = float(e.inputs.radius)
    ax = axes[0, k]
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(R * np.cos(t) * 100, R * np.sin(t) * 100, color="0.4", lw=1)
    ax.errorbar(e.azimuthal.x * 100, e.azimuthal.y * 100, yerr=e.azimuthal.sigma * 100, fmt=".", ms=3, color="k", lw=0.5,
                label="DEM surface (+-1 sigma)")
    lp = layer_profile(fits["flowing_layer"][name].inputs(0))
    ax.plot(np.asarray(lp["x"]) * 100, np.asarray(lp["y"]) * 100, color="crimson", lw=1.8, label="flowing_layer fit")
    fz = fits["zik"][name]
    xz = fz.inputs(0)
    s = jaxdrum.solve_surface(float(jaxdrum.Lambda(xz)), float(xz.friction), float(xz.fill))
    cz = np.asarray(jaxdrum.surface_curve_at(s.inflection_distance, float(jaxdrum.Lambda(xz)), float(xz.friction), int(s.fallback))) * R
    ax.plot(cz[:, 0] * 100, cz[:, 1] * 100, color="steelblue", lw=1.4, ls="--", label="Zik fit")
    ax.set_aspect("equal"); ax.set_xlabel("x (cm)"); ax.set_ylabel("y (cm)")
    ax.set_title(name, fontsize=9)
    if k == 0:
        ax.legend(fontsize=7, loc="upper left")
    ax = axes[1, k]
    arc = np.concatenate([[0], np.cumsum(np.hypot(np.diff(e.azimuthal.x), np.diff(e.azimuthal.y)))])
    ax.axhline(0, color="0.5", lw=0.8)
    ax.errorbar(arc * 100, fits["flowing_layer"][name].azimuthal_residuals[0] / d, yerr=e.azimuthal.sigma / d, fmt="o", ms=3,
                color="crimson", lw=0.5, label="flowing_layer")
    ax.plot(arc * 100, fz.azimuthal_residuals[0] / d, "s", ms=3, color="steelblue", mfc="none", label="Zik")
    ax.set_xlabel("arc length from the toe (cm)"); ax.set_ylabel("DEM - model (d)")
    if k == 0:
        ax.legend(fontsize=7)
fig.suptitle("DEM output (LAMMPS), not measurements: fitted surfaces (top) and residuals in grain diameters (bottom)", y=1.0)
fig.tight_layout()"""),
    md("""## 2. One parameter set for every speed?

A joint fit forces one (chi, mu_w; mu0 = 0) on every speed of the L = 6.7 d drum; the same for one Zik
(eta, mu). Its chi^2 against the sum of the separate fits' gives the test: with the stated sigmas,
delta chi^2 is chi^2-distributed with q = (parameters of the separate fits) - (parameters of the joint fit) degrees of freedom;
since the sigmas are not exact (chi^2 / dof far from 1), the F form, which takes the variance from
the separate fits' residuals, is printed as well (as in dem_validation.ipynb)."""),
    code("""joint = {}
t0 = time.process_time()
for model in ("flowing_layer", "zik"):
    joint[model] = fit_case(SPEEDS, model)
    report(joint[model], f"joint {model}")
    chi2_sep = sum(2 * fits[model][n].loss for n in SPEEDS)
    dof_sep = sum(fits[model][n].as_dict()["dof"] for n in SPEEDS)
    q = joint[model].as_dict()["dof"] - dof_sep  # parameters of the separate fits less the joint fit's
    inc = 2 * joint[model].loss - chi2_sep
    F = (inc / q) / (chi2_sep / dof_sep)
    print(f"  {model}: chi2 joint {2 * joint[model].loss:.2f} against {chi2_sep:.2f} for the separate fits; increase "
          f"{inc:.2f} for {q} parameters: p = {stats.chi2.sf(inc, q):.3g} (stated sigmas); F = {F:.3g}, p = {stats.f.sf(F, q, dof_sep):.3g} (variance from the residuals)")
print(f"({time.process_time() - t0:.0f} s of CPU for the joint fits)")"""),
    md("""## 3. The layer: predicted h(x) and u(x) against the DEM's

The DEM's layer (`jaxdrum.extract_flowing_layer` on each dump, referred to the extracted surface's
measured points): h is the depth normal to the surface where the mean velocity along the surface
changes sign, in stations 2 d wide; its sigma is the frames' standard error and the bin-size
systematic, inflated for the correlation between stations. The model's h = L c^(2/7) / mu_w is the
depth where the layer's stress reaches yield; its u = q / h is a depth average, compared with the
DEM's particle-weighted mean velocity over 0..h (the DEM's top-layer velocity is shown too: for the
model's own velocity profile the surface velocity is 7/3 of the depth average). Model curves: the
separate fit of each case (solid) and the joint fit (dashed)."""),
    code("""layer = {}
for name in SPEEDS + LONG:
    az = fits["zik"][name].calibration.experiments[0].azimuthal  # the measured (not continued) points
    layer[name] = jaxdrum.extract_flowing_layer(DEM / name / "dump.drum.gz", jaxdrum.load_scene(DEM / name / "scene.toml"),
                                                (np.asarray(az.x), np.asarray(az.y)))

def model_at(fitres, i, x):
    lp = layer_profile(fitres.inputs(i))
    xs = np.asarray(lp["x"])
    return {k: np.interp(x, xs, np.asarray(lp[k])) for k in ("h", "u")}, lp

print(f"{'case':18s} {'fit':8s} {'h DEM mid (d)':>15s} {'h model mid (d)':>15s} {'h model/DEM':>11s} {'RMS dh (d)':>10s} "
      f"{'chi2_h/n':>8s} {'u DEM mean':>11s} {'u model':>8s} {'u ratio':>7s} {'u_top DEM':>10s}")
LAYER_ROWS = {}
for name in SPEEDS + LONG:
    p = layer[name]
    ok = np.isfinite(p.h) & np.isfinite(p.u_mean)
    k_mid = int(np.nanargmin(np.abs(p.xi)))
    for label, fr, i in (("separate", fits["flowing_layer"][name], 0),) + ((("joint", joint["flowing_layer"], SPEEDS.index(name)),) if name in SPEEDS else ()):
        m, _ = model_at(fr, i, p.x)
        dh = (p.h - m["h"])[ok]
        row = dict(h_dem=p.h[k_mid] / d, h_model=m["h"][k_mid] / d, ratio=float(np.mean(m["h"][ok]) / np.mean(p.h[ok])),
                   rms=float(np.sqrt(np.mean(dh**2)) / d), chi2n=float(np.mean((dh / p.sigma_h[ok]) ** 2)),
                   u_dem=float(np.mean(p.u_mean[ok])), u_model=float(np.mean(m["u"][ok])), u_top=float(np.mean(p.u_surface[ok])))
        LAYER_ROWS[(name, label)] = row
        print(f"{name:18s} {label:8s} {row['h_dem']:9.2f} +- {p.sigma_h[k_mid] / d:.2f} {row['h_model']:15.2f} {row['ratio']:11.2f} "
              f"{row['rms']:10.2f} {row['chi2n']:8.1f} {row['u_dem']:9.3f} m/s {row['u_model']:6.3f} {row['u_model'] / row['u_dem']:7.2f} {row['u_top']:8.3f} m/s")
print("(mid: the station nearest the chord's midpoint; ratios and velocities: means over the stations)")"""),
    code("""cols = len(SPEEDS + LONG)
fig, axes = plt.subplots(3, cols, figsize=(4.6 * cols, 9.5), gridspec_kw={"height_ratios": [2.2, 1, 2.2]}, squeeze=False, sharex="col")
for k, name in enumerate(SPEEDS + LONG):
    p = layer[name]
    m, lp = model_at(fits["flowing_layer"][name], 0, p.x)
    ax = axes[0, k]
    ax.errorbar(p.x * 100, p.h / d, yerr=p.sigma_h / d, fmt="o", ms=3, color="k", lw=0.6, label="DEM h (+-1 sigma)")
    ax.plot(np.asarray(lp["x"]) * 100, np.asarray(lp["h"]) / d, color="crimson", label="flowing_layer, this case's fit")
    if name in SPEEDS:
        _, lj = model_at(joint["flowing_layer"], SPEEDS.index(name), p.x)
        ax.plot(np.asarray(lj["x"]) * 100, np.asarray(lj["h"]) / d, color="crimson", ls="--", label="flowing_layer, joint fit")
    ax.set_ylabel("layer thickness h (d)"); ax.set_title(name, fontsize=9)
    if k == 0:
        ax.legend(fontsize=7)
    ax = axes[1, k]
    ax.axhline(0, color="0.5", lw=0.8)
    ax.errorbar(p.x * 100, (p.h - m["h"]) / d, yerr=p.sigma_h / d, fmt="o", ms=3, color="k", lw=0.6)
    ax.set_ylabel("h DEM - model (d)")
    ax = axes[2, k]
    ax.errorbar(p.x * 100, p.u_mean, yerr=p.sigma_u_mean, fmt="o", ms=3, color="k", lw=0.6, label="DEM depth average over 0..h")
    ax.errorbar(p.x * 100, p.u_surface, yerr=p.sigma_u_surface, fmt="^", ms=3, color="0.5", lw=0.6, label="DEM top layer")
    ax.plot(np.asarray(lp["x"]) * 100, np.asarray(lp["u"]), color="crimson", label="model u = q/h")
    ax.plot(np.asarray(lp["x"]) * 100, 7 / 3 * np.asarray(lp["u"]), color="crimson", ls=":", label="model surface, 7/3 u")
    ax.set_xlabel("x (cm)"); ax.set_ylabel("velocity along the surface, downslope (m/s)")
    if k == 0:
        ax.legend(fontsize=7)
fig.suptitle("DEM output, not measurements: the flowing layer's thickness and velocity against the fitted model", y=1.0)
fig.tight_layout()"""),
    md("""## 4. The longer drum: the end-wall term predicted, not fitted

The L = 15 d case at 30 % of critical, **predicted** by the model with the parameters (chi, mu_w;
mu0 = 0) of the L = 6.7 d fit at the same speed: only L changes, with the case's own measured fill
and solids fraction. Its chi^2 is against the DEM cross-section's measured points (n points, no
parameter fitted); the predicted layer thickness is set against the DEM's. The same prediction with
L left at 6.7 d shows how much of the change the end-wall term carries. Then the case **fitted** on
its own (section 1): does mu_w come out the same at the second L/d?"""),
    code("""PRED = {}
if not LONG:
    print("the L = 15 d case was not run when this notebook was executed: the end-wall term is fitted here, not tested")
for name in LONG:
    src = "fill35_crit30"
    base = fits["flowing_layer"][src].inputs(0)
    e = fits["flowing_layer"][name].calibration.experiments[0]
    p = layer[name]
    ok = np.isfinite(p.h) & np.isfinite(p.u_mean)
    k_mid = int(np.nanargmin(np.abs(p.xi)))
    for label, length in (("L of the case", float(e.inputs.length)), ("L = 6.7 d (no end-wall change)", float(base.length))):
        x = base.replace(length=length, fill=float(e.inputs.fill), solids_fraction=float(e.inputs.solids_fraction))
        chi2, r = curve_chi2(x, e.azimuthal)
        lp = layer_profile(x)
        h = np.interp(p.x, np.asarray(lp["x"]), np.asarray(lp["h"]))
        PRED[(name, label)] = row = dict(rms=float(np.sqrt(np.mean(r**2)) / d), chi2=chi2, n=r.size, p=float(stats.chi2.sf(chi2, r.size)),
                                         thirds=thirds(r / d), h_model=h[k_mid] / d, h_dem=p.h[k_mid] / d,
                                         ratio=float(np.mean(h[ok]) / np.mean(p.h[ok])))
        print(f"{name} predicted from {src}'s fit, {label}: RMS residual {row['rms']:.3f} d, chi2 = {chi2:.1f} for n = {r.size} "
              f"(chi2/n = {chi2 / r.size:.3g}, p = {row['p']:.3g}), toe / middle / shoulder " + " / ".join(f"{v:+.2f}" for v in row["thirds"]) + " d; "
              f"layer at mid: model {row['h_model']:.2f} d, DEM {row['h_dem']:.2f} +- {p.sigma_h[k_mid] / d:.2f} d; mean h model/DEM {row['ratio']:.2f}")
    fl, fs = fits["flowing_layer"][name], fits["flowing_layer"][src]
    pw = {k: fr.as_dict()["parameters"]["end_wall_friction"] for k, fr in (("long", fl), ("short", fs))}
    diff = pw["long"]["value"] - pw["short"]["value"]
    sd = math.hypot(pw["long"]["stderr"], pw["short"]["stderr"])
    pc = {k: fr.as_dict()["parameters"]["rheology_coefficient"] for k, fr in (("long", fl), ("short", fs))}
    print(f"{name} fitted on its own: mu_w = {pw['long']['value']:.3g} +- {pw['long']['stderr']:.2g} against {pw['short']['value']:.3g} +- {pw['short']['stderr']:.2g} "
          f"at L = 6.7 d (difference {diff:+.3g} +- {sd:.2g}, {abs(diff) / sd:.1f} sigma); chi = {pc['long']['value']:.3g} +- {pc['long']['stderr']:.2g} "
          f"against {pc['short']['value']:.3g} +- {pc['short']['stderr']:.2g}; {conv(fl)}")"""),
    md("""## 5. The layer fitted with the surface: cross-section + layer profile

`jaxdrum surface` writes the DEM's layer along the surface as `layer_profile.csv` (along-chord
position xi, h, the top layer's velocity and the depth average, each with its sigma), and
`jaxdrum fit` fits it jointly with the cross-section: `[[experiment]] layer_profile =
"layer_profile.csv"`, `fields = ["h"]` (the model's h at the measured stations, interpolated along
the chord of the model's own surface). One fit per case, (chi, mu_w) from the surface-only fit's
values, mu0 = 0 fixed as above. The question: does fitting the DEM's layer thickness force
parameters that still describe the surface? Each part's chi^2 / n is printed (n its points; the
fit's chi^2 / dof is over both parts), with the cross-section's RMS residual against the
surface-only fit's."""),
    code("""def calibration_layer(name, start, fields=("h",)):
    base = case[name]["scene"]
    data = {"drum": dict(base["drum"]), "material": {**base["material"], "friction": 0.0},
            "fit": {"parameters": PARAMS["flowing_layer"], "max_iterations": MAX_ITERATIONS},
            "model": {"azimuthal": "flowing_layer", "flowing_layer": start},
            "experiment": [{"name": name, "critical_speed_fraction": base["operation"]["critical_speed_fraction"],
                            "fill": case[name]["surf"]["fill"]["value"],
                            "solids_fraction": case[name]["prov"]["bed_solids_fraction"]["value"],
                            "azimuthal_profile": f"{name}/azimuthal_profile.csv",
                            "layer_profile": f"{name}/layer_profile.csv", "fields": list(fields)}]}
    return fitting.parse_calibration(data, base_dir=DEM)

LAYERFIT = {}
t0 = time.process_time()
print(f"{'case':18s} {'chi':>14s} {'mu_w':>15s} {'chi2/dof':>8s} {'xs chi2/n':>9s} {'h chi2/n':>8s} {'xs RMS (d)':>10s} "
      f"{'(surface only)':>14s} {'h RMS (d)':>9s} {'scale':>5s}")
for name in SPEEDS + LONG:
    sep = fits["flowing_layer"][name]
    start = {k: float(sep[k]) for k in ("rheology_coefficient", "end_wall_friction")}
    f = fitting.fit(calibration_layer(name, start))
    o = f.as_dict()
    e = o["experiments"][0]
    cb = e["chi2_by_profile"]
    pr = o["parameters"]
    row = dict(chi=pr["rheology_coefficient"]["value"], chi_se=pr["rheology_coefficient"]["stderr"],
               mu_w=pr["end_wall_friction"]["value"], mu_w_se=pr["end_wall_friction"]["stderr"],
               chi2_dof=o["chi2"] / o["dof"], p=o["chi2_p_value"], scale=o["stderr_scale"],
               xs_chi2n=cb["azimuthal"]["chi2"] / cb["azimuthal"]["n"], h_chi2n=cb["layer_h"]["chi2"] / cb["layer_h"]["n"],
               n_xs=cb["azimuthal"]["n"], n_h=cb["layer_h"]["n"],
               xs_rms=e["rms_residual_by_profile"]["azimuthal"]["particle_diameters"],
               xs_rms_sep=sep.as_dict()["experiments"][0]["rms_residual_by_profile"]["azimuthal"]["particle_diameters"],
               xs_chi2n_sep=2 * sep.loss / sep.calibration.n_points,
               h_rms=e["layer_residual"]["h"]["rms"] / d, thirds=thirds(np.asarray(f.azimuthal_residuals[0]) / d),
               h_bias=float(np.mean(f.layer_residuals[0]["h"])) / d, converged=f.converged)
    LAYERFIT[name] = row
    se = lambda v: "n/i" if v is None else f"{v:.2g}"
    print(f"{name:18s} {row['chi']:7.3g} +- {se(row['chi_se']):5s} {row['mu_w']:7.3g} +- {se(row['mu_w_se']):6s} {row['chi2_dof']:8.3g} "
          f"{row['xs_chi2n']:9.3g} {row['h_chi2n']:8.3g} {row['xs_rms']:10.3f} {row['xs_rms_sep']:14.3f} {row['h_rms']:9.2f} {row['scale']:5.2g}"
          f"  {'converged' if f.converged else 'NOT converged: ' + f.message}")
    print(f"    cross-section residual by thirds toe / middle / shoulder " + " / ".join(f"{v:+.2f}" for v in row["thirds"])
          + f" d; mean h model - DEM {row['h_bias']:+.2f} d over {row['n_h']} stations; p = {row['p']:.3g}")
print("(errors scaled by sqrt(chi2/dof) where it exceeds 1: 'scale'; xs: the cross-section's measured points)")
print(f"({time.process_time() - t0:.0f} s of CPU for the joint cross-section + layer fits)")"""),
    md("""## 6. The model comparison: `[fit] models` over zik, rajchenbach, chord, taberlet, flowing_layer

The fitting package's model comparison (`fitting.compare`, what `jaxdrum fit` runs for `[fit]
models = [...]`) on the cross-sections of the 30, 45, 60 and 75 % cases together: each model
fitted once to the four cases (one parameter set for the four speeds), Eq. [2]'s parabola the
axial model of each pair (no axial profile is fitted). Zik fits (eta, mu), Rajchenbach (C, mu),
chord mu, taberlet chi (its surface depends on chi mu_w^(5/2) only, so mu_w stays at its start)
and flowing_layer (chi, mu_w); their friction starts at 0.001, and is held there for taberlet and
flowing_layer (mu0 runs to 0 in every fit, above). The tests: the goodness of fit of each model
(p < 0.01 rejects it), QAIC and QBIC (the information criteria corrected for overdispersion, with
c-hat = chi^2 / dof of the largest model) and the raw AIC / BIC; nested F tests for chord within
zik and within rajchenbach."""),
    code("""CMP_CASES = [n for n in ("fill35_crit30", "fill35_crit45", "fill35_crit60", "fill35_crit75") if n in SPEEDS]
base = case[CMP_CASES[0]]["scene"]
cmp_data = {
    "drum": dict(base["drum"]),
    "material": {**base["material"], "friction": 0.001, "granular_viscosity": 0.02},
    "model": {"flowing_layer": {"end_wall_friction": 0.7, "rheology_coefficient": 2.6},
              "taberlet": {"end_wall_friction": 0.7, "rheology_coefficient": 2.6}},
    "fit": {"models": [[m, "parabola"] for m in ("zik", "rajchenbach", "chord", "taberlet", "flowing_layer")],
            "max_iterations": MAX_ITERATIONS,
            "flowing_layer": {"parameters": ["rheology_coefficient", "end_wall_friction"]},
            "taberlet": {"parameters": ["rheology_coefficient"]}},
    "experiment": [{"name": n, "critical_speed_fraction": case[n]["scene"]["operation"]["critical_speed_fraction"],
                    "fill": case[n]["surf"]["fill"]["value"], "solids_fraction": case[n]["prov"]["bed_solids_fraction"]["value"],
                    "azimuthal_profile": f"{n}/azimuthal_profile.csv"} for n in CMP_CASES]}
t0 = time.process_time()
CMP_MODELS = ["zik", "rajchenbach", "chord", "taberlet", "flowing_layer"]
while True:  # a model that cannot be solved at its starting guesses is named and left out
    cmp_data["fit"]["models"] = [[m, "parabola"] for m in CMP_MODELS]
    try:
        comparison = fitting.compare(fitting.parse_calibration(cmp_data, base_dir=DEM))
        break
    except jaxdrum.InputError as err:
        bad = next((m for m in CMP_MODELS if f"model {m}" in str(err)), None)
        print("left out:", err)
        if bad is None:
            raise
        CMP_MODELS.remove(bad)
print(fitting.comparison_table(comparison))
CMP = {r["azimuthal"]: r for r in comparison.rows}
print()
print(f"{'model':14s} {'k':>2s} {'chi2':>8s} {'chi2/dof':>8s} {'gof p':>9s} {'rejected':>8s} {'dQAIC':>8s} {'dQBIC':>8s} "
      f"{'dAIC raw':>9s} {'dBIC raw':>9s} {'RMS (d)':>7s} converged")
for r in sorted(comparison.rows, key=lambda r: r["rank"]):
    print(f"{r['azimuthal']:14s} {r['k']:2d} {r['chi2']:8.1f} {r['chi2_per_dof']:8.3g} {r['gof_p_value']:9.2g} {str(r['rejected']):>8s} "
          f"{r['delta_qaic']:8.1f} {r['delta_qbic']:8.1f} {r['delta_aic_raw']:9.1f} {r['delta_bic_raw']:9.1f} {r['rms_residual_m'] / d:7.3f} {r['converged']}")
for t in comparison.tests:
    pv = "not identified" if t["p_value"] is None else f"{t['p_value']:.3g}"
    print(f"nested: {t['simple']} within {t['rich']}: F = {t['F']:.3g} (df {t['df']}, {t['df_den']}), p = {pv}")
best = {k: min(comparison.rows, key=lambda r: r[k])["azimuthal"] for k in ("qaic", "qbic", "aic_raw", "bic_raw")}
print("preferred: " + ", ".join(f"{k} {v}" for k, v in best.items()) + "; rejected by the goodness of fit (p < 0.01): "
      + (", ".join(r["azimuthal"] for r in comparison.rows if r["rejected"]) or "none"))
print(f"({time.process_time() - t0:.0f} s of CPU for the comparison)")"""),
    md("""## What the numbers say

The cell below restates the numbers of the cells above in one place (computed, not copied)."""),
    code("""print("Per case (separate fits): RMS residual (d), chi2/dof, mean residual toe / middle / shoulder (d)")
for name in SPEEDS + LONG:
    for model in ("flowing_layer", "zik"):
        f = fits[model][name]; o = f.as_dict()
        t = thirds(np.asarray(f.azimuthal_residuals[0]) / d)
        pars = ", ".join(f"{SYMBOL[model][k]} = {p['value']:.3g} +- {'n/i' if p['stderr'] is None else format(p['stderr'], '.2g')}"
                         for k, p in o["parameters"].items())
        print(f"  {name:18s} {model:13s} RMS {o['experiments'][0]['rms_residual_by_profile']['azimuthal']['particle_diameters']:.3f} d, "
              f"chi2/dof {o['chi2'] / o['dof']:.3g}, thirds " + " / ".join(f"{v:+.2f}" for v in t) + f"; {pars}; {'converged' if f.converged else 'NOT converged'}")
for model in ("flowing_layer", "zik"):
    o = joint[model].as_dict()
    print(f"  joint {model}: " + ", ".join(f"{SYMBOL[model][k]} = {p['value']:.3g} +- {'n/i' if p['stderr'] is None else format(p['stderr'], '.2g')}"
                                         for k, p in o["parameters"].items()) + f", chi2/dof {o['chi2'] / o['dof']:.3g}; "
          + ("converged" if joint[model].converged else "NOT converged"))
for (name, label), row in PRED.items():
    print(f"  predicted {name} ({label}): RMS {row['rms']:.3f} d, chi2/n {row['chi2'] / row['n']:.3g} (p = {row['p']:.3g}); "
          f"h at mid model {row['h_model']:.2f} d, DEM {row['h_dem']:.2f} d; mean h model/DEM {row['ratio']:.2f}")
for (name, label), row in LAYER_ROWS.items():
    print(f"  layer {name} ({label} fit): h at mid DEM {row['h_dem']:.2f} d, model {row['h_model']:.2f} d; mean h model/DEM {row['ratio']:.2f}; "
          f"u model/DEM {row['u_model'] / row['u_dem']:.2f}")
for name, row in LAYERFIT.items():
    print(f"  cross-section + layer {name}: chi = {row['chi']:.6g}, mu_w = {row['mu_w']:.6g}; chi2/dof {row['chi2_dof']:.3g}; "
          f"cross-section chi2/n {row['xs_chi2n']:.3g} (surface alone {row['xs_chi2n_sep']:.3g}), RMS {row['xs_rms']:.3f} d "
          f"(surface alone {row['xs_rms_sep']:.3f} d); layer h chi2/n {row['h_chi2n']:.4g}, RMS {row['h_rms']:.2f} d")
for r in sorted(comparison.rows, key=lambda r: r["rank"]):
    print(f"  comparison rank {r['rank']}: {r['azimuthal']}, chi2/dof {r['chi2_per_dof']:.3g}, p {r['gof_p_value']:.2g}, "
          f"dQAIC {r['delta_qaic']:.1f}, dBIC raw {r['delta_bic_raw']:.1f}")
print("n/i: not identifiable (at a bound)")
print(f"CPU time of this notebook: {time.process_time() - T_START:.0f} s")"""),
    md("""## Verdict, in plain words (DEM output, not measurements)

Cases used: fill 0.35 target at 10, 30, 45, 60 and 75 % of critical (L = 6.7 d) and at 30 % with
L = 15 d. The runs' measured fills differ (0.353 / 0.354 / 0.412 / 0.467 / 0.346 at
10 / 30 / 45 / 60 / 75 %, 0.350 at L = 15 d): the "speeds" also differ in fill. mu0 is fixed at 0 in every
`flowing_layer` fit (it ran to that bound whenever it was fitted; chi^2 rises by +0.02 to +3.6 when it
is moved to 0.01, so 0 stays the constrained optimum), and Zik's mu ran to its bound 0 in every fit
at 30-75 %, separate and joint, and was then fixed at 0 (at 10 % it is free: 0.38 +- 0.11). Every
reported fit converged.

* **At 10 % of critical both models fit and the layer's parameters are not identified.** Zik: RMS
  0.088 d, chi^2/dof 0.061, eta = 0.024 +- 0.011 and mu = 0.38 +- 0.11 (correlation -0.997);
  `flowing_layer`: the same RMS 0.088 d, with chi running to 1e5 and mu_w to 0.009 along a valley of
  constant chi mu_w^2.5 (not identifiable: the slow limit, where the surface is a local flux law and
  the data fix only one combination).

* **The cross-section: `flowing_layer` fits better than Zik in every case, to about a quarter of a
  grain only at 30 %.** RMS residual 0.316 / 0.573 / 0.691 / 0.769 d at 30 / 45 / 60 / 75 % and
  0.160 d at L = 15 d, against Zik's 0.530 / 0.896 / 2.177 / 1.163 / 0.327 d; chi^2/dof 0.624 / 1.50
  / 0.104 / 0.773 / 0.162 (45 %: p = 0.027, not rejected at 1 %), against Zik's 1.59 / 4.83 / 1.30 /
  4.80 / 0.58 (45 % and 75 %: p = 2e-20 and 1e-20, rejected). Residual pattern by thirds (toe / middle
  / shoulder): none at 30 % (+0.05 / -0.08 / +0.07 d) and at L = 15 d (+0.02 / +0.01 / -0.02 d), a
  small one in the middle at 45 % (+0.06 / +0.22 / +0.03 d), the toe at 60 % (+0.89 / -0.13 / +0.34 d:
  the DEM above the model; only the lower 60 % of that surface is measured), the middle at 75 %
  (+0.01 / +0.52 / +0.18 d).
* **What the data identify** (errors scaled by sqrt(chi^2/dof) where it exceeds 1, i.e. by 1.23 at
  45 %; elsewhere at the stated sigmas): chi = 2.68 +- 0.46 / 2.29 +- 0.26 / 2.52 +- 0.53 / 2.83 +- 0.27
  and mu_w = 0.585 +- 0.044 / 0.734 +- 0.049 / 1.03 +- 0.14 / 0.688 +- 0.052 at 30 / 45 / 60 / 75 %.
  chi agrees across the speeds within its errors (at most 1.5 sigma apart); mu_w does not (0.585 to
  1.03, 2.3 sigma between 30 and 45 %, 3 sigma between 30 and 60 %, no monotonic trend with speed).
  mu0 = 0 is not physical (the grains' friction is 0.4): the model's slope at the shell is mu0, and
  the fit uses it to make the DEM's flat foot at the toe.
* **One parameter set does not serve every speed.** The joint fit over 10-75 %, chi = 3.03 +- 0.19,
  mu_w = 0.593 +- 0.018 (errors scaled by 1.04; chi^2/dof 1.08, p = 0.23 on its own), raises chi^2
  from 108.8 (separate fits) to 184.3: an increase of 75.5 for 8 parameters, p = 4e-13 with the stated
  sigmas, F = 14.1, p = 2e-15 with the variance from the residuals: rejected, mostly by the 60 % case
  (RMS 1.11 d in the joint fit; its fill also differs). Zik does worse: one (eta, mu) = (0.0130 +- 0.0011,
  0.476 +- 0.025) raises chi^2 from 450.3 to 640.6 (increase 190.4 for 4 parameters, p = 4e-40) and the
  joint Zik fit is itself rejected (chi^2/dof 3.75, p = 2e-55).
* **The layer it predicts is 1.6-2.5 times the DEM's.** At the middle of the surface the DEM's layer
  (depth of zero velocity along the surface) is 4.92 +- 0.27 d at 10 % (the joint fit's model: 7.68 d,
  1.66x on average; the separate 10 % fit's is meaningless, its parameters unidentified), and 6.05 +- 0.25 / 7.20 +- 0.22 / 6.73 +- 0.22 / 6.81 +- 0.22 d
  at 30 / 45 / 60 / 75 % and 6.18 +- 0.26 d at L = 15 d; the fitted model's is 10.15 / 10.30 / 9.96 /
  12.61 / 14.07 d, on average over the stations 1.84 / 1.57 / 1.55 / 2.03 / 2.47 times the DEM's
  (chi^2_h / n of 210-870: rejected everywhere). Its depth-averaged velocity is 0.74 / 0.90 / 1.00 /
  1.09 / 0.63 times the DEM's particle-weighted mean over the layer. The surface fit does not
  validate the layer's mechanics.
* **The end-wall test (L = 15 d) fails.** Predicted, not fitted, from the 30 % fit at L = 6.7 d
  (only L, fill and solids fraction changed): RMS residual 1.456 d, chi^2 = 478 for 36 points
  (chi^2/n = 13.3, p = 1e-78), residuals -1.66 / +0.17 / +1.72 d by thirds; with L left at 6.7 d the
  prediction is better (RMS 1.124 d, chi^2/n = 6.99): the end-wall term at the short drum's mu_w
  over-corrects, flipping the residual pattern (+1.18 / +0.30 / -1.29 d at L = 6.7 d). The predicted
  layer at mid is 12.80 d against the DEM's 6.18 d (mean ratio 2.28). Fitted on its own the long drum
  is described very well (RMS 0.160 d), but with mu_w = 0.753 +- 0.084 against 0.585 +- 0.044 at
  L = 6.7 d (1.8 sigma apart) and chi = 4.79 +- 1.3 against 2.68 +- 0.46, and a layer of 14.07 d. The
  DEM's layer is the same at both lengths (6.05 and 6.18 d), while the model's h = L c^(2/7) / mu_w
  grows with L: in this DEM the layer thickness is not set by the end walls.

The finding, plainly: adding end-wall friction and the layer's momentum improves on Zik for the
shape of every one of these cascading cross-sections (residual RMS down by 1.5-3.2x at 30-75 %, none rejected at
1 %), but only with a zero basal friction, a different mu_w at each speed (one set over 10-75 %
rejected, p = 4e-13), a flowing layer about twice as thick as the DEM's, and an end-wall term that does not
predict the longer drum (chi^2/n = 13 predicted; mu_w 1.8 sigma higher when fitted). It is a better
curve-fitting family, not yet the physics of this drum.

* **Fitting the DEM's layer thickness with the surface breaks the surface fit at 30-75 %** (section 5:
  `[[experiment]] layer_profile`, h only, one fit per case). The layer then agrees with the DEM's to a
  third of a grain on average (mean h model - DEM +0.14 to +0.39 d, RMS 0.40-1.33 d; chi^2_h / n 1.5 /
  7.7 / 15.9 / 30.9 / 16.2 / 6.9 at 10 / 30 / 45 / 60 / 75 % and L = 15 d, against 210-870 when only
  the surface is fitted), but only with mu_w raised to 1.11 / 1.34 / 2.13 / 2.45 (from 0.59-1.03) and
  chi lowered to 0.76 / 0.99 / 1.29 / 0.95 at 30 / 45 / 60 / 75 % (errors scaled by sqrt(chi^2/dof) =
  2.4 / 3.0 / 3.3 / 3.1: mu_w +- 0.054 / 0.077 / 0.49 / 0.24, chi +- 0.05 / 0.06 / 0.28 / 0.08), and the
  cross-section no longer fits: its chi^2 / n is 4.2 / 5.2 / 1.2 / 6.5 (surface alone 0.59 / 1.42 / 0.10
  / 0.73), its RMS residual 0.85 / 1.14 / 1.06 / 1.75 d (alone 0.32 / 0.57 / 0.69 / 0.77 d), with the DEM
  above the model in the middle third by +0.9 to +2.1 d; the joint chi^2 / dof is 5.6 / 8.8 / 11.2 / 9.7
  (p = 3e-35 to 1e-76: rejected). At L = 15 d the same: chi^2 / dof 7.4, cross-section RMS 1.09 d
  against 0.16 d alone, mu_w = 1.93 +- 0.11. Only at 10 % do both parts fit together: chi = 0.88 +-
  0.04, mu_w = 0.93 +- 0.02 (errors scaled by 1.1), chi^2 / dof 1.25 (p = 0.11), cross-section chi^2 /
  n 1.06 (RMS 0.38 d), layer 1.52 (RMS 0.40 d). So no: where the layer matters (30-75 %), parameters
  that give the DEM's layer thickness do not describe its surface, and the model's closure h = L
  c^(2/7) / mu_w is what fails.
* **The model comparison prefers `flowing_layer` and rejects every other model** (section 6: `[fit]
  models`, the cross-sections of the 30 / 45 / 60 / 75 % cases with one parameter set per model, n =
  138 points). `flowing_layer` (chi = 2.85 +- 0.19, mu_w = 0.624 +- 0.022, mu0 held at 0.001): chi^2 /
  dof 1.22, p = 0.040, not rejected at 1 %; preferred by QAIC, QBIC and the raw AIC and BIC (QAIC
  weight 1.000). Rejected by their goodness of fit (p < 0.01): Zik (chi^2 / dof 4.23, dQAIC 335; its mu
  ran to the bound 0, not converged), `taberlet` (4.71, dQAIC 389: without the layer's inertia the
  surface is not described), chord (6.87, dQAIC 632) and Rajchenbach (68, dQAIC 7429: its fit ended
  far above its own chord limit, chi^2 9250 against 942, i.e. at a poor minimum, not a result for
  that law). Nested tests: chord within Zik F = 86.4, p = 2e-16 (Zik's eta is needed); chord within
  Rajchenbach F = 0, p = 1 (the poor minimum above).

Left open: a closure for the layer thickness that does not scale with L / mu_w (the DEM's h is
the same at both lengths) and a basal friction that does not run to 0; with them, the joint
surface + layer fit is the test this notebook's section 5 now runs."""),
]

nb = nbf.v4.new_notebook()
nb["cells"] = cells
nb["metadata"]["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
here = Path(__file__).resolve().parent
NotebookClient(nb, timeout=3000, kernel_name="python3", resources={"metadata": {"path": str(here)}}).execute()
nbf.write(nb, here / "flowing_layer.ipynb")
print("wrote", here / "flowing_layer.ipynb")
