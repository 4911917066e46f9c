"""DEM with LAMMPS: availability and mpirun (``lammps``), the ``[dem]`` table (``setup``), the input
writer (``script``), running it (``runner``), the driver of one drum (``driver``), what a dump
holds (``measure``, ``slip``), the provenance (``provenance``) and campaigns (``campaign``)."""

from .campaign import campaign_cases, run_campaign
from .driver import run_dem
from .lammps import load_lammps
from .measure import extract_surfaces
from .setup import dem_setup

__all__ = [
    "campaign_cases",
    "dem_setup",
    "extract_surfaces",
    "load_lammps",
    "run_campaign",
    "run_dem",
]
