"""Where an ensemble's fits run: chunks of ``ENSEMBLE_LANES`` lanes in-process or as Dask tasks.

In-process the chunks run one after another on one device. On a cluster (``--workers``,
``--scheduler``, ``[compute]``; ``jaxdrum.Cluster.map_tasks``) each chunk is one task: the worker
loads the lane program from the exported-program store the client wrote and runs the same
per-lane optimiser. Lanes never interact, so the results are the same bits as in-process,
whatever the number of workers.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxdrum._internal import cache_dir_for_workers, worker_setup

from .._problem.fit_table import ENSEMBLE_LANES
from .lane_optimiser import EXTRA_ITERATIONS, fit_chunks
from .program import ensemble_program, lane_shapes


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


def _fit_task(fields, settings, models, U, data, max_iterations: int, cache_dir) -> dict:
    """One Dask task: ``ENSEMBLE_LANES`` fits (one chunk) on a worker, which builds the lane
    program once (from the exported-program store the client wrote, where it can see it)."""
    worker_setup(cache_dir)
    return fit_chunks(ensemble_program(fields, settings, models, lane_shapes(U, data)), U, data, max_iterations)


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
    shapes = lane_shapes(U[:ENSEMBLE_LANES], jax.tree_util.tree_map(lambda x: x[:ENSEMBLE_LANES], data))
    max_it = cal.max_iterations + EXTRA_ITERATIONS
    if cluster is None:
        out = fit_chunks(ensemble_program(fields, settings, models, shapes), U, data, max_it, progress, K)
    else:
        ensemble_program(fields, settings, models, shapes)  # exported (and stored) here, once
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
