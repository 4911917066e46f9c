"""Batched jobs on a Dask cluster: the sweep's fixed-size chunks as Dask tasks.

A batch is cut into the same padded chunks as ``run_batched`` (``jaxdrum._execution.sweep``): every
chunk has ``chunk_length(N, chunk_size)`` lanes, the last padded with case 0. Each chunk is one
task, ``jaxdrum._execution.tasks.evaluate_chunk(digest, program, cache_dir, arrays)``, a pure
function of the chunk's input arrays, so the scheduler may run it anywhere, run it again after a
worker is lost (Dask reschedules the tasks of a dead worker; ``retries`` re-runs a task that
raised) and the result is the same. Results are put back in case order whatever order the chunks
finish in; since lanes do not interact and every chunk is the same XLA program on the same
inputs, the outputs are bit-identical to the in-process run (for the same chunk size; tested).

Submission is windowed: at most a few chunks per worker thread are in flight, new ones are sent
as results come back, so neither the client nor the scheduler holds the whole sweep.
"""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from .._errors import InputError
from .compute import Compute
from .tasks import Program, evaluate_chunk, export_program, identity

#: seconds to wait for a scheduler to answer before giving up (``--scheduler``)
CONNECT_TIMEOUT = 5.0
#: chunks in flight per worker thread
WINDOW_PER_THREAD = 4


class Cluster:
    """A connection to a Dask cluster: a running scheduler (``scheduler``) or a local cluster of
    ``workers`` processes with one thread each, started here and closed on exit. Use as a context
    manager; an unreachable scheduler raises ``InputError`` (one line naming the address) within
    ``timeout`` seconds."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None, timeout: float | None = None):
        if (scheduler is None) == (workers is None):
            raise ValueError("give exactly one of scheduler and workers")
        self.scheduler, self.workers = scheduler, workers
        self.timeout = CONNECT_TIMEOUT if timeout is None else timeout
        self.client = None
        self._local = None

    @classmethod
    def from_compute(cls, compute: Compute) -> Cluster:
        return cls(compute.scheduler, compute.workers)

    def __enter__(self) -> Cluster:
        import distributed

        if self.scheduler is not None:
            try:
                self.client = distributed.Client(self.scheduler, timeout=self.timeout)
            except (OSError, TimeoutError, ValueError) as err:
                reason = str(err).split("\n")[0] or type(err).__name__
                raise InputError(
                    f"{self.scheduler}: cannot reach a Dask scheduler there within {self.timeout:g} s ({reason}); "
                    "start one (`dask scheduler`) or give another --scheduler address"
                ) from None
        else:
            self._local = distributed.LocalCluster(
                n_workers=self.workers,
                threads_per_worker=1,
                processes=True,
                dashboard_address=":0",
                silence_logs=logging.ERROR,
            )
            self.client = distributed.Client(self._local)
        return self

    def __exit__(self, *exc) -> None:
        if self.client is not None:
            self.client.close()
        if self._local is not None:
            self._local.close()
        self.client = self._local = None

    @property
    def dashboard_link(self) -> str | None:
        """The Dask dashboard's address, or None where the scheduler serves none (no bokeh)."""
        try:
            if "dashboard" not in self.client.scheduler_info().get("services", {}):
                return None
            return self.client.dashboard_link
        except Exception:  # noqa: BLE001  (an informational line only)
            return None

    @property
    def n_threads(self) -> int:
        return max(1, sum(self.client.nthreads().values()))

    def map_chunks(
        self,
        program: Program,
        chunks: Iterable[tuple[int, Mapping[str, np.ndarray]]],
        n_chunks: int,
        progress: bool | None = None,
        desc: str = "",
        chunk: int | None = None,
    ) -> Iterator[tuple[int, Any]]:
        """Evaluate ``program`` on each ``(index, padded input arrays)`` of ``chunks``; yield
        ``(index, NumPy output pytree)`` as chunks finish (any order). At most
        ``WINDOW_PER_THREAD`` chunks per worker thread are in flight; ``chunks`` is consumed lazily.
        ``chunk`` (lanes per chunk) lets the program be exported once here (``export_program``)."""
        cache_dir = cache_dir_for_workers()
        token = uuid.uuid4().hex[:12]
        exported = export_program(program, chunk) if chunk is not None else None
        if exported is not None:
            # the program is a task of its own (recomputable if the worker holding it is lost);
            # each worker fetches it once and keeps the compiled program (jaxdrum._execution.tasks)
            digest = exported[0]
            payload = self.client.submit(identity, exported[1], key=f"jaxdrum-program-{digest}-{token}", retries=2)
        else:
            # a host-level driver travels as its recipe, named by its pickle, so that every run of
            # the same program reuses what the workers built
            import hashlib
            import pickle

            digest, payload = f"program-{hashlib.sha256(pickle.dumps(program)).hexdigest()[:16]}", program
        tasks = ((c, (digest, payload, cache_dir, dict(arrays))) for c, arrays in chunks)
        try:
            yield from self.map_tasks(evaluate_chunk, tasks, n_chunks, progress, desc, name="chunk")
        finally:
            if not isinstance(payload, Program):
                payload.release()

    def map_tasks(
        self,
        fn: Callable,
        tasks: Iterable[tuple[int, tuple]],
        n_tasks: int,
        progress: bool | None = None,
        desc: str = "",
        name: str | None = None,
    ) -> Iterator[tuple[int, Any]]:
        """Evaluate ``fn(*args)`` for each ``(index, args)`` of ``tasks`` on the cluster; yield
        ``(index, result)`` as tasks finish (any order). ``fn`` must be a pure, module-level
        (picklable) function: a task whose worker is lost is run again elsewhere (Dask reschedules
        it; ``retries=2`` re-runs one that raised), so it may run more than once, and its result
        is used once. At most ``WINDOW_PER_THREAD`` tasks per worker thread are in flight;
        ``tasks`` is consumed lazily. A tqdm bar over finished tasks is shown when ``progress``
        (default: more than 4 tasks). ``args`` may hold Dask futures (resolved on the worker).
        ``name`` names the tasks on the dashboard (``jaxdrum-<name>-...``; default: ``fn``'s)."""
        import distributed

        token = uuid.uuid4().hex[:12]
        name = name or getattr(fn, "__name__", "task").strip("_")
        window = max(2, WINDOW_PER_THREAD * self.n_threads)
        source = iter(tasks)
        index_of: dict[str, int] = {}
        done = distributed.as_completed(loop=self.client.loop)

        def submit_next() -> bool:
            try:
                c, args = next(source)
            except StopIteration:
                return False
            fut = self.client.submit(fn, *args, key=f"jaxdrum-{name}-{token}-{c}", retries=2)
            index_of[fut.key] = c
            done.add(fut)
            return True

        for _ in range(window):
            if not submit_next():
                break
        bar = None
        if progress if progress is not None else n_tasks > 4:
            from tqdm.auto import tqdm

            bar = tqdm(total=n_tasks, desc=desc, unit=name)
        try:
            for fut in done:
                out = fut.result()
                c = index_of.pop(fut.key)
                fut.release()
                if bar is not None:
                    bar.update(1)
                submit_next()
                yield c, out
        finally:
            if bar is not None:
                bar.close()
            for fut in list(done.futures):
                fut.cancel()


def run_batched_on(
    cluster: Cluster, program: Program, inputs, chunk_size: int = 256, progress: bool | None = None
) -> dict:
    """``run_batched`` on a cluster: the output pytree (NumPy leaves of leading dimension N, case
    order) of ``program`` over ``inputs``, bit-identical to ``run_batched(program.build(), ...)``."""
    import jax

    from .sweep import chunk_inputs, chunk_length, input_arrays

    arrays, n = input_arrays(inputs)
    chunk = chunk_length(n, chunk_size)
    n_chunks = -(-n // chunk)
    chunks = ((c, chunk_inputs(arrays, c * chunk, min((c + 1) * chunk, n), chunk)) for c in range(n_chunks))
    pieces: dict[int, Any] = {}
    for c, out in cluster.map_chunks(program, chunks, n_chunks, progress, f"{n} cases", chunk):
        if c in pieces:  # (a chunk is yielded once; a re-run after a lost worker replaces nothing)
            raise RuntimeError(f"chunk {c} returned twice")
        m = min(chunk, n - c * chunk)
        pieces[c] = jax.tree_util.tree_map(lambda x, m=m: np.asarray(x)[:m], out)
    missing = sorted(set(range(n_chunks)) - set(pieces))
    if missing:
        raise RuntimeError(f"chunks {missing[:5]} never returned")
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *(pieces[c] for c in range(n_chunks)))


def cache_dir_for_workers() -> str:
    """The compilation-cache directory the tasks name (this process's, else ``$JAXDRUM_CACHE_DIR``)."""
    from .._setup import default_cache_dir, enabled_cache_dir

    return enabled_cache_dir() or os.fspath(default_cache_dir())


def connect(compute: Compute, quiet: bool = False):
    """A context manager: a connected ``Cluster`` for ``compute`` (its dashboard link printed
    unless ``quiet``), or None for in-process."""
    import contextlib
    import sys

    if compute.in_process:
        return contextlib.nullcontext(None)

    @contextlib.contextmanager
    def session():
        with Cluster.from_compute(compute) as cluster:
            if not quiet:
                where = compute.scheduler or f"local cluster of {compute.workers} worker processes"
                link = cluster.dashboard_link
                print(f"jaxdrum: on {where}" + (f"; dashboard: {link}" if link else ""), file=sys.stderr)
            yield cluster

    return session()
