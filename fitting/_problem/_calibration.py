"""Calibration files: a jaxdrum scene with a ``[fit]`` table and ``[[experiment]]`` tables.

```toml
[drum]
radius = 0.238
length = 0.476
[material]
granular_viscosity = 0.003    # starting guess of a fitted parameter
friction = 0.3                # starting guess
[fit]
parameters = ["granular_viscosity", "friction"]   # any continuous scene inputs (or eta, mu, omega)
max_iterations = 100          # optional: L-BFGS iterations before the Levenberg-Marquardt polish
starts = 64                   # optional: multi-start from 64 Sobol points of the box (+ the guess)
bootstrap = 200               # optional: 200 refits on resampled residuals (percentile intervals)
seed = 0                      # optional: of the Sobol scrambling and the resampling
[fit.box]                     # optional: the multi-start box (SI units; default: a decade either
granular_viscosity = [1e-4, 1e-1]  # side of a positive guess, the middle 90 % of a bounded range)
[[experiment]]
critical_speed_fraction = 0.3 # any scene input key (flat) except the fitted ones
fill = 0.4
profile = "exp1.csv"          # axial profile z, y[, sigma] (m), relative to this file
azimuthal_profile = "xs1.csv" # and/or a cross-section x, y[, sigma] (m, origin on the axis)
name = "slow"                 # optional label (default: the CSV file's stem)
mirror = true                 # optional: flip the cross-section's x -> -x (a bed rising to the left)
include_continued = true      # optional: fit the points marked continued (to the shell) too
plane = "end_wall"            # optional: the cross-section is the end-wall surface (a photo), or "mid"
# axial_features = "axial_features.csv"  # instead of profile: a long drum's per-slab features
# axial_feature = "y_mid"                  # (jaxdrum surface); y_mid + R fitted as the height along z
```

A cross-section whose bed rises to the left is refused (the model's rises to the right) unless
``mirror = true``. Points a ``continued`` column marks (``jaxdrum surface`` continues each end of
the surface to the shell: extrapolated, not measured) are left out unless ``include_continued =
true``. A profile labelled ``# plane: end_wall`` (``jaxdrum surface`` on a photo) is the surface
seen at the end wall, steeper than mid-drum: fitting it as the model's mid-drum cross-section
warns (``ProfileWarning``, one line) unless the experiment says ``plane = "end_wall"`` (the user
knows) or ``plane = "mid"``.

The surface models are the scene's (``[model] azimuthal = "rajchenbach"``, ``axial = "end_wall"``,
their parameters' starting guesses in ``[model.<name>]`` tables; default zik + parabola), and a
model's parameters are fitted like any input (``parameters = ["flux_coefficient", "mu"]``); a
parameter of a model that is not selected is an error. To compare models on the same data:

```toml
[fit]
models = [["zik", "parabola"], ["rajchenbach", "parabola"], ["chord", "parabola"]]
[fit.rajchenbach]             # optional: the parameters this model fits (else its default,
parameters = ["flux_coefficient", "mu"]   # ``_models.DEFAULT_PARAMETERS``)
[model.rajchenbach]           # optional: starting guesses of its parameters
flux_coefficient = 0.1
```

(then ``[fit] parameters`` and ``[model] azimuthal/axial`` are not given: each pair is fitted as
its own calibration, ``Calibration.comparison``).

The ensembles (``starts``, ``bootstrap``: ``_ensemble``) run in-process (on one device), or on a
Dask cluster with ``--workers N`` / ``--scheduler ADDRESS`` or a ``[compute]`` table
(``scheduler`` or ``workers``).

Everything outside ``[fit]``, ``[compute]`` and ``[[experiment]]`` is the base scene shared by all experiments;
each experiment overrides the keys it names. The values of the fitted parameters in the base
scene are the starting guesses; a fitted parameter is shared by every experiment, so no
experiment may set it. An experiment gives an axial ``profile``, an ``azimuthal_profile`` (a
cross-section), or both. Everything is validated here, before anything is compiled.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import re
from pathlib import Path
from typing import Any

import numpy as np

import jaxdrum
from jaxdrum import InputError, Inputs, SolverSettings
from jaxdrum._internal import INPUT_KEYS, SCENE_KEY, Compute, did_you_mean, parse_compute, read_toml

from .._ensemble._multistart import ENSEMBLE_LANES
from ._model_pairs import check_model_parameters, default_parameters, parse_model_list
from ._parameters import FITTABLE, canonical_parameter, to_unconstrained, unit
from ._profiles import (
    AzimuthalProfile,
    Profile,
    ProfileError,
    ProfileWarning,
    check_azimuthal_profile,
    check_profile,
    read_axial_feature,
    read_azimuthal_profile,
    read_profile,
)

FIT_KEYS = ("parameters", "max_iterations", "models", "starts", "bootstrap", "seed", "box")
#: [fit] keys that every pair of a comparison of models shares
_COMMON_FIT_KEYS = ("max_iterations", "starts", "bootstrap", "seed", "box")
#: [compute] keys of ``jaxdrum run`` that a fit does not use
_RUN_ONLY_COMPUTE_KEYS = ("chunk_size", "stream", "csv")
#: flat experiment key -> scene table
EXPERIMENT_INPUT_KEYS = {key: table for table, keys in INPUT_KEYS.items() for key in keys}
#: keys of an experiment about its cross-section: include the points continued to the shell, which
#: cross-section it is ("mid" or "end_wall": said, no warning), flip x -> -x (a bed rising left)
CROSS_SECTION_KEYS = ("include_continued", "plane", "mirror")
#: the per-slab features of a long drum (``jaxdrum surface``'s axial_features.csv) in place of ``profile``:
#: ``axial_features = "axial_features.csv"``, ``axial_feature = "y_mid"`` (the default; fitted as the height
#: y_mid + R along z, ``_profile.read_axial_feature``)
AXIAL_FEATURE_KEYS = ("axial_features", "axial_feature")
EXPERIMENT_KEYS = (
    "profile",
    "azimuthal_profile",
    "name",
    *CROSS_SECTION_KEYS,
    *AXIAL_FEATURE_KEYS,
) + tuple(EXPERIMENT_INPUT_KEYS)
_SPEED_KEYS = ("speed", "critical_speed_fraction")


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
    """

    name: str
    inputs: Inputs
    critical_speed_fraction: float | None
    profile: Profile | None
    azimuthal: AzimuthalProfile | None = None

    @property
    def profiles(self) -> tuple:
        """The measured profiles of this experiment (axial first)."""
        return tuple(p for p in (self.profile, self.azimuthal) if p is not None)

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
            units; else ``_ensemble.default_box``).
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


def _parse_fit(table) -> tuple[tuple[str, ...], int]:
    if not isinstance(table, dict):
        raise InputError("fit must be a table [fit] with parameters = [...]")
    for key in table:
        if isinstance(table[key], dict) and key not in FIT_KEYS:
            raise InputError(
                f"[fit.{key}]: per-model parameter tables are read only with fit.models = [...] (a comparison of models); "
                "for one model give [fit] parameters = [...]"
            )
        if key not in FIT_KEYS:
            raise InputError(f"fit.{key}: unknown key{did_you_mean(key, FIT_KEYS)}; valid keys: {', '.join(FIT_KEYS)}")
    if "parameters" not in table:
        raise InputError(
            'fit.parameters: missing; give the inputs to fit, e.g. parameters = ["granular_viscosity", "friction"]'
        )
    names = table["parameters"]
    if isinstance(names, str):
        names = [names]
    if not isinstance(names, list) or not names:
        raise InputError(f"fit.parameters = {names!r}: must be a non-empty list of input names")
    fields = tuple(canonical_parameter(n) for n in names)
    for f in fields:
        if f not in FITTABLE:
            raise InputError(f"fit.parameters: {f!r} cannot be fitted; fittable inputs: {', '.join(FITTABLE)}")
    if len(set(fields)) != len(fields):
        raise InputError(f"fit.parameters = {names!r}: names the same input twice")
    max_it = table.get("max_iterations", 100)
    if isinstance(max_it, bool) or not isinstance(max_it, int) or not 0 <= max_it <= 100000:
        raise InputError(f"fit.max_iterations = {max_it!r}: must be an integer in [0, 100000]")
    return fields, max_it


#: (key, smallest value other than 0, largest value)
_ENSEMBLE_RANGES = {"starts": (2, 65536), "bootstrap": (10, 100000)}


def _parse_ensembles(table: dict, fields, start) -> dict:
    """``starts``, ``bootstrap``, ``seed`` and ``[fit.box]`` of ``[fit]``, validated."""
    out = {}
    for key, (lo, hi) in _ENSEMBLE_RANGES.items():
        v = table.get(key, 0)
        if isinstance(v, bool) or not isinstance(v, int) or not (v == 0 or lo <= v <= hi):
            raise InputError(f"fit.{key} = {v!r}: must be 0 (none) or an integer in [{lo}, {hi}]")
        out[key] = v
    seed = table.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2**32:
        raise InputError(f"fit.seed = {seed!r}: must be an integer in [0, 2^32)")
    out["seed"] = seed
    box = table.get("box", {})
    if not isinstance(box, dict):
        raise InputError(f"fit.box = {box!r}: must be a table [fit.box] of parameter = [low, high] (SI units)")
    if box and not out["starts"]:
        raise InputError("fit.box: the box of a multi-start; give fit.starts = N too (or remove [fit.box])")
    pairs = []
    seen: dict[str, str] = {}
    for name, bounds in box.items():
        f = canonical_parameter(name, "fit.box")
        if f in seen:
            raise InputError(f"fit.box.{name}: names {f} again (as fit.box.{seen[f]}); give each parameter once")
        seen[f] = name
        if f not in fields:
            raise InputError(f"fit.box.{name}: not a fitted parameter; fitted: {', '.join(fields)}")
        if (
            not isinstance(bounds, list)
            or len(bounds) != 2
            or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in bounds)
            or not bounds[0] < bounds[1]
        ):
            raise InputError(f"fit.box.{name} = {bounds!r}: must be [low, high] with low < high ({unit(f)})")
        for b in bounds:
            try:
                to_unconstrained(f, b)
            except InputError as err:
                raise InputError(f"fit.box.{name}: {err}".replace("starting guess", "bound")) from None
        pairs.append((f, (float(bounds[0]), float(bounds[1]))))
    out["box"] = tuple(pairs)
    return out


def _parse_fit_compute(scene) -> Compute:
    table = scene.extra.get("compute")
    compute = parse_compute(table)
    for key in _RUN_ONLY_COMPUTE_KEYS:
        if isinstance(table, dict) and key in table:
            raise InputError(
                f"compute.{key}: not used by a fit (its ensembles run {ENSEMBLE_LANES} fits per task); "
                "keep scheduler or workers"
            )
    return compute


def _experiment_name(i: int, table: dict, profile) -> str:
    name = table.get("name")
    if name is None:
        name = Path(profile).stem if isinstance(profile, str) else f"experiment{i}"
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", name):
        raise InputError(
            f"experiment[{i}].name = {name!r}: must be 1-64 letters, digits, '_', '-' or '.' (it names the figure file)"
        )
    return name


def _first_case(scene) -> Inputs:
    batch = scene.inputs()
    return Inputs(**{f: float(getattr(batch, f)[0]) for f in jaxdrum.INPUT_FIELDS})


def _scene_values(scene) -> dict[str, dict[str, float]]:
    """The scene's input tables (``[drum]``, ``[material]``, ...) as nested dicts; the models'
    tables are carried separately (raw ``[model]``)."""
    out: dict[str, dict[str, float]] = {}
    for key, v in scene.values.items():
        t, _, k = key.partition(".")
        if t in INPUT_KEYS and k in INPUT_KEYS[t]:
            out.setdefault(t, {})[k] = v
    return out


def parse_calibration(data: dict, *, base_dir: str | os.PathLike = ".", source: str | None = None) -> Calibration:
    """Validate a calibration given as a dict (the parsed TOML).

    ``profile`` of an experiment may be a path (relative to ``base_dir``) or a ``Profile``.
    Raises ``InputError`` (one line) on any problem.
    """
    if "sweep" in data:
        raise InputError(
            "[sweep]: a calibration file takes no sweep; give one [[experiment]] table per measured profile instead"
        )
    if isinstance(data.get("simulate"), dict) and "sensitivities" in data["simulate"]:
        raise InputError(
            "simulate.sensitivities: not used by a calibration (standard errors are reported instead); remove it"
        )
    for key in ("effects", "axial_points", "chunk_size"):  # the fit solves the surface and Eq. [2] at the measured z
        if isinstance(data.get("simulate"), dict) and key in data["simulate"]:
            raise InputError(
                f"simulate.{key}: not used by a calibration (the fit evaluates the azimuthal solve and "
                "Eq. [2] at the measured points, all experiments in one batch); remove it"
            )
    if isinstance(data.get("fit"), dict) and "models" in data["fit"]:
        return _parse_comparison(data, base_dir=base_dir, source=source)
    scene = jaxdrum.parse_scene(data, source=source, extra_tables=("fit", "experiment"))
    models = getattr(scene, "models", jaxdrum.Models())
    if "fit" not in data:
        raise InputError(
            "[fit]: missing; a calibration file needs [fit] parameters = [...] and one [[experiment]] per measured profile"
        )
    if "experiment" not in data:
        raise InputError(
            '[[experiment]]: missing; give one [[experiment]] table (with profile = "file.csv") per measured profile'
        )
    fields, max_it = _parse_fit(scene.extra["fit"])
    check_model_parameters(fields, models, "fit.parameters")
    compute = _parse_fit_compute(scene)
    tables = scene.extra["experiment"]
    if isinstance(tables, dict):
        tables = [tables]
    if not isinstance(tables, list) or not tables or not all(isinstance(t, dict) for t in tables):
        raise InputError("experiment must be one or more [[experiment]] tables (note the double brackets)")
    base = _scene_values(scene)
    base_inputs = _first_case(scene)
    start = np.array([float(getattr(base_inputs, f)) for f in fields])
    for f, v in zip(fields, start):
        try:
            to_unconstrained(f, v)
        except InputError as err:
            raise InputError(f"{SCENE_KEY[f]}: {err}") from None
    fitted_keys = set(fields) | (set(_SPEED_KEYS) if "speed" in fields else set())
    experiments, names = [], {}
    for i, table in enumerate(tables, start=1):
        where = f"experiment[{i}]"
        for key in table:
            if key not in EXPERIMENT_KEYS:
                raise InputError(
                    f"{where}.{key}: unknown key{did_you_mean(key, EXPERIMENT_KEYS)}; valid keys: {', '.join(EXPERIMENT_KEYS)}"
                )
            if key in fitted_keys:
                what = "speed" if key in _SPEED_KEYS else key
                raise InputError(
                    f"{where}.{key}: {what} is a fitted parameter, shared by all experiments; set its starting guess in the base scene, not per experiment"
                )
        if "axial_features" in table:
            if "profile" in table:
                raise InputError(
                    f"{where}.axial_features: give either profile or axial_features (one axial profile per experiment)"
                )
            if not isinstance(table["axial_features"], str):
                raise InputError(f"{where}.axial_features = {table['axial_features']!r}: must be a file name")
        elif "axial_feature" in table:
            raise InputError(f'{where}.axial_feature: applies to axial_features = "axial_features.csv", not given')
        if "profile" not in table and "azimuthal_profile" not in table and "axial_features" not in table:
            raise InputError(
                f'{where}.profile: missing; give the measured axial profile CSV, e.g. profile = "exp{i}.csv", '
                f'and/or a cross-section, azimuthal_profile = "xs{i}.csv"'
            )
        prof = table.get("profile")
        if prof is not None and not isinstance(prof, (str, Profile)):
            raise InputError(f"{where}.profile = {prof!r}: must be a file name (relative to the calibration file)")
        az = table.get("azimuthal_profile")
        if az is not None and not isinstance(az, (str, AzimuthalProfile)):
            raise InputError(
                f"{where}.azimuthal_profile = {az!r}: must be a file name (relative to the calibration file)"
            )
        name = _experiment_name(i, table, prof if prof is not None else az)
        if name in names:
            raise InputError(
                f"{where}.name = {name!r}: repeats the name of experiment[{names[name]}]; give each experiment its own name"
            )
        names[name] = i
        values = {t: dict(kv) for t, kv in base.items()}
        if "model" in data:
            values["model"] = copy.deepcopy(data["model"])
        if any(k in table for k in _SPEED_KEYS):
            values["operation"].pop("speed", None)
            values["operation"].pop("critical_speed_fraction", None)
        for key, v in table.items():
            if key in EXPERIMENT_INPUT_KEYS:
                d = values
                for part in EXPERIMENT_INPUT_KEYS[key].split("."):  # a model's table: [model.<name>]
                    d = d.setdefault(part, {})
                d[key] = v
        try:
            sc = jaxdrum.parse_scene(values)
        except InputError as err:
            raise InputError(f"{where}: {err}") from None
        inputs = _first_case(sc)
        frac = sc.values.get("operation.critical_speed_fraction")
        profile = _load(prof, base_dir, read_profile)
        if "axial_features" in table:
            try:
                profile = read_axial_feature(
                    Path(base_dir) / table["axial_features"],
                    table.get("axial_feature", "y_mid"),
                    float(inputs.radius),
                )
            except InputError as err:
                raise InputError(f"{where}: {err}") from None
        if profile is not None:
            check_profile(profile, float(inputs.radius), float(inputs.length), len(fields))
        azimuthal = _load(az, base_dir, read_azimuthal_profile)
        if azimuthal is not None and models.axial != jaxdrum.Models().axial:
            raise InputError(
                f"{where}.azimuthal_profile: a cross-section is fitted with the axial model {jaxdrum.Models().axial.name} only, "
                f"not {models.axial.name} (there the surface changes along the axis and the section's position is not given); "
                "fit the axial profiles alone"
            )
        azimuthal = _cross_section(azimuthal, table, where, name)
        if azimuthal is not None:
            check_azimuthal_profile(azimuthal, float(inputs.radius), len(fields))
        experiments.append(
            Experiment(name, inputs, None if "speed" in fields or frac is None else float(frac), profile, azimuthal)
        )
    weighted = [all(p.sigma is not None for p in e.profiles) for e in experiments]
    partly = [e.name for e in experiments if len({p.sigma is None for p in e.profiles}) > 1]
    if partly:
        raise InputError(
            f"sigma: given for one profile of {partly[0]} but not for the other; give a sigma column in every profile or in none"
        )
    if any(weighted) and not all(weighted):
        with_s = ", ".join(e.name for e, w in zip(experiments, weighted) if w)
        without = ", ".join(e.name for e, w in zip(experiments, weighted) if not w)
        raise InputError(
            f"sigma: given for {with_s} but not for {without}; give a sigma column in every profile or in none"
        )
    n_total = sum(e.n_points for e in experiments)
    if not weighted[0] and n_total <= len(fields):
        raise InputError(
            f"{n_total} data points in all: need more than the {len(fields)} fitted parameters to estimate the noise level (or give a sigma column)"
        )
    ensembles = _parse_ensembles(scene.extra["fit"], fields, start)
    return Calibration(
        fields, start, tuple(experiments), scene.settings, max_it, source, models, compute=compute, **ensembles
    )


def _parse_comparison(data: dict, *, base_dir, source) -> Calibration:
    """``[fit] models = [...]``: one calibration per pair of models, each from the same file with
    ``[model]`` set to that pair (and the ``[model.<name>]`` tables of its models: the starting
    guesses of their parameters) and ``[fit] parameters`` set to the pair's (``_models``)."""
    fit = data["fit"]
    pairs = parse_model_list(fit["models"])
    names = {n for pair in pairs for n in pair}
    if "parameters" in fit:
        raise InputError(
            "fit.parameters: with fit.models each model fits its own parameters; give them as "
            "[fit.<model>] parameters = [...] (defaults: zik eta, mu; rajchenbach flux_coefficient, mu; chord mu; "
            "end_wall + wall_repose_angle, wall_decay_length; flowing_layer end_wall_friction, "
            "rheology_coefficient, mu; taberlet rheology_coefficient, mu)"
        )
    per_model: dict[str, tuple[str, ...]] = {}
    for key, value in fit.items():
        if key in FIT_KEYS:
            continue
        if not isinstance(value, dict):
            raise InputError(f"fit.{key}: unknown key{did_you_mean(key, FIT_KEYS)}; valid keys: {', '.join(FIT_KEYS)}")
        if key not in names:
            raise InputError(
                f"[fit.{key}]: {key!r} is not a model of fit.models; per-model tables are for {', '.join(sorted(names))}"
            )
        for k in value:
            if k != "parameters":
                raise InputError(f"fit.{key}.{k}: unknown key; the only key of [fit.{key}] is parameters = [...]")
        plist = value.get("parameters", [])
        if isinstance(plist, str):
            plist = [plist]
        if not isinstance(plist, list):
            raise InputError(f"fit.{key}.parameters = {plist!r}: must be a list of input names")
        per_model[key] = tuple(canonical_parameter(n, f"fit.{key}.parameters") for n in plist)
    model = data.get("model", {})
    if not isinstance(model, dict):
        raise InputError(f"model = {model!r}: must be a table [model]")
    for key in ("azimuthal", "axial"):
        if key in model:
            raise InputError(
                f"model.{key}: with fit.models the pairs of models are chosen there; remove model.{key} "
                "(keep [model.<name>] tables for the starting guesses of each model's parameters)"
            )
    for key in model:
        if key not in names:
            raise InputError(
                f"[model.{key}]: {key!r} is not a model of fit.models ({', '.join(sorted(names))}); remove the table"
            )
    common = {k: v for k, v in fit.items() if k in _COMMON_FIT_KEYS}
    if "box" in common and not isinstance(common["box"], dict):
        raise InputError(
            f"fit.box = {common['box']!r}: must be a table [fit.box] of parameter = [low, high] (SI units)"
        )
    if isinstance(common.get("box"), dict):
        fitted_somewhere = {
            f
            for a, x in pairs
            for f in per_model.get(a, default_parameters(a, "azimuthal"))
            + per_model.get(x, default_parameters(x, "axial"))
        }
        for k in common["box"]:
            if canonical_parameter(k, "fit.box") not in fitted_somewhere:
                raise InputError(
                    f"fit.box.{k}: fitted by none of the pairs of fit.models; fitted: {', '.join(sorted(fitted_somewhere))}"
                )
    cals = []
    for a, x in pairs:
        params = per_model.get(a, default_parameters(a, "azimuthal")) + per_model.get(x, default_parameters(x, "axial"))
        where = f"fit.models {a}+{x}"
        if not params:
            raise InputError(f"{where}: fits no parameters; give [fit.{a}] parameters = [...]")
        if len(set(params)) != len(params):
            raise InputError(f"{where}: fits {params!r}, the same input twice; remove it from [fit.{a}] or [fit.{x}]")
        models = jaxdrum.models_from_names(a, x)
        check_model_parameters(params, models, f"fit.{a}.parameters" if a in per_model else where)
        sub = {k: v for k, v in data.items() if k not in ("fit", "model")}
        sub["fit"] = {"parameters": list(params), **common}
        if "box" in common:  # the box of the parameters this pair fits
            keep = {canonical_parameter(k, "fit.box") for k in common["box"]} & set(params)
            sub["fit"]["box"] = {k: v for k, v in common["box"].items() if canonical_parameter(k) in keep}
        sub["model"] = {"azimuthal": a, "axial": x, **{n: copy.deepcopy(model[n]) for n in (a, x) if n in model}}
        try:
            cals.append(parse_calibration(sub, base_dir=base_dir, source=source))
        except ProfileError:
            raise
        except InputError as err:
            raise InputError(f"{where}: {err}") from None
    return dataclasses.replace(cals[0], comparison=tuple(cals))


def _cross_section(az, table: dict, where: str, name: str):
    """The cross-section as the experiment's ``mirror``, ``include_continued`` and ``plane`` keys
    say: x -> -x, the continued points left out unless included, a warning for an end-wall
    surface fitted as the mid-drum one."""
    for key in CROSS_SECTION_KEYS:
        if key in table and az is None:
            raise InputError(f"{where}.{key}: applies to a cross-section; this experiment has no azimuthal_profile")
    for key in ("mirror", "include_continued"):
        if key in table and not isinstance(table[key], bool):
            raise InputError(f"{where}.{key} = {table[key]!r}: must be true or false")
    plane = table.get("plane")
    if plane is not None and plane not in ("mid", "end_wall"):
        raise InputError(f'{where}.plane = {plane!r}: must be "mid" or "end_wall"')
    if az is None:
        return None
    if table.get("mirror", False):
        az = dataclasses.replace(az, x=-np.asarray(az.x, np.float64))
    if az.continued is not None and not table.get("include_continued", False):
        az = az.subset(~az.continued)
    if az.plane == "end_wall" and plane is None:
        import warnings

        warnings.warn(
            f"{where} ({name}): {az.source or 'the cross-section'} is the surface at the end wall (a photo through "
            'the end window, steeper than mid-drum), fitted as the model\'s mid-drum cross-section; say plane = "end_wall" '
            "in its [[experiment]] to acknowledge this",
            ProfileWarning,
            stacklevel=4,
        )
    return az


def _load(value, base_dir, reader):
    """A profile given as a file name (relative to base_dir) or in memory; None stays None."""
    if isinstance(value, str):
        return reader(Path(value) if Path(value).is_absolute() else Path(base_dir) / value)
    return value


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration TOML file (profiles relative to it). Raises ``InputError``
    with a one-line message naming the file (and the CSV file and line for data problems)."""
    p = Path(path)
    data: dict[str, Any] = read_toml(p, "calibration")
    try:
        return parse_calibration(data, base_dir=p.parent, source=str(p))
    except ProfileError as err:
        raise ProfileError(str(err)) from None  # already names the CSV file and line
    except InputError as err:
        raise InputError(f"{p}: {err}") from None
