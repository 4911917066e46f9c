"""A calibration of one pair of surface models: the base scene, ``[fit]`` and the ``[[experiment]]`` tables.

Everything outside ``[fit]``, ``[compute]`` and ``[[experiment]]`` is the base scene shared by all
experiments; each experiment overrides the keys it names. The values of the fitted parameters in
the base scene are the starting guesses; a fitted parameter is shared by every experiment, so no
experiment may set it. An experiment gives an axial ``profile`` (or a long drum's
``axial_features``), an ``azimuthal_profile`` (a cross-section), or both, and, for a model with a
flowing layer (``flowing_layer``, ``taberlet``), a ``layer_profile`` (``jaxdrum surface``'s
layer_profile.csv) whose ``fields`` (default ``["h"]``) are fitted with the model's layer.

A cross-section whose bed rises to the left is refused (the model's rises to the right) unless
``mirror = true``. Points a ``continued`` column marks (``jaxdrum surface`` continues each end of
the surface to the shell: extrapolated, not measured) are left out unless ``include_continued =
true``. A profile labelled ``# plane: end_wall`` (``jaxdrum surface`` on a photo) is the surface
seen at the end wall, steeper than mid-drum: fitting it as the model's mid-drum cross-section
warns (``ProfileWarning``, one line) unless the experiment says ``plane = "end_wall"`` (the user
knows) or ``plane = "mid"``.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import re
from pathlib import Path

import numpy as np

import jaxdrum
from jaxdrum import InputError, Inputs
from jaxdrum._internal import INPUT_KEYS, SCENE_KEY, did_you_mean

from .calibration import Calibration, Experiment
from .fit_table import parse_ensembles, parse_fit_compute, parse_fit_table
from .model_pairs import check_model_parameters
from .parameters import to_unconstrained
from .profiles import (
    DEFAULT_LAYER_FIELDS,
    LAYER_FIELDS,
    AzimuthalProfile,
    LayerProfile,
    Profile,
    ProfileWarning,
    check_azimuthal_profile,
    check_layer_profile,
    check_profile,
    read_axial_feature,
    read_azimuthal_profile,
    read_layer_profile,
    read_profile,
)

#: flat experiment key -> scene table
EXPERIMENT_INPUT_KEYS = {key: table for table, keys in INPUT_KEYS.items() for key in keys}
#: keys of an experiment about its cross-section: include the points continued to the shell, which
#: cross-section it is ("mid" or "end_wall": said, no warning), flip x -> -x (a bed rising left)
CROSS_SECTION_KEYS = ("include_continued", "plane", "mirror")
#: the per-slab features of a long drum (``jaxdrum surface``'s axial_features.csv) in place of ``profile``:
#: ``axial_features = "axial_features.csv"``, ``axial_feature = "y_mid"`` (the default; fitted as the height
#: y_mid + R along z, ``profiles.read_axial_feature``)
AXIAL_FEATURE_KEYS = ("axial_features", "axial_feature")
#: the flowing layer along the surface (``jaxdrum surface``'s layer_profile.csv), fitted with the model's
#: layer (``jaxdrum.layer_profile``; models with a layer only): ``layer_profile = "layer_profile.csv"``,
#: ``fields = ["h", "u_surface"]`` (default ``["h"]``; ``profiles.LAYER_FIELDS``)
LAYER_KEYS = ("layer_profile", "fields")
EXPERIMENT_KEYS = (
    "profile",
    "azimuthal_profile",
    "name",
    *CROSS_SECTION_KEYS,
    *AXIAL_FEATURE_KEYS,
    *LAYER_KEYS,
) + tuple(EXPERIMENT_INPUT_KEYS)


def layer_models() -> tuple[str, ...]:
    """The azimuthal models that predict a flowing layer (those with a ``profile``: ``jaxdrum.layer_profile``)."""
    return tuple(n for n, cls in jaxdrum.AZIMUTHAL_MODELS.items() if hasattr(cls, "profile"))


_SPEED_KEYS = ("speed", "critical_speed_fraction")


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


def parse_single_pair(data: dict, *, base_dir: str | os.PathLike = ".", source: str | None = None) -> Calibration:
    """A calibration of one pair of surface models (no ``[fit] models``) from the parsed TOML:
    the base scene, ``[fit]``, ``[compute]`` and the ``[[experiment]]`` tables with their
    profiles (paths relative to ``base_dir``, or ``Profile`` / ``AzimuthalProfile`` objects).
    Raises ``InputError`` (one line) on any problem."""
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
    fields, max_it = parse_fit_table(scene.extra["fit"])
    check_model_parameters(fields, models, "fit.parameters")
    compute = parse_fit_compute(scene)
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
        if not any(k in table for k in ("profile", "azimuthal_profile", "axial_features", "layer_profile")):
            raise InputError(
                f'{where}.profile: missing; give the measured axial profile CSV, e.g. profile = "exp{i}.csv", '
                f'and/or a cross-section, azimuthal_profile = "xs{i}.csv"'
            )
        layer_fields = _layer_fields(table, where, models)
        prof = table.get("profile")
        if prof is not None and not isinstance(prof, (str, Profile)):
            raise InputError(f"{where}.profile = {prof!r}: must be a file name (relative to the calibration file)")
        az = table.get("azimuthal_profile")
        if az is not None and not isinstance(az, (str, AzimuthalProfile)):
            raise InputError(
                f"{where}.azimuthal_profile = {az!r}: must be a file name (relative to the calibration file)"
            )
        lay = table.get("layer_profile")
        name = _experiment_name(i, table, prof if prof is not None else az if az is not None else lay)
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
        layer = None
        if lay is not None:
            layer = (
                lay
                if isinstance(lay, LayerProfile)
                else _load(lay, base_dir, lambda q: read_layer_profile(q, layer_fields))
            )
            check_layer_profile(layer, float(inputs.radius), len(fields))
        experiments.append(
            Experiment(
                name, inputs, None if "speed" in fields or frac is None else float(frac), profile, azimuthal, layer
            )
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
    ensembles = parse_ensembles(scene.extra["fit"], fields, start)
    if ensembles.get("bootstrap") and any(e.layer is not None for e in experiments):
        raise InputError(
            f"fit.bootstrap = {ensembles['bootstrap']}: not available with a layer_profile experiment (the resampling "
            "of layer residuals is not implemented); remove bootstrap or the layer_profile"
        )
    return Calibration(
        fields, start, tuple(experiments), scene.settings, max_it, source, models, compute=compute, **ensembles
    )


def _layer_fields(table: dict, where: str, models) -> tuple[str, ...]:
    """The experiment's ``fields`` (default ``DEFAULT_LAYER_FIELDS``), checked, and a model with a layer."""
    if "fields" in table and "layer_profile" not in table:
        raise InputError(f'{where}.fields: applies to layer_profile = "layer_profile.csv", not given')
    if "layer_profile" not in table:
        return ()
    lay = table["layer_profile"]
    if not isinstance(lay, (str, LayerProfile)):
        raise InputError(f"{where}.layer_profile = {lay!r}: must be a file name (relative to the calibration file)")
    have = layer_models()
    if models.azimuthal.name not in have:
        raise InputError(
            f"{where}.layer_profile: the azimuthal model {models.azimuthal.name!r} has no flowing layer to compare with; "
            f"models with a layer: {', '.join(have)} ([model] azimuthal = {have[0]!r})"
        )
    f = table.get("fields", list(DEFAULT_LAYER_FIELDS))
    if isinstance(f, str):
        f = [f]
    if not isinstance(f, list) or not f or not all(isinstance(v, str) for v in f):
        raise InputError(f"{where}.fields = {f!r}: must be a list of {', '.join(LAYER_FIELDS)}")
    for v in f:
        if v not in LAYER_FIELDS:
            raise InputError(
                f"{where}.fields: {v!r} is not a layer quantity{did_you_mean(v, tuple(LAYER_FIELDS))}; valid: {', '.join(LAYER_FIELDS)}"
            )
    if len(set(f)) != len(f):
        raise InputError(f"{where}.fields = {f!r}: names a field twice")
    return tuple(f)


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
            stacklevel=5,  # (the caller of load_calibration: _cross_section, parse_single_pair, parse_calibration, load_calibration)
        )
    return az


def _load(value, base_dir, reader):
    """A profile given as a file name (relative to base_dir) or in memory; None stays None."""
    if isinstance(value, str):
        return reader(Path(value) if Path(value).is_absolute() else Path(base_dir) / value)
    return value
