"""The tasks a Dask worker runs: a chunk of a sweep through a compiled program.

The task carries a ``Program``, a picklable recipe for the compiled function (``factory(*args)``,
e.g. ``batched_simulator(effects, sensitivities, settings, n_z, True, models)``), not the compiled
function: each worker process builds it on its first chunk and keeps it in a module-level cache
for every later chunk. A jittable program is exported by the client once (``export_program``) and
the workers compile the exported module (or load it from the persistent compilation cache, whose
directory the task names); the host-level driver ``BatchedSimulator``
(``jaxdrum._execution.batch``) is rebuilt on each worker, which loads its stage programs from the
exported-program store next to that cache (``jaxdrum._execution.exported``) instead of tracing
them. ``evaluate_chunk`` is a pure function of the chunk's input arrays, so the scheduler may run
it anywhere and again after a worker is lost, with the same bits.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Mapping

import numpy as np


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


def identity(x):
    """``x``: the task that holds an exported program on the cluster, for the chunks to fetch."""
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


def evaluate_chunk(digest: str, program, cache_dir: str | None, arrays: Mapping[str, np.ndarray]):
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
