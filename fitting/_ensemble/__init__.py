"""Calibration ensembles: many least-squares fits of one calibration as batched, vmapped fits.

Two ensembles share this machinery: the multi-start (``[fit] starts = N``, ``_multistart``) and
the residual bootstrap (``[fit] bootstrap = B``, ``_bootstrap``). Their fits run
``ENSEMBLE_LANES`` (``_problem._fit_table``) at a time as the lanes of one exported program
(``_program``), each lane driven by its own Levenberg-Marquardt iteration (``_lane_optimiser``),
chunk after chunk in-process or one Dask task per chunk (``_dispatch``), with the same bits
either way.
"""
