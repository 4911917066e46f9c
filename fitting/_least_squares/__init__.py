"""One least-squares fit's numerics: ``objective`` (the compiled residuals, Jacobian and features of
every experiment), ``optimiser`` (L-BFGS, then a Levenberg-Marquardt polish) and ``uncertainty``
(Gauss-Newton covariance, identifiability, goodness of fit).
"""
