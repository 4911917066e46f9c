"""Batched evaluation: one compiled, vmapped call per fixed-size chunk, padded so that a sweep
of any length compiles once, with a progress bar over chunks."""

from __future__ import annotations

import jax
import numpy as np

from .._inputs.params import INPUT_FIELDS, Inputs


def chunk_length(n: int, chunk_size: int) -> int:
    """Cases per chunk for a batch of ``n``: ``min(chunk_size, next power of two >= n)``, so that
    sweeps of nearby sizes share one compiled program."""
    return max(1, min(chunk_size, 1 << (n - 1).bit_length()))


def input_arrays(inputs: Inputs) -> tuple[dict[str, np.ndarray], int]:
    """The (N,) float64 arrays of ``inputs`` (scalars broadcast) and N."""
    arrays = {f: np.atleast_1d(np.asarray(getattr(inputs, f), np.float64)) for f in INPUT_FIELDS}
    n = max(a.shape[0] for a in arrays.values())
    return {f: np.broadcast_to(a, (n,)) for f, a in arrays.items()}, n


def pad_chunk(cases: dict[str, np.ndarray], chunk: int, first: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A chunk of ``chunk`` lanes: the (m,) arrays ``cases`` (m <= chunk), padded by repeating the
    (1,) arrays ``first`` (the batch's case 0)."""
    m = next(iter(cases.values())).shape[0]
    if m == chunk:
        return {f: np.ascontiguousarray(a) for f, a in cases.items()}
    return {f: np.concatenate([a, np.repeat(first[f][:1], chunk - m)]) for f, a in cases.items()}


def chunk_inputs(arrays: dict[str, np.ndarray], lo: int, hi: int, chunk: int) -> dict[str, np.ndarray]:
    """Cases ``lo:hi`` of the (N,) ``arrays`` as one chunk of ``chunk`` lanes, padded with case 0."""
    return pad_chunk({f: a[lo:hi] for f, a in arrays.items()}, chunk, {f: a[:1] for f, a in arrays.items()})


def run_batched(fn, inputs: Inputs, chunk_size: int = 256, progress: bool | None = None):
    """Evaluate the vmapped, jitted ``fn`` over the (N,) arrays of ``inputs`` in chunks.

    Chunks hold ``chunk_length(N, chunk_size)`` cases and the last one is padded by repeating case 0,
    so every call has the same shape and ``fn`` is traced once. Memory stays bounded by ``chunk_size``
    cases. Lanes do not interact: a failing case reports its own status and leaves the others
    unchanged (so the padding does not change any case's result, and a cluster run,
    ``jaxdrum._execution.cluster``, that evaluates the same chunks elsewhere is bit-identical).

    Args:
        fn: a function of ``Inputs`` of (chunk,) arrays returning a pytree of (chunk, ...) arrays.
        inputs: ``Inputs`` of (N,) float64 arrays (SI units).
        chunk_size: cases per call.
        progress: show a progress bar (default: for more than 4 chunks).

    Returns:
        The output pytree with NumPy leaves of leading dimension N, in case order.
    """
    arrays, n = input_arrays(inputs)
    chunk = chunk_length(n, chunk_size)
    n_chunks = -(-n // chunk)
    show = progress if progress is not None else n_chunks > 4
    iterator = range(n_chunks)
    if show:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"{n} cases", unit="chunk")
    if getattr(fn, "host_driven", False):
        return _run_two_pass(fn, arrays, n, chunk, iterator)
    pieces = []
    for c in iterator:
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        out = jax.device_get(fn(Inputs(**chunk_inputs(arrays, lo, hi, chunk))))
        pieces.append(jax.tree_util.tree_map(lambda x, m=hi - lo: np.asarray(x)[:m], out))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)


def _run_two_pass(fn, arrays, n, chunk, iterator):
    """A host-level driver (``jaxdrum.BatchedSimulator``): its primary pass over every chunk, then
    the lanes of the whole batch that need the fallback tiers, re-solved together (in groups
    whose size does not depend on the batch, so the bits are those of the chunk-by-chunk
    ``fn(chunk)`` a cluster task runs, and the cost is that of the hard lanes, not of the
    chunks they fall in)."""
    from .batch import scatter

    pieces, hard, hints = [], [], []
    for c in iterator:
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        out, lanes = fn.first_pass(Inputs(**chunk_inputs(arrays, lo, hi, chunk)))
        lanes = lanes[lanes < hi - lo]  # (padding lanes are copies of case 0)
        pieces.append(jax.tree_util.tree_map(lambda x, m=hi - lo: np.asarray(x)[:m], out))
        if lanes.size:
            hard.append(lanes + lo)
            hints.append(fn.hint(out, lanes))
    out = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)
    if hard:
        hard, hints = np.concatenate(hard), np.concatenate(hints)
        scatter(out, hard, fn.resolve(Inputs(**{f: a[hard] for f, a in arrays.items()}), hints))
    return out
