"""Particle data: the readers (``readers``), free-surface extraction (``extract``) and writing a
free surface (``surface_output``)."""

from .extract import extract_free_surface
from .free_surface import FreeSurface
from .readers import ParticleData, read_particle_data
from .surface_output import write_free_surface

__all__ = [
    "FreeSurface",
    "ParticleData",
    "extract_free_surface",
    "read_particle_data",
    "write_free_surface",
]
