"""Batched jobs on a Dask cluster: the sweep's fixed-size chunks as Dask tasks.

A batch is cut into the same padded chunks as ``run_batched`` (``jaxdrum._execution.sweep``): every chunk
has ``chunk_length(N, chunk_size)`` lanes, the last padded with case 0. Each chunk is one task,
``_evaluate_chunk(program, cache_dir, arrays)``, a pure function of the chunk's input arrays, so
the scheduler may run it anywhere, run it again after a worker is lost (Dask reschedules the tasks
of a dead worker; ``retries`` re-runs a task that raised) and the result is the same. The task
carries a ``Program``, a picklable recipe for the compiled function (``factory(*args)``, e.g.
``batched_simulator(effects, sensitivities, settings, n_z, True, models)``), not the compiled
function: each worker process builds it on its first chunk and keeps it in a module-level cache
for every later chunk. A jittable program is exported here once (``export_program``) and the
workers compile the exported module (or load it from the persistent compilation cache, whose
directory the task names); the host-level driver ``BatchedSimulator`` (``jaxdrum._execution.batch``) is
rebuilt on each worker, which loads its stage programs from the exported-program store next to
that cache (``jaxdrum._execution.exported``) instead of tracing them, where the client wrote them. Results
are put back in case order whatever order the chunks finish in; since lanes do not interact and every chunk is the same XLA program on the same inputs, the
outputs are bit-identical to the in-process run (for the same chunk size; tested).

Submission is windowed: at most a few chunks per worker thread are in flight, new ones are sent
as results come back, so neither the client nor the scheduler holds the whole sweep.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import uuid
from collections.abc import Callable, Iterable, Iterator, Mapping
from typing import Any

import numpy as np

from .._errors import InputError

#: keys of a scene's ``[compute]`` table
COMPUTE_KEYS = ("scheduler", "workers", "chunk_size", "stream", "csv")
#: seconds to wait for a scheduler to answer before giving up (``--scheduler``)
CONNECT_TIMEOUT = 5.0
#: chunks in flight per worker thread
WINDOW_PER_THREAD = 4
#: default cases per task of a sweep on a cluster (``task_chunk``): measured in
#: benchmarks/results/cluster.md on a 2-core machine, 19.5 ms of overhead per task against 96 us of
#: work per case and worker, i.e. 2 % of a task's time at 8192 cases (28 % at 512)
CLUSTER_CHUNK = 8192


@dataclasses.dataclass(frozen=True)
class Compute:
    """Where and how a batched job runs (``[compute]`` table, ``--scheduler`` / ``--workers``).

    Attributes:
        scheduler: address of a running ``dask.distributed`` scheduler (``tcp://host:8786``).
        workers: number of local worker processes (one thread each) to start instead.
        chunk_size: cases per task (default: ``task_chunk``).
        stream: write results chunk by chunk to ``results.zarr`` (default: above
            ``STREAM_THRESHOLD`` cases, see ``jaxdrum._outputs.stream``).
        csv: also write ``results.csv`` for a streamed run (default: only up to ``CSV_LIMIT`` cases).
    """

    scheduler: str | None = None
    workers: int | None = None
    chunk_size: int | None = None
    stream: bool | None = None
    csv: bool | None = None

    @property
    def in_process(self) -> bool:
        return self.scheduler is None and self.workers is None


def parse_compute(table: Any) -> Compute:
    """Validate a ``[compute]`` table; ``InputError`` with one line naming the key."""
    from .._errors import did_you_mean

    if table is None:
        return Compute()
    if not isinstance(table, dict):
        raise InputError(f"compute = {table!r}: must be a table [compute]")
    kw: dict[str, Any] = {}
    for key, v in table.items():
        if key not in COMPUTE_KEYS:
            raise InputError(
                f"compute.{key}: unknown key{did_you_mean(key, COMPUTE_KEYS)}; valid keys: {', '.join(COMPUTE_KEYS)}"
            )
        if key == "scheduler":
            if not isinstance(v, str) or not v.strip():
                raise InputError(f'compute.scheduler = {v!r}: must be a scheduler address such as "tcp://host:8786"')
        elif key in ("workers", "chunk_size"):
            hi = 4096 if key == "workers" else 1 << 20
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= hi:
                raise InputError(f"compute.{key} = {v!r}: must be an integer in [1, {hi}]")
        elif not isinstance(v, bool):
            raise InputError(f"compute.{key} = {v!r}: must be true or false")
        kw[key] = v
    if "scheduler" in kw and "workers" in kw:
        raise InputError("compute: give either scheduler (a running cluster) or workers (a local one), not both")
    return Compute(**kw)


def task_chunk(scene, compute: Compute) -> int:
    """Cases per cluster task of a scene's sweep: ``[compute] chunk_size``, else the scene's
    ``[simulate] chunk_size`` where it sets one, else ``CLUSTER_CHUNK`` rounded down to a
    multiple of the scene's default chunk. The default runs the in-process programs (a chunk of
    more than ``PROGRAM_LANES`` cases per device is run as programs of that many lanes,
    ``jaxdrum._execution.batch``), so its results are bit-identical to the in-process run (tested)."""
    if compute.chunk_size is not None:
        return compute.chunk_size
    chunk = scene.chunk_cases
    if scene.chunk_size is not None:
        return chunk
    return max(chunk, CLUSTER_CHUNK // chunk * chunk)


def scene_compute(scene, scheduler: str | None = None, workers: int | None = None) -> Compute:
    """The scene's ``[compute]`` table with the command line's ``--scheduler`` / ``--workers``
    (which replace the table's) applied."""
    compute = parse_compute(scene.extra.get("compute"))
    if scheduler is not None or workers is not None:
        compute = dataclasses.replace(compute, scheduler=scheduler, workers=workers)
    return compute


def add_cluster_arguments(parser, devices: bool = True) -> None:
    """--scheduler / --workers of a command whose batches run on a Dask cluster (``jaxdrum run``,
    ``sensitivity``, ``fit``) and, with ``devices``, --devices (the host devices a chunk is
    sharded over)."""
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scheduler", metavar="ADDRESS", help="run on a running Dask scheduler (tcp://host:8786)")
    where.add_argument(
        "--workers", type=int, metavar="N", help="run on a local Dask cluster of N worker processes (1 thread each)"
    )
    if devices:
        parser.add_argument(
            "--devices",
            type=int,
            metavar="N",
            default=None,
            help="XLA host devices to split this machine's CPU into, each chunk sharded over them "
            "(default: one per core, or $JAXDRUM_DEVICES)",
        )


# --------------------------------------------------------------------------- the task
@dataclasses.dataclass(frozen=True)
class Program:
    """A compiled batched function described by how to build it: ``factory(*args)`` (picklable:
    a module-level function and hashable, picklable arguments), a jitted function of ``Inputs``
    of (chunk,) arrays. Built once per process."""

    factory: Callable
    args: tuple = ()

    def build(self):
        fn = _BUILT.get(self)
        if fn is None:
            fn = _BUILT[self] = self.factory(*self.args)
        return fn


_BUILT: dict[Program, Callable] = {}
#: this process's compiled programs by digest (on a worker: every chunk after the first reuses its program)
_PROGRAMS: dict[str, Callable] = {}
#: chunks this process evaluated, by program digest (the tests read it from the workers)
CHUNKS_EVALUATED: dict[str, int] = {}
#: programs this process exported: (Program, chunk) -> (digest, serialized jax.export.Exported)
_EXPORTS: dict[tuple[Program, int], tuple[str, bytes]] = {}


def export_program(program: Program, chunk: int) -> tuple[str, bytes] | None:
    """``program`` for (chunk,) inputs as a serialized ``jax.export.Exported`` (StableHLO) and
    its SHA-256, so that workers compile it (or load it from the persistent cache) without
    tracing the model again; None where it cannot be exported (the workers then build
    ``program`` themselves). A function of a dict of input arrays, returning the output pytree."""
    key = (program, chunk)
    if key not in _EXPORTS:
        import hashlib

        import jax

        from .._inputs.params import INPUT_FIELDS, Inputs

        fn = program.build()
        if getattr(fn, "host_driven", False):
            # a host-level driver (``jaxdrum._execution.batch.BatchedSimulator``) is no single program: its
            # workers load its stage programs from the exported-program store (``jaxdrum._execution.exported``)
            return None
        spec = {f: jax.ShapeDtypeStruct((chunk,), np.float64) for f in INPUT_FIELDS}
        try:
            blob = bytes(jax.export.export(jax.jit(lambda d: fn(Inputs(**d))))(spec).serialize())
        except (ImportError, ValueError, TypeError, NotImplementedError):
            return None
        _EXPORTS[key] = (hashlib.sha256(blob).hexdigest()[:16], blob)
    return _EXPORTS[key]


def _identity(x):
    return x


def worker_setup(cache_dir: str | None) -> None:
    """A worker process's first task: the compilation cache the client names (its own default
    where that directory does not exist there) and, where ``$JAXDRUM_DEVICES`` is set in the
    worker's environment, that many host devices (``jaxdrum.use_host_devices``; a worker with
    several devices shards each chunk over them, with the same bits). Idempotent."""
    from .._setup import enable_compilation_cache
    from .batch import use_host_devices

    if os.environ.get("JAXDRUM_DEVICES"):
        use_host_devices()
    if cache_dir is not None:
        try:
            enable_compilation_cache(cache_dir)
        except OSError:  # a remote worker without that directory: its own default cache
            enable_compilation_cache()


def _evaluate_chunk(digest: str, program, cache_dir: str | None, arrays: Mapping[str, np.ndarray]):
    """One chunk: the program (``digest``; ``program``: serialized ``Exported`` bytes or a
    ``Program``) on the padded (chunk,) float64 input ``arrays`` -> NumPy output pytree (all
    lanes, padding included). Pure: the same arguments give the same bits."""
    import jax

    fn = _PROGRAMS.get(digest)
    if fn is None:
        from .._inputs.params import Inputs

        worker_setup(cache_dir)
        if isinstance(program, Program):
            built = program.build()
            fn = lambda d: built(Inputs(**d))
        else:
            fn = jax.jit(jax.export.deserialize(bytearray(program)).call)
        _PROGRAMS[digest] = fn
    out = jax.device_get(fn({k: np.asarray(v, np.float64) for k, v in arrays.items()}))
    CHUNKS_EVALUATED[digest] = CHUNKS_EVALUATED.get(digest, 0) + 1
    return jax.tree_util.tree_map(np.asarray, out)


# --------------------------------------------------------------------------- the cluster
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
            # each worker fetches it once and keeps the compiled program in _PROGRAMS
            digest = exported[0]
            payload = self.client.submit(_identity, exported[1], key=f"jaxdrum-program-{digest}-{token}", retries=2)
        else:
            # a host-level driver travels as its recipe, named by its pickle, so that every run of
            # the same program reuses what the workers built
            import hashlib
            import pickle

            digest, payload = f"program-{hashlib.sha256(pickle.dumps(program)).hexdigest()[:16]}", program
        tasks = ((c, (digest, payload, cache_dir, dict(arrays))) for c, arrays in chunks)
        try:
            yield from self.map_tasks(_evaluate_chunk, tasks, n_chunks, progress, desc, name="chunk")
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
