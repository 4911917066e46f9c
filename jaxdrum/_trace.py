"""Instrumentation: how many times each stage of the forward model was traced (not run)."""

import collections

#: Number of times each stage ("azimuthal", "axial", "chou_lee") was traced in this process. Tests
#: use it to prove that the effects a scene does not ask for are never traced, hence never compiled
#: or run.
TRACE_COUNTS: collections.Counter = collections.Counter()
