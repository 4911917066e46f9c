"""The fit of one calibration: ``fit`` (``fit``), ``fit_result`` (``FitResult`` and fit.json),
``lambda_bounds`` (is Lambda only bounded by the data?), and ``paper_target`` (the paper's
Table I heights as a feature-level target, ``paper_target_eta``).
"""
