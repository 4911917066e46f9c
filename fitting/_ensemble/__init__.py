"""Calibration ensembles: many least-squares fits of one calibration as batched, vmapped fits.

Two ensembles share this machinery: the multi-start (``[fit] starts = N``, ``multistart``) and
the residual bootstrap (``[fit] bootstrap = B``, ``bootstrap``). Their fits run
``ENSEMBLE_LANES`` (``_problem.fit_table``) at a time as the lanes of one exported program
(``program``), each lane driven by its own Levenberg-Marquardt iteration (``lane_optimiser``),
chunk after chunk in-process or one Dask task per chunk (``dispatch``), with the same bits
either way.
"""
