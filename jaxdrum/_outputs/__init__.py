"""What a run writes: results.json/csv and the output directory (``results``), netCDF (``netcdf``),
streamed Zarr results (``stream``) and figures (``plots``, imported on first use: not here)."""

from .netcdf import sweep_dataset, write_netcdf
from .results import atomic_output_dir, results_dict, save_figures, write_results
from .stream import open_results, stream_scene

__all__ = [
    "atomic_output_dir",
    "open_results",
    "results_dict",
    "save_figures",
    "stream_scene",
    "sweep_dataset",
    "write_netcdf",
    "write_results",
]
