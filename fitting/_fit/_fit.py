"""``fit``: calibrate the fitted parameters of a ``Calibration`` against its measured profiles."""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np
from scipy import stats

import jaxdrum
from jaxdrum import InputError, Inputs, speed_from_fraction

from .._ensemble._multistart import bootstrap, multistart, on_cluster, starts_report, wants_cluster
from .._least_squares._objective import FEATURES, compiled_objective, mask, pack
from .._least_squares._optimiser import OptimResult, least_squares
from .._least_squares._uncertainty import Uncertainty, laplace, propagate
from .._problem._calibration import Calibration
from .._problem._model_pairs import model_names
from .._problem._parameters import physical_numpy, to_unconstrained, unit

_F = {name: i for i, name in enumerate(FEATURES)}


@dataclasses.dataclass
class FitResult:
    """A calibration's fitted parameters with their uncertainties.

    Attributes:
        calibration: what was fitted.
        parameters: fitted input fields; value, stderr: (p,) in SI units (stderr NaN where not
            identifiable; with sigma scaled by sqrt(max(1, chi^2 / dof)), the Birge ratio:
            ``_uncertainty``; ``stderr_unscaled`` beside it); start: the starting guesses.
        uncertainty: covariances and identifiability diagnostics.
        Lambda, Lambda_stderr: (E,) fitted Lambda of each experiment (-).
        y_mid, y_end: (E,) fitted features (m); y_mid_stderr, y_end_stderr: (E,) (m).
        residuals: per experiment, y_model - y at the measured axial points (m); None for an
            experiment without an axial profile.
        azimuthal_residuals: per experiment, the signed distance of each cross-section point from
            the fitted surface (m, positive above it, outside the bed); None without a cross-section.
        loss: 0.5 sum r^2 at the end (r = (y_model - y) / sigma with sigma, in m without: then m^2).
        loss_history: loss after each iteration (the first entry is the start).
        converged, message: convergence of the optimiser (and every solve ok).
        iterations: L-BFGS + Levenberg-Marquardt iterations; lbfgs_iterations, lm_iterations.
        evaluations: calls of the compiled objective.
        warnings: plain-language warnings (non-identifiability, correlations, chi^2, convergence).
        elapsed_s: wall time of the fit (s).
        lambda_bounded: when Lambda is only bounded by the data (``lambda_bounds``): the parameter
            whose error bar was withdrawn and the bound factor; else None.
        starts: the multi-start (``[fit] starts``; ``_ensemble.starts_report``): its box, the
            distinct minima found (parameters, loss, Delta chi^2 to the best, how many starts
            reached each); None without one.
        bootstrap: the bootstrap (``[fit] bootstrap``; ``_ensemble.bootstrap``): median, standard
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
    lambda_bounded: dict | None = None
    inflection_distance: np.ndarray | None = None
    tier: np.ndarray | None = None
    starts: dict | None = None
    bootstrap: dict | None = None

    def __getitem__(self, name: str) -> float:
        """Fitted value of a parameter by field name or alias (SI units)."""
        from .._problem._parameters import canonical_parameter

        return float(self.value[self.parameters.index(canonical_parameter(name))])

    def stderr_of(self, name: str) -> float:
        """Standard error of a parameter (SI units), scaled by ``stderr_scale``."""
        from .._problem._parameters import canonical_parameter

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


def _unconstrained_start(cal: Calibration) -> np.ndarray:
    return np.array([to_unconstrained(f, v) for f, v in zip(cal.parameters, cal.start)])


def fit(calibration: Calibration, progress: bool | object = False, cluster=None) -> FitResult:
    """Fit ``calibration.parameters`` to every experiment's profile jointly (least squares).

    With ``[fit] starts = N`` the fit is first run from N Sobol points of the parameter box as
    well as from the starting guess (batched fits), and the reported fit is polished from the
    best minimum; with ``[fit] bootstrap = B``, B refits on resampled residuals give percentile
    intervals (``_ensemble``). Both run on ``cluster`` (a connected ``jaxdrum.Cluster``) if given,
    else where ``calibration.compute`` says (in-process by default, on one device).

    Args:
        calibration: from ``load_calibration`` or ``parse_calibration``.
        progress: True for a tqdm progress bar on stderr (shown when stderr is a terminal), a
            tqdm-like object, or False.
        cluster: a connected ``jaxdrum.Cluster`` for the ensembles, or None.

    Returns:
        ``FitResult``. Raises ``InputError`` if the model cannot be solved at the starting guess
        (with a multi-start: at every starting point).
    """
    if cluster is None and wants_cluster(calibration):
        return on_cluster(lambda c: fit(calibration, progress, c), calibration, progress)
    t0 = time.perf_counter()
    cal = calibration
    fields = cal.parameters
    data = jax.tree_util.tree_map(np.asarray, pack(cal))
    evaluate = compiled_objective(fields, cal.settings, cal.models)
    bar, own_bar = None, False
    if progress is True:
        from tqdm.auto import tqdm

        bar, own_bar = (
            tqdm(desc="jaxdrum fit", unit="it", leave=False, disable=None),
            True,
        )  # off when stderr is no terminal
        bar.set_postfix_str("compiling the objective (cached after the first run)")
    elif progress not in (False, None):
        bar = progress
    u0, ens, ens_bar = _unconstrained_start(cal), None, None
    if (cal.starts or cal.bootstrap) and progress is True:
        from tqdm.auto import tqdm

        ens_bar = tqdm(desc="jaxdrum fit ensembles", unit="fit", leave=False, disable=None)
    try:
        if cal.starts:
            if ens_bar is not None:
                ens_bar.total = cal.starts + 1 + cal.bootstrap
            ens = multistart(cal, cluster, ens_bar)
            if ens["best_u"] is not None:
                u0 = ens["best_u"]
        res: OptimResult = least_squares(evaluate, data, u0, cal.max_iterations, progress=bar)
    finally:
        if own_bar:
            bar.close()
    ev = res.evaluation
    if not ev.ok:
        if ens_bar is not None:
            ens_bar.close()
        bad = [e.name for e, s in zip(cal.experiments, ev.out["status"]) if s != 0]
        names = ", ".join(
            f"{n} ({jaxdrum.STATUS_NAMES.get(int(s), s)})" for n, s in zip(bad, ev.out["status"][ev.out["status"] != 0])
        )
        where = f"{cal.source}: " if cal.source else ""
        raise InputError(
            f"{where}the surface solve fails at the starting guess for experiment {names}; change the starting guesses"
        )
    m = mask(cal).ravel()
    J = ev.out["J"][m]
    r = ev.out["r"][m]
    unc = laplace(fields, res.u, J, r, cal.weighted, cal.n_points)
    value = physical_numpy(fields, res.u)
    feats = ev.out["features"]
    Jf = ev.out["J_features"].reshape(feats.shape + (len(fields),))
    se = {k: propagate(Jf[:, _F[k], :], unc.covariance_u) for k in ("Lambda", "y_mid", "y_end")}
    lam = feats[:, _F["Lambda"]]
    se["Lambda"] = np.where(np.isfinite(lam), se["Lambda"], np.nan)  # chord: Lambda = infinity, no error bar
    with np.errstate(invalid="ignore", divide="ignore"):
        dlnlam_du = Jf[:, _F["Lambda"], :] / lam[:, None]
    warnings = list(unc.warnings)
    if not res.converged:
        warnings.insert(0, f"not converged: {res.message} after {res.lbfgs_iterations + res.lm_iterations} iterations")
    warnings += fit_warnings(unc)
    residuals, az_residuals = _split_residuals(cal, r)
    bounded = lambda_bounds(cal, evaluate, data, res.u, ev.loss, unc, lam, dlnlam_du)
    for i in bounded["flat"]:
        se["Lambda"][i] = np.nan
    if bounded["warning"]:
        warnings.append(bounded["warning"])
        for f in bounded["fields"]:
            j = fields.index(f)
            unc.stderr[j] = np.nan
            unc.stderr_unscaled[j] = np.nan
            unc.identifiable[j] = False
            for m_ in (unc.covariance, unc.correlation):
                m_[j, :] = np.nan
                m_[:, j] = np.nan
    starts_entry = boot_entry = None
    try:
        if ens is not None:
            starts_entry, w = starts_report(cal, ens, ev.loss)
            warnings += w
        if cal.bootstrap:
            if ens_bar is not None and ens_bar.total is None:
                ens_bar.total = cal.bootstrap
            boot_entry, w = bootstrap(cal, res.u, ev.out, cluster, ens_bar, unc.identifiable, bool(bounded["warning"]))
            warnings += w
    finally:
        if ens_bar is not None:
            ens_bar.close()
    return FitResult(
        calibration=cal,
        parameters=fields,
        value=value,
        stderr=unc.stderr,
        start=np.asarray(cal.start, float),
        uncertainty=unc,
        Lambda=feats[:, _F["Lambda"]],
        Lambda_stderr=se["Lambda"],
        y_mid=feats[:, _F["y_mid"]],
        y_mid_stderr=se["y_mid"],
        y_end=feats[:, _F["y_end"]],
        y_end_stderr=se["y_end"],
        residuals=residuals,
        azimuthal_residuals=az_residuals,
        lambda_bounded={"parameter": bounded["fields"][0], "lower_factor": bounded["lower_factor"]}
        if bounded["warning"]
        else None,
        starts=starts_entry,
        bootstrap=boot_entry,
        inflection_distance=feats[:, _F["inflection_distance"]],
        tier=feats[:, _F["tier"]].astype(int),
        loss=ev.loss,
        loss_history=res.history,
        converged=res.converged,
        message=res.message,
        iterations=res.lbfgs_iterations + res.lm_iterations,
        lbfgs_iterations=res.lbfgs_iterations,
        lm_iterations=res.lm_iterations,
        evaluations=res.evaluations,
        warnings=warnings,
        elapsed_s=time.perf_counter() - t0,
        u=res.u,
    )


def fit_warnings(unc: Uncertainty) -> list[str]:
    """The goodness-of-fit warnings of a weighted fit: the model rejected (p < 0.01; the standard
    errors scaled by the Birge ratio), or the sigmas overstating the scatter (P(chi^2 <= observed)
    < 1e-3; not scaled down)."""
    if unc.chi2 is None or unc.dof <= 0:
        return []
    chi2, dof = unc.chi2, unc.dof
    head = f"chi^2 = {chi2:.4g} for {dof} degrees of freedom (chi^2 / dof = {chi2 / dof:.3g}, p = {unc.p_value:.3g})"
    if unc.rejected:
        return [
            f"the model is rejected by the data: {head}; the sigma column underestimates the scatter about the model, or "
            f"the model does not describe these data; standard errors are scaled by sqrt(chi^2 / dof) = {unc.scale:.3g} "
            "(stderr_unscaled beside them), which is honest only if the misfit is noise-like"
        ]
    if stats.chi2.cdf(chi2, dof) < 1e-3:
        return [
            f"{head}: the sigma column overestimates the scatter about the model; standard errors use the stated sigmas "
            "(not scaled down)"
        ]
    return []


def _split_residuals(cal: Calibration, r: np.ndarray):
    """Per-experiment residuals in metres from the masked residual vector r (axial block first,
    then the cross-sections, each in experiment order): (axial, azimuthal) lists, None where an
    experiment lacks that profile."""
    axial, azim = [], []
    k = 0
    for kind, out in (("profile", axial), ("azimuthal", azim)):
        for e in cal.experiments:
            prof = getattr(e, kind)
            if prof is None:
                out.append(None)
                continue
            scale = prof.sigma if prof.sigma is not None else 1.0
            out.append(np.asarray(r[k : k + prof.n]) * scale)
            k += prof.n
    return axial, azim


#: Factor by which Lambda is raised to test the flat (straight-chord) limit.
FLAT_FACTOR = 1e3
#: Delta chi^2 of a two-sided 95 % interval of one parameter (the reported bound).
DCHI2 = 3.841
#: Delta chi^2 (3 sigma) below which the flat limit counts as consistent with the data.
DCHI2_FLAT = 9.0
#: Standard error of ln Lambda above which a Gauss-Newton error bar means nothing (100 %).
MAX_LN_LAMBDA_SE = 1.0


#: Fitted parameters that the azimuthal model's Lambda may scale with, in order of preference
#: (Zik: Lambda ~ 1 / (eta omega); Rajchenbach: Lambda_R = 2 C / (omega R^2)).
LAMBDA_FIELDS = ("granular_viscosity", "flux_coefficient", "speed")


def _lambda_field(fields, dlnlam_du=None) -> tuple[str | None, float]:
    """(field, s): the fitted parameter that Lambda of every experiment scales with, and
    s = d ln Lambda / d u of it (u = ln of the parameter: -1 for eta and omega, +1 for
    Rajchenbach's C), taken from the fit's feature Jacobian ``dlnlam_du`` (E, p) where given; a
    parameter that Lambda does not depend on (|s| < 0.5, e.g. eta under Rajchenbach) is skipped."""
    for f in LAMBDA_FIELDS:
        if f in fields:
            if dlnlam_du is None:
                return f, -1.0
            col = np.asarray(dlnlam_du)[:, fields.index(f)]
            col = col[np.isfinite(col)]
            s = float(np.median(col)) if col.size else 0.0
            if abs(s) >= 0.5:
                return f, s
    return None, 0.0


def lambda_bounds(cal: Calibration, evaluate, data, u, loss, unc, Lambda, dlnlam_du=None) -> dict:
    """Is Lambda only bounded (from below) by these data?

    At large Lambda the surface tends to the straight chord at slope mu and the data stop
    depending on Lambda: a fit can then report a finite Lambda with an error bar that means
    nothing. The test: raise Lambda of every experiment by ``FLAT_FACTOR`` (through eta, or omega
    when eta is not fitted; the other parameters at their fitted values) and compare the loss:
    if 2 Delta loss / s^2 < ``DCHI2_FLAT`` (3 sigma), the data cannot exclude the flat limit; and
    if the Gauss-Newton standard error of ln Lambda exceeds ``MAX_LN_LAMBDA_SE`` (100 %), the
    quadratic approximation behind the error bar does not hold. Either way Lambda is only
    bounded. Then
    the lower bound on Lambda (upper bound on eta) is located on the same line towards small
    Lambda, along the linearised profile direction (the other parameters following their
    Gauss-Newton conditional optimum), where 2 Delta loss / s^2 reaches DCHI2. s^2 is the fit's
    variance factor (``Uncertainty.residual_variance``): c-hat = max(1, chi^2 / dof) with sigma, so
    that Delta chi^2 is measured in units of the actual scatter about the model, as the standard
    errors are (a fit with chi^2 / dof = 70 needs Delta chi^2 = 70 x 3.84 for a 95 % bound).

    Returns a dict: ``flat`` (indices of the experiments concerned: all, since the parameter is
    shared, when the test fires; else empty), ``fields`` (the parameters whose error bars are
    then withdrawn), ``warning`` (a sentence or None), ``lower_factor`` (the bound as a factor on
    the fitted Lambda, or None).
    """
    out = {"flat": [], "fields": [], "warning": None, "lower_factor": None}
    f, slope = _lambda_field(cal.parameters, dlnlam_du)
    if f is None or not np.isfinite(loss) or not np.all(np.isfinite(Lambda)):
        return out  # (no Lambda to bound, e.g. the chord model's Lambda = infinity)
    if not unc.identifiable[cal.parameters.index(f)]:
        return out  # (a non-identifiable eta, e.g. with omega, has its own warning)
    j = cal.parameters.index(f)
    # u_j shift that raises Lambda by a factor e: -1 for eta and omega (Lambda ~ exp(-u_j)), +1 for C
    sign = math.copysign(1.0, slope) if abs(abs(slope) - 1.0) < 1e-3 else 1.0 / slope
    s2 = unc.residual_variance if unc.residual_variance > 0 else 1.0
    e_j = np.zeros(len(u))
    e_j[j] = 1.0  # u_j = ln eta (or ln omega): Lambda ~ exp(-u_j)

    def dchi2(v):
        ev = evaluate(np.asarray(v, np.float64), data)
        out_ = jax.device_get(ev)
        if np.any(np.asarray(out_["status"]) != 0):
            return np.inf
        r = np.asarray(out_["r"])
        return float(r @ r - 2.0 * loss) / s2

    flat = dchi2(u + sign * math.log(FLAT_FACTOR) * e_j)
    se_ln = math.sqrt(unc.covariance_u[j, j]) if np.isfinite(unc.covariance_u[j, j]) else math.inf
    if not (flat < DCHI2_FLAT or se_ln > MAX_LN_LAMBDA_SE):
        return out
    # linearised profile direction for a shift of u_j: the others follow -H_oo^-1 H_oj
    cov = unc.covariance_u
    direction = e_j.copy()
    if np.all(np.isfinite(cov)) and cov[j, j] > 0:
        direction = cov[:, j] / cov[j, j]
    lower = None
    for t in np.geomspace(0.02, math.log(1e4), 24):  # towards small Lambda (larger eta)
        if dchi2(u - sign * t * direction) >= DCHI2:
            lower = math.exp(-t)
            break
    names = ", ".join(e.name for e in cal.experiments)
    value = math.exp(u[j])
    if lower is not None:
        lams = ", ".join(f"Lambda[{e.name}] >= {lam * lower:.4g}" for e, lam in zip(cal.experiments, Lambda))
        rel = "<=" if sign < 0 else ">="
        bound = f"95 % bounds: {lams}, {f} {rel} {value * lower ** (1.0 / sign):.4g} {unit(f)}"
    else:
        bound = "no lower bound on Lambda either, within a factor 1e4 of the fit"
    out.update(
        flat=list(range(len(cal.experiments))),
        fields=[f],
        lower_factor=lower,
        warning=(
            f"Lambda is only bounded (from below), not measured: the profiles of {names} hardly tell the surface from the flat limit "
            f"Lambda -> infinity, where the surface tends to a straight chord at slope mu (raising Lambda {FLAT_FACTOR:g}-fold changes "
            f"chi^2 by only {flat:.3g}; the Gauss-Newton error of ln Lambda would be {se_ln:.2g}); {bound}; "
            f"the standard errors of {f} and Lambda are not reported"
        ),
    )
    return out
