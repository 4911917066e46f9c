"""Running many cases: vmapped batches (``batch``), chunked sweeps (``sweep``), the Dask cluster
(``cluster``: the client; ``tasks``: what a worker runs; ``compute``: the ``[compute]`` table and
options) and the store of exported programs (``exported``)."""

from .batch import BatchedSimulator, batched_simulator, lane_program, use_host_devices
from .cluster import Cluster, cache_dir_for_workers, connect
from .compute import Compute, add_cluster_arguments, parse_compute
from .sweep import run_batched
from .tasks import worker_setup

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
