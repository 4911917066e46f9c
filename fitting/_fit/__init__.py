"""The fit of one calibration: ``_fit`` (``fit``), ``_fit_result`` (``FitResult`` and fit.json),
``_lambda_bounds`` (is Lambda only bounded by the data?), and ``_paper_target`` (the paper's
Table I heights as a feature-level target, ``paper_target_eta``).
"""
