"""The pair of surface models every analysis takes, and the names a scene selects them by.

Strings become model objects here only, where a scene (or a calibration file) is read; every
function downstream takes the objects.
"""

from __future__ import annotations

import equinox as eqx

from .._axial import AXIAL_MODELS, AbstractAxialModel, Parabola
from .._azimuthal import AZIMUTHAL_MODELS, AbstractAzimuthalModel, Zik
from .._errors import InputError, did_you_mean


class Models(eqx.Module):
    """An azimuthal and an axial surface model (static, hashable: each pair compiles once).

    Attributes:
        azimuthal: the cross-section model (default ``Zik()``, the paper's Eq. [3]).
        axial: the axial-profile model (default ``Parabola()``, the paper's Eq. [2]).
    """

    azimuthal: AbstractAzimuthalModel = eqx.field(static=True, default=Zik())
    axial: AbstractAxialModel = eqx.field(static=True, default=Parabola())

    def __check_init__(self):
        if not isinstance(self.azimuthal, AbstractAzimuthalModel):
            raise TypeError(f"Models.azimuthal must be an AbstractAzimuthalModel, got {type(self.azimuthal).__name__}")
        if not isinstance(self.axial, AbstractAxialModel):
            raise TypeError(f"Models.axial must be an AbstractAxialModel, got {type(self.axial).__name__}")

    @property
    def names(self) -> tuple[str, str]:
        """(azimuthal name, axial name), as a scene writes them."""
        return self.azimuthal.name, self.axial.name

    @property
    def parameters(self) -> tuple[str, ...]:
        """The ``Inputs`` fields the two models read beyond the shared ones."""
        return self.azimuthal.parameters + self.axial.parameters


def _pick(kind: str, name, registry: dict, label: str):
    if not isinstance(name, str):
        raise InputError(f"{label} = {name!r}: must be a model name (a string); valid: {', '.join(registry)}")
    if name not in registry:
        raise InputError(
            f"{label} = {name!r}: unknown {kind} model{did_you_mean(name, list(registry))}; valid: {', '.join(registry)}"
        )
    return registry[name]()


def models_from_names(azimuthal: str = "zik", axial: str = "parabola", where: str = "model") -> Models:
    """``Models`` from scene names (``AZIMUTHAL_MODELS``, ``AXIAL_MODELS``); an unknown name is an
    ``InputError`` naming it and the valid choices (``where``: the table, for the message)."""
    return Models(
        _pick("azimuthal", azimuthal, AZIMUTHAL_MODELS, f"{where}.azimuthal"),
        _pick("axial", axial, AXIAL_MODELS, f"{where}.axial"),
    )


#: every model parameter field -> the names of the models that read it (flowing_layer and taberlet
#: share theirs)
PARAMETER_OWNER: dict[str, tuple[str, ...]] = {}
for _registry in (AZIMUTHAL_MODELS, AXIAL_MODELS):
    for _name, _cls in _registry.items():
        for _f in _cls.parameters:
            PARAMETER_OWNER[_f] = PARAMETER_OWNER.get(_f, ()) + (_name,)


def require_selected(label: str, owner: str | tuple[str, ...] | None, models: Models) -> None:
    """An ``InputError`` (``label``: what the message is about) where ``owner``, the name (or names)
    of the model a parameter belongs to (None: no model's), is not one of the models ``models``
    selects."""
    owners = (owner,) if isinstance(owner, str) else owner
    if owners is not None and not any(o in models.names for o in owners):
        raise InputError(
            f"{label}: a parameter of the {' / '.join(owners)} model, which this scene does not select "
            f"(model.azimuthal = {models.names[0]!r}, model.axial = {models.names[1]!r})"
        )


def key_owner(key: str) -> str | None:
    """The model a scene key ``model.<name>.<field>`` belongs to (None for other keys)."""
    parts = key.split(".")
    return parts[1] if len(parts) == 3 and parts[0] == "model" else None
