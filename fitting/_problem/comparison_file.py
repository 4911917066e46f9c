"""``[fit] models = [...]``: a comparison of models as one calibration per pair of models.

```toml
[fit]
models = [["zik", "parabola"], ["rajchenbach", "parabola"], ["chord", "parabola"]]
[fit.rajchenbach]             # optional: the parameters this model fits (else its default,
parameters = ["flux_coefficient", "mu"]   # ``model_pairs.DEFAULT_PARAMETERS``)
[model.rajchenbach]           # optional: starting guesses of its parameters
flux_coefficient = 0.1
```

Then ``[fit] parameters`` and ``[model] azimuthal/axial`` are not given: each pair is parsed as
its own calibration of one pair (``single_pair_file.parse_single_pair``) from the same file, and
the result is the first of them with all of them in ``Calibration.comparison``.
"""

from __future__ import annotations

import copy
import dataclasses

import jaxdrum
from jaxdrum import InputError
from jaxdrum._internal import did_you_mean

from .calibration import Calibration
from .fit_table import COMMON_FIT_KEYS, FIT_KEYS
from .model_pairs import check_model_parameters, default_parameters, parse_model_list
from .parameters import canonical_parameter
from .profiles import ProfileError
from .single_pair_file import parse_single_pair


def parse_comparison(data: dict, *, base_dir, source) -> Calibration:
    """``[fit] models = [...]``: one calibration per pair of models, each from the same file with
    ``[model]`` set to that pair (and the ``[model.<name>]`` tables of its models: the starting
    guesses of their parameters) and ``[fit] parameters`` set to the pair's (``model_pairs``)."""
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
    common = {k: v for k, v in fit.items() if k in COMMON_FIT_KEYS}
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
            cals.append(parse_single_pair(sub, base_dir=base_dir, source=source))
        except ProfileError:
            raise
        except InputError as err:
            raise InputError(f"{where}: {err}") from None
    return dataclasses.replace(cals[0], comparison=tuple(cals))
