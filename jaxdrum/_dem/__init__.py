"""DEM with LAMMPS: availability and mpirun (``lammps``), the input writer, driver and campaign
(``driver``) and the shell slip (``slip``)."""

from .driver import campaign_cases, dem_setup, extract_surfaces, run_campaign, run_dem
from .lammps import load_lammps

__all__ = [
    "campaign_cases",
    "dem_setup",
    "extract_surfaces",
    "load_lammps",
    "run_campaign",
    "run_dem",
]
