"""Case tables: ``[sweep] cases = "cases.csv"``, a CSV file of one column per scene key and one row
per case, read with pandas' C parser and validated column by column like a sweep list."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .._errors import InputError
from .._inputs.validate import show
from .keys import MAX_CASES, SPEED_KEYS, SWEEPABLE, check_column, not_sweepable

#: name of the case table in an output directory (results.json's scene refers to it)
CASES_FILE = "cases.csv"


@dataclasses.dataclass(frozen=True)
class CaseTable:
    """A case table as read: its path and its bytes (``[sweep] cases``)."""

    path: str
    data: bytes = dataclasses.field(repr=False)


def read_case_table(value, source: str | None = None) -> tuple[CaseTable, dict[str, list[float]]]:
    """Read ``[sweep] cases = "cases.csv"``: one column per scene key (the dotted keys of the sweep
    lists, e.g. ``material.granular_viscosity``), one row per case.

    Args:
        value: the path as written in the scene; relative to the scene file, else to the working
            directory.
        source: the scene file's path, if any.

    Returns:
        The ``CaseTable`` (path and bytes read) and ``"table.key" -> values`` (SI units) in column
        order.

    Raises:
        InputError: one line naming the file, and the column and row where a cell is at fault: a
            path that is not a .csv file or cannot be read, not UTF-8, no columns or rows, an
            unknown or repeated column, both speed columns, a cell that is not a number or out of
            range, more than ``MAX_CASES`` rows.
    """
    import csv
    import io

    what = f"sweep.cases = {show(value)}"
    if not isinstance(value, str) or not value.strip():
        raise InputError(f"{what}: must be the path of a CSV file (one column per scene key, one row per case)")
    path = Path(value)
    if not path.is_absolute() and source is not None:
        path = Path(source).parent / path
    if path.suffix.lower() != ".csv":
        raise InputError(f"{what}: a case table is a .csv file (one column per scene key, one row per case)")
    try:
        data = path.read_bytes()
    except OSError as err:
        raise InputError(f"{what}: cannot read {path} ({err.strerror or err})") from None
    try:
        text_head = data.split(b"\n", 1)[0].decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise InputError(f"{what}: {path} is not a UTF-8 text file (byte {err.start})") from None
    names = [c.strip() for c in next(csv.reader([text_head]), [])]
    if not names or not any(names):
        raise InputError(f"{what}: {path} is empty; its first line names the columns (scene keys)")
    for j, name in enumerate(names):
        if name not in SWEEPABLE:
            raise not_sweepable(name, f'{what}: column {j + 1} "{name}"')
        if names.index(name) != j:
            raise InputError(f'{what}: column "{name}" appears twice (columns {names.index(name) + 1} and {j + 1})')
    if all(k in names for k in SPEED_KEYS):
        raise InputError(
            f'{what}: give either a column "operation.speed" or "operation.critical_speed_fraction", not both'
        )
    import pandas as pd

    try:
        df = pd.read_csv(
            io.BytesIO(data),
            header=0,
            names=names,
            index_col=False,  # (else a row with a cell too many turns the first column into an index)
            encoding="utf-8-sig",
            skipinitialspace=True,
            keep_default_na=False,
            na_values=[],
            engine="c",
        )
    except (ValueError, pd.errors.ParserError, UnicodeDecodeError) as err:  # (a row with too many cells: its line)
        raise InputError(f"{what}: {path}: {str(err).strip().splitlines()[0]}") from None
    if len(df) == 0:
        raise InputError(f"{what}: {path} has no rows (one row per case)")
    if len(df) > MAX_CASES:
        raise InputError(f"{what}: {len(df)} cases, more than the limit of {MAX_CASES}; split the table")
    where = lambda i, name: f'{what}, row {i + 1} (case {i}), column "{name}"'
    sweep: dict[str, list[float]] = {}
    for name in names:
        col = df[name]
        if col.dtype.kind in "iuf":
            arr = col.to_numpy(np.float64)
        else:  # text in the column: the first cell that is not a number
            conv = pd.to_numeric(col, errors="coerce").to_numpy(np.float64)
            i = int(np.argmax(np.isnan(conv))) if np.isnan(conv).any() else 0
            cell = col.iloc[i]
            got = "an empty cell" if isinstance(cell, str) and not cell.strip() else f"{_type_of(cell)} {show(cell)}"
            raise InputError(f"{where(i, name)}: must be a number, got {got}")
        if np.isnan(arr).any():
            i = int(np.argmax(np.isnan(arr)))
            raise InputError(f"{where(i, name)} = nan: must be a number, got NaN (every case needs a value)")
        check_column(name, arr, lambda i, n=name: where(i, n), lambda i, a=arr: float(a[i]))
        sweep[name] = arr.tolist()
    return CaseTable(str(path), data), sweep


def _type_of(cell) -> str:
    if isinstance(cell, (bool, np.bool_)):
        return "a boolean"
    return "the text" if isinstance(cell, str) else type(cell).__name__
