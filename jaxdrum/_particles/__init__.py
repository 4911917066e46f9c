"""Particle data: the readers (``readers``), the free-surface extraction (``extract``, the pipeline;
its steps ``field``, ``contour``, ``features``, ``uncertainty``, ``axial``, ``image``; the result
types ``free_surface``) and writing a free surface (``surface_output``, ``surface_figures``)."""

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
