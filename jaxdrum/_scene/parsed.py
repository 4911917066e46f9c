"""The parsed, validated scene (``Scene``): its base values, its sweep, and its cases as ``Inputs``."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from .._inputs.params import INPUT_FIELDS, Inputs, speed_from_fraction
from .._inputs.validate import SCENE_KEY, check_cases, show
from .._simulate.registry import Models
from .._simulate.simulator import EFFECTS
from .._solve.settings import SolverSettings
from .cases import CaseTable
from .keys import DEFAULTS, INPUT_KEYS, SPEED_KEYS

#: default cases per compiled call and local device (``Scene.chunk_cases``)
CHUNK_PER_DEVICE = 256


@dataclasses.dataclass(frozen=True)
class Scene:
    """A parsed, validated scene.

    Attributes:
        values: base value of each scene key, ``"table.key" -> float`` (SI units; exactly one of
            operation.speed (rad/s) and operation.critical_speed_fraction (-) is present; the
            parameters of the selected models only, ``model.<name>.<field>``).
        models: the surface models (``[model] azimuthal = ..., axial = ...``).
        effects: effect groups to simulate.
        sensitivities: input names to differentiate with respect to (empty: none).
        settings: numerical settings of the surface solve.
        axial_points: axial samples of the Chou-Lee fit.
        chunk_size: cases per chunk of a sweep (None: ``CHUNK_PER_DEVICE`` per local device, see
            ``chunk_cases``), split over the local devices; a chunk of more than 256 cases per
            device that is a multiple of 256 runs as programs of 256 lanes
            (``jaxdrum._execution.batch.PROGRAM_LANES``).
        keep_unsolved: keep the last iterate's features of the lanes whose solve did not succeed
            (``[simulate] keep_unsolved = true``, ``jaxdrum run --keep-unsolved``); by default they
            are NaN in ``Results`` and every output file (``jaxdrum._scene.run.withhold_unsolved``).
        sweep_mode: ``"grid"`` or ``"zip"``; sweep: ``"table.key" -> list of values``.
        cases: the case table the sweep was read from (``[sweep] cases = "cases.csv"``), if any:
            its path and the bytes read (written into the output directory as ``CASES_FILE``, so
            that the run's results.json reruns it).
        extra: raw tables a caller allowed (e.g. ``fit`` and ``experiment`` for calibration).
        source: the file it came from, if any.
    """

    values: dict[str, float]
    models: Models = Models()
    effects: tuple[str, ...] = EFFECTS
    sensitivities: tuple[str, ...] = ()
    settings: SolverSettings = SolverSettings()
    axial_points: int = 101
    chunk_size: int | None = None
    keep_unsolved: bool = False
    sweep_mode: str = "grid"
    sweep: dict[str, list[float]] = dataclasses.field(default_factory=dict)
    cases: CaseTable | None = None
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)
    source: str | None = None

    # ------------------------------------------------------------------ cases
    @property
    def chunk_cases(self) -> int:
        """Cases per compiled call: ``chunk_size``, or by default ``CHUNK_PER_DEVICE`` (256) per
        local device (``jaxdrum.BatchedSimulator`` splits a chunk over the devices; a program of
        about 256 lanes costs least per case)."""
        if self.chunk_size is not None:
            return self.chunk_size
        import jax

        return CHUNK_PER_DEVICE * jax.local_device_count()

    @property
    def n_cases(self) -> int:
        """Number of cases: the product of the list lengths (grid), their common length (zip), or 1."""
        if not self.sweep:
            return 1
        lengths = [len(v) for v in self.sweep.values()]
        return math.prod(lengths) if self.sweep_mode == "grid" else lengths[0]

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Shape of a grid sweep (one axis per swept key, in scene order); (n,) for zip; () for one case."""
        if not self.sweep:
            return ()
        if self.sweep_mode == "grid":
            return tuple(len(v) for v in self.sweep.values())
        return (self.n_cases,)

    def swept_values(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Per-case values of each swept key, ``"table.key" -> (N,)`` in case order (C order for a
        grid); only cases ``lo:hi`` if given (a grid's slice is built from its indices, not from the whole grid)."""
        if not self.sweep:
            return {}
        keys = list(self.sweep)
        hi = self.n_cases if hi is None else hi
        if self.sweep_mode == "zip":
            return {k: np.asarray(self.sweep[k], float)[lo:hi] for k in keys}
        idx = np.unravel_index(np.arange(lo, hi), self.grid_shape)
        return {k: np.asarray(self.sweep[k], float)[i] for k, i in zip(keys, idx)}

    def case_values(self, lo: int = 0, hi: int | None = None) -> dict[str, np.ndarray]:
        """Every scene key's value per case, ``"table.key" -> (N,)`` (the swept speed key replaces
        the base one); only cases ``lo:hi`` if given."""
        hi = self.n_cases if hi is None else hi
        swept = self.swept_values(lo, hi)
        per_case = {k: np.full(hi - lo, v, float) for k, v in self.values.items()}
        if any(k in swept for k in SPEED_KEYS):
            for k in SPEED_KEYS:
                per_case.pop(k, None)
        per_case.update(swept)
        return per_case

    def describe_case(self, i: int) -> str:
        """``"sweep case i (key = value, ...)"``: the swept values of case i, for messages."""
        values = ", ".join(f"{k} = {show(float(v[0]))}" for k, v in self.swept_values(i, i + 1).items())
        return f"sweep case {i} ({values})"

    def inputs(self, lo: int = 0, hi: int | None = None) -> Inputs:
        """The cases as one ``Inputs``.

        Args:
            lo: first case.
            hi: one past the last case (default: every case).

        Returns:
            ``Inputs`` of float64 arrays of shape (hi - lo,), SI units.

        Raises:
            InputError: a case out of range (e.g. a speed at or above critical for its radius),
                naming the case and its swept values, or inputs the selected models refuse.
        """
        hi = self.n_cases if hi is None else hi
        per_case = self.case_values(lo, hi)
        n = hi - lo
        fields = {f: np.full(n, getattr(DEFAULTS, f), float) for f in INPUT_FIELDS}
        for key, arr in per_case.items():
            table, name = key.rsplit(".", 1)
            if name != "critical_speed_fraction":
                fields[INPUT_KEYS[table][name]] = arr
        if "operation.critical_speed_fraction" in per_case:
            frac = per_case["operation.critical_speed_fraction"]
            fields["speed"] = speed_from_fraction(frac, fields["radius"], fields["gravity"])
        if self.sweep:
            check_cases(fields, SCENE_KEY, lambda i: self.describe_case(lo + i))
        else:
            check_cases({f: a[0] for f, a in fields.items()}, SCENE_KEY)
        self.models.azimuthal.check(fields)
        self.models.axial.check(fields, self.models.azimuthal)
        return Inputs(**{f: np.asarray(fields[f], np.float64) for f in INPUT_FIELDS})
