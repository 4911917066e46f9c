"""The seam of the axial surface models: how the surface varies along the drum's axis.

``AbstractAxialModel`` has one abstract method, ``profile``: given the cross-section solved at the
scene's inputs (``surf``, metres) and the azimuthal model that solved it, the heights of the axial
surface above the drum bottom at axial positions z, the maximum vertical displacement V_disp,
the centre height y(L/2) and a status (an axial model that solves cross-sections of its own
reports their worst status). All fields static: models are hashable and compile once.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import ClassVar

import equinox as eqx


class AbstractAxialModel(eqx.Module):
    """A model of the axial surface profile (all fields static).

    Class variables:
        name: the name a scene uses (``[model] axial = name``).
        parameters: the ``Inputs`` fields it reads (scene keys ``model.<name>.<field>``).
    """

    name: ClassVar[str]
    parameters: ClassVar[tuple[str, ...]] = ()

    @abc.abstractmethod
    def profile(self, z, inputs, azimuthal, settings, surf):
        """Returns (y(z) (m above the drum bottom, shape of z), V_disp (m), y_center (m), status
        (int, 0 ok)) for axial positions z (m); ``surf`` the cross-section of ``inputs`` in metres
        (``jaxdrum.azimuthal``), ``azimuthal`` its model, ``settings`` the solver settings."""

    def check(self, values: Mapping[str, object], azimuthal) -> None:
        """Scene-level checks across fields (``values``: field -> array of every case); raises
        ``InputError``."""
