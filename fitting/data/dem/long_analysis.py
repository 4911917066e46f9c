"""The long-drum DEM campaign (long.toml, cases under long/) against Eq. [2], the Chou & Lee fit and
the end-wall law, and the semi-empirical closure fitted across it (issue 20 items 4 and 5).

DEM output (LAMMPS simulations made by ``jaxdrum dem``), not measurements. Used by
notebooks/build_axial_validation.py (the notebook shows and prints what these functions return) and,
with ``--write``, writes the closure's coefficients into jaxdrum/_axial/closure.json:

    python fitting/data/dem/long_analysis.py            # print the per-case table and the closure
    python fitting/data/dem/long_analysis.py --write    # also write jaxdrum/_axial/closure.json

Statistics (every fit): weighted least squares with the extraction's total sigmas; parameter errors
from the covariance, multiplied by sqrt(chi^2/dof) where that exceeds 1 (the scatter says the sigmas
are too small); a model is "rejected" where chi^2/dof has p < 0.01.

Per case:
- Eq. [2]'s prediction from the cross-section of the central half of the length (surface.json:
  y_mid, y_end above the axis, m): V_eq2 = (y_end - y_mid) L / (8 pi R), alpha_eq2 = 2 (y_end - y_mid)
  / (2 pi R L) (curvature, 1/m), sigma from the two features' sigmas (independent).
- The DEM's axial profile (axial_profile.csv: height above the drum bottom at the inflection abscissa
  x_mid, per slab along z): the Chou & Lee (2009) Eq. [1] fit y = y_c + alpha_z / 2 (z - L/2)^2 gives
  the DEM's curvature alpha_z and V_disp = alpha_z L^2 / 8 (the parabola's end-to-middle rise).
- The end-wall law (jaxdrum's ``EndWall`` axial model's theta(z)) fitted to the local dynamic angle
  per slab (axial_features.csv): theta(z) = theta_m + (theta_w - theta_m) cosh((z - L/2)/xi) /
  cosh(L/(2 xi)), three parameters (theta_m, theta_w, xi), against a constant angle (one parameter);
  the same cosh shape fitted to the axial height profile, y(z) = y_c + b (cosh((z - L/2)/xi) - 1)
  (three parameters) against Chou & Lee's parabola (two).
"""

from __future__ import annotations

import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np
from scipy import optimize, stats

HERE = Path(__file__).resolve().parent
CAMPAIGN = HERE / "long.toml"
LONG = HERE / "long"
G = 9.81

#: the closure's outputs (mid-length cross-section, in units of R; angle in degrees) and inputs
OUTPUTS = ("v_disp", "x_end", "y_end", "x_start", "y_start", "angle")
INPUTS = ("speed_fraction", "fill", "length_ratio", "diameter_ratio", "end_wall_friction")


def planned_cases() -> list[tuple[str, dict]]:
    """(name, swept values) of every case of long.toml, in its order (case000, ...)."""
    raw = tomllib.loads(CAMPAIGN.read_text())
    sweep = {k: v for k, v in raw["sweep"].items() if k != "mode"}
    n = len(next(iter(sweep.values())))
    return [(f"case{i:03d}", {k: v[i] for k, v in sweep.items()}) for i in range(n)]


def finished_cases(root: Path = LONG) -> list[str]:
    """The planned cases whose directory (under ``root``) holds a provenance.json and the extracted surfaces."""
    return [
        n
        for n, _ in planned_cases()
        if (root / n / "provenance.json").is_file() and (root / n / "surface.json").is_file()
    ]


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a jaxdrum CSV (comment lines '#', one header line)."""
    lines = [ln for ln in path.read_text().splitlines() if ln and not ln.startswith("#")]
    header = lines[0].split(",")
    data = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]], dtype=np.float64).reshape(-1, len(header))
    return {h: data[:, i] for i, h in enumerate(header)}


def load_case(name: str, root: Path = LONG) -> dict:
    """Everything the analysis reads of one finished case under ``root`` (SI units)."""
    d = root / name
    prov = json.loads((d / "provenance.json").read_text())
    surf = json.loads((d / "surface.json").read_text())
    scene = tomllib.loads((d / "scene.toml").read_text())
    R, L = prov["drum"]["radius_m"], prov["drum"]["length_m"]
    dp = prov["particles_spec"]["diameter_m"]
    omega = prov["operation"]["omega_rad_s"]
    feat = {}
    for group in ("inflection", "shoulder", "toe"):
        for k, v in surf[group].items():
            feat[k] = (v["value"], v["sigma"])
    feat["angle"] = (surf["repose_angle"]["value"], surf["repose_angle"]["sigma"])
    feat["fill"] = (surf["fill"]["value"], surf["fill"]["sigma"])
    return {
        "name": name,
        "prov": prov,
        "surf": surf,
        "scene": scene,
        "R": R,
        "L": L,
        "d": dp,
        "omega": omega,
        "froude": omega**2 * R / G,
        "speed_fraction": omega / math.sqrt(G / R),
        "end_wall_friction": prov["dem"]["end_wall_friction"],
        "features": feat,
        "axial": read_csv(d / "axial_profile.csv"),
        "slabs": read_csv(d / "axial_features.csv") if (d / "axial_features.csv").is_file() else None,
        "slip": prov.get("shell_slip", {}),
    }


def inputs_of(c: dict) -> dict[str, float]:
    """The closure's inputs of a case: omega / omega_c = sqrt(Fr), the measured fill, L/R, d/R, mu_w."""
    return {
        "speed_fraction": c["speed_fraction"],
        "fill": c["features"]["fill"][0],
        "length_ratio": c["L"] / c["R"],
        "diameter_ratio": c["d"] / c["R"],
        "end_wall_friction": c["end_wall_friction"],
    }


def scale_of(chi2: float, dof: int) -> float:
    """sqrt(chi^2 / dof) where it exceeds 1, else 1."""
    return max(1.0, math.sqrt(chi2 / dof)) if dof > 0 else 1.0


def p_value(chi2: float, dof: int) -> float:
    return float(stats.chi2.sf(chi2, dof)) if dof > 0 else float("nan")


def linear_fit(A: np.ndarray, y: np.ndarray, s: np.ndarray) -> dict:
    """Weighted linear least squares y ~ A c (sigmas s): c, its covariance (scaled where chi^2/dof > 1),
    chi^2, dof, p, scale, residuals (y - A c)."""
    W = 1.0 / s
    Aw, yw = A * W[:, None], y * W
    c, *_ = np.linalg.lstsq(Aw, yw, rcond=None)
    cov = np.linalg.pinv(Aw.T @ Aw)
    r = y - A @ c
    chi2 = float(np.sum((r * W) ** 2))
    dof = len(y) - A.shape[1]
    k = scale_of(chi2, dof)
    return {"c": c, "cov": cov * k * k, "chi2": chi2, "dof": dof, "p": p_value(chi2, dof), "scale": k, "resid": r}


def eq2_prediction(c: dict) -> dict:
    """Eq. [2] from the mid-length cross-section: V (m) and the curvature alpha (1/m), with sigmas."""
    (ym, sm), (ye, se) = c["features"]["y_mid"], c["features"]["y_end"]
    R, L = c["R"], c["L"]
    dy, sdy = ye - ym, math.hypot(sm, se)
    return {
        "V": dy * L / (8 * math.pi * R),
        "sV": sdy * L / (8 * math.pi * R),
        "alpha": dy / (math.pi * R * L),
        "salpha": sdy / (math.pi * R * L),
    }


def chou_lee_fit(c: dict) -> dict:
    """Eq. [1] fitted to the DEM's axial profile: y_c (m), alpha_z (1/m), V = alpha_z L^2 / 8 (m)."""
    a = c["axial"]
    z, y, s = a["z"], a["y"], a["sigma"]
    L = c["L"]
    A = np.stack([np.ones_like(z), 0.5 * (z - L / 2) ** 2], axis=1)
    f = linear_fit(A, y, s)
    alpha, salpha = f["c"][1], math.sqrt(f["cov"][1, 1])
    return {
        **f,
        "y_c": f["c"][0],
        "alpha": alpha,
        "salpha": salpha,
        "V": alpha * L**2 / 8,
        "sV": salpha * L**2 / 8,
        "z": z,
        "y": y,
        "s": s,
    }


def _cosh_w(z, L, xi):
    """cosh((z - L/2)/xi) / cosh(L/(2 xi)), without overflow."""
    a, b = np.abs(z - L / 2) / xi, L / (2 * xi)
    return np.exp(a - b) * (1 + np.exp(-2 * a)) / (1 + np.exp(-2 * b))


def end_wall_angle_fit(c: dict, xi_bounds: tuple[float, float] | None = None) -> dict | None:
    """The end-wall law theta(z) = theta_m + (theta_w - theta_m) w(z; xi) fitted to the local angle per
    slab (degrees), against a constant angle; None without per-slab features."""
    sl = c["slabs"]
    if sl is None or len(sl["z"]) < 4:
        return None
    z, th, s = sl["z"], sl["angle"], np.maximum(sl["sigma_angle"], 1e-3)
    L, d = c["L"], c["d"]
    lo, hi = xi_bounds or (0.25 * d, 2.0 * L)
    const = linear_fit(np.ones((len(z), 1)), th, s)

    def model(p):
        return p[0] + (p[1] - p[0]) * _cosh_w(z, L, p[2])

    best = None
    for xi0 in (1.0 * d, 3.0 * d, 8.0 * d, 0.3 * L):
        xi0 = min(max(xi0, lo * 1.01), hi * 0.99)
        p0 = [float(np.median(th)), float(th.max()), xi0]
        try:
            r = optimize.least_squares(lambda p: (model(p) - th) / s, p0, bounds=([0, 0, lo], [90, 90, hi]))
        except ValueError:
            continue
        if best is None or r.cost < best.cost:
            best = r
    J = best.jac
    chi2 = float(2 * best.cost)
    dof = len(z) - 3
    k = scale_of(chi2, dof)
    cov = np.linalg.pinv(J.T @ J) * k * k
    err = np.sqrt(np.diag(cov))
    at_bound = bool(best.x[2] <= lo * 1.001 or best.x[2] >= hi * 0.999)
    theta_m_at_bound = bool(best.x[0] <= 1e-6)
    dchi = const["chi2"] - chi2
    p_f = float(stats.chi2.sf(max(dchi, 0.0), 2)) if dof > 0 else float("nan")
    return {
        "theta_m": best.x[0],
        "theta_w": best.x[1],
        "xi": best.x[2],
        "s_theta_m": err[0],
        "s_theta_w": err[1],
        "s_xi": err[2],
        "xi_at_bound": at_bound,
        "theta_m_at_bound": theta_m_at_bound,
        "chi2": chi2,
        "dof": dof,
        "p": p_value(chi2, dof),
        "scale": k,
        "const_chi2": const["chi2"],
        "const_dof": const["dof"],
        "const_p": const["p"],
        "const_theta": const["c"][0],
        "p_improvement": p_f,
        "resid": th - model(best.x),
        "z": z,
        "theta": th,
        "s": s,
        "model": model(best.x),
    }


def cosh_height_fit(c: dict) -> dict:
    """y(z) = y_c + b (cosh((z - L/2)/xi) - 1) fitted to the axial height profile (m): the end-wall
    shape against Chou & Lee's parabola; xi bounded to [d/4, 2 L] (large xi: the parabola)."""
    a = c["axial"]
    z, y, s = a["z"], a["y"], a["sigma"]
    L, d = c["L"], c["d"]
    best = None
    for xi0 in (1.5 * d, 5 * d, 0.2 * L, L):

        def res(p):
            xi = p[2]
            u = np.abs(z - L / 2) / xi
            return (p[0] + p[1] * (np.cosh(np.minimum(u, 50)) - 1) - y) / s

        try:
            r = optimize.least_squares(res, [float(y.min()), 1e-4, xi0], bounds=([-1, -1, 0.25 * d], [1, 1, 2 * L]))
        except ValueError:
            continue
        if best is None or r.cost < best.cost:
            best = r
    chi2 = float(2 * best.cost)
    dof = len(z) - 3
    k = scale_of(chi2, dof)
    cov = np.linalg.pinv(best.jac.T @ best.jac) * k * k
    xi = best.x[2]
    V = best.x[1] * (math.cosh(min(L / (2 * xi), 50)) - 1)
    return {
        "xi": xi,
        "s_xi": math.sqrt(cov[2, 2]),
        "chi2": chi2,
        "dof": dof,
        "p": p_value(chi2, dof),
        "V": V,
        "scale": k,
    }


def free_length(theta_m: float, theta_w: float, xi: float, tol_deg: float = 0.5) -> float:
    """The drum length (m) whose midpoint angle exceeds theta_m by less than tol_deg under the end-wall
    law: (theta_w - theta_m) / cosh(L / (2 xi)) <= tol (0 where the excess is below tol at the wall)."""
    ex = abs(theta_w - theta_m)
    return 0.0 if ex <= tol_deg else 2 * xi * math.acosh(ex / tol_deg)


def case_table(names: list[str] | None = None, root: Path = LONG) -> list[dict]:
    """The per-case results (SI units; angles in degrees) of the cases under ``root``."""
    out = []
    for n in finished_cases(root) if names is None else names:
        c = load_case(n, root)
        out.append(
            {
                "case": c,
                "eq2": eq2_prediction(c),
                "chou_lee": chou_lee_fit(c),
                "wall": end_wall_angle_fit(c),
                "cosh": cosh_height_fit(c),
            }
        )
    return out


# ---------------------------------------------------------------------------- the closure
#: the inputs' transforms (the closure is linear in them about the base case, long.toml's case000)
def features(x: dict) -> np.ndarray:
    """The closure's regressors: 1, omega/omega_c, fill, R/L, d/R, mu_w (the end-wall terms decay with
    the drum length, hence R/L, which vanishes for an infinitely long drum)."""
    return np.array(
        [1.0, x["speed_fraction"], x["fill"], 1.0 / x["length_ratio"], x["diameter_ratio"], x["end_wall_friction"]]
    )


TERMS = ("1", "omega/omega_c", "fill", "R/L", "d/R", "mu_w")


def targets(r: dict) -> dict[str, tuple[float, float]]:
    """The closure's outputs of one case (value, sigma): V_disp / R (the DEM's Chou-Lee V), the mid-length
    shoulder and toe positions / R, the mid-length dynamic angle (degrees)."""
    c, R = r["case"], r["case"]["R"]
    f = c["features"]
    return {
        "v_disp": (r["chou_lee"]["V"] / R, r["chou_lee"]["sV"] / R),
        "x_end": (f["x_end"][0] / R, f["x_end"][1] / R),
        "y_end": (f["y_end"][0] / R, f["y_end"][1] / R),
        "x_start": (f["x_start"][0] / R, f["x_start"][1] / R),
        "y_start": (f["y_start"][0] / R, f["y_start"][1] / R),
        "angle": f["angle"],
    }


def _identified(X: np.ndarray) -> np.ndarray:
    """Which regressors the design varies among the rows of X (the constant always)."""
    keep = np.ptp(X, axis=0) > 1e-9
    keep[0] = True
    return keep


def design_inputs(name: str) -> dict[str, float]:
    """The closure's inputs of a case as long.toml designs it (target fill, nominal speed): which
    factors a set of cases varies is read from these, the regression uses the measured ones."""
    raw = tomllib.loads(CAMPAIGN.read_text())
    sw = dict(planned_cases())[name]
    R = sw.get("drum.radius", raw["drum"]["radius"])
    L = sw.get("drum.length", raw["drum"]["length"])
    d = raw["material"]["particle_diameter"]
    return {
        "speed_fraction": sw.get("operation.critical_speed_fraction", raw["operation"].get("critical_speed_fraction")),
        "fill": sw.get("operation.fill", raw["operation"]["fill"]),
        "length_ratio": L / R,
        "diameter_ratio": d / R,
        "end_wall_friction": sw.get("dem.end_wall_friction", raw["dem"]["end_wall_friction"]),
    }


def fit_closure(rows: list[dict]) -> dict:
    """The closure fitted across the cases: per output, the coefficients of ``TERMS`` (those the
    design does not vary among the cases are fixed at 0), their errors (scaled by sqrt(chi^2/dof)
    where > 1), chi^2, dof, p, the cases supporting each coefficient (those off the base in that
    input) and the leave-one-case-out prediction errors (a coefficient that only the left-out case
    identifies is fixed at 0 in its refit)."""
    X = np.array([features(inputs_of(r["case"])) for r in rows])
    names = [r["case"]["name"] for r in rows]
    D = np.array([features(design_inputs(n)) for n in names])
    base = features(design_inputs("case000"))
    support = {t: [names[i] for i in range(len(rows)) if abs(D[i, j] - base[j]) > 1e-9] for j, t in enumerate(TERMS)}
    support["1"] = names
    keep = _identified(D)
    out = {"terms": list(TERMS), "cases": names, "support": support, "outputs": {}}
    ranges = {
        k: [min(inputs_of(r["case"])[k] for r in rows), max(inputs_of(r["case"])[k] for r in rows)] for k in INPUTS
    }
    out["range"] = ranges
    for q in OUTPUTS:
        y = np.array([targets(r)[q][0] for r in rows])
        s = np.array([targets(r)[q][1] for r in rows])
        s = np.maximum(s, 1e-6 * max(1.0, float(np.max(np.abs(y)))))
        f = linear_fit(X[:, keep], y, s)
        coef = np.zeros(len(TERMS))
        err = np.zeros(len(TERMS))
        coef[keep] = f["c"]
        err[keep] = np.sqrt(np.diag(f["cov"]))
        loo = []
        for i in range(len(rows)):
            m = np.arange(len(rows)) != i
            k2 = _identified(D[m]) & keep
            if m.sum() <= k2.sum():  # not enough cases left: fewest terms
                k2 = np.zeros_like(keep)
                k2[0] = True
            g = linear_fit(X[m][:, k2], y[m], s[m])
            loo.append(float(y[i] - X[i, k2] @ g["c"]))
        loo = np.array(loo)
        out["outputs"][q] = {
            "coef": coef.tolist(),
            "err": err.tolist(),
            "chi2": f["chi2"],
            "dof": f["dof"],
            "p": f["p"],
            "scale": f["scale"],
            "resid": f["resid"].tolist(),
            "sigma": s.tolist(),
            "loo": loo.tolist(),
            "loo_rms": float(np.sqrt(np.mean(loo**2))),
            "values": y.tolist(),
        }
    return out


def closure_json(cl: dict) -> dict:
    """What jaxdrum/_axial/closure.json holds: coefficients, errors, LOO RMS errors, the validity range."""
    return {
        "label": "semi-empirical closure fitted to DEM output (fitting/data/dem/long, LAMMPS simulations), not measurements",
        "generator": "fitting/data/dem/long_analysis.py --write",
        "terms": cl["terms"],
        "inputs": list(INPUTS),
        "cases": cl["cases"],
        "support": {t: len(v) for t, v in cl["support"].items()},
        "range": cl["range"],
        "outputs": {
            q: {k: cl["outputs"][q][k] for k in ("coef", "err", "chi2", "dof", "p", "loo_rms")} for q in OUTPUTS
        },
        "units": {"v_disp": "R", "x_end": "R", "y_end": "R", "x_start": "R", "y_start": "R", "angle": "degrees"},
    }


def main(argv: list[str]) -> int:
    rows = case_table()
    print(f"finished cases: {', '.join(r['case']['name'] for r in rows)}")
    for r in rows:
        c, e, cl, w = r["case"], r["eq2"], r["chou_lee"], r["wall"]
        xi = f"{w['xi'] / c['d']:.2f} +- {w['s_xi'] / c['d']:.2f} d" if w else "-"
        print(
            f"{c['name']}: V_DEM = {cl['V'] * 1e3:.3f} +- {cl['sV'] * 1e3:.3f} mm, V_eq2 = {e['V'] * 1e3:.3f} +- {e['sV'] * 1e3:.3f} mm, "
            f"chi2/dof(parabola) = {cl['chi2']:.1f}/{cl['dof']}, xi = {xi}, slip = {c['slip'].get('slip_ratio', float('nan')):.3f}"
        )
    if len(rows) >= 2:
        cl = fit_closure(rows)
        for q in OUTPUTS:
            o = cl["outputs"][q]
            print(
                q,
                " ".join(f"{t}={v:.4g}+-{s:.2g}" for t, v, s in zip(TERMS, o["coef"], o["err"])),
                f"LOO RMS {o['loo_rms']:.4g}",
            )
        if "--write" in argv:
            path = HERE.parents[2] / "jaxdrum" / "_axial" / "closure.json"
            path.write_text(json.dumps(closure_json(cl), indent=2) + "\n")
            print("wrote", path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
