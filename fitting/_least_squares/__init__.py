"""One least-squares fit's numerics: ``_objective`` (the compiled residuals, Jacobian and features of
every experiment), ``_optimiser`` (L-BFGS, then a Levenberg-Marquardt polish) and ``_uncertainty``
(Gauss-Newton covariance, identifiability, goodness of fit).
"""
