"""The seam of the azimuthal (cross-sectional) surface models.

Two abstract ``eqx.Module`` classes, in the manner of diffrax's ``AbstractSolver`` and
optimistix's ``AbstractRootFinder``: a few abstract methods, concrete models small and final,
all fields static (models are hashable, so each one compiles once), capability flags as class
variables. Parameters a model reads (e.g. Rajchenbach's flux coefficient) are fields of
``Inputs``, traced like eta and mu, so sweeps, Sobol, sensitivities and fits see them.

``AbstractAzimuthalModel``: any model of the cross-section. ``lumped`` is its dimensionless
lumped parameter (the ``Lambda`` reported), ``solve`` returns the features in units of R,
``curve_at`` samples a solved surface, ``centre_height`` is the height of the surface at the
drum's centre line x = 0 (what the end-wall axial law needs).

``AbstractFluxLaw``: the models whose slope depends on the distance r from the axis only,
through a flux law F(s) = c, c = (1 - r^2/R^2) / Lambda. The local flux through the flowing
layer, omega (R^2 - r^2) / 2 per unit length of drum, is what the solid-body rotation of the
bed beneath feeds into it (Zik et al. 1994; Rajchenbach 1990), so any rheology that gives the
flux as an increasing function of the surface slope gives such a law. The generic shooting solve
(``jaxdrum._solve``) needs F'(s) (default: ``jax.grad`` of ``flux``), the inverse ``slope(c)``
at the inflection point, and ``valid``; a user plugs a rheology in by subclassing with
``flux``, ``slope`` and ``lumped``.
"""

from __future__ import annotations

import abc
from collections.abc import Mapping
from typing import ClassVar

import diffrax as dfx
import equinox as eqx
import jax
import jax.numpy as jnp

from .._inputs.params import Inputs
from .._solve import AzimuthalSurface, SolverSettings, differentiable_curve, solve_surface


class AbstractAzimuthalModel(eqx.Module):
    """A model of the cross-sectional free surface (all fields static).

    Class variables:
        name: the name a scene uses (``[model] azimuthal = name``).
        parameters: the ``Inputs`` fields the model reads beyond the drum, material and operation
            ones every model shares (they are scene keys ``model.<name>.<field>``).
        mirror_symmetric: the surface of fill 1 - alpha is that of alpha turned by 180 degrees
            (true of every law whose slope depends on r and s only).
    """

    name: ClassVar[str]
    parameters: ClassVar[tuple[str, ...]] = ()
    mirror_symmetric: ClassVar[bool] = True

    @abc.abstractmethod
    def lumped(self, inputs: Inputs):
        """The model's dimensionless lumped parameter (reported as ``Lambda``)."""

    @abc.abstractmethod
    def solve(self, lumped, inputs: Inputs, settings: SolverSettings) -> AzimuthalSurface:
        """The surface of ``inputs`` in units of R; ``lumped`` is ``self.lumped(inputs)``, NaN where
        the inputs are out of range (the lane then reports ``invalid_input``)."""

    @abc.abstractmethod
    def curve_at(self, d, inputs: Inputs, tier, n_points: int, settings: SolverSettings):
        """The solved surface of inflection distance ``d`` (units of R) sampled from toe to
        shoulder, (n_points, 2), units of R; ``tier`` the fallback tier that solved it (a traced
        int is fine), ``n_points`` odd (static). Differentiable in d and the inputs, forward and
        reverse mode (what a cross-section fit needs)."""

    @abc.abstractmethod
    def centre_height(self, surf: AzimuthalSurface, inputs: Inputs, settings: SolverSettings):
        """Height y (units of R, from the axis) of the solved surface ``surf`` (units of R) at x = 0."""

    def check(self, values: Mapping[str, object]) -> None:
        """Scene-level checks across fields (``values``: field -> array of every case); raises
        ``InputError``. The per-field ranges are ``jaxdrum._inputs.validate.RANGES``."""


class AbstractFluxLaw(AbstractAzimuthalModel):
    """A flux law F(s) = (1 - r^2) / Lambda, solved by the generic shooting solve.

    F must be increasing in s with F(mu) = 0 (the surface meets the shell, r = R, at slope mu).

    Class variables:
        stand_in: values of the extra parameters ``k`` at which invalid lanes are solved harmlessly.
    """

    stand_in: ClassVar[tuple[float, ...]] = ()
    #: the shooting solve takes ds/dc from ``slope_rate(c)`` instead of 1 / ``dflux(s)`` (for laws
    #: whose F'(s) is singular where the surface meets the shell, as Rajchenbach's)
    rate_from_c: ClassVar[bool] = False
    #: the law integrates the two branches itself (``shoot_branches``): for laws whose slope
    #: depends on more than the distance r (the flowing layer's inertia depends on the direction of
    #: travel), or whose end on the shell needs its own variable
    own_branches: ClassVar[bool] = False
    #: the lambda segment is integrated in tau, lambda / lambda_B = 1 - (1 - tau)^3 (1 + 2 tau), so
    #: that c vanishes as (1 - tau)^3 at the shell (for laws whose parameter derivatives are singular
    #: there, as Rajchenbach's c^(1/n) ln c)
    shell_grading: ClassVar[bool] = False

    @abc.abstractmethod
    def flux(self, s, mu, k):
        """F(s) (dimensionless) for slope s, friction mu and extra parameters ``k`` (array)."""

    @abc.abstractmethod
    def slope(self, c, mu, k):
        """The inverse of ``flux``: the slope s with F(s) = c (c >= 0)."""

    def extra(self, inputs: Inputs):
        """The law's extra traced parameters ``k`` (array; empty by default)."""
        return jnp.zeros((0,), jnp.result_type(float))

    def dflux(self, s, c, mu, k):
        """F'(s) at a point of slope s where c = (1 - r^2) / Lambda (> 0); ``jax.grad`` of ``flux``
        by default. A law may use c instead of s where that is smoother (Rajchenbach's)."""
        return jnp.vectorize(jax.grad(lambda s: self.flux(s, mu, k)))(s)

    def slope_rate(self, c, mu, k):
        """ds/dc of the inverse law (used where ``rate_from_c``); ``jax.grad`` of ``slope`` by default."""
        return jnp.vectorize(jax.grad(lambda c: self.slope(c, mu, k)))(c)

    def shoot_branches(self, d, Lam, mu, k, scheme, n_save=None):
        """Both branches shot from the point at distance ``d`` closest to the axis (only where
        ``own_branches``): the end states (2, 4) of (x, y, s, Green's area integral), forward to
        the shoulder then backward to the toe, the start point (2,), the two generalised branch
        lengths (2,) and diffrax's success; with ``n_save = (n_a, n_b)`` the states saved at
        ``n_a`` and ``n_b`` evenly spaced times of the two segments instead. ``scheme`` is the
        ``jaxdrum._solve.schemes.Scheme`` (steps or tolerances) of the tier."""
        raise NotImplementedError(f"{type(self).__name__} sets own_branches but has no shoot_branches")

    def smooth(self, mu, k):
        """Traceable: whether the surface is smooth (C^5, say) up to the shell, so that the
        fixed-step error estimate (the difference from a solve with a quarter fewer steps) bounds
        the error; ``True`` (the Python constant) by default. Where it is not, the lane is solved
        by the adaptive tier."""
        return True

    def valid(self, Lambda, mu, k):
        """Traceable: where the law applies (bool)."""
        return (Lambda > 0) & (mu >= 0)

    def solve(self, lumped, inputs, settings):
        return solve_surface(lumped, inputs.friction, inputs.fill, settings, self, self.extra(inputs))

    def curve_at(self, d, inputs, tier, n_points, settings):
        lam = self.lumped(inputs)
        return differentiable_curve(d, lam, inputs.friction, tier, n_points, settings, self, self.extra(inputs))

    def centre_height(self, surf, inputs, settings):
        """Integrates y(x) from the inflection point to x = 0: dy/dx = s, ds/dx = dc/dx / F'(s)
        with dc/dx = -2 (x + y s) / Lambda (Tsit5, 48 fixed steps over |x_mid|, up to ~0.6 R,
        where the surface is a graph of x; measured: 16 steps were 1.2e-7 R off at Lambda 0.17, fill
        0.1, mu 0.9, |x_mid| = 0.59 R; forward- and reverse-mode differentiable)."""
        lam = self.lumped(inputs)
        mu, k = inputs.friction, self.extra(inputs)
        x0, y0 = surf.x_mid, surf.y_mid
        s0 = self.slope((1.0 - x0 * x0 - y0 * y0) / lam, mu, k)

        def field(t, u, args):  # x = x0 (1 - t), t in [0, 1]
            y, s = u
            x = x0 * (1.0 - t)
            c = (1.0 - x * x - y * y) / lam
            dcdx = -2.0 * (x + y * s) / lam
            dsdx = dcdx * self.slope_rate(c, mu, k) if self.rate_from_c else dcdx / self.dflux(s, c, mu, k)
            return jnp.stack([s, dsdx]) * (-x0)

        sol = dfx.diffeqsolve(
            dfx.ODETerm(field),
            dfx.Tsit5(),
            0.0,
            1.0,
            1.0 / 48,
            jnp.stack([y0, s0]),
            stepsize_controller=dfx.ConstantStepSize(),
            adjoint=dfx.DirectAdjoint(),
            max_steps=48,
            throw=False,
        )
        return sol.ys[-1, 0]
