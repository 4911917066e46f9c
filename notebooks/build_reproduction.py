"""Builds notebooks/reproduction.ipynb (the paper reproduction) and executes it in place.

Run: python notebooks/build_reproduction.py
"""
import nbformat as nbf
from nbclient import NotebookClient
from pathlib import Path

md, code = nbf.v4.new_markdown_cell, nbf.v4.new_code_cell
cells = [
md("""# Reproducing "The geometric axial surface profiles of granular flows in rotating drums"

Everything below is computed by `jaxdrum` (float64, default solver settings). Each study puts the
paper's statement beside our number. Conventions (see `docs/method.md`):

* Eq. [4] uses the **bulk density** rho_b = phi rho = 1450 kg/m^3, consistently with P0 = rho phi g h0 cos(theta0).
* Eq. [2] uses **A = 2 pi R L**; the printed A = 2 omega R L is a typo (shown below: it reverses the speed trend).
* The Froude number is Fr = omega^2 R / g (printed omega^2 g / R, a typo).
* Table I's density unit "g/m^3" is a typo for kg/m^3."""),
code("""import numpy as np, jax, jax.numpy as jnp, matplotlib.pyplot as plt
import jaxdrum
from jaxdrum import Inputs
jaxdrum.enable_compilation_cache()
sim = jaxdrum.compiled_simulator(batched=True)           # one compiled, vmapped entry point
def run(**fields):
    n = max(np.size(v) for v in fields.values()) if fields else 1
    base = Inputs()
    x = Inputs(**{f: np.broadcast_to(np.asarray(fields.get(f, getattr(base, f)), float), (n,)) for f in jaxdrum.INPUT_FIELDS})
    return jax.device_get(sim(x))
omega_c = float(jaxdrum.critical_speed(0.238))
print(f"critical speed sqrt(g/R) = {omega_c:.4f} rad/s")"""),
md("## Table I: Lambda, y_mid and y_end"),
code("""t1 = run()
lam = float(t1['Lambda'][0])
ym, ye = t1['azimuthal']['y_mid'][0] * 100, t1['azimuthal']['y_end'][0] * 100
# the same with the particle density (2500 kg/m^3) in the denominator of Eq. [4]:
# Lambda_particle = Lambda_bulk * (rho_b / rho_p)^2
lam_p = lam * 0.58**2
tp = jax.device_get(jax.jit(jaxdrum.solve_surface)(lam_p, 0.4, 0.4))
print(f"{'quantity':10s} {'paper':>10s} {'bulk density (ours)':>20s} {'particle density':>18s}")
print(f"{'Lambda':10s} {'-':>10s} {lam:20.4f} {lam_p:18.4f}")
print(f"{'y_mid':10s} {'-1.92 cm':>10s} {ym:17.3f} cm {tp.y_mid*23.8:15.3f} cm")
print(f"{'y_end':10s} {'16.34 cm':>10s} {ye:17.2f} cm {tp.y_end*23.8:15.2f} cm")
print(f"fill achieved: {t1['azimuthal']['fill'][0]:.15f}, status {jaxdrum.STATUS_NAMES[int(t1['status'][0])]}")"""),
md("""Our y_mid = -1.908 cm is within 0.6 % of the paper's -1.92 cm and y_end = 16.72 cm within 2.3 % of
its 16.34 cm. With the particle density the numbers move far away (-1.40 and 19.26 cm), which is
why the bulk density is used. The remaining 2 % in y_end is within what the paper's own numerics
explain (it does not state its solver, tolerance or how the fill was enforced); we do not tune to it.
An independent SciPy solve (tests/reference.py) agrees with ours to better than 1e-8 R."""),
md("## Figures 2 and 3: the azimuthal surface and the axial profile for Table I"),
code("""fig, axes = plt.subplots(1, 2, figsize=(12, 4.8))
x1 = jax.tree_util.tree_map(lambda a: a, Inputs().as_arrays())
jaxdrum.plot_azimuthal(x1, ax=axes[0])
jaxdrum.plot_axial(x1, t1['azimuthal']['y_mid'][0], t1['azimuthal']['y_end'][0], ax=axes[1])
fig.tight_layout()"""),
md("""## Figure 4: drum speed (1 %, 40 %, 85 % of critical)
Paper: at 1 % the azimuthal surface is flat and V_disp < 1 cm; at 40 % slightly S-shaped with V_disp < 1.5 cm;
at 85 % the most S-shaped, V_disp = 1.5 cm. Beside it: what the printed A = 2 omega R L would give."""),
code("""fr = np.array([0.01, 0.4, 0.85])
r = run(speed=fr * omega_c)
R, L = 0.238, 0.476
vd = r['axial']['V_disp'] * 100
vd_typo = (r['azimuthal']['y_end'] - r['azimuthal']['y_mid']) * (L / 2)**2 / (2 * fr * omega_c * R * L) * 100
paper = ['< 1 cm', '< 1.5 cm', '= 1.5 cm']
print(f"{'speed':>6s} {'Fr':>7s} {'regime':>12s} {'Lambda':>8s} {'y_mid cm':>9s} {'y_end cm':>9s} {'V_disp cm':>10s} {'paper':>9s} {'A=2wRL typo':>12s}")
for i in range(3):
    print(f"{fr[i]*100:5.0f}% {r['froude'][i]:7.4f} {jaxdrum.regime(r['froude'][i]):>12s} {r['Lambda'][i]:8.4f} {r['azimuthal']['y_mid'][i]*100:9.3f} "
          f"{r['azimuthal']['y_end'][i]*100:9.3f} {vd[i]:10.3f} {paper[i]:>9s} {vd_typo[i]:12.2f}")
fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
for ax, f in zip(axes, fr):
    jaxdrum.plot_azimuthal(Inputs(speed=f * omega_c).as_arrays(), ax=ax)
    ax.set_title(f"{f*100:.0f} % of critical")
fig.tight_layout()"""),
md("""Our numbers: V_disp = 0.76 cm at 1 % (< 1 cm as the paper says), 1.40 cm at 40 % (< 1.5 cm) and 1.54 cm at
85 % (the paper's 1.5 cm). The surface goes from flat (Lambda = 11.6, slope mu) to S-shaped (Lambda = 0.136). With the
printed A = 2 omega R L instead, V_disp would *fall* with speed, from 37 cm at 1 % to 0.9 cm at 85 %, contradicting the paper's own
Figure 4 text: the typo matters, and A = 2 pi R L is the only reading consistent with it."""),
md("""## Figure 5: drum length L = R, 2R, 4R
Paper: the azimuthal surface does not vary with L; V_disp doubles each time L doubles."""),
code("""r = run(length=np.array([1, 2, 4]) * 0.238)
for i, m in enumerate([1, 2, 4]):
    print(f"L = {m}R: y_mid = {r['azimuthal']['y_mid'][i]*100:.4f} cm, y_end = {r['azimuthal']['y_end'][i]*100:.4f} cm, V_disp = {r['axial']['V_disp'][i]*100:.4f} cm")
print("ratios V_disp(2R)/V_disp(R), V_disp(4R)/V_disp(2R):", r['axial']['V_disp'][1] / r['axial']['V_disp'][0], r['axial']['V_disp'][2] / r['axial']['V_disp'][1])"""),
md("""In the model the azimuthal surface is independent of L exactly (Eq. [3] has no L), and V_disp = (y_end - y_mid) L / (8 pi R)
is exactly proportional to L: the paper's "doubling" is this proportionality."""),
md("""## Figure 6: fill fraction 0.1, 0.2, 0.4, 0.8
Paper: increasing the fill shifts the axial surface upward without much influence on V_disp."""),
code("""fills = np.array([0.1, 0.2, 0.4, 0.8])
r = run(fill=fills)
for i, a in enumerate(fills):
    print(f"fill {a:.1f}: y_center = {r['axial']['y_center'][i]*100:7.3f} cm, y_end = {r['azimuthal']['y_end'][i]*100:7.3f} cm, V_disp = {r['axial']['V_disp'][i]*100:.4f} cm")
fig, ax = plt.subplots(figsize=(6, 4))
z = np.linspace(0, L, 101)
for i, a in enumerate(fills):
    ax.plot(z * 100, np.asarray(jaxdrum.axial_profile(z, r['azimuthal']['y_mid'][i], r['azimuthal']['y_end'][i], R, L)) * 100, label=f"fill {a}")
ax.set_xlabel("axial position z (cm)"); ax.set_ylabel("surface height above drum bottom y (cm)"); ax.legend(); ax.set_title("Eq. [2] for four fills")"""),
md("""The axial surface moves up by 16 cm between fill 0.1 and 0.8 (y_center 14.1 -> 30.2 cm) while V_disp stays between
0.93 and 1.48 cm (largest near half fill, smaller toward the extremes). The paper's "shift upward without much influence on
V_disp" holds for fills 0.2-0.8 (V_disp within 0.26 cm); at fill 0.1 the shallow bed gives a visibly smaller V_disp.

## The Froude-number typo
Fr = omega^2 R / g = (omega / omega_c)^2: 1 %, 40 %, 85 % of critical are Fr = 1e-4, 0.16, 0.72. The printed
omega^2 g / R is not dimensionless (units 1/s^4)."""),
]
nb = nbf.v4.new_notebook(cells=cells, metadata={"kernelspec": {"name": "python3", "display_name": "Python 3", "language": "python"}})
path = Path(__file__).with_name("reproduction.ipynb")
NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}).execute()
nbf.write(nb, path)
print("wrote", path)
