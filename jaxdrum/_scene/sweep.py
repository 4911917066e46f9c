"""The ``[sweep]`` table: lists of values per scene key, combined as a grid (every combination, in
C order) or zipped (case i takes the i-th value of every list), or a case table
(``jaxdrum._scene.cases``)."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from .._errors import InputError
from .._inputs.validate import number, show
from .cases import CaseTable, read_case_table
from .keys import INPUT_KEYS, MAX_CASES, SPEED_KEYS, SWEEPABLE, check_column, check_key, not_sweepable


def _sweep_entries(table: Mapping) -> dict[str, Any]:
    """Flatten ``"operation.fill" = [...]`` and ``[sweep.operation] fill = [...]`` to ``table.key``."""
    entries: dict[str, Any] = {}
    for key, value in table.items():
        if key == "mode":
            continue
        if isinstance(value, dict) and key == "model":
            for name, sub in value.items():
                for k, v in sub.items() if isinstance(sub, dict) else [("", sub)]:
                    entries[f"model.{name}.{k}"] = v
        elif isinstance(value, dict) and key in INPUT_KEYS:
            for sub, v in value.items():
                entries[f"{key}.{sub}"] = v
        else:
            entries[key] = value
    return entries


def _list_values(key: str, values: list) -> list[float]:
    """The numbers of the TOML sweep list ``values`` of scene key ``key``, checked: type by type,
    then the ranges as one array (the same messages as one value at a time)."""
    label = lambda i: f'sweep."{key}"[{i}]'
    try:
        arr = np.asarray(values, np.float64) if all(type(v) is float or type(v) is int for v in values) else None
    except OverflowError:  # an integer beyond float64: the loop below says which
        arr = None
    if arr is None:
        out = []
        for i, v in enumerate(values):
            out.append(number(label(i), v))
            check_key(key, v, label(i))
        return out
    check_column(key, arr, label, lambda i: values[i])
    return arr.tolist()


def parse_sweep(table: Mapping, source: str | None = None) -> tuple[str, dict[str, list[float]], CaseTable | None]:
    """Validate the ``[sweep]`` table.

    Args:
        table: ``mode`` (``"grid"``, the default, or ``"zip"``) and either lists of values per
            swept key (``"operation.fill" = [...]`` or ``[sweep.operation] fill = [...]``) or
            ``cases = "cases.csv"`` (a case table, ``read_case_table``).
        source: the scene file's path, if any (a case table's path is relative to it).

    Returns:
        The mode, ``"table.key" -> values`` (SI units, in the order given) and the case table
        read, if any (its mode is ``"zip"``).

    Raises:
        InputError: an unknown mode, a key that is not sweepable, an empty list or a value that is
            not a number or out of range, both speed keys, lists of unequal length under zip,
            lists beside a case table, more than ``MAX_CASES`` cases.
    """
    mode = table.get("mode", "grid")
    if mode not in ("grid", "zip"):
        raise InputError(f'sweep.mode = {show(mode)}: must be "grid" or "zip"')
    sweep: dict[str, list[float]] = {}
    cases = None
    entries = _sweep_entries(table)
    if "cases" in entries:
        lists = [k for k in entries if k != "cases"]
        if lists:
            raise InputError(
                f"sweep: give the swept keys either as columns of sweep.cases or as lists, not both (lists: {', '.join(lists)})"
            )
        if "mode" in table and mode != "zip":
            raise InputError(f'sweep.mode = {show(mode)}: a case table (sweep.cases) is one case per row: mode "zip"')
        cases, sweep = read_case_table(entries["cases"], source)
        mode = "zip"
    for key, values in entries.items():
        if cases is not None:
            break
        if key not in SWEEPABLE:
            raise not_sweepable(key, f'sweep."{key}"')
        if not isinstance(values, list) or not values:
            raise InputError(f'sweep."{key}" = {show(values)}: must be a non-empty list of numbers')
        sweep[key] = _list_values(key, values)
    if all(k in sweep for k in SPEED_KEYS):
        raise InputError('sweep: give either "operation.speed" or "operation.critical_speed_fraction", not both')
    if mode == "zip" and len({len(v) for v in sweep.values()}) > 1:
        lens = ", ".join(f"{k}: {len(v)}" for k, v in sweep.items())
        raise InputError(f'sweep: mode "zip" needs lists of equal length, got {lens}')
    n = math.prod(len(v) for v in sweep.values()) if mode == "grid" else len(next(iter(sweep.values()), []))
    if n > MAX_CASES:
        raise InputError(f'sweep: {n} cases (mode "{mode}"), more than the limit of {MAX_CASES}; split the sweep')
    return mode, sweep, cases
