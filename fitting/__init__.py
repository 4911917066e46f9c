"""fitting: calibration of jaxdrum's hard-to-measure parameters against measured axial profiles."""
