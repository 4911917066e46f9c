"""The result types of a free-surface extraction: ``FreeSurface`` and the per-slab ``AxialFeatures``
(the method: ``jaxdrum._particles.extract``)."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class AxialFeatures:
    """The cross-section features per axial slab (step 7 of the module docstring; m, degrees).

    Attributes:
        z: slab centres from the end wall (m), slabs with a surface only.
        values: ``{"y_mid", "y_end", "angle"} -> (n,)``: inflection and shoulder heights above
            the axis (m), local dynamic angle of repose (degrees).
        sigmas: the same keys: the total sqrt(stat^2 + level^2 + grid^2) (not inflated).
        parts: the same keys -> {"sigma_stat", "sigma_level", "sigma_grid"} arrays.
        frames_used: (n,) frames whose own slab surface was found.
        slab_width: m; n_slabs: slabs across L; slabs_without_surface: those left out.
        top_z, top_x, top_height: the bed seen from above, for the figure: cell centres (m, cells
            of one diameter) and the height above the drum bottom (m) of the highest sphere top
            in each (z, x) cell, mean over the frames (NaN where no sphere lay).
    """

    z: np.ndarray
    values: dict
    sigmas: dict
    parts: dict
    frames_used: np.ndarray
    slab_width: float
    n_slabs: int
    slabs_without_surface: int
    top_z: np.ndarray | None = None
    top_x: np.ndarray | None = None
    top_height: np.ndarray | None = None


@dataclasses.dataclass(frozen=True)
class FreeSurface:
    """A free surface extracted from particle data (metres, origin on the axis, bed rising right).

    Attributes:
        x, y, sigma: azimuthal profile points from toe to shoulder, and the standard error of
            each point normal to the curve (m).
        z, y_axial, sigma_axial: axial profile (m): z from the end wall, y the surface height
            above the drum bottom (y + R) at x = x_mid; None for a photo.
        x_mid, y_mid, x_end, y_end, x_start, y_start: inflection point, shoulder, toe (m).
        repose_angle: dynamic angle of repose (degrees), slope of the middle third.
        repose_angle_inflection: local slope angle at the inflection point (degrees).
        fill: measured fill fraction (area below the surface / pi R^2).
        sigmas: standard error of each feature (same units), from the spread between frames.
        radius, length: the drum (m), from the scene.
        particle_diameter: d (m) used for the kernel and the margins.
        n_frames: frames (or tracer time blocks) averaged; unit: "frames", "time blocks" or "photo".
        n_used: frames whose own surface was found (those entering the spread).
        mirrored: True when the data were mirrored (x -> -x, a drum turning clockwise).
        kind, source, origin: data kind, file, and what the data are (e.g. "DEM output").
        bulk, level: bulk value of the field and the level of the surface.
        field, field_x, field_y: mean cross-section field (ny, nx) and its cell centres (m).
        axial_field, axial_z, axial_yc: (ny, nz) density in the (z, y) plane near x_mid; None for a photo.
        settings: the method's numbers (cell size, kernel radius, z range, slab width, ...).
        continued: (n,) bool, True for the profile points continued to the shell (extrapolated,
            not measured); fits leave them out unless asked.
        sigma_parts, sigma_parts_axial: the terms of ``sigma`` / ``sigma_axial`` (module
            docstring, step 6): ``sigma_stat``, ``sigma_level``, ``sigma_grid`` (m, arrays), the
            lag-1 autocorrelation ``rho_lag1``, ``n_points``, ``n_eff`` and the ``inflation``
            sqrt(n / n_eff) of the total.
        plane: which cross-section the profile is: "mid" (the central part of the length) or
            "end_wall" (a photo through the end window: the surface at the wall).
        feature_sigma_parts: per feature, its (stat, level, grid) standard deviations.
        axial_features: the cross-section features per axial slab (``AxialFeatures``) of a long
            drum (particle data with at least ``MIN_FEATURE_SLABS`` slabs), else None.
    """

    x: np.ndarray
    y: np.ndarray
    sigma: np.ndarray
    z: np.ndarray | None
    y_axial: np.ndarray | None
    sigma_axial: np.ndarray | None
    x_mid: float
    y_mid: float
    x_end: float
    y_end: float
    x_start: float
    y_start: float
    repose_angle: float
    repose_angle_inflection: float
    fill: float
    sigmas: dict
    radius: float
    length: float
    particle_diameter: float
    n_frames: int
    unit: str
    n_used: int
    mirrored: bool
    kind: str
    source: str | None
    origin: str
    bulk: float
    level: float
    field: np.ndarray
    field_x: np.ndarray
    field_y: np.ndarray
    axial_field: np.ndarray | None = None
    axial_z: np.ndarray | None = None
    axial_y: np.ndarray | None = None
    settings: dict = dataclasses.field(default_factory=dict)
    continued: np.ndarray | None = None
    sigma_parts: dict | None = None
    sigma_parts_axial: dict | None = None
    plane: str = "mid"
    feature_sigma_parts: dict = dataclasses.field(default_factory=dict)
    axial_features: AxialFeatures | None = None

    @property
    def features(self) -> dict:
        """The features by name (m, degrees, -)."""
        names = (
            "x_mid",
            "y_mid",
            "x_end",
            "y_end",
            "x_start",
            "y_start",
            "repose_angle",
            "repose_angle_inflection",
            "fill",
        )
        return {n: float(getattr(self, n)) for n in names}
