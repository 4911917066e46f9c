"""The calibration problem: what is fitted, against which data (no JAX programs).

``parameters`` (fittable inputs, unconstrained coordinates), ``profiles`` (profile CSVs),
``model_pairs`` (the surface models a calibration fits), ``calibration`` (the validated
``Calibration``), and the calibration file: ``calibration_file`` (entry point, format),
``fit_table`` (``[fit]``, ``[compute]``), ``single_pair_file`` (one pair of models and its
``[[experiment]]`` tables), ``comparison_file`` (``[fit] models``).
"""
