"""The calibration problem: what is fitted, against which data (no JAX programs).

``_parameters`` (fittable inputs, unconstrained coordinates), ``_profiles`` (profile CSVs),
``_model_pairs`` (the surface models a calibration fits), ``_calibration`` (the validated
``Calibration``), and the calibration file: ``_calibration_file`` (entry point, format),
``_fit_table`` (``[fit]``, ``[compute]``), ``_single_pair_file`` (one pair of models and its
``[[experiment]]`` tables), ``_comparison_file`` (``[fit] models``).
"""
