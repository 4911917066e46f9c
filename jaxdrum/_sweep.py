"""Batched evaluation: one compiled, vmapped call per fixed-size chunk, padded so that a sweep
of any length compiles once, with a progress bar over chunks."""

from __future__ import annotations

import jax
import numpy as np

from ._params import INPUT_FIELDS, Inputs


def run_batched(fn, inputs: Inputs, chunk_size: int = 256, progress: bool | None = None):
    """Evaluate the vmapped, jitted ``fn`` over the (N,) arrays of ``inputs`` in chunks.

    Chunks hold ``min(chunk_size, next power of two >= N)`` cases and the last one is padded by
    repeating the first case, so every call has the same shape and ``fn`` is traced once. Memory stays bounded by ``chunk_size`` cases. Returns the output
    pytree with NumPy leaves of leading dimension N. Lanes do not interact: a failing case
    reports its own status and leaves the others unchanged.
    """
    arrays = {f: np.atleast_1d(np.asarray(getattr(inputs, f), np.float64)) for f in INPUT_FIELDS}
    n = max(a.shape[0] for a in arrays.values())
    arrays = {f: np.broadcast_to(a, (n,)) for f, a in arrays.items()}
    # pad to a power of two below chunk_size: sweeps of nearby sizes share one compiled program
    chunk = max(1, min(chunk_size, 1 << (n - 1).bit_length()))
    n_chunks = -(-n // chunk)
    show = progress if progress is not None else n_chunks > 4
    iterator = range(n_chunks)
    if show:
        from tqdm.auto import tqdm

        iterator = tqdm(iterator, desc=f"{n} cases", unit="chunk")
    pieces = []
    for c in iterator:
        lo, hi = c * chunk, min((c + 1) * chunk, n)
        idx = np.arange(lo, lo + chunk)
        idx[hi - lo :] = 0  # pad with case 0
        batch = Inputs(**{f: a[idx] for f, a in arrays.items()})
        out = jax.device_get(fn(batch))
        pieces.append(jax.tree_util.tree_map(lambda x, m=hi - lo: np.asarray(x)[:m], out))
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)
