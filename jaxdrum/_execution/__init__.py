"""Running many cases: vmapped batches (``batch``), chunked sweeps (``sweep``), the Dask cluster
(``cluster``) and the store of exported programs (``exported``)."""

from .batch import BatchedSimulator, batched_simulator, lane_program, use_host_devices
from .cluster import (
    Cluster,
    Compute,
    add_cluster_arguments,
    cache_dir_for_workers,
    connect,
    parse_compute,
    worker_setup,
)
from .sweep import run_batched

__all__ = [
    "BatchedSimulator",
    "Cluster",
    "Compute",
    "add_cluster_arguments",
    "batched_simulator",
    "cache_dir_for_workers",
    "connect",
    "lane_program",
    "parse_compute",
    "run_batched",
    "use_host_devices",
    "worker_setup",
]
