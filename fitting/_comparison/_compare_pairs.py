"""``compare``: fit every pair of surface models of ``[fit] models`` to the same experiments and
rank them (QAIC, QBIC, QAIC weights: the overdispersion-corrected AIC and BIC, with c-hat =
chi^2 / dof of the largest model; F tests for nested pairs; a goodness-of-fit p per model and
"every model is rejected by the data" when each fails it). The raw AIC, BIC, Akaike weights and
likelihood-ratio p (from chi^2 as if the sigmas were right) are kept beside them, named raw.

Each pair is an ordinary ``fit`` of its own calibration (``Calibration.comparison``: same
experiments, the pair's models, parameters and starting guesses), so each gets the standard
errors, identifiability and "Lambda is only bounded" warnings of a single fit. The statistics
are in ``_compare`` (conventions there: with a sigma column AIC = chi^2 + 2 k and BIC =
chi^2 + k ln n, the Gaussian log-likelihood up to a constant shared by all models; without,
n ln(RSS / n) in place of chi^2). Nested pairs: chord within zik and within rajchenbach (the
Lambda -> infinity limit, a boundary of the richer model's space, so p = 0.5 P(chi^2_1 > LR) for
one extra parameter; Self & Liang 1987), with the same axial model and the simpler pair's fitted
parameters among the richer's. Parabola and end_wall are not nested (``_models.NOT_NESTED_AXIAL``).
A nested test gets no p-value where an extra parameter of the richer model other than the one that
carries Lambda (the boundary parameter) is not identified by its fit (the fit's identifiability
diagnosis, a bound of its range, or a relative standard error above ``MAX_RELATIVE_STDERR``):
Rajchenbach's flux_exponent near the chord limit, a parameter present only under the alternative,
where neither the chi^2 nor the F reference distribution holds (Davies 1977); it reads "not
identified".
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math

import numpy as np

from jaxdrum import InputError

from .._ensemble._multistart import on_cluster, wants_cluster
from .._fit._fit import FitResult, fit
from .._problem._calibration import Calibration
from .._problem._model_pairs import NESTED_AZIMUTHAL, NOT_NESTED_AXIAL, label
from .._problem._parameters import unit
from . import _criteria

CONVENTION_SIGMA = (
    "Gaussian errors with the profiles' sigma (known): -2 ln L = chi2 + const (the same const for every model), "
    "AIC = chi2 + 2k, BIC = chi2 + k ln n, LR = chi2_simple - chi2_rich"
)
CONVENTION_RSS = (
    "Gaussian errors of one unknown sigma (no sigma column, fitted as RSS/n): -2 ln L = n ln(RSS/n) + const, "
    "AIC = n ln(RSS/n) + 2k, BIC = n ln(RSS/n) + k ln n (the variance parameter, common to all, not counted), "
    "LR = n ln(RSS_simple/RSS_rich)"
)
CONVENTION_Q = (
    "overdispersion-corrected (Burnham & Anderson 2002, Sect. 2.5): c_hat = max(1, chi2/dof) of the largest model, "
    "QAIC = chi2/c_hat + 2K, QBIC = chi2/c_hat + K ln n, K = k + 1 when c_hat > 1 (else k); ranked by QAIC; "
    "nested pairs: F = (delta chi2 / q) / (chi2_rich / dof_rich), p from the F distribution (boundary mixture); "
    "goodness of fit p = P(chi2_dof >= chi2), rejected below 0.01. aic, bic, delta_aic, delta_bic, akaike_weight "
    "(also as *_raw) and LR, p_value_raw are the raw criteria, as if the sigmas were right"
)
CONVENTION_Q_RSS = (
    "no sigma column: the noise variance is fitted (n ln(RSS/n)), c_hat = 1, QAIC = AIC, QBIC = BIC; nested pairs: "
    "F = ((RSS_simple - RSS_rich) / q) / (RSS_rich / dof_rich), p from the F distribution (boundary mixture); "
    "no goodness-of-fit test"
)
#: relative standard error of an extra parameter above which a nested test reports "not identified"
MAX_RELATIVE_STDERR = 1.0
REJECTED_ALL = "every model is rejected by the data"
BOUNDARY_TEST = (
    "simpler model on the boundary of the richer one's space (Lambda -> infinity): LR ~ 0.5 chi2_(q-1) + 0.5 chi2_q "
    "under the simpler model (Self & Liang 1987), q = k_rich - k_simple; p = 0.5 P(chi2_(q-1) >= LR) + 0.5 P(chi2_q >= LR)"
)
BOUNDARY_F_TEST = (
    "simpler model on the boundary of the richer one's space (Lambda -> infinity), the variance from the richer "
    "model's residuals: p = 0.5 P(F_(q-1, dof_rich) >= q F / (q-1)) + 0.5 P(F_(q, dof_rich) >= F), the first term "
    "0 for q = 1 (Self & Liang 1987 with chi2_j / j replaced by F_(j, dof_rich))"
)


@dataclasses.dataclass
class ComparisonResult:
    """The fits of every pair of models and their comparison.

    Attributes:
        calibration: the calibration (its ``comparison`` holds one calibration per pair).
        fits: one ``FitResult`` per pair, in the order of ``[fit] models``.
        rows: per pair, the comparison's numbers (``as_dict()["comparison"]["models"]``).
        tests: likelihood-ratio tests of the nested pairs.
        notes: pairs compared by QAIC/QBIC only, and why.
        weighted: True when the profiles carry sigma (then chi2 is reported).
        c_hat: the overdispersion factor of QAIC (1 without sigma); c_hat_model: the model it
            came from (None without sigma).
    """

    calibration: Calibration
    fits: tuple[FitResult, ...]
    rows: list[dict]
    tests: list[dict]
    notes: list[str]
    weighted: bool
    c_hat: float = 1.0
    c_hat_model: str | None = None

    @property
    def all_rejected(self) -> bool:
        """True when every model fails the goodness-of-fit test (p < 0.01)."""
        return bool(self.rows) and all(r["rejected"] for r in self.rows)

    @property
    def labels(self) -> list[str]:
        return [r["model"] for r in self.rows]

    def best(self) -> FitResult:
        """The fit ranked first (smallest QAIC)."""
        return self.fits[[r["rank"] for r in self.rows].index(1)]

    def comparison_dict(self) -> dict:
        order = sorted(range(len(self.rows)), key=lambda i: self.rows[i]["rank"])
        return {
            "convention": CONVENTION_SIGMA if self.weighted else CONVENTION_RSS,
            "convention_corrected": CONVENTION_Q if self.weighted else CONVENTION_Q_RSS,
            "ranking": [self.rows[i]["model"] for i in order],
            "ranked_by": "QAIC (smallest first); QBIC, delta_QBIC and the raw AIC, BIC given alongside",
            "c_hat": self.c_hat,
            "c_hat_model": self.c_hat_model,
            "every_model_rejected": self.all_rejected,
            "verdict": REJECTED_ALL if self.all_rejected else None,
            "models": self.rows,
            "likelihood_ratio_tests": self.tests,
            "nested_tests": self.tests,
            "not_nested": self.notes,
        }

    def as_dict(self) -> dict:
        """The content of fit.json for a comparison: ``comparison`` and each pair's fit."""
        return {
            "calibration": self.calibration.source,
            "comparison": self.comparison_dict(),
            "fits": {lab: f.as_dict() for lab, f in zip(self.labels, self.fits)},
        }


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
        _criteria.information_criteria(n, k, chi2=two_loss)
        if cal.weighted
        else _criteria.information_criteria(n, k, rss=two_loss)
    )
    scale = result.stderr_scale
    dof = n - k
    gof = _criteria.goodness_of_fit(two_loss, dof) if cal.weighted else None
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
        "rejected": gof is not None and gof < _criteria.REJECT_P,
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
        c, ic = _criteria.c_hat([r["chi2"] for r in rows], [r["k"] for r in rows], rows[0]["n"])
    else:
        c, ic = 1.0, -1
    for r in rows:
        if weighted:
            q = _criteria.quasi_criteria(r["n"], r["k"], r["chi2"], c)
            r.update(qaic=_num(q["qaic"]), qbic=_num(q["qbic"]), K=q["K"])
        else:  # the noise variance is fitted: QAIC = AIC
            r.update(qaic=r["aic"], qbic=r["bic"], K=r["k"])

    def inf(v):
        return math.inf if v is None else v

    aic, bic = [inf(r["aic"]) for r in rows], [inf(r["bic"]) for r in rows]
    qaic, qbic = [inf(r["qaic"]) for r in rows], [inf(r["qbic"]) for r in rows]
    d_aic, w = _criteria.akaike_weights(aic)
    d_bic, _ = _criteria.akaike_weights(bic)
    d_qaic, wq = _criteria.akaike_weights(qaic)
    d_qbic, _ = _criteria.akaike_weights(qbic)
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
            rank=int(_criteria.ranking(qaic)[i]),
        )
    return rows, c, ic


def unidentified_extra(fit: FitResult, extra: list[str]) -> list[str]:
    """The extra parameters of a nested test's richer ``fit``, other than the one Lambda scales with
    (the boundary parameter), that its fit does not identify: the identifiability diagnosis (flat
    direction, a bound of the range, Lambda only bounded), or a relative standard error above
    ``MAX_RELATIVE_STDERR``; each as "name (why)"."""
    from .._fit._fit import _lambda_field

    boundary, _ = _lambda_field(fit.parameters)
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
                lr = _criteria.likelihood_ratio(n, chi2_simple=rows[i]["chi2"], chi2_rich=rows[j]["chi2"])
            else:
                lr = _criteria.likelihood_ratio(n, rss_simple=rows[i]["rss_m2"], rss_rich=rows[j]["rss_m2"])
            df = len(extra)
            dof_rich = rows[j]["dof"]
            F, p_F = _criteria.f_test(rows[i][key], rows[j][key], df, dof_rich) if dof_rich > 0 else (None, None)
            p_raw = _criteria.boundary_lr_pvalue(lr, df)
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


CSV_COLUMNS = (
    "rank",
    "model",
    "azimuthal",
    "axial",
    "n",
    "k",
    "chi2",
    "chi2_per_dof",
    "gof_p_value",
    "rejected",
    "rss_m2",
    "rms_residual_m",
    "c_hat",
    "qaic",
    "delta_qaic",
    "qaic_weight",
    "qbic",
    "delta_qbic",
    "aic",
    "delta_aic",
    "akaike_weight",
    "bic",
    "delta_bic",
    "converged",
    "parameters",
)


def comparison_csv(result: ComparisonResult) -> str:
    """comparison.csv: one row per pair of models, best first (by QAIC); ``aic`` .. ``delta_bic``
    are the raw criteria; ``parameters`` as ``name=value+-stderr unit`` (the scaled standard error)
    separated by ``;`` (SI units)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in sorted(result.rows, key=lambda r: r["rank"]):
        params = "; ".join(f"{f}={p['value']!r}+-{p['stderr']!r} {p['unit']}" for f, p in r["parameters"].items())
        w.writerow(["" if r[c] is None else r[c] for c in CSV_COLUMNS[:-1]] + [params])
    return buf.getvalue()


def _g(v, fmt=".5g") -> str:
    return "-" if v is None else format(v, fmt)


def _p(v) -> str:
    return "-" if v is None else f"{v:.3g}"


def comparison_table(result: ComparisonResult) -> str:
    """The printed comparison: one line per pair (best first, by QAIC), then the nested tests, the
    verdict when every model is rejected, and the notes."""
    stat = "chi2" if result.weighted else "RSS (m^2)"
    head = (
        f"  {'rank':>4}  {'model':<22} {'n':>5} {'k':>2} {stat:>11} {'chi2/dof':>9} {'GOF p':>8} {'RMS (m)':>10} "
        f"{'QAIC':>11} {'dQAIC':>8} {'weight':>7} {'QBIC':>11} {'dQBIC':>8} {'dAIC raw':>9}"
    )
    lines = [head]
    for r in sorted(result.rows, key=lambda r: r["rank"]):
        chi = r["chi2"] if result.weighted else r["rss_m2"]
        lines.append(
            f"  {r['rank']:>4}  {r['model']:<22} {r['n']:>5} {r['k']:>2} {_g(chi):>11} {_g(r['chi2_per_dof'], '.3g'):>9} "
            f"{_p(r['gof_p_value']):>8} {_g(r['rms_residual_m'], '.3g'):>10} {_g(r['qaic']):>11} "
            f"{_g(r['delta_qaic'], '.3g'):>8} {r['qaic_weight']:>7.3f} {_g(r['qbic']):>11} {_g(r['delta_qbic'], '.3g'):>8} "
            f"{_g(r['delta_aic_raw'], '.3g'):>9}"
        )
        params = ", ".join(
            f"{f} = {_g(p['value'])}" + ("" if p["stderr"] is None else f" ± {p['stderr']:.3g}") + f" {p['unit']}"
            for f, p in r["parameters"].items()
        )
        lines.append(
            f"        {params}{'' if r['converged'] else '  (NOT converged)'}{'  (rejected: p < 0.01)' if r['rejected'] else ''}"
        )
    if result.weighted:
        lines.append(
            f"  c-hat = {result.c_hat:.4g} (max(1, chi2/dof) of {result.c_hat_model}, the largest model): "
            "QAIC = chi2/c-hat + 2K, QBIC = chi2/c-hat + K ln n, weights from QAIC; standard errors scaled by sqrt(chi2/dof) of each fit"
        )
    for t in result.tests:
        head = f"  F test {t['simple']} within {t['rich']} (+{', '.join(t['extra_parameters'])}): "
        if t["not_identified"]:
            lines.append(
                head
                + f"not identified ({'; '.join(t['not_identified'])}): no p-value, the reference distribution does not hold"
            )
            continue
        lines.append(
            head + f"F = {_g(t['F'], '.4g')}, p = {_p(t['p_value'])} (F_({t['df']}, {t['df_den']}), boundary mixture); "
            f"raw LR = {t['LR']:.4g}, raw p = {_p(t['p_value_raw'])}"
        )
    if result.all_rejected:
        lines.append(
            f"  {REJECTED_ALL} (goodness-of-fit p < 0.01 for each): the ranking says which misfit is smaller, "
            "not that any model describes the data"
        )
    for note in result.notes:
        lines.append(f"  note: {note}")
    lines.append(f"  convention: {CONVENTION_Q if result.weighted else CONVENTION_Q_RSS}")
    return "\n".join(lines)
