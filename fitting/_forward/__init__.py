"""The forward model at given parameters, no fitting: ``_predict`` (heights, cross-sections,
predictions at a calibration's points), ``_synthetic`` (synthetic data: the model plus stated
noise), ``_bands`` (uncertainty bands from parameter draws of a fit).
"""
