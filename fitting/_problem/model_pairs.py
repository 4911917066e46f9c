"""Which surface models a calibration fits, and which of their parameters.

A calibration file selects one pair of models the way a scene does (``[model] azimuthal = ...,
axial = ...``, parsed by ``jaxdrum.parse_scene``; default Zik + Eq. [2]'s parabola) and fits
``[fit] parameters``. ``[fit] models = [["zik", "parabola"], ["chord", "parabola"], ...]`` fits
every pair instead, each its own parameters: ``[fit.<model>] parameters = [...]`` where given,
else the model's default (``DEFAULT_PARAMETERS``); a pair fits its azimuthal model's list followed
by its axial model's. A parameter that belongs to a model (a field in some model's
``parameters``) may be fitted only by a pair containing that model.
"""

from __future__ import annotations

import jaxdrum
from jaxdrum import InputError
from jaxdrum._internal import did_you_mean

#: Parameters each built-in model fits by default in a comparison (``[fit.<model>] parameters``
#: overrides): an azimuthal model its material parameter(s) and the friction, an axial model
#: its own parameters (added to the azimuthal model's). A model not listed (one a user plugged
#: in) fits the friction and the parameters it declares.
DEFAULT_PARAMETERS: dict[str, tuple[str, ...]] = {
    "zik": ("granular_viscosity", "friction"),
    "rajchenbach": ("flux_coefficient", "friction"),
    "chord": ("friction",),
    "parabola": (),
    "end_wall": ("wall_repose_angle", "wall_decay_length"),
    "flowing_layer": ("end_wall_friction", "rheology_coefficient", "friction"),
    # Taberlet's surface depends on chi and mu_w only through Lambda ~ 1 / (chi mu_w^(5/2)): one of them
    "taberlet": ("rheology_coefficient", "friction"),
}

#: Nested azimuthal pairs (simpler, richer): the simpler model is a limit of the richer one with
#: one parameter on the boundary of its space (so the likelihood-ratio statistic follows the
#: Self & Liang 50:50 chi^2 mixture, ``fitting._comparison.criteria.boundary_lr_pvalue``).
NESTED_AZIMUTHAL: dict[tuple[str, str], str] = {
    ("chord", "zik"): "chord is zik's Lambda -> infinity limit (1 / Lambda -> 0, the boundary)",
    ("chord", "rajchenbach"): "chord is rajchenbach's Lambda_R -> infinity limit (C -> infinity, the boundary)",
}

#: Why the two built-in axial models are not nested (AIC and BIC only).
NOT_NESTED_AXIAL = (
    "parabola and end_wall are not nested: end_wall's xi -> infinity limit makes the repose angle "
    "uniform along the axis, hence a flat axial profile, not Eq. [2]'s parabola; compare them by AIC/BIC"
)


def model_names(models) -> dict[str, str]:
    """{"azimuthal": name, "axial": name} of a ``jaxdrum.Models``."""
    return {"azimuthal": models.azimuthal.name, "axial": models.axial.name}


def label(models) -> str:
    """``"zik+parabola"``: the name of a pair in tables, fit.json and file names."""
    return f"{models.azimuthal.name}+{models.axial.name}"


def _registry() -> dict[str, dict]:
    return {"azimuthal": dict(jaxdrum.AZIMUTHAL_MODELS), "axial": dict(jaxdrum.AXIAL_MODELS)}


def owners() -> dict[str, tuple[str, ...]]:
    """Input field -> the names of the models it is a parameter of (``cls.parameters``)."""
    out: dict[str, list[str]] = {}
    for table in _registry().values():
        for name, cls in table.items():
            for f in getattr(cls, "parameters", ()):
                out.setdefault(f, []).append(name)
    return {f: tuple(v) for f, v in out.items()}


def check_model_parameters(fields, models, where: str) -> None:
    """InputError (one line) if a fitted field is a parameter of a model that is not in the pair."""
    selected = {models.azimuthal.name, models.axial.name}
    for f, names in owners().items():
        if f in fields and not selected & set(names):
            raise InputError(
                f"{where}: {f!r} is a parameter of the {' / '.join(names)} model, not of {label(models)}; "
                f"fit it with a pair that contains {names[0]}"
            )


def default_parameters(name: str, kind: str) -> tuple[str, ...]:
    """The parameters model ``name`` (``kind`` "azimuthal" or "axial") fits by default."""
    if name in DEFAULT_PARAMETERS:
        return DEFAULT_PARAMETERS[name]
    cls = _registry()[kind][name]
    own = tuple(getattr(cls, "parameters", ()))
    return (("friction",) + own) if kind == "azimuthal" else own


def parse_model_list(value) -> list[tuple[str, str]]:
    """``[fit] models``: a non-empty list of distinct [azimuthal, axial] name pairs (a bare name
    means that azimuthal model with the parabola)."""
    reg = _registry()
    if not isinstance(value, list) or not value:
        raise InputError(
            f'fit.models = {value!r}: must be a non-empty list of [azimuthal, axial] pairs, e.g. [["zik", "parabola"], ["chord", "parabola"]]'
        )
    pairs: list[tuple[str, str]] = []
    for i, item in enumerate(value, start=1):
        where = f"fit.models[{i}]"
        if isinstance(item, str):
            item = [item, "parabola"]
        if not (isinstance(item, list) and len(item) == 2 and all(isinstance(n, str) for n in item)):
            raise InputError(
                f'{where} = {item!r}: must be a pair of model names [azimuthal, axial], e.g. ["zik", "parabola"]'
            )
        for name, kind in zip(item, ("azimuthal", "axial")):
            if name not in reg[kind]:
                other = "axial" if kind == "azimuthal" else "azimuthal"
                hint = f" ({name!r} is an {other} model: the pair is [azimuthal, axial])" if name in reg[other] else ""
                hint = hint or did_you_mean(name, tuple(reg[kind]))
                raise InputError(
                    f"{where}: unknown {kind} model {name!r}{hint}; valid {kind} models: {', '.join(reg[kind])}"
                )
        pair = (item[0], item[1])
        if pair in pairs:
            raise InputError(f"{where} = {list(pair)!r}: listed twice")
        pairs.append(pair)
    return pairs
