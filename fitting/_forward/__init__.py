"""The forward model at given parameters, no fitting: ``predict`` (heights, cross-sections,
predictions at a calibration's points), ``synthetic`` (synthetic data: the model plus stated
noise), ``bands`` (uncertainty bands from parameter draws of a fit).
"""
