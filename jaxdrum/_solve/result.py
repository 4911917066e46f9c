"""The result type of the shooting solve: the features of one cross-sectional free surface."""

from __future__ import annotations

import equinox as eqx
import jax


class AzimuthalSurface(eqx.Module):
    """Features of the cross-sectional free surface (metres when returned by ``azimuthal_surface``).

    Attributes:
        x_mid, y_mid: inflection point, the point of the surface closest to the axis.
        x_end, y_end: shoulder, where the surface leaves the shell (upper right).
        x_start, y_start: toe, where the surface enters the shell (lower left).
        fill: fill fraction of the returned surface, re-evaluated by integrating the curve shot
            from the returned ``inflection_distance`` (dimensionless).
        fill_residual: ``fill`` minus the requested fill fraction (dimensionless): a measurement
            of the returned curve, not the root find's extrapolation.
        inflection_distance: signed distance of the inflection point from the axis.
        branch_lengths: generalised lengths (sigma_A + lambda_B) of the two branches.
        newton_steps: Newton iterations taken, fallback included (int).
        status: 0 ok, 1 not converged, 2 invalid input, 3 non-finite, 4 inaccurate (error
            estimate above ``tol`` even after the fallback), 5 integration failed (diffrax did not
            reach the end of a branch, e.g. cut off at ``max_steps``), 6 derivative non-finite
            (the lane solved, but its Jacobian is not finite: only set where derivatives are
            traced, its tangents are zero) (int; see ``STATUS_NAMES``).
        fallback: the tier that solved the lane (int): 0 the primary fixed-step solve, 1 the same
            scheme with three times the steps, 2 the adaptive implicit fallback.
        error: estimated error of the point coordinates (units of R; metres once scaled): the
            difference from a solve with a quarter fewer fixed steps (d-shift included), for
            tier-2 (adaptive) lanes twice the difference from a solve at a tenth of its
            tolerances, and at least the end-point residual max |r^2 - 1| plus the d-shift the
            fill residual implies; an adaptive primary solve (``n_steps=None``) has the last two only.
    """

    x_mid: jax.Array
    y_mid: jax.Array
    x_end: jax.Array
    y_end: jax.Array
    x_start: jax.Array
    y_start: jax.Array
    fill: jax.Array
    fill_residual: jax.Array
    inflection_distance: jax.Array
    branch_lengths: jax.Array
    newton_steps: jax.Array
    status: jax.Array
    fallback: jax.Array
    error: jax.Array

    def scaled(self, R) -> AzimuthalSurface:
        """Lengths multiplied by R (m); dimensionless fields unchanged."""
        return AzimuthalSurface(
            self.x_mid * R,
            self.y_mid * R,
            self.x_end * R,
            self.y_end * R,
            self.x_start * R,
            self.y_start * R,
            self.fill,
            self.fill_residual,
            self.inflection_distance * R,
            self.branch_lengths * R,
            self.newton_steps,
            self.status,
            self.fallback,
            self.error * R,
        )
