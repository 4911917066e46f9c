"""``FitResult``: a calibration's fitted parameters with their uncertainties, and fit.json.

``FitResult.as_dict`` is the content of fit.json: per parameter its value, scaled and unscaled
standard errors (the Birge-ratio convention, ``STDERR_CONVENTION``), the fitted Lambda and
features of each experiment, the goodness of fit, the optimiser's record and the ensembles.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

import jaxdrum
from jaxdrum import Inputs, speed_from_fraction

from .._least_squares.uncertainty import Uncertainty
from .._problem.calibration import Calibration
from .._problem.model_pairs import model_names
from .._problem.parameters import canonical_parameter, unit


@dataclasses.dataclass
class FitResult:
    """A calibration's fitted parameters with their uncertainties.

    Attributes:
        calibration: what was fitted.
        parameters: fitted input fields; value, stderr: (p,) in SI units (stderr NaN where not
            identifiable; with sigma scaled by sqrt(max(1, chi^2 / dof)), the Birge ratio:
            ``_least_squares.uncertainty``; ``stderr_unscaled`` beside it); start: the starting guesses.
        uncertainty: covariances and identifiability diagnostics.
        Lambda, Lambda_stderr: (E,) fitted Lambda of each experiment (-).
        y_mid, y_end: (E,) fitted features (m); y_mid_stderr, y_end_stderr: (E,) (m).
        residuals: per experiment, y_model - y at the measured axial points (m); None for an
            experiment without an axial profile.
        azimuthal_residuals: per experiment, the signed distance of each cross-section point from
            the fitted surface (m, positive above it, outside the bed); None without a cross-section.
        layer_residuals: per experiment, {field: model - measured} at the layer profile's stations
            (m for h, m/s for the velocities); None without a layer profile.
        loss: 0.5 sum r^2 at the end (r = (y_model - y) / sigma with sigma, in m without: then m^2).
        loss_history: loss after each iteration (the first entry is the start).
        converged, message: convergence of the optimiser (and every solve ok).
        iterations: L-BFGS + Levenberg-Marquardt iterations; lbfgs_iterations, lm_iterations.
        evaluations: calls of the compiled objective.
        warnings: plain-language warnings (non-identifiability, correlations, chi^2, convergence).
        elapsed_s: wall time of the fit (s).
        lambda_bounded: when Lambda is only bounded by the data (``lambda_bounds``): the parameter
            whose error bar was withdrawn and the bound factor; else None.
        starts: the multi-start (``[fit] starts``; ``_ensemble.multistart.starts_report``): its box, the
            distinct minima found (parameters, loss, Delta chi^2 to the best, how many starts
            reached each); None without one.
        bootstrap: the bootstrap (``[fit] bootstrap``; ``_ensemble.bootstrap.bootstrap``): median, standard
            deviation and 68 % / 95 % percentile intervals of each parameter (SI units) and of
            each experiment's Lambda over the refits; None without one.
    """

    calibration: Calibration
    parameters: tuple[str, ...]
    value: np.ndarray
    stderr: np.ndarray
    start: np.ndarray
    uncertainty: Uncertainty
    Lambda: np.ndarray
    Lambda_stderr: np.ndarray
    y_mid: np.ndarray
    y_mid_stderr: np.ndarray
    y_end: np.ndarray
    y_end_stderr: np.ndarray
    residuals: list[np.ndarray]
    loss: float
    loss_history: list[float]
    converged: bool
    message: str
    iterations: int
    lbfgs_iterations: int
    lm_iterations: int
    evaluations: int
    warnings: list[str]
    elapsed_s: float
    u: np.ndarray
    azimuthal_residuals: list = dataclasses.field(default_factory=list)
    layer_residuals: list = dataclasses.field(default_factory=list)
    lambda_bounded: dict | None = None
    inflection_distance: np.ndarray | None = None
    tier: np.ndarray | None = None
    starts: dict | None = None
    bootstrap: dict | None = None

    def __getitem__(self, name: str) -> float:
        """Fitted value of a parameter by field name or alias (SI units)."""
        return float(self.value[self.parameters.index(canonical_parameter(name))])

    def stderr_of(self, name: str) -> float:
        """Standard error of a parameter (SI units), scaled by ``stderr_scale``."""
        return float(self.stderr[self.parameters.index(canonical_parameter(name))])

    @property
    def stderr_scale(self) -> float:
        """The factor sqrt(max(1, chi^2 / dof)) applied to every standard error (1 without sigma)."""
        return float(self.uncertainty.scale)

    @property
    def stderr_unscaled(self) -> np.ndarray:
        """Standard errors with the stated sigmas taken as they are (``stderr / stderr_scale``)."""
        return self.stderr / self.stderr_scale

    @property
    def chi2_p_value(self) -> float | None:
        """Goodness-of-fit p-value P(chi^2_dof >= chi^2) (None without sigma)."""
        return self.uncertainty.p_value

    @property
    def rejected(self) -> bool:
        """True when the goodness-of-fit test rejects the model (p < 0.01)."""
        return self.uncertainty.rejected

    def inputs(self, i: int) -> Inputs:
        """Inputs of experiment i (0-based) at the fitted parameters (float64 scalars, SI units)."""
        e = self.calibration.experiments[i]
        changes = {f: float(v) for f, v in zip(self.parameters, self.value)}
        x = e.inputs.replace(**changes)
        if e.critical_speed_fraction is not None:
            x = x.replace(speed=speed_from_fraction(e.critical_speed_fraction, float(x.radius), float(x.gravity)))
        return x.as_arrays()

    def as_dict(self) -> dict:
        """The content of fit.json."""
        cal = self.calibration
        unc = self.uncertainty

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        scale = self.stderr_scale

        def se(value, stderr):
            return {"value": num(value), "stderr": num(stderr), "stderr_unscaled": num(stderr / scale)}

        exps = []
        for i, e in enumerate(cal.experiments):
            x = self.inputs(i)
            diameter = float(x.particle_diameter)
            rms = {}
            for kind, res in (
                ("axial", self.residuals[i]),
                ("azimuthal", self.azimuthal_residuals[i] if self.azimuthal_residuals else None),
            ):
                if res is not None:
                    v = float(np.sqrt(np.mean(res**2)))
                    rms[kind] = {"m": num(v), "particle_diameters": num(v / diameter)}
            chi2_by = {}
            for kind, prof in (("axial", e.profile), ("azimuthal", e.azimuthal)):
                res = (
                    self.residuals[i]
                    if kind == "axial"
                    else (self.azimuthal_residuals[i] if self.azimuthal_residuals else None)
                )
                if res is not None and prof.sigma is not None:
                    chi2_by[kind] = {"chi2": num(np.sum((res / prof.sigma) ** 2)), "n": int(prof.n)}
            lres = self.layer_residuals[i] if self.layer_residuals else None
            layer_entry = None
            if lres is not None:
                layer_entry = {}
                for f, res in lres.items():
                    _, _, sg = e.layer.of(f)
                    layer_entry[f] = {
                        "rms": num(np.sqrt(np.mean(res**2))) if res.size else None,
                        "unit": "m" if f == "h" else "m/s",
                        "chi2": num(np.sum((res / sg) ** 2)),
                        "n": int(res.size),
                    }
                    chi2_by[f"layer_{f}"] = {"chi2": layer_entry[f]["chi2"], "n": int(res.size)}
            chou = None
            if e.profile is not None:
                z = e.profile.z
                y_c, a_z = (
                    float(v)
                    for v in jaxdrum.fit_chou_lee(
                        z, e.profile.y, float(x.length), None if e.profile.sigma is None else 1.0 / e.profile.sigma**2
                    )
                )
                chou = {"y_c": y_c, "alpha_z": a_z}
            exps.append(
                {
                    "name": e.name,
                    "profile": None if e.profile is None else e.profile.source,
                    "n_points": 0 if e.profile is None else e.profile.n,
                    "azimuthal_profile": None if e.azimuthal is None else e.azimuthal.source,
                    "n_azimuthal_points": 0 if e.azimuthal is None else e.azimuthal.n,
                    "layer_profile": None if e.layer is None else e.layer.source,
                    "layer_fields": None if e.layer is None else list(e.layer.fields),
                    "n_layer_points": 0 if e.layer is None else e.layer.n,
                    "layer_residual": layer_entry,
                    "chi2_by_profile": chi2_by,
                    "speed": float(x.speed),
                    "critical_speed_fraction": e.critical_speed_fraction,
                    "fill": float(x.fill),
                    "radius": float(x.radius),
                    "length": float(x.length),
                    "Lambda": se(self.Lambda[i], self.Lambda_stderr[i]),
                    "y_mid": se(self.y_mid[i], self.y_mid_stderr[i]),
                    "y_end": se(self.y_end[i], self.y_end_stderr[i]),
                    "V_disp": num(jaxdrum.V_disp(self.y_mid[i], self.y_end[i], float(x.radius), float(x.length)))
                    if cal.models == jaxdrum.Models()
                    else None,  # Eq. [2]'s V_disp; another axial model's is not a function of y_mid, y_end
                    "rms_residual": None
                    if self.residuals[i] is None
                    else num(np.sqrt(np.mean(self.residuals[i] ** 2))),
                    "rms_residual_by_profile": rms,
                    "particle_diameter": diameter,
                    "chou_lee_fit_to_data": chou,
                }
            )
        return {
            "calibration": cal.source,
            "models": model_names(cal.models),
            "parameters": {
                f: {
                    "value": num(v),
                    "stderr": num(s),
                    "stderr_unscaled": num(s / scale),
                    "start": num(s0),
                    "unit": unit(f),
                    "identifiable": bool(ok),
                }
                for f, v, s, s0, ok in zip(self.parameters, self.value, self.stderr, self.start, unc.identifiable)
            },
            "stderr_scale": scale,
            "stderr_convention": STDERR_CONVENTION if cal.weighted else STDERR_CONVENTION_RSS,
            "Lambda": [num(v) for v in self.Lambda],
            "Lambda_stderr": [num(v) for v in self.Lambda_stderr],
            "Lambda_stderr_unscaled": [num(v / scale) for v in self.Lambda_stderr],
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "lbfgs_iterations": self.lbfgs_iterations,
            "lm_iterations": self.lm_iterations,
            "evaluations": self.evaluations,
            "message": self.message,
            "warnings": list(self.warnings),
            "lambda_only_bounded": self.lambda_bounded,
            "noise": "sigma column of the profiles"
            if cal.weighted
            else "estimated from the residuals (no sigma column)",
            "residual_variance": unc.residual_variance,
            "chi2": 2 * self.loss if cal.weighted else None,
            "dof": unc.dof,
            "chi2_per_dof": 2 * self.loss / unc.dof if cal.weighted and unc.dof > 0 else None,
            "chi2_p_value": unc.p_value,
            "rejected": unc.rejected,
            "n_points": cal.n_points,
            "correlation": [[num(c) for c in row] for row in unc.correlation],
            "condition_number": num(unc.condition_number),
            "loss_history": [num(v) for v in self.loss_history],
            "experiments": exps,
            "starts": self.starts,
            "bootstrap": self.bootstrap,
            "elapsed_s": self.elapsed_s,
        }


STDERR_CONVENTION = (
    "stderr = stderr_unscaled * stderr_scale, stderr_scale = sqrt(max(1, chi2 / dof)) (Birge ratio; Bevington & "
    "Robinson Sect. 8.1, the PDG scale factor): the stated sigmas are scaled up when they understate the scatter "
    "about the model, never down; chi2_p_value = P(chi2_dof >= chi2), the model rejected when it is below 0.01"
)
STDERR_CONVENTION_RSS = (
    "no sigma column: the noise variance is estimated from the residuals (s^2 = RSS / dof), stderr_scale = 1, "
    "and there is no goodness-of-fit test (chi2_p_value null)"
)
