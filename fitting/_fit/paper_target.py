"""The paper's own Table I numbers as a calibration target: which eta reproduces them?

The paper reports, for Table I (R = 0.238 m, L = 2R, 60 % of critical speed, fill 0.4,
mu = 0.4, eta = 0.006 Pa s), y_mid = -1.92 cm and y_end = 16.34 cm. With the bulk density in
Eq. [4] our solve gives -1.908 and 16.72 cm at eta = 0.006 Pa s. ``paper_target_eta`` asks the
inverse question with mu fixed at 0.4: the eta that matches both heights in least squares
(equal weights, metres), the eta that matches each alone, and, freeing mu too, the (eta, mu)
pair that matches both exactly.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum
from jaxdrum import Inputs, SolverSettings

from .._least_squares.optimiser import least_squares
from .._problem.parameters import MU_MAX

#: Table I of the paper: y_mid and y_end (m) as printed.
PAPER_TABLE1 = {"y_mid": -0.0192, "y_end": 0.1634}


@functools.cache
def _features(settings: SolverSettings, model=None):
    model = jaxdrum.Models().azimuthal if model is None else model

    def f(u, inputs):
        x = inputs.replace(granular_viscosity=jnp.exp(u[0]), friction=MU_MAX * jax.nn.sigmoid(u[1]))
        s = jaxdrum.azimuthal(x, settings, model=model)
        return jnp.stack([s.y_mid, s.y_end]), (s.status, model.lumped(x))

    def with_jac(u, inputs):
        y, pullback, aux = jax.vjp(lambda uu: f(uu, inputs), u, has_aux=True)
        (J,) = jax.vmap(pullback)(jnp.eye(2, dtype=y.dtype))
        return y, J, aux[0], aux[1]

    return jax.jit(with_jac)


@dataclasses.dataclass
class TargetResult:
    """Answer of ``paper_target_eta`` (SI units: eta in Pa s, heights in m).

    Attributes:
        eta: least-squares eta for both heights at fixed mu; y_mid, y_end, Lambda: the model there.
        eta_y_mid, eta_y_end: eta matching each height alone at fixed mu (None if no eta does).
        eta_free, mu_free: the (eta, mu) pair matching both heights (None if not found).
        mu: the fixed friction; target: the target heights.
        converged: every one of these solves converged.
    """

    eta: float
    y_mid: float
    y_end: float
    Lambda: float
    eta_y_mid: float | None
    eta_y_end: float | None
    eta_free: float | None
    mu_free: float | None
    mu: float
    target: dict
    converged: bool


def paper_target_eta(
    y_mid: float = PAPER_TABLE1["y_mid"],
    y_end: float = PAPER_TABLE1["y_end"],
    mu: float = 0.4,
    inputs: Inputs | None = None,
    eta0: float | None = None,
    settings: SolverSettings = SolverSettings(),
) -> TargetResult:
    """Which eta (Pa s) reproduces the heights y_mid, y_end (m) of the axial model's features,
    with friction fixed at ``mu``, for ``inputs`` (default Table I)? See the module docstring."""
    x = (inputs or Inputs()).as_arrays()
    fn = _features(settings)
    target = np.array([y_mid, y_end])
    eta0 = float(x.granular_viscosity) if eta0 is None else eta0
    logit_mu = math.log(mu / MU_MAX) - math.log1p(-mu / MU_MAX)
    all_ok = True

    def solve(select, free, exact):
        nonlocal all_ok

        def evaluate(u, data):
            full = np.array([float(u[0]), logit_mu]) if not free else np.asarray(u, float)
            y, J, status, lam = jax.device_get(fn(jnp.asarray(full), x))
            r = (np.asarray(y) - target)[select]
            Jr = np.asarray(J)[select][:, : (2 if free else 1)]
            return {
                "r": r,
                "J": Jr,
                "grad": Jr.T @ r,
                "status": np.atleast_1d(status),
                "Lambda": lam,
                "y": np.asarray(y),
            }

        u0 = np.array([math.log(eta0), logit_mu]) if free else np.array([math.log(eta0)])
        res = least_squares(evaluate, None, u0, max_iterations=60)
        if exact and not (res.evaluation.ok and math.sqrt(2 * res.evaluation.loss) < 1e-9):
            return None, res  # no parameter value reproduces the target exactly
        all_ok = all_ok and res.converged
        return res.u, res

    u_both, res_both = solve([0, 1], False, exact=False)
    u_mid, _ = solve([0], False, exact=True)
    u_end, _ = solve([1], False, exact=True)
    u_free, _ = solve([0, 1], True, exact=True)
    ev = res_both.evaluation.out
    return TargetResult(
        eta=math.exp(u_both[0]),
        y_mid=float(ev["y"][0]),
        y_end=float(ev["y"][1]),
        Lambda=float(ev["Lambda"]),
        eta_y_mid=None if u_mid is None else math.exp(u_mid[0]),
        eta_y_end=None if u_end is None else math.exp(u_end[0]),
        eta_free=None if u_free is None else math.exp(u_free[0]),
        mu_free=None if u_free is None else MU_MAX / (1 + math.exp(-u_free[1])),
        mu=mu,
        target={"y_mid": y_mid, "y_end": y_end},
        converged=all_ok,
    )
