"""Least-squares minimisation: optax L-BFGS, then a Levenberg-Marquardt polish.

Every evaluation of the objective goes through one compiled function ``evaluate(u, data)``
(``objective.compiled_objective``), which returns the residuals r, their Jacobian J and the
gradient of 0.5 |r|^2 in a single pass. optax's L-BFGS with its zoom (strong Wolfe) line search
drives the optimisation: its ``value_fn`` is a ``jax.pure_callback`` into that compiled function
(with a ``custom_vjp`` returning the gradient computed alongside), so the shooting solve is
compiled once per calibration shape, not once more inside the line search. When the
Gauss-Newton step predicted by J falls below 0.1 (``GN_SWITCH``, in the unconstrained coordinates,
i.e. about a 10 % change: inside the quadratic basin) or L-BFGS stalls, a Levenberg-Marquardt
polish using the same J converges quadratically to the final digits. Its steps are taken in the
column-scaled space and restricted to the directions the data determine (eigenvalues of the
scaled J^T J above 1e-10 of the largest), so a flat valley of the loss (non-identifiable
parameters) is not wandered along.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import optax

#: Eigenvalue ratio of the column-scaled J^T J below which a direction counts as undetermined.
RCOND = 1e-10
GN_SWITCH = 0.1
LM_XTOL = 1e-11
LM_GTOL = 1e-10


@dataclasses.dataclass
class Evaluation:
    """The objective at one point: u, loss 0.5 |r|^2 (inf when a solve failed), ok, and the
    arrays returned by the compiled function (NumPy)."""

    u: np.ndarray
    loss: float
    ok: bool
    out: dict


class _Recorder:
    def __init__(self, evaluate, data):
        self.evaluate = evaluate
        self.data = data
        self.count = 0
        self.recent: list[Evaluation] = []
        self.best: Evaluation | None = None
        # L-BFGS calls back into the objective from a host callback, where JAX sets the default
        # device; a different default device is a different trace context, so the compiled
        # objective would be traced and compiled a second time. Evaluate under the caller's
        # default device instead.
        self.device = jax.config.jax_default_device

    def __call__(self, u) -> Evaluation:
        u = np.array(u, np.float64)
        with jax.default_device(self.device):
            out = jax.device_get(self.evaluate(jnp.asarray(u), self.data))
        out = {k: np.asarray(v) for k, v in out.items()}
        self.count += 1
        r = out["r"]
        loss = 0.5 * float(r @ r)
        ok = bool(np.all(out["status"] == 0) and math.isfinite(loss) and np.all(np.isfinite(out["J"])))
        ev = Evaluation(u, loss if ok else math.inf, ok, out)
        self.recent = (self.recent + [ev])[-64:]
        if ok and (self.best is None or ev.loss < self.best.loss):
            self.best = ev
        return ev

    def lookup(self, u) -> Evaluation | None:
        for ev in reversed(self.recent):
            if np.max(np.abs(ev.u - u)) <= 1e-13 * (1.0 + np.max(np.abs(u))):
                return ev
        return None


_ACTIVE: list[_Recorder] = []


@contextlib.contextmanager
def _active(rec: _Recorder):
    _ACTIVE.append(rec)
    try:
        yield rec
    finally:
        _ACTIVE.pop()


def _host_value_and_grad(u, scale):
    ev = _ACTIVE[-1](u)
    s = float(scale)
    if not ev.ok:
        return np.float64(np.inf), np.zeros_like(ev.u)
    return np.float64(ev.loss / s), (ev.out["grad"] / s).astype(np.float64)


@functools.cache
def _lbfgs(p: int, memory_size: int = 10):
    """(init, step) of optax L-BFGS for p parameters; the objective is the active recorder."""
    opt = optax.lbfgs(
        memory_size=memory_size,
        linesearch=optax.scale_by_zoom_linesearch(max_linesearch_steps=30, initial_guess_strategy="one"),
    )
    shapes = (jax.ShapeDtypeStruct((), jnp.float64), jax.ShapeDtypeStruct((p,), jnp.float64))

    @jax.custom_vjp
    def value_fn(u, scale):
        return jax.pure_callback(_host_value_and_grad, shapes, u, scale)[0]

    def fwd(u, scale):
        v, g = jax.pure_callback(_host_value_and_grad, shapes, u, scale)
        return v, (g, scale)

    def bwd(res, ct):
        g, scale = res
        return ct * g, jnp.zeros_like(scale)

    value_fn.defvjp(fwd, bwd)

    @jax.jit
    def step(u, state, scale):
        value, grad = optax.value_and_grad_from_state(value_fn)(u, scale, state=state)
        updates, state = opt.update(grad, state, u, value=value, grad=grad, value_fn=value_fn, scale=scale)
        new_u = optax.apply_updates(u, updates)
        return new_u, state, optax.tree.get(state, "value")

    return jax.jit(opt.init), step


def scaled_normal_equations(J: np.ndarray, r: np.ndarray):
    """Column scales d = |J_i|, eigen-decomposition (w ascending, V) of the scaled J^T J, and the
    scaled gradient J^T r / d."""
    H = J.T @ J
    d = np.sqrt(np.diag(H))
    d = np.where(d > 0, d, 1.0)
    Hs = H / np.outer(d, d)
    w, V = np.linalg.eigh(Hs)
    return d, w, V, (J.T @ r) / d


def damped_step(d, w, V, gs, damping: float = 0.0) -> np.ndarray:
    """The damped Gauss-Newton (Levenberg-Marquardt) step from ``scaled_normal_equations``'s
    (d, w, V, gs), restricted to the determined directions (eigenvalues above ``RCOND`` of the
    largest)."""
    keep = w > RCOND * max(w[-1], 1e-300)
    coef = -(V[:, keep].T @ gs) / (w[keep] + damping)
    return (V[:, keep] @ coef) / d


def gauss_newton_step(J, r, damping: float = 0.0) -> np.ndarray:
    """Damped Gauss-Newton (Levenberg-Marquardt) step, restricted to determined directions."""
    return damped_step(*scaled_normal_equations(J, r), damping)


@dataclasses.dataclass
class OptimResult:
    """Outcome of ``least_squares``: the final point and its evaluation, the loss after each
    iteration (0.5 |r|^2), iteration counts, evaluations of the compiled objective, convergence."""

    u: np.ndarray
    evaluation: Evaluation
    history: list[float]
    lbfgs_iterations: int
    lm_iterations: int
    evaluations: int
    converged: bool
    message: str


def least_squares(evaluate, data, u0, max_iterations: int = 100, max_polish: int = 50, progress=None) -> OptimResult:
    """Minimise 0.5 |r(u)|^2 from u0, with ``evaluate(u, data)`` compiled (see the module docstring).

    ``progress``: None or a tqdm-like bar (``update``, ``set_postfix_str``). Raises nothing; a
    failed start is reported by ``evaluation.ok == False``.
    """
    u0 = np.asarray(u0, np.float64)
    rec = _Recorder(evaluate, data)
    ev = rec(u0)
    history = [ev.loss]
    if not ev.ok:
        return OptimResult(u0, ev, history, 0, 0, rec.count, False, "the model fails at the starting guess")

    def tick(stage, loss):
        history.append(loss)
        if progress is not None:
            progress.update(1)
            progress.set_postfix_str(f"{stage} loss={loss:.6g}", refresh=False)

    scale = ev.loss if ev.loss > 0 else 1.0
    init, step = _lbfgs(u0.size)
    u, state = jnp.asarray(u0), init(jnp.asarray(u0))
    n_lbfgs = 0
    with _active(rec):
        current = ev
        while n_lbfgs < max_iterations and current.loss > 0:
            if np.max(np.abs(gauss_newton_step(current.out["J"], current.out["r"]))) < GN_SWITCH:
                break
            new_u, state, value = step(u, state, jnp.float64(scale))
            n_lbfgs += 1
            new_u_np = np.asarray(new_u)
            value = float(value) * scale
            if not math.isfinite(value) or not np.all(np.isfinite(new_u_np)):
                break
            prev = current.loss
            u = new_u
            current = rec.lookup(new_u_np) or rec(new_u_np)
            tick("L-BFGS", current.loss)
            if not current.ok or prev - current.loss <= 1e-12 * prev:
                break
    start = rec.best
    # Levenberg-Marquardt polish
    u, ev = start.u, start
    lam, n_lm, converged, message = 1e-3, 0, False, "Levenberg-Marquardt polish did not converge"
    while n_lm < max_polish:
        J, r = ev.out["J"], ev.out["r"]
        d, w, V, gs = scaled_normal_equations(J, r)
        rnorm = math.sqrt(2.0 * ev.loss)
        if ev.loss == 0.0 or np.max(np.abs(gs)) <= LM_GTOL * rnorm:
            converged, message = True, "gradient orthogonal to the residuals (first-order optimality)"
            break
        delta = damped_step(d, w, V, gs, lam)
        if np.max(np.abs(delta)) <= LM_XTOL * (1.0 + np.max(np.abs(u))):
            converged, message = True, "step below tolerance"
            break
        delta = delta * min(1.0, 2.0 / np.max(np.abs(delta)))  # trust region: at most a factor e^2 per step
        trial = rec(u + delta)
        n_lm += 1
        if trial.ok and trial.loss <= ev.loss:
            small = np.max(np.abs(delta)) <= 1e3 * LM_XTOL * (1.0 + np.max(np.abs(u)))
            u, ev = trial.u, trial
            lam = max(lam / 10.0, 1e-12)
            tick("LM", ev.loss)
            if small:
                converged, message = True, "step below tolerance"
                break
        else:
            lam *= 10.0
            if lam > 1e12:
                message = "no step reduces the loss further"
                break
    return OptimResult(u, ev, history, n_lbfgs, n_lm, rec.count, converged, message)
