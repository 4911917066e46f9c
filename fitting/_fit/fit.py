"""``fit``: calibrate the fitted parameters of a ``Calibration`` against its measured profiles.

The optimiser (``_least_squares.optimiser.least_squares``: L-BFGS, then a Levenberg-Marquardt
polish) runs on the compiled objective from the starting guess (with ``[fit] starts``, from the
best minimum of the multi-start); the Gauss-Newton covariance at the minimum gives the standard
errors and identifiability (``_least_squares.uncertainty``), the delta method those of the
features, and ``lambda_bounds`` withdraws the error bars of a Lambda that the data only bound.
``[fit] bootstrap`` then refits on resampled residuals about the result.
"""

from __future__ import annotations

import time

import jax
import numpy as np
from scipy import stats

import jaxdrum
from jaxdrum import InputError

from .._ensemble.bootstrap import bootstrap
from .._ensemble.dispatch import on_cluster, wants_cluster
from .._ensemble.multistart import multistart, starts_report
from .._least_squares.objective import FEATURES, compiled_objective, mask, pack
from .._least_squares.optimiser import OptimResult, least_squares
from .._least_squares.uncertainty import Uncertainty, laplace, propagate
from .._problem.calibration import Calibration
from .._problem.parameters import physical_numpy, to_unconstrained
from .fit_result import FitResult
from .lambda_bounds import lambda_bounds

_F = {name: i for i, name in enumerate(FEATURES)}


def _unconstrained_start(cal: Calibration) -> np.ndarray:
    return np.array([to_unconstrained(f, v) for f, v in zip(cal.parameters, cal.start)])


def fit(calibration: Calibration, progress: bool | object = False, cluster=None) -> FitResult:
    """Fit ``calibration.parameters`` to every experiment's profile jointly (least squares).

    With ``[fit] starts = N`` the fit is first run from N Sobol points of the parameter box as
    well as from the starting guess (batched fits), and the reported fit is polished from the
    best minimum; with ``[fit] bootstrap = B``, B refits on resampled residuals give percentile
    intervals (``fitting._ensemble``). Both run on ``cluster`` (a connected ``jaxdrum.Cluster``) if given,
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
    residuals, az_residuals, layer_residuals = _split_residuals(cal, r)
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
        layer_residuals=layer_residuals,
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
    """Per-experiment residuals in SI units from the masked residual vector r (axial block first,
    then the cross-sections, then the layer profiles, each in experiment order): (axial, azimuthal,
    layer) lists, None where an experiment lacks that profile; a layer's entry is
    {field: model - measured (m or m/s)}."""
    axial, azim, layer = [], [], []
    k = 0
    for kind, out in (("profile", axial), ("azimuthal", azim), ("layer", layer)):
        for e in cal.experiments:
            prof = getattr(e, kind)
            if prof is None:
                out.append(None)
                continue
            scale = prof.sigma if prof.sigma is not None else 1.0
            res = np.asarray(r[k : k + prof.n]) * scale
            if kind == "layer":
                res = {f: res[np.asarray(prof.field) == j] for j, f in enumerate(prof.fields)}
            out.append(res)
            k += prof.n
    return axial, azim, layer
