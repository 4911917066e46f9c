"""The lane program of an ensemble: the calibration's objective over ``ENSEMBLE_LANES`` fits at once.

``jax.vmap`` of the calibration's objective (``_least_squares.objective.evaluate``: residuals,
Jacobian, features and status of every experiment) over the lanes' parameters *and* data (a
bootstrap lane has its own heights), exported once (``jax.export``, in the store of exported
programs next to the compilation cache; ``jaxdrum._internal.lane_program``), so that cluster
workers load it instead of tracing the model. The program runs on one device: the same program
``shard_map``-ped over several host devices rounds the Jacobian differently, which would break the
bit-identity of in-process ensembles with the cluster's one-device tasks.
"""

from __future__ import annotations

import functools
import hashlib
from pathlib import Path

import jax
import numpy as np

from jaxdrum._internal import lane_program

from .._least_squares.objective import evaluate
from .._problem.fit_table import ENSEMBLE_LANES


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


@functools.cache
def ensemble_program(fields, settings, models, shapes: tuple):
    """evaluate((U, data)) over ``ENSEMBLE_LANES`` lanes: U (lanes, p), data a ``ProblemData``
    with a leading lane axis; ``shapes`` (``lane_shapes``: the tree structure and per-lane leaf
    shapes) fixes it. The exported program takes the flat list of leaves (``jax.export``
    serialises no custom pytree node); it runs on one device (module docstring)."""
    ev = jax.vmap(functools.partial(evaluate, fields=fields, settings=settings, models=models))
    treedef, leaf_shapes = shapes
    spec = [jax.ShapeDtypeStruct((ENSEMBLE_LANES,) + s, np.float64) for s in leaf_shapes]
    key = ("fit-ensemble", _fitting_digest(), fields, settings, models, str(treedef), leaf_shapes, ENSEMBLE_LANES)
    prog = lane_program(lambda leaves: ev(*jax.tree_util.tree_unflatten(treedef, leaves)), spec, key, 1)
    return lambda tree: prog(jax.tree_util.tree_leaves(tree))


def lane_shapes(U, data) -> tuple:
    """(tree structure, per-lane leaf shapes) of the lanes' (U, data): what fixes their program."""
    leaves, treedef = jax.tree_util.tree_flatten((U, data))
    return treedef, tuple(np.shape(x)[1:] for x in leaves)
