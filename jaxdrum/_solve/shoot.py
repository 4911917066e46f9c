"""One shot: the curve from the inflection point at signed axis distance ``d`` (units of R) to the
shell along both branches, and its features G(d; Lambda, mu, k).

The shooting unknown is the signed distance ``d`` of the inflection point from the axis (d > 0:
above-left of the axis, fill > 1/2); there the radius vector is normal to the surface, so the
point and its slope follow from ``d`` alone. The two branches, forward to the shoulder and backward
to the toe, are integrated together over the two segments of ``fields``. The bed's area is the
circular arc from toe to shoulder closed by the curve (Green's integral A carried in the state).
"""

from __future__ import annotations

import diffrax as dfx
import jax.numpy as jnp
import numpy as np

from .fields import TERM_ARC, TERM_ARC_ISOLATED, TERM_LAMBDA, TERM_LAMBDA_ISOLATED, graded_ts
from .schemes import Scheme, fixed_steps_pair, integrate

# indices into the feature vector G
FILL, SHELL, LEN = 6, slice(7, 9), slice(9, 11)


def shot_start(law, d, Lam, mu, k):
    """The start of a shot from inflection distance ``d`` (units of R) for the flux law ``law``:
    the inflection point p0 (2,), the initial state (x, y, s, A) of both branches (2, 4) and the
    half chord sqrt(1 - d^2)."""
    s0 = law.slope((1.0 - d * d) / Lam, mu, k)
    c0 = 1.0 / jnp.sqrt(1.0 + s0 * s0)
    p0 = jnp.stack([-d * s0 * c0, d * c0])
    y0 = jnp.stack([jnp.stack([p0[0], p0[1], s0, jnp.zeros_like(s0)])] * 2)
    half = jnp.sqrt(jnp.maximum(1.0 - d * d, 0.0))
    return p0, y0, half


def segment_saves(n_save):
    """diffrax ``SaveAt`` of the two segments for ``n_save`` = (points on segment 1, points on
    segment 2) uniform in t, or (None, None) without ``n_save`` (the end states only)."""
    if n_save is None:
        return None, None
    return dfx.SaveAt(ts=jnp.linspace(0.0, 1.0, n_save[0])), dfx.SaveAt(ts=jnp.linspace(0.0, 1.0, n_save[1]))


def shoot(d, Lam, mu, k, scheme: Scheme, n_save=None):
    """Integrate both branches from the inflection point at distance d.

    Returns the end states (2, 4) (or, with ``n_save``, the sampled curve points of each segment),
    the inflection point, the two generalised branch lengths and whether diffrax succeeded. A law
    with ``own_branches`` integrates them itself (``law.shoot_branches``, same contract).
    """
    if scheme.law.own_branches:
        return scheme.law.shoot_branches(d, Lam, mu, k, scheme, n_save)
    p0, y0, half = shot_start(scheme.law, d, Lam, mu, k)
    sigma_A = scheme.arc_fraction * half
    save_a, save_b = segment_saves(n_save)
    if n_save is not None and scheme.law.shell_grading:  # the same points of the curve, at uniform lambda
        save_b = dfx.SaveAt(ts=jnp.asarray(graded_ts(np.linspace(0.0, 1.0, n_save[1]))))
    adaptive = scheme.n_arc is None
    SA, ok_a = integrate(
        TERM_ARC_ISOLATED if adaptive else TERM_ARC,
        y0,
        (scheme.law, Lam, mu, k, sigma_A),
        scheme.solver,
        scheme.n_arc,
        scheme.rtol,
        scheme.atol,
        scheme.max_steps,
        save_a,
    )
    SA_end = SA if n_save is None else SA[-1]
    rho_A = jnp.sqrt(jnp.maximum(SA_end[:, 0] ** 2 + SA_end[:, 1] ** 2 - d * d, 0.0))
    lam_B = (half - rho_A) + scheme.ell * (jnp.arctan(SA_end[:, 2]) - jnp.arctan(mu))
    SB, ok_b = integrate(
        TERM_LAMBDA_ISOLATED if adaptive else TERM_LAMBDA,
        SA_end,
        (scheme.law, Lam, mu, k, d * d, lam_B, scheme.ell),
        scheme.solver,
        scheme.n_lambda,
        scheme.rtol,
        scheme.atol,
        scheme.max_steps,
        save_b,
    )
    if n_save is not None:
        return SA, SB
    return SB, p0, sigma_A + lam_B, ok_a & ok_b


def _angle_toe_to_shoulder(start, end):
    # counter-clockwise angle from toe to shoulder, in (0, 2 pi): pi + angle(-start -> end)
    cross = -start[0] * end[1] + start[1] * end[0]
    dot = -start[0] * end[0] - start[1] * end[1]
    return jnp.pi + jnp.arctan2(cross, dot)


def shoot_pair(d, Lam, mu, k, a: Scheme, b: Scheme):
    """``shoot`` (end states) of two fixed-step schemes ``a`` and ``b`` from the same d, their
    integrations of each segment in one scan (``schemes.fixed_steps_pair``); a law with
    ``own_branches`` shoots them one after the other. Returns a pair of ``shoot`` results."""
    if a.law.own_branches:
        return shoot(d, Lam, mu, k, a), shoot(d, Lam, mu, k, b)
    p0, y0, half = shot_start(a.law, d, Lam, mu, k)
    sigma_A = a.arc_fraction * half
    arc = fixed_steps_pair(TERM_ARC, (y0, y0), ((a.law, Lam, mu, k, sigma_A),) * 2, a.solver, (a.n_arc, b.n_arc))
    args, lams = [], []
    for (SA_end, _), scheme in zip(arc, (a, b)):
        rho_A = jnp.sqrt(jnp.maximum(SA_end[:, 0] ** 2 + SA_end[:, 1] ** 2 - d * d, 0.0))
        lam_B = (half - rho_A) + scheme.ell * (jnp.arctan(SA_end[:, 2]) - jnp.arctan(mu))
        args.append((scheme.law, Lam, mu, k, d * d, lam_B, scheme.ell))
        lams.append(lam_B)
    ends = fixed_steps_pair(TERM_LAMBDA, (arc[0][0], arc[1][0]), tuple(args), a.solver, (a.n_lambda, b.n_lambda))
    return tuple((SB, p0, sigma_A + lam_B, ok_a & ok_b) for (SB, ok_b), (_, ok_a), lam_B in zip(ends, arc, lams))


def features_pair(d, Lam, mu, k, a: Scheme, b: Scheme):
    """``features`` of two fixed-step schemes at the same d in one pass (``shoot_pair``):
    ((G_a, ok_a), (G_b, ok_b))."""
    return tuple(_features_of(*shot) for shot in shoot_pair(d, Lam, mu, k, a, b))


def features(d, Lam, mu, k, scheme: Scheme):
    """G(d; Lambda, mu, k): (x_mid, y_mid, x_end, y_end, x_start, y_start, fill, r_end^2 - 1,
    r_start^2 - 1, length_end, length_start) of the curve shot from d, and diffrax's success;
    ``k`` the flux law's extra parameters (an array, empty for Zik's)."""
    return _features_of(*shoot(d, Lam, mu, k, scheme))


def _features_of(E, p0, lengths, ok):
    end, start = E[0], E[1]
    # bed = circular arc toe -> shoulder (ccw) closed by the curve traversed shoulder -> toe
    fill = 0.5 * (_angle_toe_to_shoulder(start, end) - (end[3] - start[3])) / jnp.pi
    G = jnp.stack(
        [
            p0[0],
            p0[1],
            end[0],
            end[1],
            start[0],
            start[1],
            fill,
            end[0] ** 2 + end[1] ** 2 - 1.0,
            start[0] ** 2 + start[1] ** 2 - 1.0,
            lengths[0],
            lengths[1],
        ]
    )
    return G, ok
