"""Independent SciPy reference solver for the rotating-drum free surface.

This module is the *independent reference* used by the tests.  It was written
without looking at (and does not import) the ``jaxdrum`` package; it uses only
numpy / scipy and has no side effects at import time.

Physics (Zik et al. 1994)
-------------------------
Dimensionless coordinates in units of the drum radius R (R = 1), origin on the
drum axis, x horizontal, Y up, the bed rising to the right.  The free surface
Y(x) obeys

    Lambda * (Y' - mu) * (1 + Y'^2) = 1 - x^2 - Y^2,        (Zik eq. [3])

with Lambda > 0 and 0 <= mu < sqrt(3).  The bed is the part of the unit disk
below / right of the curve and the fill fraction is alpha = bed area / pi.

Formulation used here
---------------------
* Write the slope as t = tan(theta).  The cubic (t - mu)(1 + t^2) = c with
  c = (1 - r^2)/Lambda has exactly one real root for every real c because
  mu^2 < 3 (its derivative 3t^2 - 2 mu t + 1 > 0).  It is solved in closed form
  (cancellation-free Cardano) plus one Newton polish.  The tangent angle
  theta(r) is therefore a smooth function of the distance r to the axis only.
* The surface is an integral curve of the unit direction field
  (cos theta(r), sin theta(r)), integrated in arc length s:
      dx/ds = cos theta,  dY/ds = sin theta,
      dA/ds = ((x - x_m) sin theta - (Y - y_m) cos theta) / 2   (Green).
  Arc length makes nearly vertical surfaces (small Lambda) harmless.
* d(r^2/2)/ds = x cos + Y sin vanishes at most once (its derivative is 1 there),
  so r has a single minimum on the curve: the inflection point, i.e. the point
  closest to the axis.  The family of curves is parametrised by the signed
  distance d in (-1, 1) of that point from the axis:
      P_mid = d * (-sin theta_m, cos theta_m),  theta_m = theta(|d|),
  (d > 0: surface up/left of the axis, fill > 1/2).  From P_mid the curve is
  integrated forward (to the shoulder) and backward (to the toe) until r = 1
  (terminal events).  Integrating outward from the inflection point is the
  numerically stable direction.
* Bed area by Green's theorem about the inflection point (x_m, y_m):
  area = arc/2 - (x_m (Y_e - Y_s) - y_m (x_e - x_s))/2 - A_toe->shoulder, with
  arc the angle from the toe counter-clockwise to the shoulder and
  A' = ((x - x_m) sin theta - (Y - y_m) cos theta)/2 carried as an extra ODE
  state; fill = area / pi.
* The fill fraction is a monotone function of d (integral curves do not
  cross).  The shooting variable is p = "fill of the straight chord at distance
  d" (exact in both limits Lambda -> 0 and Lambda -> infinity, so fill(p) ~ p),
  and brentq solves fill(p) = alpha (for rtol < COARSE_RTOL a cheap solve at
  COARSE_RTOL comes first and is polished by 2-3 secant steps at full rtol).
* Integration, per branch (atol = rtol unless given):
  - interior, r^2 < max(1 - C_SWITCH * Lambda, 1/4): Cartesian (x, Y, A), DOP853;
  - near the shell: polar state (phi, w, A) with w = (1 - r^2)/min(Lambda, 1),
    terminal event w = 0 (the shell), DOP853.  The exit point is then a
    well-conditioned zero of a state variable even where the surface meets the
    shell at a grazing angle.
  - For small Lambda (< STIFF_LAMBDA) the surface may hug the shell inside the
    O(Lambda) boundary layer (when its nearly vertical middle part meets the
    shell outside the arc where an exit with slope mu is possible, e.g. mu = 0
    and alpha < 1/2 at the toe).  That slow manifold is attracting with rate
    ~2/Lambda, i.e. stiff: once the explicit solver has spent HUG_BUDGET*Lambda
    of arc length in the layer it hands over to the implicit STIFF_METHOD (BDF
    with analytic Jacobian; "Radau" and "LSODA" are also supported and agree to
    ~1e-14 on the test set).

Units: everything returned by ``reference_surface`` is dimensionless (R = 1);
``reference_features`` returns metres.
"""

import math

import numpy as np
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

__all__ = [
    "slope_root",
    "reference_surface",
    "reference_features",
    "STIFF_LAMBDA",
    "zik_flux",
    "zik_slope",
    "rajchenbach_flux",
    "rajchenbach_slope",
    "rajchenbach_valid",
    "reference_lambda_rajchenbach",
    "reference_flux_surface",
    "reference_rajchenbach_surface",
    "reference_rajchenbach_exponent_derivative",
    "reference_flux_fill_at",
    "rajchenbach_angle",
    "reference_chord",
    "chord_distance",
    "chord_fill",
    "reference_centreline_height",
    "end_wall_angle",
    "reference_end_wall",
    "layer_groups",
    "layer_slope",
    "reference_layer_shoot",
    "reference_layer_surface",
]

#: below this Lambda shell hugging is integrated with the implicit STIFF_METHOD
STIFF_LAMBDA = 3e-3

#: the polar (near-shell) formulation is used where c = (1 - r^2)/Lambda < C_SWITCH
C_SWITCH = 10.0

#: arc length (in units of Lambda) the explicit solver may spend in the layer
HUG_BUDGET = 100.0

#: tolerance of the coarse pre-solve (used when rtol is tighter than this)
COARSE_RTOL = 1e-8

#: implicit solver used where the surface hugs the shell
STIFF_METHOD = "BDF"

_TWO_PI = 2.0 * math.pi


def slope_root(c, mu):
    """Real root t of (t - mu) * (1 + t^2) = c, for 0 <= mu < sqrt(3), any real c."""
    p = 1.0 - mu * mu / 3.0
    q = -2.0 * mu**3 / 27.0 - 2.0 * mu / 3.0 - c
    disc = math.sqrt(0.25 * q * q + p * p * p / 27.0)
    a = (0.5 * abs(q) + disc) ** (1.0 / 3.0)
    if q > 0.0:
        a = -a
    t = a - p / (3.0 * a) + mu / 3.0
    # one Newton polish on the well-conditioned factored form
    f = (t - mu) * (1.0 + t * t) - c
    t -= f / (3.0 * t * t - 2.0 * mu * t + 1.0)
    return t


def _cartesian_system(Lam, mu, sigma, xm, ym):
    """Cartesian form, state (x, Y, A), used away from the shell.

    A accumulates the Green integral ((x - xm) dY - (Y - ym) dx)/2 with the
    origin shifted to the inflection point (xm, ym): A stays small, so its
    relative error does not swamp small fills."""
    inv_lam = 1.0 / Lam

    def rhs(s, y):
        x = y[0]
        Y = y[1]
        t = slope_root((1.0 - x * x - Y * Y) * inv_lam, mu)
        ct = 1.0 / math.sqrt(1.0 + t * t)
        st = t * ct
        return np.array([sigma * ct, sigma * st, 0.5 * ((x - xm) * st - (Y - ym) * ct)])

    return rhs


def _polar_system(Lam, mu, sigma, ell, xm, ym):
    """Polar form near the shell, state (phi, w, A) with w = (1 - r^2)/ell.

    The shell is w = 0 exactly, so the exit point is well conditioned even
    where the surface meets the shell at a grazing angle (shell hugging).
    Returns rhs, analytic Jacobian and the terminal shell event.
    """
    k = ell / Lam  # c = k * w

    def _common(y):
        phi = y[0]
        w = y[1]
        r = math.sqrt(max(1.0 - ell * w, 0.01))  # clamp: guards wild trial stages only
        t = slope_root(k * w, mu)
        ct = 1.0 / math.sqrt(1.0 + t * t)
        st = t * ct
        cp = math.cos(phi)
        sp = math.sin(phi)
        C = ct * cp + st * sp  # cos(theta - phi)
        S = st * cp - ct * sp  # sin(theta - phi)
        return r, t, ct, st, C, S

    def rhs(s, y):
        r, t, ct, st, C, S = _common(y)
        return np.array([sigma * S / r, -2.0 * sigma * r * C / ell, 0.5 * (r * S - xm * st + ym * ct)])

    def jac(s, y):
        r, t, ct, st, C, S = _common(y)
        th_w = ct * ct * k / (3.0 * t * t - 2.0 * mu * t + 1.0)  # d theta / d w
        r_w = -0.5 * ell / r
        return np.array(
            [
                [-sigma * C / r, sigma * (C * th_w / r - S * r_w / (r * r)), 0.0],
                [-2.0 * sigma * r * S / ell, -2.0 * sigma * (r_w * C - r * S * th_w) / ell, 0.0],
                [-0.5 * r * C, 0.5 * (r_w * S + (r * C - xm * ct - ym * st) * th_w), 0.0],
            ]
        )

    def shell(s, y):
        return y[1]

    shell.terminal = True
    shell.direction = -1.0
    return rhs, jac, shell


def _refine_to_shell(rhs, jac, s_prev, y_prev, s_e, y_e, rtol, atol):
    """Radau only: make the terminal point a step end rather than a value of
    Radau's (lower-order) dense output, Newton-correcting s onto w = 0."""
    for _ in range(4):
        if s_e <= s_prev:
            break
        sub = solve_ivp(rhs, (s_prev, s_e), y_prev, method="Radau", rtol=rtol, atol=atol, jac=jac)
        y_e = sub.y[:, -1]
        dw = rhs(s_e, y_e)[1]
        if dw >= 0.0:
            break
        ds = -y_e[1] / dw
        s_e += ds
        if abs(ds) <= 1e-15 * (1.0 + abs(s_e)):
            break
    return s_e, y_e


def _integrate_branch(Lam, mu, sigma, y0, rtol, atol, stiff):
    """Integrate from the inflection point y0 = (x, Y, 0) to the shell.

    Phase 1 (Cartesian, DOP853) runs until r^2 = q_sw, the edge of the
    boundary layer c = (1 - r^2)/Lambda = C_SWITCH (but at least r^2 >= 1/4);
    phase 2 (polar, DOP853, handing over to STIFF_METHOD if the surface hugs
    the shell and ``stiff``) runs to the shell.
    Returns (x_exit, Y_exit, phi_exit, A), A = int ((x-x0) dY - (Y-y0) dx)/2.
    """
    ell = min(Lam, 1.0)
    q_sw = max(1.0 - Lam * C_SWITCH, 0.25)
    s_max = 4.0 * math.pi + 4.0
    y0 = np.asarray(y0, dtype=float)
    xm, ym = float(y0[0]), float(y0[1])
    s0 = 0.0
    if y0[0] ** 2 + y0[1] ** 2 < q_sw:
        rhs_c = _cartesian_system(Lam, mu, sigma, xm, ym)

        def layer(s, y):
            return y[0] * y[0] + y[1] * y[1] - q_sw

        layer.terminal = True
        layer.direction = 1.0
        sol = solve_ivp(rhs_c, (0.0, s_max), y0, method="DOP853", rtol=rtol, atol=atol, events=layer)
        if sol.status != 1 or len(sol.t_events[0]) == 0:
            raise RuntimeError(f"surface did not reach the layer: {sol.message}")
        s0 = float(sol.t_events[0][0])
        y0 = np.array(sol.y_events[0][0], dtype=float)
    z0 = np.array([math.atan2(y0[1], y0[0]), (1.0 - y0[0] * y0[0] - y0[1] * y0[1]) / ell, y0[2]])
    rhs, jac, shell = _polar_system(Lam, mu, sigma, ell, xm, ym)
    events = [shell]
    if stiff:
        # explicit until the surface has run HUG_BUDGET * Lambda of arc length
        # inside the layer without reaching the shell (i.e. it hugs the shell)
        s_budget = s0 + HUG_BUDGET * Lam

        def budget(s, y):
            return s - s_budget

        budget.terminal = True
        budget.direction = 1.0
        events.append(budget)
    sol = solve_ivp(rhs, (s0, s0 + s_max), z0, method="DOP853", rtol=rtol, atol=atol, events=events)
    if sol.status != 1:
        raise RuntimeError(f"surface did not reach the shell: {sol.message}")
    if len(sol.t_events[0]):
        s_e = float(sol.t_events[0][0])
        z_e = np.array(sol.y_events[0][0], dtype=float)
    else:
        # stiff phase along the shell
        s1 = float(sol.t[-1])
        z1 = sol.y[:, -1]
        kw = dict(rtol=rtol, atol=atol, events=shell)
        if STIFF_METHOD != "LSODA":
            kw["jac"] = jac
        sol = solve_ivp(rhs, (s1, s1 + s_max), z1, method=STIFF_METHOD, **kw)
        if sol.status != 1 or len(sol.t_events[0]) == 0:
            raise RuntimeError(f"surface did not reach the shell: {sol.message}")
        s_e = float(sol.t_events[0][0])
        z_e = np.array(sol.y_events[0][0], dtype=float)
        if STIFF_METHOD == "Radau":
            if len(sol.t) >= 2:
                s_prev, z_prev = float(sol.t[-2]), sol.y[:, -2]
            else:
                s_prev, z_prev = s1, z1
            s_e, z_e = _refine_to_shell(rhs, jac, s_prev, z_prev, s_e, z_e, rtol, atol)
    phi = float(z_e[0])
    r = math.sqrt(max(0.0, 1.0 - ell * float(z_e[1])))
    return r * math.cos(phi), r * math.sin(phi), phi, float(z_e[2])


def _chord_distance(p):
    """Signed distance d of a straight chord whose 'bed' side has fill p."""
    if p == 0.5:
        return 0.0
    small = min(p, 1.0 - p) * math.pi  # area of the small segment

    def g(e):
        return math.acos(e) - e * math.sqrt(max(0.0, 1.0 - e * e)) - small

    e = brentq(g, 0.0, 1.0, xtol=1e-17, rtol=8.9e-16, maxiter=200)
    return e if p > 0.5 else -e


def _shoot(Lam, mu, d, rtol, atol, stiff):
    """Integrate the curve whose inflection point is at signed distance d."""
    t_m = slope_root((1.0 - d * d) / Lam, mu)
    c_m = 1.0 / math.sqrt(1.0 + t_m * t_m)
    s_m = t_m * c_m
    x_m, y_m = -d * s_m, d * c_m
    y0 = np.array([x_m, y_m, 0.0])
    xe, ye, phi_e, a_e = _integrate_branch(Lam, mu, +1.0, y0, rtol, atol, stiff)
    xs, ys, phi_s, a_s = _integrate_branch(Lam, mu, -1.0, y0, rtol, atol, stiff)
    green = a_e + a_s  # int_toe^shoulder ((x - x_m) dY - (Y - y_m) dx)/2
    arc = (phi_e - phi_s) % _TWO_PI  # counter-clockwise from toe to shoulder
    # Green's theorem about (x_m, y_m): the shell arc toe -> shoulder contributes
    # arc/2 - (x_m (y_e - y_s) - y_m (x_e - x_s))/2, the curve (reversed) -green
    area = 0.5 * arc - 0.5 * (x_m * (ye - ys) - y_m * (xe - xs)) - green
    return dict(
        x_mid=x_m,
        y_mid=y_m,
        x_end=xe,
        y_end=ye,
        x_start=xs,
        y_start=ys,
        fill=float(area / math.pi),
        d=d,
    )


#: Table I of the paper, SI units (particle density, solids fraction, particle diameter, layer
#: depth in diameters, repose angle in degrees, granular viscosity, gravity)
TABLE1 = dict(rho=2500.0, phi=0.58, d=3e-3, h0=1.3, theta0=40.0, eta=0.006, g=9.81, R=0.238, L=0.476)


def reference_lambda(
    R,
    omega,
    eta=TABLE1["eta"],
    rho=TABLE1["rho"],
    phi=TABLE1["phi"],
    d=TABLE1["d"],
    h0=TABLE1["h0"],
    theta0=TABLE1["theta0"],
    g=TABLE1["g"],
):
    """Eq. [4] from the physical inputs (SI; theta0 in degrees), with the bulk density
    rho_b = phi rho (paper-reading note, section 4): Lambda = 2 P0^3 / (3 eta omega rho_b^2 g^2 R^2),
    P0 = rho_b g h0 d cos(theta0). Written here from the paper, not taken from jaxdrum."""
    rho_b = phi * rho
    P0 = rho_b * g * h0 * d * math.cos(math.radians(theta0))
    return 2.0 * P0**3 / (3.0 * eta * omega * rho_b**2 * g**2 * R**2)


def reference_fill_at(Lambda, mu, d, rtol=1e-12):
    """Fill fraction of the bed under the curve whose inflection point is at signed distance d
    (units of R) from the axis: the area the reference integrates for it, over pi. Lets a test
    measure the fill of a curve another solver returned, independently of that solver."""
    Lambda, mu, d = float(Lambda), float(mu), float(d)
    return _shoot(Lambda, mu, d, rtol, rtol, Lambda < STIFF_LAMBDA)["fill"]


def reference_surface(Lambda, mu, alpha, rtol=1e-12, atol=None, stiff=None):
    """Free surface of the bed for given Lambda, friction mu and fill fraction.

    Parameters
    ----------
    Lambda : float > 0
    mu : float, 0 <= mu < sqrt(3)
    alpha : float, 0 < alpha < 1 (fill fraction = bed area / (pi R^2))
    rtol : integrator relative tolerance, >= ~2.3e-14 (atol defaults to rtol);
        the fill is matched to 1e-2 * rtol (or to the integration noise)
    stiff : None (auto: Lambda < STIFF_LAMBDA) or bool; whether shell hugging
        may be handed over to the implicit STIFF_METHOD.

    Returns
    -------
    dict with dimensionless (R = 1) keys
        x_mid, y_mid     inflection point (point of the surface closest to the axis)
        x_end, y_end     shoulder (upper-right end on the shell)
        x_start, y_start toe (lower-left end on the shell)
        fill             fill fraction achieved by the returned curve
        d                signed distance of the inflection point from the axis
    """
    Lambda = float(Lambda)
    mu = float(mu)
    alpha = float(alpha)
    if not Lambda > 0.0:
        raise ValueError("Lambda must be > 0")
    if not 0.0 <= mu < math.sqrt(3.0):
        raise ValueError("need 0 <= mu < sqrt(3)")
    if not 0.0 < alpha < 1.0:
        raise ValueError("need 0 < alpha < 1")
    if atol is None:
        atol = rtol
    if stiff is None:
        stiff = Lambda < STIFF_LAMBDA
    # stop once |fill - alpha| <= ftol, or the bracket on p is below xtol
    # (the computed fill is only a piecewise smooth function of p: adaptive
    # step selection makes it jump at the level of the integration error)
    ftol = 1e-2 * rtol
    xtol = max(1e-16, 1e-3 * rtol)
    if rtol < COARSE_RTOL:
        # cheap coarse solve first, then a few secant steps at full accuracy
        coarse, slope = _solve_fill(
            Lambda, mu, alpha, COARSE_RTOL, COARSE_RTOL, stiff, 0.1 * COARSE_RTOL, 1e-2 * COARSE_RTOL
        )
        best = _solve_fill(Lambda, mu, alpha, rtol, atol, stiff, ftol, xtol, p_start=coarse["p"], slope=slope)[0]
    else:
        best = _solve_fill(Lambda, mu, alpha, rtol, atol, stiff, ftol, xtol)[0]
    out = dict(best)
    del out["p"]
    return out


class _Converged(Exception):
    pass


def _solve_fill(Lambda, mu, alpha, rtol, atol, stiff, ftol, xtol, p_start=None, slope=None):
    """Find the curve with fill = alpha.  Returns (best record, slope dF/dp)."""
    cache = {}

    def resid(p):
        r = cache.get(p)
        if r is None:
            r = _shoot(Lambda, mu, _chord_distance(p), rtol, atol, stiff)
            r["p"] = p
            cache[p] = r
        f = r["fill"] - alpha
        if abs(f) <= ftol:
            raise _Converged(p)
        return f

    def result():
        best = min(cache.values(), key=lambda r: abs(r["fill"] - alpha))
        return best, _slope_estimate(cache, alpha, 10.0 * rtol)

    def clamp(p, p_ref):
        # stay strictly inside (0, 1): approach the ends geometrically
        if p <= 0.0:
            return 0.5 * p_ref
        if p >= 1.0:
            return 0.5 * (1.0 + p_ref)
        return p

    try:
        if p_start is not None:
            # secant iteration started from a (coarse) root estimate
            p0, g = p_start, slope
            f0 = resid(p0)
            for _ in range(6):
                if not (g > 0.0 and math.isfinite(g)):
                    break
                p1 = clamp(p0 - f0 / g, p0)
                if abs(p1 - p0) < xtol:
                    break
                f1 = resid(p1)
                if f1 == f0:
                    break
                g = (f1 - f0) / (p1 - p0)
                p0, f0 = p1, f1
        # bracket search in the chord-fill variable p (fill(p) ~ p, increasing)
        pts = sorted((p, r["fill"] - alpha) for p, r in cache.items())
        lo = max((pf for pf in pts if pf[1] < 0.0), default=None)
        hi = min((pf for pf in pts if pf[1] > 0.0), default=None)
        if lo is None and hi is None:
            f = resid(alpha)
            lo, hi = ((alpha, f), None) if f < 0.0 else (None, (alpha, f))
        step = 1.5 * abs((lo or hi)[1])
        for _ in range(80):
            if lo is not None and hi is not None:
                break
            if lo is None:
                p = clamp(hi[0] - step, hi[0])
                f = resid(p)
                lo, hi = ((p, f), hi) if f < 0.0 else (None, (p, f))
            else:
                p = clamp(lo[0] + step, lo[0])
                f = resid(p)
                lo, hi = (lo, (p, f)) if f > 0.0 else ((p, f), None)
            step *= 2.0
        else:
            raise RuntimeError("could not bracket the fill fraction")
        brentq(resid, lo[0], hi[0], xtol=xtol, rtol=8.9e-16, maxiter=200)
    except _Converged:
        pass
    return result()


def _slope_estimate(cache, alpha, noise):
    """Secant slope dF/dp from the evaluated points: the adjacent pair that
    minimises (noise / spacing + distance from the root) in relative slope
    error, F being known only to about `noise`."""
    pts = sorted((p, r["fill"] - alpha) for p, r in cache.items())
    if len(pts) < 2:
        return 1.0
    best = None
    for (p1, f1), (p2, f2) in zip(pts[:-1], pts[1:]):
        if p2 - p1 <= 0.0:
            continue
        g = (f2 - f1) / (p2 - p1)
        score = abs(f1) + abs(f2) + noise / (p2 - p1)
        if g > 0.0 and (best is None or score < best[0]):
            best = (score, g)
    return best[1] if best else 1.0


def reference_features(R, L, Lambda, mu, alpha, rtol=1e-12):
    """Dimensional features (metres) of the surface in a drum of radius R (m).

    Returns dict with
        y_mid  : height of the inflection point above the axis (m)
        y_end  : height of the shoulder above the axis (m)
        V_disp : (y_end - y_mid) * L / (8 pi R)  (m)
    plus x_mid, x_end, x_start, y_start (m) and the dimensionless 'fill'.
    """
    s = reference_surface(Lambda, mu, alpha, rtol=rtol)
    out = {k: s[k] * R for k in ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")}
    out["V_disp"] = (out["y_end"] - out["y_mid"]) * L / (8.0 * math.pi * R)
    out["fill"] = s["fill"]
    return out


# =============================================================================
# Issue 11: generic monotone flux laws, Rajchenbach's law, the chord, the end-wall axial law.
# Written from the equations of the models seam (CONTRACT.md), not from jaxdrum's code.
# =============================================================================
#
# Every shooting model's surface obeys F(s) = c, c = (1 - r^2)/Lambda, s = dY/dx, r the distance to
# the axis, F increasing with F(mu) = 0. So the tangent angle theta = atan(s) is a function of r alone,
# theta(r) = atan(slope(c(r), mu)), and everything said above for Zik's cubic carries over: d(r^2/2)/ds
# = P.T has derivative 1 + kappa (P.N) = 1 where it vanishes (kappa = theta'(r) (P.T)/r = 0 there), so r
# has one minimum on the curve, the inflection point P_mid = d (-sin theta_m, cos theta_m), theta_m =
# theta(|d|); the ODE is invariant under (x, Y) -> (-x, -Y), so fill 1 - alpha is the point mirror of
# fill alpha; as Lambda -> infinity theta -> atan(mu) and the surface tends to the chord at slope mu.
#
# Numerics here (deliberately simpler than the Zik reference above, which it is checked against):
# * each branch is integrated in arc length sigma, state (x, Y, A), A = int (x dY - Y dx)/2 about the
#   axis, DOP853 at rtol = atol = 1e-12, terminal event r^2 = 1; the exit is then polished: the last
#   step is re-integrated from the last accepted step point to the event, and Newton steps along the
#   curve put r^2 - 1 at rounding level (the event root of the dense output alone is ~1e-13 off);
# * bed area = (arc from toe counter-clockwise to shoulder)/2 - int_toe^shoulder (x dY - Y dx)/2;
# * fill(d) is increasing in d; brentq on d, bracketed outward from the chord's d;
# * the height of a section's surface on the centre line x = 0 (the end-wall law) integrates Y as a
#   function of x from x_mid to 0 (x is monotone along the curve: |theta| < pi/2), a second,
#   independent parametrisation with an exact end point (no event).
# Not for small Lambda (shell hugging, the stiff layer the Zik reference handles with BDF): use it
# over the core range, Lambda >~ 0.05.


def zik_flux(s, mu):
    """Zik's flux law F(s) = (s - mu)(1 + s^2) (dimensionless)."""
    return (s - mu) * (1.0 + s * s)


def zik_slope(c, mu):
    """Inverse of ``zik_flux``: the real root s of (s - mu)(1 + s^2) = c."""
    return slope_root(c, mu)


def _signed_power(c, p):
    """sign(c) |c|^p: c^p for c >= 0, continued to c < 0 (trial stages just outside the shell)."""
    return math.copysign(abs(c) ** p, c)


def rajchenbach_flux(s, mu, n=0.5):
    """Rajchenbach's flux law as the seam states it, F(s) = (atan s - atan mu)^n (dimensionless),
    for s >= mu (continued as sign(.)|.|^n below)."""
    return _signed_power(math.atan(s) - math.atan(mu), n)


def rajchenbach_slope(c, mu, n=0.5):
    """Inverse of ``rajchenbach_flux``: s = tan(atan mu + c^(1/n)). Needs atan mu + c^(1/n) < pi/2."""
    return math.tan(math.atan(mu) + _signed_power(c, 1.0 / n))


def rajchenbach_valid(Lambda, mu, n=0.5):
    """The seam's validity condition of Rajchenbach's law: (1/Lambda)^(1/n) < pi/2 - atan(mu), i.e.
    the tangent angle stays below 90 degrees wherever the surface may run (c <= 1/Lambda)."""
    return (1.0 / Lambda) ** (1.0 / n) < 0.5 * math.pi - math.atan(mu)


def reference_lambda_rajchenbach(C, omega, R):
    """Rajchenbach's lumped parameter Lambda_R = 2 C / (omega R^2) (dimensionless) from the flux
    coefficient C (m^2/s), the speed omega (rad/s) and the radius R (m): the flux C (theta -
    theta_c)^n carries what the rotating bed brings in, omega (R^2 - r^2)/2."""
    return 2.0 * C / (omega * R * R)


def _angle_function(flux, slope, mu, angle):
    """theta(c), the tangent angle for c = (1 - r^2)/Lambda, from ``angle(c)`` or atan(slope(c, mu))."""
    if angle is not None:
        return angle
    return lambda c: math.atan(slope(c, mu))


def _branch(theta_of_c, Lambda, sign, p0, rtol, atol):
    """Integrate one branch from the inflection point p0 = (x, Y) to the shell.

    sign = +1: forward (to the shoulder), -1: backward (to the toe). Returns (x_e, Y_e, A) with
    A = int_{p0}^{exit} (x dY - Y dx)/2 along the direction of integration."""
    inv_lam = 1.0 / Lambda

    def rhs(s, u):
        x, y = u[0], u[1]
        th = theta_of_c((1.0 - x * x - y * y) * inv_lam)
        dx, dy = sign * math.cos(th), sign * math.sin(th)
        return np.array([dx, dy, 0.5 * (x * dy - y * dx)])

    def shell(s, u):
        return u[0] * u[0] + u[1] * u[1] - 1.0

    shell.terminal = True
    shell.direction = 1.0
    u0 = np.array([p0[0], p0[1], 0.0])
    sol = solve_ivp(rhs, (0.0, 10.0), u0, method="DOP853", rtol=rtol, atol=atol, events=shell)
    if sol.status != 1 or len(sol.t_events[0]) == 0:
        raise RuntimeError(f"branch did not reach the shell: {sol.message}")
    # polish the exit: re-integrate the last step from its accepted start, then Newton along the curve
    s_prev, u_prev, s_e = float(sol.t[-2]), sol.y[:, -2], float(sol.t_events[0][0])
    u = solve_ivp(rhs, (s_prev, s_e), u_prev, method="DOP853", rtol=rtol, atol=atol).y[:, -1]
    s = s_e
    for _ in range(4):
        f = rhs(s, u)
        g = u[0] * u[0] + u[1] * u[1] - 1.0
        ds = -g / (2.0 * (u[0] * f[0] + u[1] * f[1]))
        if abs(ds) < 1e-7:
            u = u + ds * rhs(s, u + 0.5 * ds * f)  # midpoint step: error O(ds^3)
            break
        u = solve_ivp(rhs, (s, s + ds), u, method="DOP853", rtol=rtol, atol=atol).y[:, -1]
        s += ds
    return float(u[0]), float(u[1]), float(u[2])


def _inflection(theta_of_c, Lambda, d):
    """Inflection point (x_m, Y_m) and its tangent angle for signed distance d (units of R)."""
    th = theta_of_c((1.0 - d * d) / Lambda)
    return -d * math.sin(th), d * math.cos(th), th


def _flux_shoot(theta_of_c, Lambda, d, rtol, atol):
    """Features (units of R) and fill of the curve whose inflection point is at signed distance d."""
    xm, ym, _ = _inflection(theta_of_c, Lambda, d)
    xe, ye, ae = _branch(theta_of_c, Lambda, +1.0, (xm, ym), rtol, atol)
    xs, ys, as_ = _branch(theta_of_c, Lambda, -1.0, (xm, ym), rtol, atol)
    arc = (math.atan2(ye, xe) - math.atan2(ys, xs)) % _TWO_PI  # toe -> shoulder, counter-clockwise
    area = 0.5 * arc - (ae - as_)  # the curve toe -> shoulder is -backward + forward
    return dict(x_mid=xm, y_mid=ym, x_end=xe, y_end=ye, x_start=xs, y_start=ys, fill=area / math.pi, d=d)


def chord_fill(d):
    """Fill fraction of the bed below a straight chord at signed distance d from the axis (any slope):
    1 - (acos d - d sqrt(1 - d^2)) / pi (the segment beyond the chord has area acos d - d sqrt(1 - d^2))."""
    return 1.0 - (math.acos(d) - d * math.sqrt(max(0.0, 1.0 - d * d))) / math.pi


def chord_distance(alpha):
    """Signed distance d (units of R) of the chord that cuts off fill alpha: brentq on ``chord_fill``."""
    if alpha == 0.5:
        return 0.0
    return brentq(lambda d: chord_fill(d) - alpha, -1.0, 1.0, xtol=1e-16, rtol=8.9e-16, maxiter=200)


def reference_chord(mu, alpha):
    """The straight chord at slope mu cutting off fill alpha (closed form but for d): the
    Lambda -> infinity limit of every flux law. Same keys as ``reference_surface`` (units of R);
    x_mid, y_mid is the chord's midpoint (its point closest to the axis)."""
    mu, alpha = float(mu), float(alpha)
    if not 0.0 < alpha < 1.0:
        raise ValueError("need 0 < alpha < 1")
    d = chord_distance(alpha)
    th = math.atan(mu)
    c, s = math.cos(th), math.sin(th)
    h = math.sqrt(max(0.0, 1.0 - d * d))
    xm, ym = -d * s, d * c
    return dict(
        x_mid=xm,
        y_mid=ym,
        x_end=xm + h * c,
        y_end=ym + h * s,
        x_start=xm - h * c,
        y_start=ym - h * s,
        fill=chord_fill(d),
        d=d,
    )


def reference_flux_surface(flux, slope, Lambda, mu, alpha, rtol=1e-12, angle=None):
    """Free surface for a generic monotone flux law F(s) = (1 - r^2)/Lambda.

    Parameters
    ----------
    flux : callable flux(s, mu) -> F, increasing in s with F(mu) = 0 (used to check ``slope``)
    slope : callable slope(c, mu) -> s, the inverse of ``flux`` (defined for c slightly below 0 too)
    Lambda : float > 0, the law's lumped parameter (>~ 0.05: no shell-hugging stiff layer here)
    mu : float >= 0, the slope where the surface meets the shell
    alpha : fill fraction, 0 < alpha < 1
    rtol : DOP853 tolerance (atol = rtol); features accurate to ~10 rtol (units of R)
    angle : optional callable angle(c) -> atan(slope(c, mu)), to skip the tan/atan round trip

    Returns the keys of ``reference_surface`` (units of R): x_mid, y_mid, x_end, y_end, x_start,
    y_start, fill (of the returned curve, measured), d (signed distance of the inflection point).
    """
    Lambda, mu, alpha = float(Lambda), float(mu), float(alpha)
    if not Lambda > 0.0:
        raise ValueError("Lambda must be > 0")
    if not 0.0 < alpha < 1.0:
        raise ValueError("need 0 < alpha < 1")
    if not abs(slope(0.0, mu) - mu) <= 1e-12 * (1.0 + mu):
        raise ValueError(f"slope(0) = {slope(0.0, mu)} must be mu = {mu} (F(mu) = 0)")
    for s in (mu + 0.01, mu + 0.3, mu + 1.0):  # slope must invert flux (checked in s: well conditioned)
        s2 = slope(flux(s, mu), mu)
        if not abs(s2 - s) <= 1e-9 * (1.0 + abs(s)):
            raise ValueError(f"slope is not the inverse of flux at s = {s}: slope(flux(s)) = {s2}")
    theta_of_c = _angle_function(flux, slope, mu, angle)
    cache = {}

    def resid(d):
        if d not in cache:
            cache[d] = _flux_shoot(theta_of_c, Lambda, d, rtol, rtol)
        return cache[d]["fill"] - alpha

    lim = 1.0 - 1e-9
    d0 = chord_distance(alpha)
    f0 = resid(d0)
    if f0 == 0.0:
        return dict(cache[d0])
    step = 0.05 * (1.0 if f0 < 0.0 else -1.0)
    d1 = d0
    for _ in range(60):
        d1 = min(max(d1 + step, -lim), lim)
        f1 = resid(d1)
        if (f1 > 0.0) != (f0 > 0.0) or f1 == 0.0:
            break
        d0, f0 = d1, f1
        step *= 1.6
    else:
        raise RuntimeError("could not bracket the fill fraction")
    lo, hi = sorted((d0, d1))
    d = brentq(resid, lo, hi, xtol=1e-15, rtol=8.9e-16, maxiter=200)
    resid(d)
    best = min(cache.values(), key=lambda r: abs(r["fill"] - alpha))
    return dict(best)


def reference_flux_fill_at(slope, Lambda, mu, d, rtol=1e-12, angle=None):
    """Fill fraction of the bed under the curve of the flux law with inverse ``slope(c, mu)`` (or
    tangent angle ``angle(c)``) whose inflection point is at signed distance d (units of R): lets a
    test measure the fill of a curve another solver returned, independently of that solver."""
    theta_of_c = _angle_function(None, slope, float(mu), angle)
    return _flux_shoot(theta_of_c, float(Lambda), float(d), rtol, rtol)["fill"]


def rajchenbach_angle(mu, n=0.5):
    """Tangent angle theta(c) = atan(mu) + c^(1/n) of Rajchenbach's law (radians), for ``angle=``."""
    th_c, p = math.atan(mu), 1.0 / n
    return lambda c: th_c + _signed_power(c, p)


def reference_rajchenbach_surface(Lambda, mu, alpha, n=0.5, rtol=1e-12):
    """Free surface of Rajchenbach's law (atan s - atan mu)^n = (1 - r^2)/Lambda_R, the seam's form
    (see notes_literature.md: the law and n = 1/2 are the issue's, not checked against the 1990 text).
    Raises ValueError outside its validity, (1/Lambda)^(1/n) >= pi/2 - atan(mu)."""
    Lambda, mu, n = float(Lambda), float(mu), float(n)
    if not n > 0.0:
        raise ValueError("need n > 0")
    if not rajchenbach_valid(Lambda, mu, n):
        raise ValueError(
            f"Rajchenbach's law overturns: (1/Lambda)^(1/n) = {(1 / Lambda) ** (1 / n)} "
            f">= pi/2 - atan(mu) = {0.5 * math.pi - math.atan(mu)}"
        )
    return reference_flux_surface(
        lambda s, m: rajchenbach_flux(s, m, n),
        lambda c, m: rajchenbach_slope(c, m, n),
        Lambda,
        mu,
        alpha,
        rtol=rtol,
        angle=rajchenbach_angle(mu, n),
    )


def reference_rajchenbach_exponent_derivative(Lambda, mu, alpha, n=0.5, h=5e-4, rtol=1e-13):
    """d(feature)/dn (units of R per unit n) of Rajchenbach's surface with respect to its exponent,
    by Richardson-extrapolated central differences of tight reference solves: (4 D(h) - D(2h)) / 3,
    D(h) = (f(n (1 + h)) - f(n (1 - h))) / (2 h n). Truncation error O(h^4) (~1e-12), solve noise
    ~10 rtol / (h n) (~1e-9 relative). Keys of ``reference_surface`` (fill and d included)."""

    def central(step):
        up = reference_rajchenbach_surface(Lambda, mu, alpha, n=n * (1.0 + step), rtol=rtol)
        down = reference_rajchenbach_surface(Lambda, mu, alpha, n=n * (1.0 - step), rtol=rtol)
        return {k: (up[k] - down[k]) / (2.0 * step * n) for k in up}

    d1, d2 = central(h), central(2.0 * h)
    return {k: (4.0 * d1[k] - d2[k]) / 3.0 for k in d1}


def reference_centreline_height(slope_of_c, Lambda, d, rtol=1e-12, x_target=0.0):
    """Height Y(0) (units of R, above the axis) where the curve with inflection distance d crosses
    the centre line x = 0: dY/dx = slope((1 - x^2 - Y^2)/Lambda) integrated in x from x_mid to 0
    (x is monotone along the curve). ``slope_of_c`` is the law's slope with mu bound. ``x_target``
    (units of R) evaluates the curve elsewhere, e.g. at the shoulder's x to check this
    parametrisation against the arc-length one."""
    th = math.atan(slope_of_c((1.0 - d * d) / Lambda))
    xm, ym = -d * math.sin(th), d * math.cos(th)
    if xm == x_target:
        return ym
    inv_lam = 1.0 / Lambda

    def rhs(x, y):
        return [slope_of_c((1.0 - x * x - y[0] * y[0]) * inv_lam)]

    sol = solve_ivp(rhs, (xm, x_target), [ym], method="DOP853", rtol=rtol, atol=rtol)
    if sol.status != 0:
        raise RuntimeError(sol.message)
    return float(sol.y[0, -1])


def end_wall_angle(z, theta_m, theta_w, xi, L):
    """Repose angle (radians) along the axis, the seam's end-wall law:
    theta(z) = theta_m + (theta_w - theta_m) cosh((z - L/2)/xi) / cosh(L/(2 xi)), written without
    overflow as exp(|u| - L/(2 xi)) (1 + exp(-2|u|)) / (1 + exp(-L/xi)), u = (z - L/2)/xi."""
    u = abs(z - 0.5 * L) / xi
    h = 0.5 * L / xi
    ratio = math.exp(u - h) * (1.0 + math.exp(-2.0 * u)) / (1.0 + math.exp(-2.0 * h))
    return theta_m + (theta_w - theta_m) * ratio


def reference_end_wall(Lambda, mu, alpha, theta_w, xi, L, R, z, model="zik", n=0.5, rtol=1e-12):
    """The seam's end-wall axial law ("end-wall law in Dury's form").

    Each section z (m, 0 <= z <= L) is solved with the azimuthal model (``zik``: the Zik reference
    above; ``rajchenbach``; ``chord``) at mu(z) = tan theta(z), theta(z) from ``end_wall_angle`` with
    theta_m = atan(mu), theta_w in degrees, xi (m); the same Lambda and fill in every section. The
    profile is that section's surface height on the centre line x = 0, above the drum bottom:
    y(z) = R (Y(0) + 1) (m).

    Returns dict: z (m), theta (rad), mu (-), y (m), and V_disp = y(0) - y(L/2) (m).
    """
    theta_m, theta_w = math.atan(mu), math.radians(theta_w)
    zs = np.atleast_1d(np.asarray(z, dtype=float))

    def height(m):
        if model == "chord":
            d = chord_distance(alpha)
            return d * math.sqrt(1.0 + m * m)  # Y(0) = d / cos(atan m)
        if model == "zik":
            d = reference_surface(Lambda, m, alpha, rtol=rtol)["d"]
            return reference_centreline_height(lambda c: slope_root(c, m), Lambda, d, rtol)
        if model == "rajchenbach":
            d = reference_rajchenbach_surface(Lambda, m, alpha, n=n, rtol=rtol)["d"]
            return reference_centreline_height(lambda c: rajchenbach_slope(c, m, n), Lambda, d, rtol)
        raise ValueError(f"unknown model {model!r}: zik, rajchenbach or chord")

    th = np.array([end_wall_angle(zi, theta_m, theta_w, xi, L) for zi in zs])
    mus = np.tan(th)
    ys = np.array([R * (height(m) + 1.0) for m in mus])
    y_wall = R * (height(math.tan(end_wall_angle(0.0, theta_m, theta_w, xi, L))) + 1.0)
    y_mid = R * (height(math.tan(end_wall_angle(0.5 * L, theta_m, theta_w, xi, L))) + 1.0)
    return dict(z=zs, theta=th, mu=mus, y=ys, V_disp=y_wall - y_mid)


# ------------------------------------------------------------------ the flowing layer (issue 19)
# Written from the equations of the derivation (jaxdrum/_azimuthal/layer.py's docstring), not
# from its code: the slope is solved from the implicit law at every point by brentq (the code
# carries it as a state), the branches are integrated in arc length (the code uses nu = c^(1/7)
# near the shell) with an event on the shell, and the fill by brentq on d (the code: Newton).
def layer_groups(R, L, d, g, omega, mu0, mu_w, chi):
    """(Lambda, J) of the flowing layer from SI inputs, by the printed formulas."""
    gp = g * math.cos(math.atan(mu0))
    lam = 8.0 / 35.0 * math.sqrt(gp) * L**2.5 / (chi * d * omega * mu_w**2.5 * R**2)
    beta = 77.0 / 48.0
    J = 6.0 / 7.0 * beta * (omega**2 * R / gp) * lam * (mu_w * R / L) ** 2
    return lam, J


def layer_slope(x, y, lam, mu0, J):
    """s with s = mu0 + c^(2/7) + J c^(3/7) (x + y s) / sqrt(1 + s^2), c = (1 - x^2 - y^2) / Lambda."""
    c = max((1.0 - x * x - y * y) / lam, 0.0)
    a, b = mu0 + c ** (2.0 / 7.0), J * c ** (3.0 / 7.0)
    if b == 0.0:
        return a
    r = math.hypot(x, y)

    def G(s):
        return s - a - b * (x + y * s) / math.sqrt(1.0 + s * s)

    return brentq(G, a - b * r - 1e-9, a + b * r + 1e-9, xtol=1e-15, rtol=1e-15)


def _layer_branch(lam, mu0, J, p0, sign, rtol):
    def rhs(t, u):
        s = layer_slope(u[0], u[1], lam, mu0, J)
        cx, cy = sign / math.sqrt(1.0 + s * s), sign * s / math.sqrt(1.0 + s * s)
        return [cx, cy, u[0] * cy - u[1] * cx]

    def shell(t, u):
        return u[0] ** 2 + u[1] ** 2 - 1.0

    shell.terminal, shell.direction = True, 1.0
    sol = solve_ivp(
        rhs,
        (0.0, 4.0),
        [p0[0], p0[1], 0.0],
        method="DOP853",
        rtol=rtol,
        atol=rtol * 1e-2,
        events=shell,
        dense_output=True,
    )
    return sol.y_events[0][0], sol


def reference_layer_shoot(lam, mu0, J, d, rtol=1e-12):
    """Both branches from the point at distance d closest to the axis: (fill, p0, end, start, sols)."""
    s0 = mu0 + ((1.0 - d * d) / lam) ** (2.0 / 7.0)
    n = math.hypot(1.0, s0)
    p0 = (-d * s0 / n, d / n)
    end, sol_e = _layer_branch(lam, mu0, J, p0, 1.0, rtol)
    start, sol_s = _layer_branch(lam, mu0, J, p0, -1.0, rtol)
    a_start, a_end = math.atan2(start[1], start[0]), math.atan2(end[1], end[0])
    arc = (a_end - a_start) % (2 * math.pi)  # counter-clockwise, toe -> bottom -> shoulder
    # bed area: the arc (R^2 arc / 2) plus the surface traversed shoulder -> toe
    area = 0.5 * arc - 0.5 * (end[2] - start[2])
    return area / math.pi, p0, end, start, (sol_e, sol_s)


def reference_layer_surface(lam, mu0, J, alpha, rtol=1e-12):
    """The flowing-layer surface meeting fill alpha: dict of d, x_mid, y_mid, x_end, y_end, x_start,
    y_start (units of R) and ``y_of_x``, the surface height at x (units of R) from the dense output."""
    d0 = chord_distance(alpha)
    f = lambda d: reference_layer_shoot(lam, mu0, J, d, rtol)[0] - alpha  # noqa: E731
    lo, hi = d0 - 0.05, d0 + 0.05
    while f(lo) > 0:
        lo -= 0.05
    while f(hi) < 0:
        hi += 0.05
    d = brentq(f, max(lo, -1 + 1e-9), min(hi, 1 - 1e-9), xtol=1e-14, rtol=1e-15)
    _, p0, end, start, (sol_e, sol_s) = reference_layer_shoot(lam, mu0, J, d, rtol)

    def y_of_x(x):
        sol, t1 = (sol_e, sol_e.t_events[0][0]) if x >= p0[0] else (sol_s, sol_s.t_events[0][0])
        t = brentq(lambda t: sol.sol(t)[0] - x, 0.0, t1, xtol=1e-15)
        return sol.sol(t)[1]

    return dict(
        d=d, x_mid=p0[0], y_mid=p0[1], x_end=end[0], y_end=end[1], x_start=start[0], y_start=start[1], y_of_x=y_of_x
    )
