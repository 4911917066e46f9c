"""What a fit writes: ``_write`` (fit.json, comparison.csv and the figures, all or nothing) and
``_figures`` (one figure per experiment).
"""
