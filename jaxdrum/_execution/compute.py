"""Where a batched job runs: the ``[compute]`` table of a scene, the ``--scheduler`` / ``--workers``
/ ``--devices`` options of the commands, and the cases per cluster task."""

from __future__ import annotations

import dataclasses
from typing import Any

from .._errors import InputError

#: keys of a scene's ``[compute]`` table
COMPUTE_KEYS = ("scheduler", "workers", "chunk_size", "stream", "csv")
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
    """Validate a ``[compute]`` table (``None``: in-process).

    Returns:
        The ``Compute``.

    Raises:
        InputError: one line naming the key: unknown, a value outside what is valid, or both
            ``scheduler`` and ``workers``.
    """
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
