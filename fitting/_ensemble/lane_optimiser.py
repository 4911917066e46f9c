"""The optimiser of an ensemble: a Levenberg-Marquardt iteration per lane, on the host.

The polish of ``_least_squares.optimiser`` applied from the start, per lane (numpy: p is a
handful of parameters): steps restricted to the directions the data determine, damping x10 on a
rejected step and /10 on an accepted one, a trust region of e^2 per step in the unconstrained
coordinates, and the same tolerances (``LM_GTOL``, ``LM_XTOL``). Every iteration evaluates every
lane of the program (``program.ensemble_program``) at once; a lane that has stopped keeps its
state. Lanes never interact, so a fit's result depends on its own start and data only.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from .._least_squares.optimiser import LM_GTOL, LM_XTOL, damped_step, scaled_normal_equations
from .._problem.fit_table import ENSEMBLE_LANES

#: Levenberg-Marquardt iterations of an ensemble fit beyond ``[fit] max_iterations``
EXTRA_ITERATIONS = 50


class _LaneLM:
    """Levenberg-Marquardt state of a chunk of lanes (numpy; see the module docstring)."""

    def __init__(self, U0: np.ndarray, out: dict, max_iterations: int):
        self.U = np.array(U0, np.float64)
        K = self.U.shape[0]
        self.out = out
        self.loss, self.ok = _loss(out)
        self.lam = np.full(K, 1e-3)
        self.iterations = np.zeros(K, int)
        self.converged = np.zeros(K, bool)
        self.done = ~self.ok  # a lane whose start fails stops at once (ok False)
        self.max_iterations = max_iterations
        self._trial = None
        self._small = None

    def propose(self) -> np.ndarray:
        """Trial parameters for every lane (a lane that has stopped proposes its own)."""
        trial = self.U.copy()
        self._small = np.zeros(len(trial), bool)
        for k in np.flatnonzero(~self.done):
            if self.iterations[k] >= self.max_iterations:
                self.done[k] = True
                continue
            u = self.U[k]
            d, w, V, gs = scaled_normal_equations(self.out["J"][k], self.out["r"][k])
            if self.loss[k] == 0.0 or np.max(np.abs(gs)) <= LM_GTOL * math.sqrt(2.0 * self.loss[k]):
                self.converged[k] = self.done[k] = True
                continue
            delta = damped_step(d, w, V, gs, self.lam[k])
            step = np.max(np.abs(delta))
            if step <= LM_XTOL * (1.0 + np.max(np.abs(u))):
                self.converged[k] = self.done[k] = True
                continue
            delta = delta * min(1.0, 2.0 / step)
            self._small[k] = step <= 1e3 * LM_XTOL * (1.0 + np.max(np.abs(u)))
            trial[k] = u + delta
        self._trial = trial
        return trial

    def accept(self, out: dict) -> None:
        """Take each lane's trial step if it lowers the loss (and solves), else raise its damping."""
        loss, ok = _loss(out)
        for k in np.flatnonzero(~self.done):
            self.iterations[k] += 1
            if ok[k] and loss[k] <= self.loss[k]:
                self.U[k] = self._trial[k]
                self.loss[k] = loss[k]
                for name in self.out:
                    self.out[name][k] = out[name][k]
                self.lam[k] = max(self.lam[k] / 10.0, 1e-12)
                if self._small[k]:
                    self.converged[k] = self.done[k] = True
            else:
                self.lam[k] *= 10.0
                if self.lam[k] > 1e12:
                    self.done[k] = True  # no step reduces the loss further

    def result(self) -> dict:
        return {
            "u": self.U,
            "loss": np.where(self.ok, self.loss, np.inf),
            "ok": self.ok & np.all(self.out["status"] == 0, axis=1),
            "converged": self.converged,
            "iterations": self.iterations,
            "features": self.out["features"],
            "status": self.out["status"],
            "r": self.out["r"],
        }


def _loss(out: dict):
    r = out["r"]
    loss = 0.5 * np.sum(r * r, axis=1)
    ok = np.all(out["status"] == 0, axis=1) & np.isfinite(loss) & np.all(np.isfinite(out["J"]), axis=(1, 2))
    return np.where(ok, loss, np.inf), ok


def _numpy(out) -> dict:
    return {k: np.array(v) for k, v in jax.device_get(out).items()}


def fit_chunks(program, U: np.ndarray, data, max_iterations: int, progress=None, n_fits: int | None = None) -> dict:
    """Fit the lanes of ``U`` (a multiple of ``ENSEMBLE_LANES`` rows) to their ``data`` lanes,
    one chunk of ``ENSEMBLE_LANES`` after another through the one-chunk ``program``. Returns the
    concatenated ``_LaneLM.result``. ``progress`` (a tqdm-like bar) counts the first ``n_fits``
    lanes (default all; the rest is padding)."""
    n_fits = U.shape[0] if n_fits is None else n_fits
    results: list[dict] = []
    for lo in range(0, U.shape[0], ENSEMBLE_LANES):
        rows = slice(lo, lo + ENSEMBLE_LANES)
        sub = jax.tree_util.tree_map(lambda x: x[rows], data)
        lm = _LaneLM(U[rows], _numpy(program((U[rows], sub))), max_iterations)
        while not lm.done.all():
            trial = lm.propose()
            if lm.done.all():
                break
            lm.accept(_numpy(program((trial, sub))))
        results.append(lm.result())
        if progress is not None:
            progress.update(max(0, min(ENSEMBLE_LANES, n_fits - lo)))
    return {k: np.concatenate([r[k] for r in results]) for k in results[0]}
