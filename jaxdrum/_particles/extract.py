"""Free surfaces from particle data: a solids-fraction (occupancy) field and its half-bulk level set.

Method
------
Coordinates as in ``jaxdrum._particles.readers`` (axis z from 0 to L, gravity along -y, bed rising to the
right; a drum turning clockwise seen from +z is mirrored, x -> -x, first).

1. **Field.** Particles of the *central part* of the drum, ``|z - L/2| <= central_fraction L/2``
   (default: the central half; the end walls distort the surface within a few grains of them,
   and Eq. [2] of the paper puts the azimuthal Zik surface at the middle, z = L/2), are deposited
   on a square grid of the cross-section (cell h = max(d/4, 2R/400)) as spheres: each centre's
   volume (4/3) pi a^3 is spread over the cells by the sphere's projected chord length
   2 sqrt(a^2 - rho^2) (a = mean particle radius, normalised on the grid), smoothed by a
   Gaussian of d/4, and divided by h^2 times the slab length: a solids fraction phi(x, y), one
   per frame, and their mean. Near the shell the kernel reaches where no centre can lie
   (r > R - a); the field is divided by the fraction of each cell's kernel that lies where
   centres can (normalised convolution), so the bed keeps its bulk value up to the wall and the
   level set is not pulled in there. The correction is capped: a corrected cell rises at most to
   the bulk value (step 2; never below its uncorrected value), what a kernel full of bed holds.
   Uncapped, the shell's ordering of centres into a layer at r = R - a (which the correction
   assumes spread evenly) amplified the outermost cells to solids fractions of 1.3-1.8 in DEM
   output, and lifted a sparse layer carried up the shell above half the bulk. A tracer location deposits its residence time the same way
   (kernel radius the larger of the particle radius and R sqrt(300 / n), n the locations in the
   slab, so that a kernel holds ~300 of them), normalised by the total time: an occupancy
   density (1/m^3).
2. **Bulk value and level.** An Otsu threshold (scikit-image) splits the drum's cells into bed and
   air; the bulk value is the median field over bed cells at least two kernel radii inside the
   bed and 2 d inside the shell; the surface is the contour of the mean field at half that
   bulk value (``skimage.measure.find_contours``, linear interpolation between cells). For a
   photo, the grey levels inside the drum circle are the field and the Otsu threshold between
   bed and air is the level.
3. **Free surface.** The contour's points farther than a wall margin (1.2 d; a photo: 3 pixels)
   from the shell are candidates; the longest such run is kept and oriented from the toe
   (lower end) to the shoulder (upper end). A free surface of the model is a graph y(x), x
   growing from toe to shoulder: from the run's point closest to the axis, the run is cut on
   each side where x stops advancing, i.e. over the next margin of arc x advances less than
   sin 10 deg of it (the contour turns within 10 deg of vertical or back: along the shell or
   round a layer on it). At the shoulder the shell moves up out of the bed and (rough) carries
   particles up with it: their centres lie at least a from the shell and they reach the field a
   kernel support (a + 3 sigma_smooth) further, so the shoulder end is cut at a margin of
   a + that support (1.75 d by default) from the shell. Each end is continued to the shell
   r = R along a parabola fitted (in the frame of its least-squares line) over its last 3
   margins of arc (a straight line where the parabola would turn within 10 deg of vertical or
   back before the shell). The
   profile points are this curve resampled evenly in arc length, about one point per particle
   diameter (21 to 201 points).
4. **Features.** Inflection point (x_mid, y_mid): the point of the profile closest to the axis
   (vertex of a parabola fitted to r^2(s) within +-10 % of the arc length s of the closest
   sample). Shoulder (x_end, y_end) and toe (x_start, y_start): the ends on the shell. Dynamic
   angle of repose: the slope of a total-least-squares line through the middle third (by arc
   length) of the profile, in degrees (the local slope at the inflection point, over +-10 % of
   the arc, is reported too). Measured fill: the area of the cross-section below the surface
   (bounded by the profile and the shell arc through the drum bottom) / (pi R^2).
5. **Axial profile.** Axial slabs of width max(2 d, L/40) across 0 <= z <= L; in each, the field
   of a strip around x = x_mid is built the same way (normalised by the slab's length where
   centres can lie, a from the end walls) and the surface height is where the column
   at x_mid falls through half the bulk value (the crossing nearest y_mid), reported as the
   height above the drum bottom, y + R (Eq. [2]).
6. **Uncertainty.** Every step is repeated on each frame (tracer: each time block) alone (a
   frame's contour, too noisy for the graph test of step 3, is clipped to the x range where the
   mean's graph part ends, with the same margins). A profile point's ``sigma`` is the total
   sqrt(n / n_eff) sqrt(sigma_stat^2 + sigma_level^2 + sigma_grid^2), the one fits use:
   ``sigma_stat`` the standard error of the mean of its per-frame normal offsets,
   std / sqrt(n_frames) (frames treated as independent); ``sigma_level`` half the spread of the
   mean field's surfaces at 35 % and 65 % of the bulk value (``LEVEL_BAND``) about the one at
   50 % (where the surface of a dilated flowing layer lies is a choice within that band);
   ``sigma_grid`` the running RMS over 5 points of the offset of the whole extraction repeated
   on cells ``GRID_FACTOR`` = 1.5 times larger (the floor h / sqrt(12) where that finds no
   surface). Neighbouring points are correlated (a kernel spans about one point spacing): rho
   is the pooled lag-1 autocorrelation along the profile of the frames' fluctuations about
   their mean, over the measured (not continued) points, n_eff = n (1 - rho) / (1 + rho) with
   rho clipped to [0, 0.9], and the total is inflated by sqrt(n / n_eff): the variance of the
   mean of an AR(1) series is (sigma^2 / n) (1 + rho) / (1 - rho), so a fit that weights the n
   points as independent gets what n_eff independent points hold, no more. The points continued
   to the shell (step 3) are marked (``continued``). The axial profile's sigma has the same
   terms, per slab. The features' sigmas have the same three terms (not inflated). A photo:
   ``sigma_level`` from the grey levels 35 % and 65 % of the way from the air's mean to the
   bed's, ``sigma_grid`` the pixel / sqrt(12), no ``sigma_stat``; its plane is the end wall.
7. **Cross-section features along z** (``AxialFeatures``, a long drum: at least
   ``MIN_FEATURE_SLABS`` slabs of width max(4 d, L/40)). In each slab the cross-section field is
   built from the slab's particles alone as in step 1 (the central part's cell, kernel,
   smoothing and shell correction; normalised by the slab's length where centres can lie), its
   surface found at the central part's level (half its bulk value) as in step 3, and its
   features as in step 4: z (the slab's centre), y_mid, y_end and the local dynamic angle. Each
   feature's sigma has the terms of step 6 for the features: the frames' standard error (each
   frame's slab surface, clipped to the slab mean's x range), half the spread of the surfaces at
   35 % and 65 % of the bulk value, and the cell floor h / sqrt(12) (0 for the angle) for the
   grid. A slab whose field has no surface is left out and counted.

The steps are modules: ``field`` (steps 1-2), ``contour`` (3), ``features`` (4), ``axial`` (5 and 7),
``uncertainty`` (6) and ``image`` (a photo); this module runs them in order.
"""

from __future__ import annotations

import numpy as np

from .._errors import InputError
from .axial import MIN_FEATURE_SLABS, axial_image, axial_profile, feature_slab_width, slab_features
from .contour import MARGIN, arclength, resample_marked, surface_line
from .features import surface_features
from .field import LEVEL, MAX_CELLS, TRACER_COUNT, Bed, Section, section_field
from .free_surface import FreeSurface
from .image import from_image
from .readers import ParticleData
from .uncertainty import GRID_FACTOR, LEVEL_BAND, feature_sigmas, normal_offsets, profile_sigma

#: what the data are, by kind, where the caller does not say (``origin``)
ORIGINS = {
    "lammps": "simulation output (LAMMPS dump)",
    "csv": "particle snapshots (origin not stated)",
    "tracer": "measurement (positron emission particle tracking)",
    "image": "measurement (photo)",
}


def extract_free_surface(
    data: ParticleData,
    scene,
    *,
    clockwise: bool = False,
    central_fraction: float = 0.5,
    origin: str | None = None,
    smoothing: float | None = None,
    axial_features: bool | None = None,
) -> FreeSurface:
    """The time-averaged free surface of particle, tracer or photo data (method in this module's docstring).

    Args:
        data: from ``read_particle_data``.
        scene: a ``jaxdrum.Scene``: its drum radius R and length L (m) and particle diameter d (m,
            used where the data carry no radius, and for the grid, kernel and margins); its fill
            is not used (the measured fill is reported).
        clockwise: the drum turned clockwise seen from +z (bed rising to the left): mirror x -> -x.
        central_fraction: the central part of the length whose particles make the azimuthal
            profile, in (0, 1].
        origin: what the data are, for the provenance ("DEM output", "measurement"); default by kind.
        smoothing: standard deviation (m) of the Gaussian that smooths the field on top of the
            sphere kernel; default a quarter of a particle diameter.
        axial_features: extract the cross-section features per axial slab (step 7); default
            (None): for particle data (not a tracer) of a long drum, at least MIN_FEATURE_SLABS
            slabs of max(4 d, L/40).

    Returns:
        A ``FreeSurface`` (metres, degrees).

    Raises:
        InputError: (one line) a scene with a ``[sweep]``, ``central_fraction`` out of (0, 1], no
            particle in the drum or its central part, a uniform field, no surface, the bed rising
            to the left without ``clockwise``, no axial slab with a surface crossing, or
            ``axial_features`` asked of a tracer or a short drum.
    """
    R, L, d_scene = _scene_drum(scene)
    src = data.source or "particle data"
    if not (0.0 < central_fraction <= 1.0):
        raise InputError(f"central_fraction = {central_fraction!r}: must be in (0, 1]")
    if clockwise:
        data = data.mirrored()
    if origin is None:
        origin = ORIGINS[data.kind]
    if data.kind == "image":
        return from_image(data, R, L, d_scene, src, clockwise, origin)
    bed = _bed_in_drum(data, R, L, d_scene, src)
    sec = _central_part(bed, central_fraction, smoothing, src)
    # steps 1-2: the field of the central part and its level
    h = max(bed.diameter / 4.0, 2.0 * R / MAX_CELLS)
    grid, kern, per, bulk = section_field(sec, h)
    if bulk is None:
        raise InputError(f"{src}: the field of the central part is uniform: no bed and no free surface to find")
    level = LEVEL * bulk
    mean = per[sec.present].mean(axis=0)
    # step 3: the surface of the mean field, its features (step 4) and the profile points
    margin, shoulder_margin = _margins(sec)
    info = {}
    P = surface_line(mean, grid, level, R, margin, shoulder_margin, info=info)
    if P is None:
        raise InputError(
            f"{src}: no free surface: the {'occupancy' if bed.tracer else 'solids fraction'} never crosses half its bulk value inside the drum"
        )
    feats = surface_features(P, R)
    if feats["x_end"] < feats["x_start"]:
        raise InputError(
            f"{src}: the bed rises to the left (shoulder at x = {feats['x_end']:.4g} m, toe at x = {feats['x_start']:.4g} m): "
            f"the drum turns {'counter-clockwise' if clockwise else 'clockwise'} seen from +z; "
            f"{'drop' if clockwise else 'pass'} --clockwise (clockwise={not clockwise}) to mirror it"
        )
    n_pts = int(np.clip(round(arclength(P)[-1] / bed.diameter), 21, 201))
    Q, continued = resample_marked(P, n_pts, info["graph_arc"])
    # step 6: each frame's surface, the level band and the second grid
    lines = _frame_surfaces(per, sec.present, grid, level, R, margin, shoulder_margin, info["x_range"])
    fts = [surface_features(Pf, R) if Pf is not None else None for Pf in lines]
    off = normal_offsets(Q, lines)
    # systematic band 1: the level (35 % and 65 % of the bulk value instead of 50 %)
    lv_lines = [surface_line(mean, grid, f * bulk, R, margin, shoulder_margin) for f in LEVEL_BAND]
    # systematic band 2: the grid (the whole extraction again on cells GRID_FACTOR times larger)
    h2 = GRID_FACTOR * h
    grid2, kern2, bulk2, P2 = _second_grid(sec, h2, margin, shoulder_margin)
    parts = profile_sigma(Q, off, lv_lines, P2, h, continued)
    feats_lv = [surface_features(p, R) if p is not None else None for p in lv_lines]
    feats_g = surface_features(P2, R) if P2 is not None else None
    sig, sig_parts = feature_sigmas(feats, fts, feats_lv, feats_g, h / np.sqrt(12.0))
    # step 5: the axial profile, and the (z, y) density near x_mid for the figure
    ax = axial_profile(
        bed, feats["x_mid"], feats["y_mid"], sec.kernel_radius, (grid, h, kern, bulk), (grid2, h2, kern2, bulk2), src
    )
    axial_field, zgrid = axial_image(bed, feats["x_mid"], grid, h, kern)
    # step 7: the cross-section features per axial slab of a long drum
    feats_z = None
    if _wants_axial_features(axial_features, bed, src):
        feats_z = slab_features(bed, feature_slab_width(bed), grid, kern, bulk, margin, shoulder_margin, sec.present, h)
    settings = {
        "cell_size_m": h,
        "second_cell_size_m": h2,
        "kernel_radius_m": sec.kernel_radius,
        "smoothing_m": sec.smoothing,
        "particle_diameter_m": bed.diameter,
        "central_z_m": list(sec.z_range),
        "central_fraction": central_fraction,
        "wall_margin_m": margin,
        "shoulder_margin_m": shoulder_margin,
        "level_fraction_of_bulk": LEVEL,
        "level_band_fractions_of_bulk": list(LEVEL_BAND),
        "slab_width_m": ax.slab_width,
        "n_slabs": ax.n_slabs,
        "slabs_without_surface": ax.slabs_without_surface,
        "points_in_drum": bed.n_inside,
        "points_outside_drum": bed.n_outside,
        "n_profile_points": n_pts,
        "n_continued_points": int(continued.sum()),
    }
    return FreeSurface(
        x=Q[:, 0],
        y=Q[:, 1],
        sigma=parts["sigma"],
        z=ax.z,
        y_axial=ax.height,
        sigma_axial=ax.parts["sigma"],
        **{k: float(v) for k, v in feats.items()},
        sigmas=sig,
        radius=R,
        length=L,
        particle_diameter=bed.diameter,
        n_frames=int(sec.present.sum()),
        unit="time blocks" if bed.tracer else "frames",
        n_used=sum(p is not None for p in lines),
        mirrored=bool(clockwise),
        kind=data.kind,
        source=data.source,
        origin=origin,
        bulk=bulk,
        level=level,
        field=mean,
        field_x=grid.xc,
        field_y=grid.yc,
        axial_field=axial_field,
        axial_z=zgrid.xc,
        axial_y=zgrid.yc,
        settings=settings,
        continued=continued,
        sigma_parts=parts,
        sigma_parts_axial=ax.parts,
        plane="mid",
        feature_sigma_parts=sig_parts,
        axial_features=feats_z,
    )


def _scene_drum(scene) -> tuple[float, float, float]:
    """(R, L, d) of a scene of one drum (m)."""
    if getattr(scene, "sweep", None):
        raise InputError(f"{scene.source or 'scene'}: [sweep] describes several drums; give the scene of one drum")
    v = scene.values
    return float(v["drum.radius"]), float(v["drum.length"]), float(v["material.particle_diameter"])


def _bed_in_drum(data: ParticleData, R: float, L: float, d_scene: float, src: str) -> Bed:
    """The data points inside the drum (within d / 2 of it), what each deposits, and the particle
    diameter: the data's mean one where they carry radii (all positive), else the scene's."""
    pos = data.positions
    if data.radius is not None:
        rad = data.radius
        d = 2.0 * float(np.mean(rad)) if np.all(rad > 0) else d_scene
    else:
        rad = np.full(len(pos), 0.5 * d_scene)
        d = d_scene
    r_xy = np.hypot(pos[:, 0], pos[:, 1])
    tol = 0.5 * d
    ind = (r_xy <= R + tol) & (pos[:, 2] >= -tol) & (pos[:, 2] <= L + tol)
    if not ind.any():
        lo, hi = pos.min(axis=0), pos.max(axis=0)
        raise InputError(
            f"{src}: no particles inside the drum (R = {R:g} m, 0 <= z <= L = {L:g} m) in any of {data.n_frames} frame(s); "
            f"the data span x {lo[0]:g}..{hi[0]:g}, y {lo[1]:g}..{hi[1]:g}, z {lo[2]:g}..{hi[2]:g}: coordinates must be metres with the axis at x = y = 0"
        )
    pos, rad = pos[ind], rad[ind]
    frame = data.frame[ind]
    nf = data.n_frames
    tracer = data.kind == "tracer"
    w_all = data.weight[ind] if tracer else (4.0 / 3.0) * np.pi * rad**3
    tot = None
    if tracer:
        tot = np.bincount(frame, weights=w_all, minlength=nf)  # time per block (s), whole length
        tot = np.where(tot > 0, tot, 1.0)
    return Bed(
        pos=pos,
        weight=w_all,
        frame=frame,
        n_frames=nf,
        radius=R,
        length=L,
        diameter=d,
        a=0.5 * d,
        tracer=tracer,
        block_time=tot,
        n_inside=int(ind.sum()),
        n_outside=int((~ind).sum()),
    )


def _central_part(bed: Bed, central_fraction: float, smoothing: float | None, src: str) -> Section:
    """The central part |z - L/2| <= central_fraction L/2 and the kernel of its field (step 1)."""
    L, R, a, d = bed.length, bed.radius, bed.a, bed.diameter
    z0, z1 = 0.5 * L * (1 - central_fraction), 0.5 * L * (1 + central_fraction)
    sel = (bed.pos[:, 2] >= z0) & (bed.pos[:, 2] <= z1)
    if not sel.any():
        raise InputError(
            f"{src}: no particles in the central part of the drum, {z0:g} <= z <= {z1:g} m (central_fraction {central_fraction:g})"
        )
    ka = a
    if bed.tracer:
        ka = max(a, R * np.sqrt(TRACER_COUNT / sel.sum()))
    return Section(
        bed=bed,
        inside=sel,
        z_range=(z0, z1),
        present=np.bincount(bed.frame[sel], minlength=bed.n_frames) > 0,
        kernel_radius=ka,
        smoothing=0.25 * d if smoothing is None else float(smoothing),
    )


def _margins(sec: Section) -> tuple[float, float]:
    """The wall margin (m) and the one at the shoulder end (m, step 3). Above the shoulder the
    shell, moving up out of the bed, carries particles (a rough shell: a layer touching it); they
    reach the field up to a kernel support beyond their centres, which lie at least a from the
    shell: the shoulder end is cut that far from the shell."""
    margin = MARGIN * sec.bed.diameter
    return margin, max(margin, sec.bed.a + sec.kernel_radius + 3.0 * sec.smoothing)


def _frame_surfaces(per, present, grid, level, R, margin, shoulder_margin, x_range) -> list:
    """Each frame's surface (None where the frame is empty or its field has none), clipped to the
    mean's ``x_range`` (step 6)."""
    return [
        surface_line(per[f], grid, level, R, margin, shoulder_margin, x_range=x_range) if present[f] else None
        for f in range(len(per))
    ]


def _second_grid(sec: Section, h2: float, margin: float, shoulder_margin: float) -> tuple:
    """The whole extraction again on cells of ``h2`` (m) (sigma_grid, step 6): (grid, kernel, bulk
    value, surface); the last two None where that field has no bed, the surface None where it has
    no surface."""
    grid2, kern2, per2, bulk2 = section_field(sec, h2)
    P2 = None
    if bulk2 is not None:
        P2 = surface_line(per2[sec.present].mean(axis=0), grid2, LEVEL * bulk2, sec.bed.radius, margin, shoulder_margin)
    return grid2, kern2, bulk2, P2


def _wants_axial_features(asked: bool | None, bed: Bed, src: str) -> bool:
    """Whether to extract the per-slab features (step 7): as asked, by default for particle data
    (not a tracer) of a drum of at least ``MIN_FEATURE_SLABS`` slabs."""
    wf = feature_slab_width(bed)
    if asked is None:
        return not bed.tracer and int(bed.length // wf) >= MIN_FEATURE_SLABS
    if asked and (bed.tracer or int(bed.length // wf) < MIN_FEATURE_SLABS):
        raise InputError(
            f"{src}: axial features need particle data of a drum at least {MIN_FEATURE_SLABS} slabs of "
            f"{wf:.4g} m long (L = {bed.length:g} m)"
        )
    return bool(asked)
