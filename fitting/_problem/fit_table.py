"""The ``[fit]`` and ``[compute]`` tables of a calibration file: keys, fitted parameters, ensembles.

``[fit]`` names the fitted inputs (``parameters``), the L-BFGS iterations before the
Levenberg-Marquardt polish (``max_iterations``) and the ensembles (``starts``, ``bootstrap``,
``seed``, ``[fit.box]``); ``[compute]`` where the ensembles run (``scheduler`` or ``workers``).
Each is validated with a one-line ``InputError`` naming the key, the value and the valid range.
"""

from __future__ import annotations

from jaxdrum import InputError
from jaxdrum._internal import Compute, did_you_mean, parse_compute

from .parameters import FITTABLE, canonical_parameter, to_unconstrained, unit

#: the keys of [fit]
FIT_KEYS = ("parameters", "max_iterations", "models", "starts", "bootstrap", "seed", "box")
#: [fit] keys that every pair of a comparison of models shares
COMMON_FIT_KEYS = ("max_iterations", "starts", "bootstrap", "seed", "box")
#: [compute] keys of ``jaxdrum run`` that a fit does not use
_RUN_ONLY_COMPUTE_KEYS = ("chunk_size", "stream", "csv")
#: fits per program of an ensemble (one chunk: one call of the lane program in-process, or one Dask task)
ENSEMBLE_LANES = 8


def parse_fit_table(table) -> tuple[tuple[str, ...], int]:
    """``parameters`` and ``max_iterations`` of ``[fit]`` (one pair of models), validated: (fields, max_iterations)."""
    if not isinstance(table, dict):
        raise InputError("fit must be a table [fit] with parameters = [...]")
    for key in table:
        if isinstance(table[key], dict) and key not in FIT_KEYS:
            raise InputError(
                f"[fit.{key}]: per-model parameter tables are read only with fit.models = [...] (a comparison of models); "
                "for one model give [fit] parameters = [...]"
            )
        if key not in FIT_KEYS:
            raise InputError(f"fit.{key}: unknown key{did_you_mean(key, FIT_KEYS)}; valid keys: {', '.join(FIT_KEYS)}")
    if "parameters" not in table:
        raise InputError(
            'fit.parameters: missing; give the inputs to fit, e.g. parameters = ["granular_viscosity", "friction"]'
        )
    names = table["parameters"]
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names:
        raise InputError(f"fit.parameters = {names!r}: must be a non-empty list of input names")
    fields = tuple(canonical_parameter(n) for n in names)
    for f in fields:
        if f not in FITTABLE:
            raise InputError(f"fit.parameters: {f!r} cannot be fitted; fittable inputs: {', '.join(FITTABLE)}")
    if len(set(fields)) != len(fields):
        raise InputError(f"fit.parameters = {names!r}: names the same input twice")
    max_it = table.get("max_iterations", 100)
    if isinstance(max_it, bool) or not isinstance(max_it, int) or not 0 <= max_it <= 100000:
        raise InputError(f"fit.max_iterations = {max_it!r}: must be an integer in [0, 100000]")
    return fields, max_it


#: (key, smallest value other than 0, largest value)
_ENSEMBLE_RANGES = {"starts": (2, 65536), "bootstrap": (10, 100000)}


def parse_ensembles(table: dict, fields, start) -> dict:
    """``starts``, ``bootstrap``, ``seed`` and ``[fit.box]`` of ``[fit]``, validated."""
    out = {}
    for key, (lo, hi) in _ENSEMBLE_RANGES.items():
        v = table.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, int) or not (v == 0 or lo <= v <= hi):
            raise InputError(f"fit.{key} = {v!r}: must be 0 (none) or an integer in [{lo}, {hi}]")
        out[key] = v
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise InputError(f"fit.seed = {seed!r}: must be an integer in [0, 2^32)")
    out["seed"] = seed
    box = table.get("box", {})
    if not isinstance(box, dict):
        raise InputError(f"fit.box = {box!r}: must be a table [fit.box] of parameter = [low, high] (SI units)")
    if box and not out["starts"]:
        raise InputError("fit.box: the box of a multi-start; give fit.starts = N too (or remove [fit.box])")
    pairs = []
    seen: dict[str, str] = {}
    for name, bounds in box.items():
        f = canonical_parameter(name, "fit.box")
        if f in seen:
            raise InputError(f"fit.box.{name}: names {f} again (as fit.box.{seen[f]}); give each parameter once")
        seen[f] = name
        if f not in fields:
            raise InputError(f"fit.box.{name}: not a fitted parameter; fitted: {', '.join(fields)}")
        if (
            not isinstance(bounds, list)
            or len(bounds) != 2
            or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)
            or not bounds[0] < bounds[1]
        ):
            raise InputError(f"fit.box.{name} = {bounds!r}: must be [low, high] with low < high ({unit(f)})")
        for b in bounds:
            try:
                to_unconstrained(f, b)
            except InputError as err:
                raise InputError(f"fit.box.{name}: {err}".replace("starting guess", "bound")) from None
        pairs.append((f, (float(bounds[0]), float(bounds[1]))))
    out["box"] = tuple(pairs)
    return out


def parse_fit_compute(scene) -> Compute:
    """The ``[compute]`` table of a fit (where its ensembles run), validated."""
    table = scene.extra.get("compute")
    compute = parse_compute(table)
    for key in _RUN_ONLY_COMPUTE_KEYS:
        if isinstance(table, dict) and key in table:
            raise InputError(
                f"compute.{key}: not used by a fit (its ensembles run {ENSEMBLE_LANES} fits per task); "
                "keep scheduler or workers"
            )
    return compute
