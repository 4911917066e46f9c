"""The root find on the inflection distance ``d`` that meets the fill fraction alpha (bed area / pi).

A scalar root find from the straight-chord guess (``chord_distance``), in two stages
(``two_stage``): optimistix Newton on a coarse scheme (a third of the steps) to |step| < 3e-5, its
derivative coming with the residual from one forward-mode pass (a custom_jvp makes
``jax.linearize`` reuse it instead of re-running the ODE solve), then the chord method on the full
scheme with that coarse slope (accurate to the coarse discretisation error, so each step gains
about five digits). It stops once the step in ``d`` is below ``RootFind.atol``, and the curve shot
from the final ``d`` is integrated once more: the returned features, ``fill`` and
``fill_residual`` are those of that curve, measured, not extrapolated along the last step. A
branch that diffrax does not finish makes its lane ``integration_failed``, whatever its residuals.

``two_stage_fixed`` is the same root find as a straight-line program (fixed-count scans masked per
lane), behind ``schemes.PROGRAM["fixed_newton"]``: measured slower (benchmarks/results/primary_program.md),
so off by default.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optimistix as optx

from .schemes import PROGRAM, Scheme, coarse_scheme, primary
from .settings import SolverSettings
from .shoot import FILL, features, features_pair


def _residual_fn(scheme: Scheme):
    """fn(d, p) -> (fill(d) - alpha, (d, G, dG/dd)), with a JVP rule that evaluates G and its
    d-derivative in one forward-mode pass, so that ``jax.linearize`` (inside optimistix Newton)
    does not re-run the ODE solve to apply the linearisation."""

    @jax.custom_jvp
    def fn(d, p):
        G, _ = features(d, p[0], p[1], p[3:], scheme)
        return G[FILL] - p[2], (d, G, jnp.zeros_like(G))

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (d, p), (dd, _) = primals, tangents
        G, dG = jax.jvp(lambda x: features(x, p[0], p[1], p[3:], scheme)[0], (d,), (jnp.ones_like(d),))
        out = (G[FILL] - p[2], (d, G, dG))
        zero = jnp.zeros_like(G)
        return out, (dG[FILL] * dd, (jnp.zeros_like(d), zero, zero))

    return fn


def _frozen_fn(scheme: Scheme):
    """fn(d, (p, slope)) -> (fill(d) - alpha, (d, G)) whose derivative is the frozen ``slope``:
    Newton on it is the chord method, one primal solve per iteration."""

    @jax.custom_jvp
    def fn(d, args):
        p, _ = args
        G, _ = features(d, p[0], p[1], p[3:], scheme)
        return G[FILL] - p[2], (d, G)

    @fn.defjvp
    def fn_jvp(primals, tangents):
        (d, args), (dd, _) = primals, tangents
        out = fn(d, args)
        return out, (args[1] * dd, (jnp.zeros_like(d), jnp.zeros_like(out[1][1])))

    return fn


def _bounds(d0):
    bound = 1.0 - 1e-12
    return dict(lower=jnp.asarray(-bound, d0.dtype), upper=jnp.asarray(bound, d0.dtype))


def _at(d, p, scheme: Scheme):
    """The features of the curve shot from the returned d (one primal integration): what the lane
    returns is what was integrated, so its fill residual is measured, not extrapolated."""
    G, integrated = features(d, p[0], p[1], p[3:], scheme)
    finite = jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    return G, integrated, finite


def newton(p, d0, scheme: Scheme, settings: SolverSettings, max_steps: int, atol=None, final=True):
    """Newton on d; returns (d, G, dG/dd, iterations, converged, integrated).

    With ``final`` G is re-evaluated at the returned d (``_at``) and ``converged`` is judged on
    that curve's fill residual; without it (the coarse first stage, of which only d and the slope
    are used) G is the last iterate's, extrapolated to d."""
    atol = settings.root.atol if atol is None else atol
    sol = optx.root_find(
        _residual_fn(scheme),
        optx.Newton(settings.root.rtol, atol),
        d0,
        args=p,
        has_aux=True,
        max_steps=max_steps,
        throw=False,
        options=_bounds(d0),
    )
    d = sol.value
    d_k, G_k, dG_k = sol.aux
    if final:
        G, integrated, finite = _at(d, p, scheme)
    else:
        G = G_k + dG_k * (d - d_k)
        integrated, finite = jnp.array(True), jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    converged = (sol.result == optx.RESULTS.successful) & finite & integrated & (jnp.abs(G[FILL] - p[2]) <= 2 * atol)
    return d, G, dG_k, sol.stats["num_steps"], converged, integrated


def two_stage(p, d0, settings: SolverSettings, law):
    """The primary fixed-step root find from ``d0`` (units of R) for the parameters
    ``p`` = (Lambda, mu, alpha, *k): Newton on the coarse scheme (a third of the steps) to
    |step| < 3e-5, then the chord method on the primary scheme with the coarse slope, which is
    accurate to the coarse discretisation error, so each chord step gains some five digits; the
    returned curve is then integrated once more at the final d. An adaptive primary scheme
    (``n_steps`` None) takes plain Newton.

    Returns:
        (d, G, dG/dd, iterations, converged, integrated).
    """
    coarse = coarse_scheme(settings, law)
    if coarse is None:
        return newton(p, d0, primary(settings, law), settings, settings.root.max_newton)
    if PROGRAM["fixed_newton"]:
        return two_stage_fixed(p, d0, settings, law)
    d_c, G_c, dG_c, n_c, conv_c, _ = newton(p, d0, coarse, settings, settings.root.max_newton, atol=3e-5, final=False)
    slope_chord = 2.0 * jnp.sqrt(jnp.maximum(1.0 - d0 * d0, 1e-12)) / jnp.pi  # dfill/dd of a straight chord
    use = conv_c & jnp.isfinite(dG_c[FILL]) & (dG_c[FILL] > 0)
    start = jnp.where(use, d_c, d0)
    slope = jnp.where(use, dG_c[FILL], slope_chord)
    sol = optx.root_find(
        _frozen_fn(primary(settings, law)),
        optx.Newton(settings.root.rtol, settings.root.atol),
        start,
        args=(p, slope),
        has_aux=True,
        max_steps=settings.root.max_newton,
        throw=False,
        options=_bounds(d0),
    )
    d = sol.value
    dG = jnp.where(use, dG_c, jnp.zeros_like(dG_c).at[FILL].set(slope_chord))
    G, integrated, finite = _at(d, p, primary(settings, law))
    converged = (
        (sol.result == optx.RESULTS.successful)
        & finite
        & integrated
        & (jnp.abs(G[FILL] - p[2]) <= 2 * settings.root.atol)
    )
    return d, G, dG, n_c + sol.stats["num_steps"], converged, integrated


#: iterations of the straight-line root find (``two_stage_fixed``), each capped by max_newton:
#: Newton steps on the coarse scheme, and evaluations of the primary scheme in the chord stage
#: (the last of which is the returned curve)
FIXED_ITERATIONS = {"coarse": 4, "chord": 3}


def _small(step, d, rtol, atol):
    return jnp.abs(step) <= atol + rtol * jnp.abs(d)


def two_stage_fixed(p, d0, settings: SolverSettings, law, check: Scheme | None = None):
    """``two_stage`` as a straight-line program: both stages are ``lax.scan`` s of a fixed number
    of iterations (``FIXED_ITERATIONS``), masked per lane (a lane whose step fell below the
    tolerance is frozen, so it gets the same d as in a loop that stops for it), instead of
    optimistix's while loops, which under vmap run until the slowest lane stops anyway.

    Coarse stage: Newton on the coarse scheme from ``d0``, G and dG/dd from one forward-mode pass,
    to |step| < 3e-5. Chord stage: from the coarse root, d <- d - F(d) / slope with the coarse
    slope on the primary scheme, ``FIXED_ITERATIONS["chord"] - 1`` evaluations, a lane frozen
    after the step that falls below ``RootFind`` 's tolerance; then the curve shot from the
    stepped d is integrated once more and is the lane's answer (the re-evaluation of
    ``two_stage``: the returned features and fill residual are those of the curve shot from the
    returned d), with ``check`` (the error estimate's scheme, a quarter fewer steps) in the same
    pass where given (``shoot.features_pair``). A lane that has made no small step within the
    fixed count is ``converged`` False: it goes to the fallback tiers like a lane whose loop hit
    ``max_newton``.

    Returns:
        (d, G, dG/dd, iterations, converged, integrated), as ``two_stage``, and with ``check``
        also (G_check, ok_check), the features of the check scheme at the returned d.
    """
    alpha, rtol, atol = p[2], settings.root.rtol, settings.root.atol
    bound = 1.0 - 1e-12
    coarse, fine = coarse_scheme(settings, law), primary(settings, law)

    def coarse_step(carry, _):
        d, dG, done, n = carry
        G, dG_new = jax.jvp(lambda x: features(x, p[0], p[1], p[3:], coarse)[0], (d,), (jnp.ones_like(d),))
        slope = dG_new[FILL]
        step = (G[FILL] - alpha) / jnp.where(slope == 0, 1.0, slope)
        d_new = jnp.clip(d - step, -bound, bound)
        keep = done | ~jnp.isfinite(d_new)
        return (
            jnp.where(keep, d, d_new),
            jnp.where(keep, dG, dG_new),
            done | (_small(step, d_new, rtol, 3e-5) & jnp.isfinite(d_new)),
            n + jnp.where(keep, 0, 1),
        ), None

    dG0 = jnp.full((11,), jnp.nan, d0.dtype)
    n_coarse = min(FIXED_ITERATIONS["coarse"], settings.root.max_newton)
    zero = jnp.zeros((), jnp.int32)
    (d_c, dG_c, conv_c, n_c), _ = jax.lax.scan(coarse_step, (d0, dG0, jnp.array(False), zero), None, n_coarse)
    slope_chord = 2.0 * jnp.sqrt(jnp.maximum(1.0 - d0 * d0, 1e-12)) / jnp.pi  # dfill/dd of a straight chord
    use = conv_c & jnp.isfinite(dG_c[FILL]) & (dG_c[FILL] > 0)
    start = jnp.where(use, d_c, d0)
    slope = jnp.where(use, dG_c[FILL], slope_chord)

    def chord_step(carry, _):
        d, small, n = carry
        G, _ = features(d, p[0], p[1], p[3:], fine)
        step = (G[FILL] - alpha) / slope
        d_new = jnp.clip(d - step, -bound, bound)
        keep = small | ~jnp.isfinite(d_new)  # a lane after its small step is frozen
        return (jnp.where(keep, d, d_new), small | _small(step, d_new, rtol, atol), n + jnp.where(keep, 0, 1)), None

    n_chord = min(FIXED_ITERATIONS["chord"], settings.root.max_newton + 1) - 1
    (d, small, n_f), _ = jax.lax.scan(chord_step, (start, jnp.array(False), zero), None, n_chord)
    # the final evaluation, at the stepped d (with the error estimate's check scheme, if given)
    if check is None:
        G, integrated = features(d, p[0], p[1], p[3:], fine)
        checked = None
    else:
        (G, integrated), checked = features_pair(d, p[0], p[1], p[3:], fine, check)
    dG = jnp.where(use, dG_c, jnp.zeros_like(dG_c).at[FILL].set(slope_chord))
    finite = jnp.all(jnp.isfinite(G)) & jnp.isfinite(d)
    converged = small & finite & integrated & (jnp.abs(G[FILL] - alpha) <= 2 * atol)
    out = (d, G, dG, n_c + n_f, converged, integrated)
    return out if check is None else (*out, checked)


def chord_distance(alpha):
    """Signed distance from the axis (units of R) of a straight chord cutting off fill fraction alpha."""

    def residual(d, a):
        return (jnp.arccos(-d) + d * jnp.sqrt(1.0 - d * d)) / jnp.pi - a

    # a cubic-root first guess from the small-segment asymptote keeps Newton inside (-1, 1)
    a = jnp.clip(alpha, 1e-12, 1 - 1e-12)
    lo = -1.0 + (0.75 * jnp.pi * a) ** (2 / 3) / 2 ** (1 / 3)
    hi = 1.0 - (0.75 * jnp.pi * (1 - a)) ** (2 / 3) / 2 ** (1 / 3)
    guess = jnp.where(a < 0.15, lo, jnp.where(a > 0.85, hi, (a - 0.5) * jnp.pi / 2))
    sol = optx.root_find(residual, optx.Newton(1e-14, 1e-15), guess, a, max_steps=32, throw=False)
    return sol.value


def lane_valid(p, law):
    """p = (Lambda, mu, alpha, *k) in the law's range (``law.valid``), alpha in (0, 1), all finite."""
    Lambda, mu, alpha = p[0], p[1], p[2]
    return law.valid(Lambda, mu, p[3:]) & (alpha > 0) & (alpha < 1) & jnp.all(jnp.isfinite(p))


def safe_parameters(p, law):
    # invalid lanes are solved at a harmless stand-in so that nothing non-finite is computed
    stand_in = jnp.array([1.0, 0.5, 0.5, *law.stand_in], p.dtype)
    return jnp.where(lane_valid(p, law), p, stand_in)
