"""``compare``: fit every pair of surface models of ``[fit] models`` to the same experiments and
rank them (QAIC, QBIC, QAIC weights: the overdispersion-corrected AIC and BIC, with c-hat =
chi^2 / dof of the largest model; F tests for nested pairs; a goodness-of-fit p per model and
"every model is rejected by the data" when each fails it). The raw AIC, BIC, Akaike weights and
likelihood-ratio p (from chi^2 as if the sigmas were right) are kept beside them, named raw.

Each pair is an ordinary ``fit`` of its own calibration (``Calibration.comparison``: same
experiments, the pair's models, parameters and starting guesses), so each gets the standard
errors, identifiability and "Lambda is only bounded" warnings of a single fit. The statistics
are in ``criteria`` (conventions there: with a sigma column AIC = chi^2 + 2 k and BIC =
chi^2 + k ln n, the Gaussian log-likelihood up to a constant shared by all models; without,
n ln(RSS / n) in place of chi^2). Nested pairs: chord within zik and within rajchenbach (the
Lambda -> infinity limit, a boundary of the richer model's space, so p = 0.5 P(chi^2_1 > LR) for
one extra parameter; Self & Liang 1987), with the same axial model and the simpler pair's fitted
parameters among the richer's. Parabola and end_wall are not nested (``_problem.model_pairs.NOT_NESTED_AXIAL``).
A nested test gets no p-value where an extra parameter of the richer model other than the one that
carries Lambda (the boundary parameter) is not identified by its fit (the fit's identifiability
diagnosis, a bound of its range, or a relative standard error above ``MAX_RELATIVE_STDERR``):
Rajchenbach's flux_exponent near the chord limit, a parameter present only under the alternative,
where neither the chi^2 nor the F reference distribution holds (Davies 1977); it reads "not
identified".

The result and its fit.json: ``comparison_result``; comparison.csv and the printed table:
``comparison_table``.
"""

from __future__ import annotations

import math

import numpy as np

from jaxdrum import InputError

from .._ensemble.dispatch import on_cluster, wants_cluster
from .._fit.fit import fit
from .._fit.fit_result import FitResult
from .._fit.lambda_bounds import lambda_field
from .._problem.calibration import Calibration
from .._problem.model_pairs import NESTED_AZIMUTHAL, NOT_NESTED_AXIAL, label
from .._problem.parameters import unit
from . import criteria
from .comparison_result import ComparisonResult

#: relative standard error of an extra parameter above which a nested test reports "not identified"
MAX_RELATIVE_STDERR = 1.0
BOUNDARY_TEST = (
    "simpler model on the boundary of the richer one's space (Lambda -> infinity): LR ~ 0.5 chi2_(q-1) + 0.5 chi2_q "
    "under the simpler model (Self & Liang 1987), q = k_rich - k_simple; p = 0.5 P(chi2_(q-1) >= LR) + 0.5 P(chi2_q >= LR)"
)
BOUNDARY_F_TEST = (
    "simpler model on the boundary of the richer one's space (Lambda -> infinity), the variance from the richer "
    "model's residuals: p = 0.5 P(F_(q-1, dof_rich) >= q F / (q-1)) + 0.5 P(F_(q, dof_rich) >= F), the first term "
    "0 for q = 1 (Self & Liang 1987 with chi2_j / j replaced by F_(j, dof_rich))"
)


def _num(v):
    v = float(v)
    return v if math.isfinite(v) else None


def _row(result: FitResult) -> dict:
    cal = result.calibration
    res = [r for r in result.residuals if r is not None] + [r for r in result.azimuthal_residuals if r is not None]
    res_m = np.concatenate(res) if res else np.zeros(0)
    n, k = cal.n_points, len(result.parameters)
    two_loss = 2.0 * float(result.loss)
    ic = (
        criteria.information_criteria(n, k, chi2=two_loss)
        if cal.weighted
        else criteria.information_criteria(n, k, rss=two_loss)
    )
    scale = result.stderr_scale
    dof = n - k
    gof = criteria.goodness_of_fit(two_loss, dof) if cal.weighted else None
    return {
        "model": label(cal.models),
        "azimuthal": cal.models.azimuthal.name,
        "axial": cal.models.axial.name,
        "parameters": {
            f: {"value": _num(v), "stderr": _num(s), "stderr_unscaled": _num(s / scale), "unit": unit(f)}
            for f, v, s in zip(result.parameters, result.value, result.stderr)
        },
        "n": n,
        "k": k,
        "dof": dof,
        "chi2": two_loss if cal.weighted else None,
        "chi2_per_dof": two_loss / dof if cal.weighted and dof > 0 else None,
        "gof_p_value": gof,
        "rejected": gof is not None and gof < criteria.REJECT_P,
        "rss_m2": None if cal.weighted else two_loss,
        "rms_residual_m": _num(np.sqrt(np.mean(res_m**2))) if res_m.size else None,
        "aic_raw": _num(ic["aic"]),
        "bic_raw": _num(ic["bic"]),
        "aic": _num(ic["aic"]),
        "bic": _num(ic["bic"]),
        "converged": bool(result.converged),
        "warnings": list(result.warnings),
    }


def comparison_rows(fits) -> tuple[list[dict], float, int]:
    """The comparison's row of each fit, with QAIC / QBIC (c-hat from the largest model), their
    deltas and weights, the QAIC rank, and the raw AIC / BIC criteria beside them; and (c-hat, the
    index of the model it came from, -1 without sigma)."""
    rows = [_row(f) for f in fits]
    weighted = all(r["chi2"] is not None for r in rows)
    if weighted:
        c, ic = criteria.c_hat([r["chi2"] for r in rows], [r["k"] for r in rows], rows[0]["n"])
    else:
        c, ic = 1.0, -1
    for r in rows:
        if weighted:
            q = criteria.quasi_criteria(r["n"], r["k"], r["chi2"], c)
            r.update(qaic=_num(q["qaic"]), qbic=_num(q["qbic"]), K=q["K"])
        else:  # the noise variance is fitted: QAIC = AIC
            r.update(qaic=r["aic"], qbic=r["bic"], K=r["k"])

    def inf(v):
        return math.inf if v is None else v

    aic, bic = [inf(r["aic"]) for r in rows], [inf(r["bic"]) for r in rows]
    qaic, qbic = [inf(r["qaic"]) for r in rows], [inf(r["qbic"]) for r in rows]
    d_aic, w = criteria.akaike_weights(aic)
    d_bic, _ = criteria.akaike_weights(bic)
    d_qaic, wq = criteria.akaike_weights(qaic)
    d_qbic, _ = criteria.akaike_weights(qbic)
    for i, r in enumerate(rows):
        r.update(
            c_hat=c,
            delta_qaic=_num(d_qaic[i]),
            qaic_weight=float(wq[i]),
            delta_qbic=_num(d_qbic[i]),
            delta_aic_raw=_num(d_aic[i]),
            delta_bic_raw=_num(d_bic[i]),
            akaike_weight_raw=float(w[i]),
            delta_aic=_num(d_aic[i]),
            delta_bic=_num(d_bic[i]),
            akaike_weight=float(w[i]),
            rank=int(criteria.ranking(qaic)[i]),
        )
    return rows, c, ic


def unidentified_extra(fit: FitResult, extra: list[str]) -> list[str]:
    """The extra parameters of a nested test's richer ``fit``, other than the one Lambda scales with
    (the boundary parameter), that its fit does not identify: the identifiability diagnosis (flat
    direction, a bound of the range, Lambda only bounded), or a relative standard error above
    ``MAX_RELATIVE_STDERR``; each as "name (why)"."""
    boundary, _ = lambda_field(fit.parameters)
    out = []
    for f in extra:
        if f == boundary:
            continue
        j = fit.parameters.index(f)
        v, se = float(fit.value[j]), float(fit.stderr[j])
        if not bool(fit.uncertainty.identifiable[j]) or not math.isfinite(se):
            out.append(f"{f} (not identifiable by the fit)")
        elif v == 0.0 or se / abs(v) > MAX_RELATIVE_STDERR:
            out.append(f"{f} (relative standard error {se / abs(v) if v else math.inf:.3g})")
    return out


def nested_tests(fits, rows) -> tuple[list[dict], list[str]]:
    """Likelihood-ratio tests of the nested pairs of fits, and notes on the pairs that are not."""
    tests, notes = [], []
    for i, fs in enumerate(fits):
        for j, fr in enumerate(fits):
            ms, mr = fs.calibration.models, fr.calibration.models
            if i == j or ms.axial != mr.axial:
                if i < j and ms.azimuthal == mr.azimuthal and ms.axial != mr.axial:
                    names = {ms.axial.name, mr.axial.name}
                    why = (
                        NOT_NESTED_AXIAL if names == {"parabola", "end_wall"} else "not nested (different axial models)"
                    )
                    notes.append(f"{rows[i]['model']} vs {rows[j]['model']}: {why}")
                continue
            reason = NESTED_AZIMUTHAL.get((ms.azimuthal.name, mr.azimuthal.name))
            if reason is None:
                continue
            extra = [f for f in fr.parameters if f not in fs.parameters]
            if not set(fs.parameters) <= set(fr.parameters) or not extra:
                notes.append(
                    f"{rows[i]['model']} vs {rows[j]['model']}: no likelihood-ratio test, the simpler pair's parameters "
                    f"({', '.join(fs.parameters)}) are not a subset of the richer's ({', '.join(fr.parameters)})"
                )
                continue
            n = rows[i]["n"]
            key = "chi2" if fs.calibration.weighted else "rss_m2"
            if fs.calibration.weighted:
                lr = criteria.likelihood_ratio(n, chi2_simple=rows[i]["chi2"], chi2_rich=rows[j]["chi2"])
            else:
                lr = criteria.likelihood_ratio(n, rss_simple=rows[i]["rss_m2"], rss_rich=rows[j]["rss_m2"])
            df = len(extra)
            dof_rich = rows[j]["dof"]
            F, p_F = criteria.f_test(rows[i][key], rows[j][key], df, dof_rich) if dof_rich > 0 else (None, None)
            p_raw = criteria.boundary_lr_pvalue(lr, df)
            unidentified = unidentified_extra(fr, extra)
            if unidentified:
                p_F = p_raw = None
            tests.append(
                {
                    "simple": rows[i]["model"],
                    "rich": rows[j]["model"],
                    "why_nested": reason,
                    "extra_parameters": extra,
                    "df": df,
                    "F": F,
                    "df_den": dof_rich,
                    "p_value": p_F,
                    "not_identified": unidentified,
                    "null_distribution": BOUNDARY_F_TEST,
                    "LR": lr,
                    "p_value_raw": p_raw,
                    "null_distribution_raw": BOUNDARY_TEST,
                }
            )
    return tests, notes


def compare(calibration: Calibration, progress: bool | object = False, cluster=None) -> ComparisonResult:
    """Fit every pair of ``calibration.comparison`` (from ``[fit] models``) and compare them.

    Raises ``InputError`` (naming the pair) if a pair's model cannot be solved at its starting
    guesses. The ensembles of every pair run on ``cluster``, or on the one cluster that the
    calibration's ``[compute]`` table names, connected once for all pairs."""
    if cluster is None and wants_cluster(calibration):
        return on_cluster(lambda c: compare(calibration, progress, c), calibration, progress)
    cals = calibration.comparison or (calibration,)
    fits = []
    for c in cals:
        try:
            fits.append(fit(c, progress=progress, cluster=cluster))
        except InputError as err:
            raise InputError(f"model {label(c.models)}: {err}") from None
    rows, c, ic = comparison_rows(fits)
    tests, notes = nested_tests(fits, rows)
    return ComparisonResult(
        calibration, tuple(fits), rows, tests, notes, bool(cals[0].weighted), c, rows[ic]["model"] if ic >= 0 else None
    )
