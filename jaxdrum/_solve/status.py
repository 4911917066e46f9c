"""The status of a solved lane: one enumeration, ``Status``, whose integer values are those written
in the outputs (``AzimuthalSurface.status``, results.json's ``status`` names via ``STATUS_NAMES``)."""

from __future__ import annotations

import enum


class Status(enum.IntEnum):
    """How a lane's solve ended (the integer values are part of the outputs).

    Attributes:
        OK: converged, error estimate within ``SolverSettings.tol``.
        NOT_CONVERGED: the root find did not meet its tolerances.
        INVALID_INPUT: Lambda, mu, the fill or a law's parameter out of range, or not finite.
        NON_FINITE: a feature or the inflection distance is not finite.
        INACCURATE: the error estimate exceeds ``tol`` even after the fallback.
        INTEGRATION_FAILED: diffrax did not reach the end of a branch (e.g. cut off at ``max_steps``).
        DERIVATIVE_NON_FINITE: the lane solved, but its Jacobian is not finite (set only where
            derivatives are traced; its tangents are zero).
    """

    OK = 0
    NOT_CONVERGED = 1
    INVALID_INPUT = 2
    NON_FINITE = 3
    INACCURATE = 4
    INTEGRATION_FAILED = 5
    DERIVATIVE_NON_FINITE = 6


#: Status code -> name (``Status`` member names, lower case), as results.json writes them.
STATUS_NAMES = {int(s): s.name.lower() for s in Status}

# the integer constants of earlier versions
STATUS_OK = int(Status.OK)
STATUS_NOT_CONVERGED = int(Status.NOT_CONVERGED)
STATUS_INVALID_INPUT = int(Status.INVALID_INPUT)
STATUS_NON_FINITE = int(Status.NON_FINITE)
STATUS_INACCURATE = int(Status.INACCURATE)
STATUS_INTEGRATION_FAILED = int(Status.INTEGRATION_FAILED)
STATUS_DERIVATIVE_NON_FINITE = int(Status.DERIVATIVE_NON_FINITE)
