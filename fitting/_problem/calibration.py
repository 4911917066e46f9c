"""The validated calibration problem: ``Calibration`` and its ``Experiment``s.

Built from a calibration file by ``calibration_file.parse_calibration`` (the file format is
described there); everything in them is validated, in SI units.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

import jaxdrum
from jaxdrum import InputError, Inputs, SolverSettings

from .parameters import canonical_parameter, to_unconstrained
from .profiles import AzimuthalProfile, LayerProfile, Profile


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One measured profile and the drum and operation it was measured at.

    Attributes:
        name: label (used for figure file names).
        inputs: the experiment's inputs (float64 scalars, SI units) at the starting guess.
        critical_speed_fraction: omega / sqrt(g / R) when the experiment gives its speed that way
            (then the speed follows R and g if those are fitted), else None.
        profile: the measured axial profile, or None.
        azimuthal: the measured cross-section, or None (at least one of the two is given).
        layer: the measured flowing layer along the surface (``LayerProfile``), or None.
    """

    name: str
    inputs: Inputs
    critical_speed_fraction: float | None
    profile: Profile | None
    azimuthal: AzimuthalProfile | None = None
    layer: LayerProfile | None = None

    @property
    def profiles(self) -> tuple:
        """The measured profiles of this experiment (axial first, then the cross-section and the layer)."""
        return tuple(p for p in (self.profile, self.azimuthal, self.layer) if p is not None)

    @property
    def n_points(self) -> int:
        return sum(p.n for p in self.profiles)


@dataclasses.dataclass(frozen=True)
class Calibration:
    """A validated calibration problem.

    Attributes:
        parameters: fitted input fields, in order.
        start: starting guesses (SI units), shape (p,).
        experiments: the measured profiles with their drums and operating points.
        settings: numerical settings of the surface solve (from ``[simulate]``).
        max_iterations: L-BFGS iterations before the Levenberg-Marquardt polish.
        source: the TOML file, if any.
        models: the surface models fitted (``jaxdrum.Models``; from ``[model]``, default Zik +
            Eq. [2]'s parabola).
        comparison: with ``[fit] models``, one calibration per pair of models (each with its own
            ``models``, ``parameters`` and starting guesses; this calibration is the first of
            them); empty for a single fit.
        starts: fits from that many Sobol points of ``box`` as well as from ``start`` (0: none).
        bootstrap: refits on resampled residuals (0: none).
        seed: of the Sobol scrambling and of the resampling.
        box: ((field, (low, high)), ...): the multi-start box where ``[fit.box]`` sets it (SI
            units; else ``_ensemble.multistart.default_box``).
        compute: where the ensembles run (``[compute]``; in-process by default).
    """

    parameters: tuple[str, ...]
    start: np.ndarray
    experiments: tuple[Experiment, ...]
    settings: SolverSettings = SolverSettings()
    max_iterations: int = 100
    source: str | None = None
    models: jaxdrum.Models = jaxdrum.Models()
    comparison: tuple[Calibration, ...] = ()
    starts: int = 0
    bootstrap: int = 0
    seed: int = 0
    box: tuple = ()
    compute: Any = None

    @property
    def weighted(self) -> bool:
        """True when the profiles carry a sigma column (then no noise level is estimated)."""
        return self.experiments[0].profiles[0].sigma is not None

    @property
    def n_points(self) -> int:
        return sum(e.n_points for e in self.experiments)

    @property
    def has_axial(self) -> bool:
        return any(e.profile is not None for e in self.experiments)

    @property
    def has_azimuthal(self) -> bool:
        return any(e.azimuthal is not None for e in self.experiments)

    @property
    def has_layer(self) -> bool:
        return any(e.layer is not None for e in self.experiments)

    def with_layer(self, values) -> Calibration:
        """The same calibration with new layer values (``LayerProfile.value`` order, SI) for each
        experiment (None for an experiment without a layer profile); in every pair of a comparison too."""
        values = list(values)
        exps = tuple(
            e if v is None else dataclasses.replace(e, layer=e.layer.with_values(v))
            for e, v in zip(self.experiments, values, strict=True)
        )
        comparison = tuple(c.with_layer(values) for c in self.comparison)
        return dataclasses.replace(self, experiments=exps, comparison=comparison)

    def with_profiles(self, ys) -> Calibration:
        """The same calibration with new heights y (m) for each experiment's axial points (None
        for an experiment without an axial profile); in every pair of a comparison too."""
        ys = list(ys)
        exps = tuple(
            e if y is None else dataclasses.replace(e, profile=e.profile.with_y(y))
            for e, y in zip(self.experiments, ys, strict=True)
        )
        comparison = tuple(c.with_profiles(ys) for c in self.comparison)
        return dataclasses.replace(self, experiments=exps, comparison=comparison)

    def with_azimuthal(self, points) -> Calibration:
        """The same calibration with new cross-section points, one (n, 2) array of (x, y) (m) per
        experiment (None for an experiment without a cross-section); in every pair of a comparison too."""
        points = list(points)
        exps = tuple(
            e
            if xy is None
            else dataclasses.replace(e, azimuthal=e.azimuthal.with_points(np.asarray(xy)[:, 0], np.asarray(xy)[:, 1]))
            for e, xy in zip(self.experiments, points, strict=True)
        )
        comparison = tuple(c.with_azimuthal(points) for c in self.comparison)
        return dataclasses.replace(self, experiments=exps, comparison=comparison)

    def with_start(self, **start) -> Calibration:
        """The same calibration from other starting guesses (SI units, by field name or alias)."""
        s = self.start.copy()
        for k, v in start.items():
            f = canonical_parameter(k)
            if f not in self.parameters:
                raise InputError(f"with_start: {k!r} is not a fitted parameter; fitted: {', '.join(self.parameters)}")
            to_unconstrained(f, v)
            s[self.parameters.index(f)] = float(v)
        return dataclasses.replace(self, start=s)
