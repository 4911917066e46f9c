"""Calibration ensembles: many least-squares fits of one calibration as batched, vmapped fits.

Two ensembles share this machinery (``[fit] starts = N``, ``[fit] bootstrap = B``):

- **multi-start**: the fit from ``N`` starting points, a scrambled Sobol sample (Owen-scrambled
  Sobol' points, ``scipy.stats.qmc.Sobol``, seed ``[fit] seed``) of the parameter box (``[fit.box]``
  bounds per parameter, SI units; default: a decade either side of the file's starting guess
  for a positive parameter, the middle 90 % of its interval for a bounded one), sampled
  uniformly in the logarithm of a positive parameter and in the value of a bounded one, plus the
  file's own starting guess. The converged fits are grouped into distinct minima by their
  predictions: two fits are the same minimum when their residual vectors differ by less than
  ``SAME_MINIMUM`` in chi^2 units (|r_a - r_b|^2 / s^2, s^2 the residual variance of the best
  fit; with a sigma column c-hat = max(1, chi^2 / dof), the Birge ratio of ``_uncertainty``, so
  that the thresholds, like the standard errors, are in units of the actual scatter about the
  model; the "another minimum within Delta chi^2 < 3.84" test divides by the same), so a flat valley of the loss (eta and omega from one speed) is one
  minimum with a range of parameter values, not many. The reported fit is the usual one
  (``fit``: L-BFGS then Levenberg-Marquardt, Gauss-Newton standard errors) from the best minimum.
- **bootstrap**: ``B`` refits on resampled residuals (the residual bootstrap of Davison & Hinkley
  1997, *Bootstrap Methods and their Application*, Algorithm 6.1 with the leverage-modified,
  centred residuals of their Eq. 6.9 and 6.10): the standardised residuals e_i = (data - model) /
  sigma of each profile at the fit, divided by sqrt(1 - h_ii) (h the diagonal of the hat matrix
  J (J^T J)^+ J^T on the determined directions) and centred, are resampled with replacement within
  that profile, and added to the fitted model: an axial point gets y* = y_model + sigma e*, a
  cross-section point is moved along the normal of the fitted surface to the signed distance
  sigma e* (the normal is the gradient of ``jaxdrum.curve_distance``). Each refit starts from the
  fitted parameters. The percentile intervals of the refitted parameters and Lambdas stand beside
  the Gauss-Newton standard errors: they do not assume the loss is quadratic in the parameters.
  They resample the actual residuals, not the stated sigmas, so they need no Birge scaling: the
  same data with every sigma divided by 3 give the same resampled heights (tested), and their
  spread compares with the scaled standard errors when chi^2 / dof > 1.

**Batched fits.** An ensemble's fits run ``ENSEMBLE_LANES`` at a time as the lanes of one
program: ``jax.vmap`` of the calibration's objective (``_objective._evaluate``: residuals,
Jacobian, features, status of every experiment) over the lanes' parameters *and* data (a
bootstrap lane has its own heights), exported once (``jax.export``, in the store of exported
programs next to the compilation cache; ``jaxdrum._internal.lane_program``), so that cluster
workers load it instead of tracing the model. In-process the chunks run one after another on
one device (``_lane_program`` says why not sharded). The optimiser is a
Levenberg-Marquardt iteration per lane (numpy, on the host: p is a handful of parameters), the
polish of ``_optimise`` applied from the start: its steps restricted to the directions the data
determine, damping x10 on a rejected step and /10 on an accepted one, a trust region of e^2 per
step in the unconstrained coordinates, and the same tolerances. Every iteration evaluates every
lane of the program at once; a lane that has stopped keeps its state. Lanes never interact, so a
fit's result depends on its own start and data only: a chunk of lanes run as a Dask task
(``--workers``, ``--scheduler``, ``[compute]``; ``jaxdrum.Cluster.map_tasks``) gives the same bits
as in-process, whatever the number of workers (tested).
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxdrum
from jaxdrum._internal import cache_dir_for_workers, lane_program, worker_setup

from .._least_squares._objective import FEATURES, _evaluate, experiment_inputs, mask, model_curves, pack
from .._least_squares._optimiser import LM_GTOL, LM_XTOL, RCOND, damped_step, scaled_normal_equations
from .._problem._parameters import FITTABLE, physical_numpy, to_unconstrained

#: fits per program (one chunk: one call of the lane program in-process, or one Dask task)
ENSEMBLE_LANES = 8
#: |r_a - r_b|^2 / s^2 below which two converged fits are the same minimum
SAME_MINIMUM = 1e-2
#: Levenberg-Marquardt iterations of an ensemble fit beyond ``[fit] max_iterations``
EXTRA_ITERATIONS = 50
_F = {name: i for i, name in enumerate(FEATURES)}


def wants_cluster(cal) -> bool:
    """True when ``cal`` has an ensemble (``starts`` or ``bootstrap``) and its ``compute`` names a
    cluster (``[compute]``, ``--scheduler``, ``--workers``)."""
    return bool(cal.starts or cal.bootstrap) and cal.compute is not None and not cal.compute.in_process


def on_cluster(fn, cal, progress):
    """``fn(cluster)`` with the cluster of ``cal.compute`` connected for its duration (the
    dashboard line printed unless ``progress`` is False)."""
    from jaxdrum._internal import connect

    with connect(cal.compute, quiet=progress is False) as cluster:
        return fn(cluster)


# --------------------------------------------------------------------------- the program
@functools.cache
def _fitting_digest() -> str:
    """SHA-256 of this package's sources: part of the exported program's key (jaxdrum's own
    sources are in it already), so that an edited ``fitting`` never loads a stale program."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parents[1]
    for p in sorted(root.rglob("*.py")):
        rel = p.relative_to(root)
        if rel.parts[0] != "data":  # (scripts that regenerate the shipped data)
            h.update(rel.as_posix().encode())
            h.update(p.read_bytes())
    return h.hexdigest()


def _spec(tree):
    return jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(np.shape(x), np.float64), tree)


@functools.cache
def _lane_program(fields, settings, models, shapes: tuple):
    """evaluate((U, data)) over ``ENSEMBLE_LANES`` lanes: U (lanes, p), data a ``ProblemData``
    with a leading lane axis; ``shapes`` (the tree structure and per-lane leaf shapes) fixes it.
    The exported program takes the flat list of leaves (``jax.export`` serialises no custom
    pytree node). One device: the same program ``shard_map``-ped over two host devices rounds
    the Jacobian differently (measured), which would break the bit-identity with the cluster's
    one-device tasks, and a chunk costs milliseconds (3 ms for the two-profile example) against
    about a minute's compile per extra device."""
    ev = jax.vmap(functools.partial(_evaluate, fields=fields, settings=settings, models=models))
    treedef, leaf_shapes = shapes
    spec = [jax.ShapeDtypeStruct((ENSEMBLE_LANES,) + s, np.float64) for s in leaf_shapes]
    key = ("fit-ensemble", _fitting_digest(), fields, settings, models, str(treedef), leaf_shapes, ENSEMBLE_LANES)
    prog = lane_program(lambda leaves: ev(*jax.tree_util.tree_unflatten(treedef, leaves)), spec, key, 1)
    return lambda tree: prog(jax.tree_util.tree_leaves(tree))


def _shapes(U, data) -> tuple:
    leaves, treedef = jax.tree_util.tree_flatten((U, data))
    return treedef, tuple(np.shape(x)[1:] for x in leaves)


# --------------------------------------------------------------------------- the optimiser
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


def _fit_chunks(program, U: np.ndarray, data, max_iterations: int, progress=None, n_fits: int | None = None) -> dict:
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


def _fit_task(fields, settings, models, U, data, max_iterations: int, cache_dir) -> dict:
    """One Dask task: ``ENSEMBLE_LANES`` fits (one chunk) on a worker, which builds the lane
    program once (from the exported-program store the client wrote, where it can see it)."""
    worker_setup(cache_dir)
    return _fit_chunks(_lane_program(fields, settings, models, _shapes(U, data)), U, data, max_iterations)


def fit_lanes(cal, U0: np.ndarray, data, cluster=None, progress=None) -> dict:
    """Fit every lane: start U0 (K, p) (unconstrained), data a ``ProblemData`` whose leaves have
    a leading axis of K. In-process (one device, chunk after chunk) or on ``cluster`` (a connected
    ``jaxdrum.Cluster``: one task per chunk of ``ENSEMBLE_LANES`` lanes). Returns per-lane arrays:
    u, loss (inf for a lane whose fit failed), ok, converged, iterations, features (K, E, 8),
    status (K, E), r (K, n)."""
    K = U0.shape[0]
    pad = (-K) % ENSEMBLE_LANES
    idx = np.r_[np.arange(K), np.zeros(pad, int)]  # padded with lane 0 (discarded)
    U = np.asarray(U0, np.float64)[idx]
    data = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64)[idx], data)
    fields, settings, models = cal.parameters, cal.settings, cal.models
    shapes = _shapes(U[:ENSEMBLE_LANES], jax.tree_util.tree_map(lambda x: x[:ENSEMBLE_LANES], data))
    max_it = cal.max_iterations + EXTRA_ITERATIONS
    if cluster is None:
        out = _fit_chunks(_lane_program(fields, settings, models, shapes), U, data, max_it, progress, K)
    else:
        _lane_program(fields, settings, models, shapes)  # exported (and stored) here, once
        n_chunks = U.shape[0] // ENSEMBLE_LANES
        cache = cache_dir_for_workers()
        tasks = (
            (
                c,
                (
                    fields,
                    settings,
                    models,
                    U[c * ENSEMBLE_LANES : (c + 1) * ENSEMBLE_LANES],
                    jax.tree_util.tree_map(lambda x, c=c: x[c * ENSEMBLE_LANES : (c + 1) * ENSEMBLE_LANES], data),
                    max_it,
                    cache,
                ),
            )
            for c in range(n_chunks)
        )
        pieces = {}
        for c, res in cluster.map_tasks(_fit_task, tasks, n_chunks, progress=False, name="fit"):
            pieces[c] = res
            if progress is not None:  # (the bar counts fits as their tasks finish)
                progress.update(max(0, min(ENSEMBLE_LANES, K - c * ENSEMBLE_LANES)))
        out = {k: np.concatenate([pieces[c][k] for c in range(n_chunks)]) for k in pieces[0]}
    return {k: v[:K] for k, v in out.items()}


def lanes_of(data, K: int):
    """``data`` (a ``ProblemData`` of NumPy arrays) repeated over K lanes (a leading axis)."""
    return jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x, np.float64)[None], K, axis=0), data)


# --------------------------------------------------------------------------- multi-start
def default_box(field: str, start: float) -> tuple[float, float]:
    """The default search box of a parameter (SI units): start / 10 .. start * 10 for a positive
    parameter, the middle 90 % of the interval of a bounded one."""
    lo, hi, _ = FITTABLE[field]
    if hi is None:
        return start / 10.0, start * 10.0
    return lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)


def start_points(cal) -> np.ndarray:
    """The ensemble's starting points (N + 1, p) in the unconstrained coordinates: the file's
    starting guess first, then ``cal.starts`` scrambled Sobol points of the box (module docstring)."""
    from scipy.stats import qmc

    p = len(cal.parameters)
    box = dict(cal.box)
    lo = np.empty(p)
    hi = np.empty(p)
    logs = np.zeros(p, bool)
    for j, (f, s) in enumerate(zip(cal.parameters, cal.start)):
        a, b = box.get(f, default_box(f, float(s)))
        logs[j] = FITTABLE[f][1] is None
        lo[j], hi[j] = (math.log(a), math.log(b)) if logs[j] else (a, b)
    m = max(1, math.ceil(math.log2(max(cal.starts, 1))))
    sobol = qmc.Sobol(p, scramble=True, seed=cal.seed).random_base2(m)[: cal.starts]
    values = lo + sobol * (hi - lo)
    values = np.where(logs, np.exp(values), values)
    U = [[to_unconstrained(f, s) for f, s in zip(cal.parameters, cal.start)]]
    U += [[to_unconstrained(f, v) for f, v in zip(cal.parameters, row)] for row in values]
    return np.array(U)


@dataclasses.dataclass
class Minimum:
    """A distinct minimum of the multi-start: its best fit's parameters (SI units) and loss, how
    many starts reached it, the range of the parameters over those fits (a flat valley shows as a
    wide range at one loss), and the Lambda of each experiment."""

    value: np.ndarray
    loss: float
    starts: int
    low: np.ndarray
    high: np.ndarray
    Lambda: np.ndarray
    u: np.ndarray
    from_file_start: bool


def group_minima(lanes: dict, fields, s2: float) -> list[Minimum]:
    """Group the converged lanes into distinct minima by their predictions (module docstring),
    best first. ``s2``: the residual variance that scales |r_a - r_b|^2."""
    good = np.flatnonzero(lanes["ok"] & lanes["converged"])
    good = good[np.argsort(lanes["loss"][good], kind="stable")]
    groups: list[list[int]] = []
    for k in good:
        for g in groups:
            dr = lanes["r"][k] - lanes["r"][g[0]]
            if float(dr @ dr) / s2 < SAME_MINIMUM:
                g.append(k)
                break
        else:
            groups.append([k])
    out = []
    for g in groups:
        vals = np.array([physical_numpy(fields, lanes["u"][k]) for k in g])
        out.append(
            Minimum(
                value=vals[0],
                loss=float(lanes["loss"][g[0]]),
                starts=len(g),
                low=vals.min(axis=0),
                high=vals.max(axis=0),
                Lambda=lanes["features"][g[0]][:, _F["Lambda"]],
                u=lanes["u"][g[0]],
                from_file_start=0 in g,
            )
        )
    return out


def _residual_variance(cal, loss: float) -> float:
    """The unit of Delta chi^2 in the multi-start's thresholds: c-hat = max(1, chi^2 / dof) with a
    sigma column (the Birge ratio of ``_uncertainty``, as the standard errors), RSS / dof without."""
    dof = max(cal.n_points - len(cal.parameters), 1)
    return max(1.0, 2.0 * loss / dof) if cal.weighted else max(2.0 * loss / dof, 1e-300)


def multistart(cal, cluster=None, progress=None) -> dict:
    """``[fit] starts``: fit from every starting point (``start_points``) as batched fits; returns
    the lanes' results and the distinct minima (``group_minima``)."""
    U0 = start_points(cal)
    data = pack(cal)
    lanes = fit_lanes(cal, U0, lanes_of(data, len(U0)), cluster, progress)
    best = float(np.min(lanes["loss"])) if np.any(np.isfinite(lanes["loss"])) else math.inf
    minima = group_minima(lanes, cal.parameters, _residual_variance(cal, best)) if math.isfinite(best) else []
    # the reported fit starts from the best minimum; where no fit converged (a parameter running
    # to a bound of its range never meets the tolerances), from the best fit that solves
    best_u = minima[0].u if minima else (lanes["u"][int(np.argmin(lanes["loss"]))] if math.isfinite(best) else None)
    return {"lanes": lanes, "minima": minima, "n": len(U0), "best_u": best_u}


def starts_report(cal, ens: dict, final_loss: float) -> tuple[dict, list[str]]:
    """fit.json's ``starts`` entry and the warnings of a multi-start."""
    lanes, minima = ens["lanes"], ens["minima"]
    s2 = _residual_variance(cal, final_loss)
    warnings = []
    file_min = next((m for m in minima if m.from_file_start), None)
    if not minima:
        warnings.append(
            f"multi-start: none of the {ens['n']} fits converged within {cal.max_iterations + EXTRA_ITERATIONS} "
            "Levenberg-Marquardt iterations (a parameter running to a bound of its range does not); "
            "the reported fit starts from the best of them"
        )
    if minima and (file_min is None or file_min is not minima[0]):
        where = "does not converge" if file_min is None else f"stops in a local minimum (loss {file_min.loss:.6g})"
        warnings.append(
            f"multi-start: the fit from the file's starting guess {where}; "
            f"the best of {ens['n']} starts (loss {minima[0].loss:.6g}, reached from {minima[0].starts}) is reported"
        )
    solved = lanes["loss"][np.isfinite(lanes["loss"])]
    if minima and solved.size and 2.0 * (minima[0].loss - float(solved.min())) / s2 > 3.841:
        warnings.append(
            f"multi-start: a fit that did not converge reached loss {float(solved.min()):.6g}, below the best "
            f"converged minimum ({minima[0].loss:.6g}; Delta chi^2 > 3.84): a parameter may run to a bound of its range"
        )
    close = [m for m in minima[1:] if 2.0 * (m.loss - minima[0].loss) / s2 < 3.841]
    if close:
        warnings.append(
            f"multi-start: {len(close)} other minim{'um' if len(close) == 1 else 'a'} within Delta chi^2 < 3.84 of the best "
            f"(95 %): the data do not choose between them; see fit.json starts.minima"
        )

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    report = {
        "n_starts": ens["n"],
        "converged": int(np.sum(lanes["ok"] & lanes["converged"])),
        "failed": int(np.sum(~lanes["ok"])),
        "box": {f: list(dict(cal.box).get(f, default_box(f, float(s)))) for f, s in zip(cal.parameters, cal.start)},
        "seed": cal.seed,
        "minima": [
            {
                "loss": m.loss,
                "delta_chi2": 2.0 * (m.loss - minima[0].loss) / s2,
                "starts": m.starts,
                "from_file_start": m.from_file_start,
                "parameters": {
                    f: {"value": num(v), "low": num(a), "high": num(b)}
                    for f, v, a, b in zip(cal.parameters, m.value, m.low, m.high)
                },
                "Lambda": {e.name: num(v) for e, v in zip(cal.experiments, m.Lambda)},
            }
            for m in minima
        ],
    }
    return report, warnings


# --------------------------------------------------------------------------- bootstrap
def _leverages(J: np.ndarray) -> np.ndarray:
    """diag of J (J^T J)^+ J^T on the determined directions (column-scaled, as ``_optimise``)."""
    d, w, V, _ = scaled_normal_equations(J, np.zeros(J.shape[0]))
    keep = w > RCOND * max(w[-1], 1e-300)
    A = (J / d) @ V[:, keep]
    return np.sum(A * A / w[keep], axis=1)


@functools.cache
def _normals_program():
    """Unit normals (up to normalisation) of the polylines at the points: the gradient of each
    point's signed distance (``jaxdrum.curve_distance``) with respect to the point, per experiment."""
    grad = jax.grad(lambda points, curve: jnp.sum(jaxdrum.curve_distance(points, curve)))
    return jax.jit(jax.vmap(grad))


@functools.cache
def _curves_program(fields, settings, models):
    def curves(feats, u, data):
        return model_curves(feats, experiment_inputs(fields, u, data), settings, models)

    return jax.jit(curves)


def bootstrap_data(cal, u: np.ndarray, out: dict, B: int, seed: int):
    """B resampled data sets (a ``ProblemData`` with a leading lane axis B) about the fit at u
    (``out``: the objective there): see the module docstring."""
    data = pack(cal)
    E, N = data.y.shape
    M = data.az_xy.shape[1]
    r = np.asarray(out["r"])
    m = mask(cal)
    lev = np.zeros(r.size)
    lev[m] = _leverages(np.asarray(out["J"])[m])
    r_ax = r[: E * N].reshape(E, N)
    h_ax = lev[: E * N].reshape(E, N)
    lanes = lanes_of(data, B)
    y, xy = lanes.y, lanes.az_xy
    rng = np.random.default_rng(seed)
    y_model = data.y + np.where(data.sqrt_w > 0, r_ax / np.where(data.sqrt_w > 0, data.sqrt_w, 1.0), 0.0)
    if M:
        r_az = r[E * N :].reshape(E, M)
        h_az = lev[E * N :].reshape(E, M)
        program = _curves_program(cal.parameters, cal.settings, cal.models)
        curves = np.asarray(program(jnp.asarray(out["features"]), jnp.asarray(u), data))
        normals = np.array(_normals_program()(jnp.asarray(data.az_xy), jnp.asarray(curves)))
        normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-300)
    for i, e in enumerate(cal.experiments):
        if e.profile is not None:
            n = e.profile.n
            pool = -r_ax[i, :n] / np.sqrt(np.maximum(1.0 - h_ax[i, :n], 1e-3))
            pool = pool - pool.mean()
            draws = pool[rng.integers(0, n, size=(B, n))]
            y[:, i, :n] = y_model[i, :n] + draws / data.sqrt_w[i, :n]
        if e.azimuthal is not None:
            n = e.azimuthal.n
            dist = r_az[i, :n] / data.az_sqrt_w[i, :n]  # signed distance (m) of the data from the fit
            pool = r_az[i, :n] / np.sqrt(np.maximum(1.0 - h_az[i, :n], 1e-3))
            pool = pool - pool.mean()
            draws = pool[rng.integers(0, n, size=(B, n))] / data.az_sqrt_w[i, :n]
            xy[:, i, :n, :] = data.az_xy[i, :n, :] + normals[i, :n, :] * (draws - dist)[..., None]
    return lanes._replace(y=y, az_xy=xy)


def percentiles(values: np.ndarray) -> dict:
    """Summary of an ensemble of values (one per fit): median, standard deviation and the 68 %
    and 95 % percentile intervals (order statistics, ``method="inverted_cdf"``, so an infinite
    value, Lambda of a refit that went flat, counts as the largest rather than being dropped;
    the standard deviation is then None). NaNs are left out; ``n`` is how many values were used."""
    v = np.asarray(values, float)
    v = v[~np.isnan(v)]
    empty = {"median": None, "std": None, "p2.5": None, "p16": None, "p84": None, "p97.5": None}
    if v.size < 2:
        return {**empty, "n": int(v.size), "n_infinite": int(np.isinf(v).sum())}
    q = np.percentile(v, [2.5, 16, 50, 84, 97.5], method="inverted_cdf")

    def num(x):
        return float(x) if np.isfinite(x) else None

    finite = bool(np.all(np.isfinite(v)))
    return {
        "median": num(q[2]),
        "std": float(np.std(v, ddof=1)) if finite else None,
        "p2.5": num(q[0]),
        "p16": num(q[1]),
        "p84": num(q[3]),
        "p97.5": num(q[4]),
        "n": int(v.size),
        "n_infinite": int(np.isinf(v).sum()),
    }


def _withheld(why: str) -> dict:
    return {"median": None, "std": None, "p2.5": None, "p16": None, "p84": None, "p97.5": None, "withheld": why}


def bootstrap(
    cal, u: np.ndarray, out: dict, cluster=None, progress=None, identifiable=None, lambda_bounded: bool = False
) -> tuple[dict, list[str]]:
    """``[fit] bootstrap``: ``cal.bootstrap`` refits on resampled residuals about the fit at u
    (``out``: the objective there) as batched fits. Returns fit.json's ``bootstrap`` entry and
    warnings.

    The intervals use every refit that solves, converged or not (one that runs towards a bound of
    a parameter's range is evidence too; how many did is reported). A parameter that is not
    ``identifiable`` (the fit's diagnosis, (p,) bool) gets no interval: every refit starts at the
    fit and moves only along the directions the data determine, so its spread along a flat
    direction would be zero, not the truth; likewise the Lambdas when ``lambda_bounded``."""
    B = cal.bootstrap
    data = bootstrap_data(cal, u, out, B, cal.seed)
    lanes = fit_lanes(cal, np.repeat(np.asarray(u, np.float64)[None], B, axis=0), data, cluster, progress)
    return bootstrap_report(cal, lanes, identifiable, lambda_bounded)


def bootstrap_report(cal, lanes: dict, identifiable=None, lambda_bounded: bool = False) -> tuple[dict, list[str]]:
    """fit.json's ``bootstrap`` entry and the warnings, from the refits ``lanes`` (``fit_lanes``)."""
    B = len(lanes["u"])
    ok = lanes["ok"]
    converged = ok & lanes["converged"]
    ident = np.ones(len(cal.parameters), bool) if identifiable is None else np.asarray(identifiable, bool)
    vals = np.array([physical_numpy(cal.parameters, uk) for uk in lanes["u"]])
    lam = lanes["features"][:, :, _F["Lambda"]]
    warnings = []
    if converged.sum() < 0.9 * B:
        warnings.append(
            f"bootstrap: {int(converged.sum())} of {B} refits converged, {int((ok & ~converged).sum())} stopped "
            f"unconverged (a parameter running to a bound of its range, or the iteration limit) and "
            f"{int((~ok).sum())} failed to solve; the intervals use the {int(ok.sum())} that solve"
        )
    hidden = [f for f, i in zip(cal.parameters, ident) if not i]
    if hidden:
        warnings.append(
            f"bootstrap: no interval for {', '.join(hidden)}: not identifiable from these data (the refits start at "
            "the fit and move only along the directions the data determine)"
        )
    no_id = "not identifiable from these data"
    report = {
        "n": B,
        "converged": int(converged.sum()),
        "stopped_unconverged": int((ok & ~converged).sum()),
        "failed": int((~ok).sum()),
        "seed": cal.seed,
        "method": "residual bootstrap: leverage-modified, centred residuals resampled within each profile "
        "(Davison & Hinkley 1997, Algorithm 6.1); refits from the fitted parameters",
        "parameters": {
            f: percentiles(vals[ok, j]) if ident[j] else _withheld(no_id) for j, f in enumerate(cal.parameters)
        },
        "Lambda": {
            e.name: _withheld("Lambda is only bounded by these data") if lambda_bounded else percentiles(lam[ok, i])
            for i, e in enumerate(cal.experiments)
        },
    }
    return report, warnings
