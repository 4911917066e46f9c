"""``fit``: calibrate the fitted parameters of a ``Calibration`` against its measured profiles."""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np
from scipy import stats

import jaxdrum
from jaxdrum import InputError, Inputs

from ._calibration import Calibration
from ._objective import FEATURES, compiled_objective, mask, pack
from ._optimise import OptimResult, least_squares
from ._params import physical_numpy, to_unconstrained, unit
from ._uncertainty import Uncertainty, laplace, propagate

_F = {name: i for i, name in enumerate(FEATURES)}


@dataclasses.dataclass
class FitResult:
    """A calibration's fitted parameters with their uncertainties.

    Attributes:
        calibration: what was fitted.
        parameters: fitted input fields; value, stderr: (p,) in SI units (stderr NaN where not
            identifiable); start: the starting guesses.
        uncertainty: covariances and identifiability diagnostics.
        Lambda, Lambda_stderr: (E,) fitted Lambda of each experiment (-).
        y_mid, y_end: (E,) fitted features (m); y_mid_stderr, y_end_stderr: (E,) (m).
        residuals: per experiment, y_model - y at the measured points (m).
        loss: 0.5 sum r^2 at the end (r = (y_model - y) / sigma with sigma, in m without: then m^2).
        loss_history: loss after each iteration (the first entry is the start).
        converged, message: convergence of the optimiser (and every solve ok).
        iterations: L-BFGS + Levenberg-Marquardt iterations; lbfgs_iterations, lm_iterations.
        evaluations: calls of the compiled objective.
        warnings: plain-language warnings (non-identifiability, correlations, chi^2, convergence).
        elapsed_s: wall time of the fit (s).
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

    def __getitem__(self, name: str) -> float:
        """Fitted value of a parameter by field name or alias (SI units)."""
        from ._params import canonical_parameter

        return float(self.value[self.parameters.index(canonical_parameter(name))])

    def stderr_of(self, name: str) -> float:
        from ._params import canonical_parameter

        return float(self.stderr[self.parameters.index(canonical_parameter(name))])

    def inputs(self, i: int) -> Inputs:
        """Inputs of experiment i (0-based) at the fitted parameters (float64 scalars, SI units)."""
        e = self.calibration.experiments[i]
        changes = {f: float(v) for f, v in zip(self.parameters, self.value)}
        x = e.inputs.replace(**changes)
        if e.critical_speed_fraction is not None:
            x = x.replace(speed=e.critical_speed_fraction * math.sqrt(float(x.gravity) / float(x.radius)))
        return x.as_arrays()

    def as_dict(self) -> dict:
        """The content of fit.json."""
        cal = self.calibration
        unc = self.uncertainty

        def num(v):
            v = float(v)
            return v if math.isfinite(v) else None

        exps = []
        for i, e in enumerate(cal.experiments):
            x = self.inputs(i)
            z = e.profile.z
            y_c, a_z = (float(v) for v in jaxdrum.fit_chou_lee(z, e.profile.y, float(x.length),
                                                              None if e.profile.sigma is None else 1.0 / e.profile.sigma**2))
            exps.append({
                "name": e.name, "profile": e.profile.source, "n_points": e.profile.n,
                "speed": float(x.speed), "critical_speed_fraction": e.critical_speed_fraction, "fill": float(x.fill),
                "radius": float(x.radius), "length": float(x.length),
                "Lambda": {"value": num(self.Lambda[i]), "stderr": num(self.Lambda_stderr[i])},
                "y_mid": {"value": num(self.y_mid[i]), "stderr": num(self.y_mid_stderr[i])},
                "y_end": {"value": num(self.y_end[i]), "stderr": num(self.y_end_stderr[i])},
                "V_disp": num(jaxdrum.V_disp(self.y_mid[i], self.y_end[i], float(x.radius), float(x.length))),
                "rms_residual": num(np.sqrt(np.mean(self.residuals[i] ** 2))),
                "chou_lee_fit_to_data": {"y_c": y_c, "alpha_z": a_z},
            })
        return {
            "calibration": cal.source,
            "parameters": {
                f: {"value": num(v), "stderr": num(s), "start": num(s0), "unit": unit(f), "identifiable": bool(ok)}
                for f, v, s, s0, ok in zip(self.parameters, self.value, self.stderr, self.start, unc.identifiable)
            },
            "Lambda": [num(v) for v in self.Lambda],
            "Lambda_stderr": [num(v) for v in self.Lambda_stderr],
            "loss": self.loss,
            "converged": self.converged,
            "iterations": self.iterations,
            "lbfgs_iterations": self.lbfgs_iterations,
            "lm_iterations": self.lm_iterations,
            "evaluations": self.evaluations,
            "message": self.message,
            "warnings": list(self.warnings),
            "noise": "sigma column of the profiles" if cal.weighted else "estimated from the residuals (no sigma column)",
            "residual_variance": unc.residual_variance,
            "chi2": 2 * self.loss if cal.weighted else None,
            "dof": unc.dof,
            "n_points": cal.n_points,
            "correlation": [[num(c) for c in row] for row in unc.correlation],
            "condition_number": num(unc.condition_number),
            "loss_history": [num(v) for v in self.loss_history],
            "experiments": exps,
            "elapsed_s": self.elapsed_s,
        }


def _unconstrained_start(cal: Calibration) -> np.ndarray:
    return np.array([to_unconstrained(f, v) for f, v in zip(cal.parameters, cal.start)])


def fit(calibration: Calibration, progress: bool | object = False) -> FitResult:
    """Fit ``calibration.parameters`` to every experiment's profile jointly (least squares).

    Args:
        calibration: from ``load_calibration`` or ``parse_calibration``.
        progress: True for a tqdm progress bar on stderr (shown when stderr is a terminal), a
            tqdm-like object, or False.

    Returns:
        ``FitResult``. Raises ``InputError`` if the model cannot be solved at the starting guess.
    """
    t0 = time.perf_counter()
    cal = calibration
    fields = cal.parameters
    data = jax.tree_util.tree_map(np.asarray, pack(cal))
    evaluate = compiled_objective(fields, cal.settings)
    bar, own_bar = None, False
    if progress is True:
        from tqdm.auto import tqdm

        bar, own_bar = tqdm(desc="jaxdrum fit", unit="it", leave=False, disable=None), True  # off when stderr is no terminal
        bar.set_postfix_str("compiling the objective (cached after the first run)")
    elif progress not in (False, None):
        bar = progress
    try:
        res: OptimResult = least_squares(evaluate, data, _unconstrained_start(cal), cal.max_iterations, progress=bar)
    finally:
        if own_bar:
            bar.close()
    ev = res.evaluation
    if not ev.ok:
        bad = [e.name for e, s in zip(cal.experiments, ev.out["status"]) if s != 0]
        names = ", ".join(f"{n} ({jaxdrum.STATUS_NAMES.get(int(s), s)})" for n, s in zip(bad, ev.out["status"][ev.out["status"] != 0]))
        where = f"{cal.source}: " if cal.source else ""
        raise InputError(f"{where}the surface solve fails at the starting guess for experiment {names}; change the starting guesses")
    m = mask(cal).ravel()
    J = ev.out["J"][m]
    r = ev.out["r"][m]
    unc = laplace(fields, res.u, J, r, cal.weighted, cal.n_points)
    value = physical_numpy(fields, res.u)
    feats = ev.out["features"]
    Jf = ev.out["J_features"].reshape(feats.shape + (len(fields),))
    se = {k: propagate(Jf[:, _F[k], :], unc.covariance_u) for k in ("Lambda", "y_mid", "y_end")}
    warnings = list(unc.warnings)
    if not res.converged:
        warnings.insert(0, f"not converged: {res.message} after {res.lbfgs_iterations + res.lm_iterations} iterations")
    if cal.weighted and unc.dof > 0:
        chi2 = float(r @ r)
        p_hi = stats.chi2.sf(chi2, unc.dof)
        p_lo = stats.chi2.cdf(chi2, unc.dof)
        if min(p_hi, p_lo) < 1e-3:
            warnings.append(
                f"chi^2 = {chi2:.4g} for {unc.dof} degrees of freedom (chi^2 / dof = {chi2 / unc.dof:.3g}): the sigma column "
                f"{'underestimates' if p_hi < p_lo else 'overestimates'} the scatter about the model, or the model does not fit; standard errors assume the sigmas are right"
            )
    scale = (np.concatenate([e.profile.sigma for e in cal.experiments]) if cal.weighted else np.ones(cal.n_points))
    resid_m = r * scale
    splits = np.cumsum([e.profile.n for e in cal.experiments])[:-1]
    return FitResult(
        calibration=cal, parameters=fields, value=value, stderr=unc.stderr, start=np.asarray(cal.start, float),
        uncertainty=unc, Lambda=feats[:, _F["Lambda"]], Lambda_stderr=se["Lambda"],
        y_mid=feats[:, _F["y_mid"]], y_mid_stderr=se["y_mid"], y_end=feats[:, _F["y_end"]], y_end_stderr=se["y_end"],
        residuals=np.split(resid_m, splits), loss=ev.loss, loss_history=res.history, converged=res.converged,
        message=res.message, iterations=res.lbfgs_iterations + res.lm_iterations, lbfgs_iterations=res.lbfgs_iterations,
        lm_iterations=res.lm_iterations, evaluations=res.evaluations, warnings=warnings,
        elapsed_s=time.perf_counter() - t0, u=res.u,
    )
