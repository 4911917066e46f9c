"""The flowing layer of a cascading drum: end-wall friction, a linearised mu(I) rheology and inertia.

Two azimuthal models: ``flowing_layer`` (depth-averaged mass and momentum of the flowing layer,
with its inertia) and its inertia-free limit ``taberlet``.

Sources, and what was read
--------------------------
* Taberlet, Richard, Valance, Losert, Pasini, Jenkins & Delannay, PRL 91, 264301 (2003), and
  Taberlet, Richard & Hinch, PRE 73, 050301(R) (2006): the primary texts were not available (the
  project's ``search`` found neither). Read: P. Richard's abstract "Superstable granular heap in
  thin channel" (Isaac Newton Institute programme page, newton.ac.uk/programmes/GPF): flow atop a
  static heap much steeper than the repose angle, explained by side-wall friction, the relevant
  parameter being W/h (wall gap over flow height). The relation tan(theta) = mu + mu_w h / W is
  quoted by issue 19 and the project's notes; it is derived below, not copied.
* Hung, Stark & Capart, PRE 93, 030903(R) (2016): not available. What we know of its equations
  comes from course notes that restate them (``3POAssignment.PDF`` in the public repository
  itskhethon/rotating-drum-modelling, as summarised in the project's notes; its MATLAB code has
  wrong coefficients): mass d(hu)/dx = -omega x along a basal line at atan(mu0), momentum
  d(beta h u^2)/dx = g' h S - (mu_w / L) g' h^2 with beta = 77/48, and an energy balance with a
  dissipation (35/9) chi d g'^(1/2) u^2 h^(-1/2) that closes h.
* Lloyd, Maguire, Mistry, Reynolds, Johnson & Gray, J. Fluid Mech. (2025), "On the formation of
  super-stable granular heaps": read the abstract only (width-averaged mass and momentum balances
  with side-wall friction model the super-stable heap).
* Khakhar, McCarthy, Shinbrot & Ottino, Phys. Fluids 9, 31 (1997), and Orpe & Khakhar (PRE 64,
  031302, 2001; J. Fluid Mech. 571, 2007): not available; the layer-thickness profile
  delta0 sqrt(1 - x^2/c^2) attributed to Khakhar et al. (constant shear rate, q ~ delta^2) is
  what our flow rule replaces (q ~ h^(7/2), below).
* The linearised mu(I) rheology: mu(I) = mu_s + dmu / (1 + I0 / I) (GDR MiDi 2004; Jop,
  Forterre & Pouliquen 2006) is mu0 + chi I for I << I0 with chi = dmu / I0, I = gamma_dot d /
  sqrt(sigma / rho).

Derivation (our own; lengths in m until made dimensionless)
------------------------------------------------------------
Thin flowing layer of thickness h beneath the free surface (inclination theta, tan(theta) = s =
dY/dx), on a bed in solid-body rotation omega; constant bulk density in layer and bed; steady;
end walls a distance L apart.

1. *Mass.* The stream function of the rigid rotation is omega r^2 / 2 (up to sign), and the shell
   is a streamline, so the flux through the layer per unit drum length is what the rotation
   carries across the layer's base between the shell and the point: q = omega (R^2 - r_b^2) / 2,
   r_b the base's distance from the axis. Along a straight chord of half-length c, with x from
   its midpoint, R^2 - r^2 = c^2 - x^2, which is the issue's q = omega (c^2 - x^2) / 2 and
   d(h u)/dx = -omega x (either sign of x: q is even). Like Zik's model we take r at the
   *surface* point (thin layer, error O(h / R) in q); and the flux is uniform along the axis
   (the walls do not change the bed's rotation).
2. *Stresses in the layer.* Lithostatic normal stress sigma = rho g' zeta at depth zeta below the
   surface, taken isotropic (the walls see the same pressure; the Janssen coefficient K = 1 is an
   assumption), g' = g cos(theta0) with theta0 = atan(mu0) (issue 19's g'; using g cos(theta)
   instead changes the flow rule by a factor cos(theta)^(1/2) / cos(theta0)^(1/2), and h by its
   2/7 power: a percent where theta - theta0 ~ 10 degrees). Coulomb friction on two walls pulls
   on the layer above depth zeta with 2 int_0^zeta mu_w rho g' z dz / L = mu_w rho g' zeta^2 / L
   per unit area of bed. With a depth-uniform acceleration a along the flow (the Saint-Venant
   assumption), the shear stress at depth zeta is
       tau(zeta) = rho g' zeta (tan(theta) - a / g') - mu_w rho g' zeta^2 / L.
3. *Rheology.* tau = sigma (mu0 + chi I): I(zeta) = (tan(theta) - a / g' - mu0 - mu_w zeta / L) / chi.
   I falls linearly with depth and the layer ends where it vanishes: the base is at yield, at
       h = L (tan(theta) - mu0 - a / g') / mu_w,   i.e.   tan(theta) = mu0 + mu_w h / L + a / g'.
   Without inertia (a = 0) this is Taberlet et al.'s tan(theta) = mu + mu_w h / L, with h the
   depth of the flowing layer and W = L. The shear rate gamma_dot = I sqrt(g' zeta) / d
   = (mu_w / (chi L d)) sqrt(g') zeta^(1/2) (h - zeta) (no slip on the bed, whose own motion,
   O(omega r), is neglected against the layer's) gives the velocity profile and the flux
       q = int_0^h zeta gamma_dot dzeta = (4/35) mu_w g'^(1/2) h^(7/2) / (chi d L)      (flow rule)
   and the shape factor beta = <u^2> / <u>^2 = 77/48, the value of the notes above (so this
   profile is theirs; we find it independently).
4. *Momentum.* Depth-integrating along the flow (downslope arc length sigma_d), with the base at
   yield (basal stress mu0 sigma_b: the rate-dependent part vanishes there) and exchanged grains
   entering or leaving at the base velocity (zero),
       d(beta h u^2)/dsigma_d = g' h (tan(theta) - mu0) - (mu_w / L) g' h^2,
   which is issue 19's momentum balance with S = tan(theta) - mu0; it defines the acceleration
   a = (1 / h) d(beta q^2 / h)/dsigma_d of step 2. The rheology enters through the flow rule,
   which sets h from q alone (h ~ q^(2/7)), so no energy balance is needed: **where we differ from
   issue 19's starting point (and, as far as the notes tell, from Hung et al.)**: the closure is
   the local rheology's yield condition at the base with its profile, not an energy balance; h is
   algebraic in q, and the base of the layer is not a fixed straight line.
5. *Result.* With q(h) ~ h^(7/2), d(q^2 / h)/dsigma_d = (12/7)(q / h) dq/dsigma_d, so
       tan(theta) = mu0 + mu_w h / L + (12/7) beta q (dq/dsigma_d) / (g' h^2).
   Dimensionless (lengths in R; c = (1 - r^2) / Lambda, P . T the radial component of the unit
   tangent pointing to the shoulder, which is dq/dsigma_d / (omega R)):
       s = mu0 + c^(2/7) + J c^(3/7) (P . T),
       Lambda = (8/35) g'^(1/2) L^(5/2) / (chi d omega mu_w^(5/2) R^2),
       J = (6/7) beta Fr' Lambda (mu_w R / L)^2,   Fr' = omega^2 R / g',
   and the layer h = L c^(2/7) / mu_w, its mean velocity u = q / h = omega R^2 Lambda mu_w c^(5/7) / (2 L).
   ``taberlet`` is J = 0: the local flux law (s - mu0)^(7/2) = c. The inertia term steepens the
   upper half (the layer accelerates: dq/dsigma_d > 0) and flattens the lower half, where it
   decelerates and deposits: the asymmetric S with a flat toe. It vanishes at the point closest to
   the axis (P . T = 0) and on the shell (c = 0), where the surface meets the shell at slope mu0.

Limitations: h = L (tan(theta) - mu0) / mu_w is set by the walls alone, so in long drums
(L >> h) the predicted layer is thick (about 40 d at Table I's L = 2 R: there other mechanisms,
the bed's creep, limit it); the model is meant for the narrow drums of the DEM (L = 3-20 d). The
thin-layer geometry (h << R) is assumed; near the ends the layer's surface may leave the circle
by O(h^2 / c) over O(h^2 d_axis^2 / c^3). Where the implicit slope law folds,
1 - J c^(3/7) (P . N) / (1 + s^2) <= 0 (P . N the tangent line's distance from the axis), the
steady layer has no smooth solution (a jump); such lanes report a non-finite or failed status.

Numerics
--------
Shot from the point closest to the axis (P . T = 0, slope mu0 + c^(2/7)), as every model of the
catalogue, with (x, y, s, Green's area) as state: segment 1 in arc length (the generic solve's),
segment 2 in nu = c^(1/7), which runs from nu_A to 0 on the shell, a known end. In nu every state
is a polynomial near the shell (c ~ nu^7, s - mu0 ~ nu^2), while in arc length s - mu0 ~ c^(2/7)
is not smooth there: so fixed steps converge at their order and the generic error estimate holds.
ds/dsigma follows from differentiating the slope law E(x, y, s) = 0 along the curve (E is an
invariant, kept to the integration error).
"""

from __future__ import annotations

import diffrax as dfx
import jax
import jax.numpy as jnp
import numpy as np

from .._solve.fields import LaneIsolatedTerm
from .._solve.schemes import integrate
from .._solve.shoot import segment_saves, shot_start
from .base import AbstractFluxLaw

#: shape factor <u^2> / <u>^2 of the layer's velocity profile (step 3 of the derivation)
BETA = 77.0 / 48.0
# forward (to the shoulder), backward (to the toe); NumPy, not jnp: a jnp array at import would start
# the XLA backend before use_host_devices() can give it several host devices
_SIGN = np.array([1.0, -1.0])
_TINY = 1e-300
#: width (in the segment's time) of the end zone where nu is linear in time (``_nu_of_t``)
NU_BLEND = 0.15


def reduced_gravity(inputs):
    """g' = g cos(atan mu0) (m/s^2)."""
    return inputs.gravity / jnp.sqrt(1.0 + inputs.friction**2)


def layer_lambda(inputs):
    """Lambda = (8/35) g'^(1/2) L^(5/2) / (chi d omega mu_w^(5/2) R^2) (dimensionless)."""
    gp = reduced_gravity(inputs)
    return (
        (8.0 / 35.0)
        * jnp.sqrt(gp)
        * inputs.length**2.5
        / (
            inputs.rheology_coefficient
            * inputs.particle_diameter
            * inputs.speed
            * inputs.end_wall_friction**2.5
            * inputs.radius**2
        )
    )


def inertia_number(inputs):
    """J = (6/7) beta (omega^2 R / g') Lambda (mu_w R / L)^2 (dimensionless)."""
    fr = inputs.speed**2 * inputs.radius / reduced_gravity(inputs)
    m = inputs.end_wall_friction * inputs.radius / inputs.length
    return (6.0 / 7.0) * BETA * fr * layer_lambda(inputs) * m * m


def _pos(c):
    return jnp.maximum(c, _TINY)


def _geometry(S, J):
    x, y, s = S[:, 0], S[:, 1], S[:, 2]
    c2 = 1.0 / (1.0 + s * s)
    cr = jnp.sqrt(c2)
    cos, sin = _SIGN * cr, _SIGN * (s * cr)
    w = (x + y * s) * cr  # P . T, T the unit tangent towards the shoulder
    pn = (y - x * s) * cr  # P . N
    return x, y, cos, sin, w, pn, c2


def _field_arc(t, S, args):
    """Segment 1, arc length sigma = t sigma_A: ds/dsigma = -(dE/dsigma at fixed s) / (dE/ds)."""
    Lam, mu, J, sigma_A = args
    x, y, cos, sin, w, pn, c2 = _geometry(S, J)
    c = _pos((1.0 - x * x - y * y) / Lam)
    dc = -2.0 * _SIGN * w / Lam
    dE = -(2.0 / 7.0) * c ** (-5.0 / 7.0) * dc - J * (
        (3.0 / 7.0) * c ** (-4.0 / 7.0) * dc * w + c ** (3.0 / 7.0) * _SIGN
    )
    Es = 1.0 - J * c ** (3.0 / 7.0) * pn * c2
    ds = -dE / Es
    return jnp.stack([cos, sin, ds, x * sin - y * cos], axis=1) * sigma_A[:, None]


def _nu_of_t(t, nu_A):
    """nu(t) on segment 2 and dnu/dt: nu = nu_A (1 + e)^(6/7) u (u + e)^(-6/7), u = 1 - t, e =
    ``NU_BLEND``: c ~ nu^7 is nearly uniform in t over most of the segment (steps spread along the
    branch) and nu is linear in t over the last ~e (the states are smooth in nu at the shell)."""
    e = NU_BLEND
    u = 1.0 - t
    k = (1.0 + e) ** (6.0 / 7.0)
    nu = nu_A * k * u * (u + e) ** (-6.0 / 7.0)
    dnu = -nu_A * k * (u + e) ** (-13.0 / 7.0) * (u / 7.0 + e)
    return nu, dnu


def _field_nu(t, S, args):
    """Segment 2 in nu = c^(1/7) (``_nu_of_t``): dsigma/dnu = -(7/2) Lambda nu^6 / (P . T_travel),
    ds/dnu = (2 nu + 3 J nu^2 w - (7/2) J Lambda nu^9 / w) / (dE/ds)."""
    Lam, mu, J, nu_A = args
    x, y, cos, sin, w, pn, c2 = _geometry(S, J)
    nu, dnu = _nu_of_t(t, nu_A)
    sw = _SIGN * w  # > 0 along both branches
    dsig = -3.5 * Lam * nu**6 / sw * dnu
    Es = 1.0 - J * nu**3 * pn * c2
    ds = (2.0 * nu + 3.0 * J * nu * nu * w - 3.5 * J * Lam * nu**9 / w) / Es * dnu
    return jnp.stack([cos * dsig, sin * dsig, ds, (x * sin - y * cos) * dsig], axis=1)


_TERM_ARC = dfx.ODETerm(_field_arc)
_TERM_NU = dfx.ODETerm(_field_nu)
_TERM_ARC_ISOLATED = LaneIsolatedTerm(_field_arc)
_TERM_NU_ISOLATED = LaneIsolatedTerm(_field_nu)


class _LayerLaw(AbstractFluxLaw):
    """Shared by ``Taberlet`` and ``FlowingLayer``: the slope law s = mu0 + c^(2/7) + J c^(3/7) (P . T)
    (``inertia``: J, zero for Taberlet's), integrated by its own branches (``own_branches``)."""

    own_branches = True
    parameters = ("end_wall_friction", "rheology_coefficient")

    def lumped(self, inputs):
        return layer_lambda(inputs)

    def flux(self, s, mu, k):
        return jnp.maximum(s - mu, 0.0) ** 3.5

    def slope(self, c, mu, k):
        return mu + jnp.maximum(c, 0.0) ** (2.0 / 7.0)

    def dflux(self, s, c, mu, k):
        return 3.5 * jnp.maximum(s - mu, 0.0) ** 2.5

    def _inertia(self, k):
        return k[0] if k.shape[0] else jnp.zeros((), k.dtype)

    def shoot_branches(self, d, Lam, mu, k, scheme, n_save=None):
        J = self._inertia(k)
        p0, y0, half = shot_start(self, d, Lam, mu, k)
        sigma_A = jnp.stack([scheme.arc_fraction * half] * 2)
        save_a, save_b = segment_saves(n_save)
        adaptive = scheme.n_arc is None
        SA, ok_a = integrate(
            _TERM_ARC_ISOLATED if adaptive else _TERM_ARC,
            y0,
            (Lam, mu, J, sigma_A),
            scheme.solver,
            scheme.n_arc,
            scheme.rtol,
            scheme.atol,
            scheme.max_steps,
            save_a,
        )
        SA_end = SA if n_save is None else SA[-1]
        nu_A = _pos((1.0 - SA_end[:, 0] ** 2 - SA_end[:, 1] ** 2) / Lam) ** (1.0 / 7.0)
        SB, ok_b = integrate(
            _TERM_NU_ISOLATED if adaptive else _TERM_NU,
            SA_end,
            (Lam, mu, J, nu_A),
            scheme.solver,
            scheme.n_lambda,
            scheme.rtol,
            scheme.atol,
            scheme.max_steps,
            save_b,
        )
        if n_save is not None:
            return SA, SB
        return SB, p0, sigma_A + nu_A, ok_a & ok_b

    def centre_height(self, surf, inputs, settings):
        """Height (units of R) at x = 0: cubic Lagrange interpolation of the solved curve sampled at
        257 points (the slope depends on the direction of travel, so the generic integration in x
        does not apply); the points are about 0.008 R apart, the interpolation error O(1e-9) R."""
        pts = self.curve_at(surf.inflection_distance, inputs, surf.fallback, 257, settings)
        x, y = pts[:, 0], pts[:, 1]
        i = jnp.clip(jnp.searchsorted(jax.lax.stop_gradient(x), 0.0) - 2, 0, x.shape[0] - 4)
        xs, ys = jax.lax.dynamic_slice(x, (i,), (4,)), jax.lax.dynamic_slice(y, (i,), (4,))
        out = 0.0
        for a in range(4):
            term = ys[a]
            for b in range(4):
                if b != a:
                    term = term * (0.0 - xs[b]) / (xs[a] - xs[b])
            out = out + term
        return out

    def profile(self, d, inputs, tier, n_points, settings):
        """The flowing layer along the solved surface of inflection distance ``d`` (units of R), toe
        to shoulder: a dict of x, y (m, the surface point), h (m, the layer's thickness normal to
        the surface, L c^(2/7) / mu_w), q (m^2/s, the flux omega (R^2 - r^2) / 2) and u (m/s, the
        depth-averaged velocity q / h), each (n_points,). Differentiable in d and the inputs."""
        pts = self.curve_at(d, inputs, tier, n_points, settings)
        r2 = jnp.sum(pts * pts, axis=-1)
        lam = self.lumped(inputs)
        c = jnp.maximum((1.0 - r2) / lam, 0.0)
        R, L, mw = inputs.radius, inputs.length, inputs.end_wall_friction
        return {
            "x": pts[:, 0] * R,
            "y": pts[:, 1] * R,
            "h": L * c ** (2.0 / 7.0) / mw,
            "q": 0.5 * inputs.speed * R * R * jnp.maximum(1.0 - r2, 0.0),
            "u": inputs.speed * R * R * lam * mw * c ** (5.0 / 7.0) / (2.0 * L),
        }


class Taberlet(_LayerLaw):
    """The inertia-free layer: tan(theta) = mu0 + mu_w h / L with the flow rule q ~ h^(7/2), i.e.
    the flux law (s - mu0)^(7/2) = (1 - r^2) / Lambda (``layer_lambda``)."""

    name = "taberlet"


class FlowingLayer(_LayerLaw):
    """The flowing layer with inertia: s = mu0 + c^(2/7) + J c^(3/7) (P . T) (``inertia_number``)."""

    name = "flowing_layer"
    stand_in = (0.0,)
    #: the inertia term depends on the direction of flow: fill 1 - alpha is not alpha turned over
    mirror_symmetric = False

    def extra(self, inputs):
        return jnp.reshape(jnp.asarray(inertia_number(inputs), jnp.result_type(float)), (1,))

    def valid(self, Lambda, mu, k):
        return (Lambda > 0) & (mu >= 0) & (k[0] >= 0)


def layer_profile(inputs, settings=None, model=None, n_points: int = 201):
    """Solve the surface of ``inputs`` (SI) with ``model`` (``FlowingLayer()`` by default, or
    ``Taberlet()``) and return its flowing layer along the surface, toe to shoulder, as
    ``_LayerLaw.profile`` does, plus ``status`` and the solved ``surface`` (metres)."""
    from .._solve import SolverSettings
    from .public import azimuthal

    settings = SolverSettings() if settings is None else settings
    model = FlowingLayer() if model is None else model
    surf = azimuthal(inputs, settings=settings, model=model)
    d = surf.inflection_distance / inputs.radius
    out = model.profile(d, inputs, surf.fallback, n_points, settings)
    out["status"] = surf.status
    out["surface"] = surf
    return out
