"""What a fit writes: ``write`` (fit.json, comparison.csv and the figures, all or nothing) and
``figures`` (one figure per experiment).
"""
