"""``compare``: fit every pair of surface models of ``[fit] models`` to the same experiments and
rank them (AIC, BIC, Akaike weights; likelihood-ratio tests for nested pairs).

Each pair is an ordinary ``fit`` of its own calibration (``Calibration.comparison``: same
experiments, the pair's models, parameters and starting guesses), so each gets the standard
errors, identifiability and "Lambda is only bounded" warnings of a single fit. The statistics
are in ``_compare`` (conventions there: with a sigma column AIC = chi^2 + 2 k and BIC =
chi^2 + k ln n, the Gaussian log-likelihood up to a constant shared by all models; without,
n ln(RSS / n) in place of chi^2). Nested pairs: chord within zik and within rajchenbach (the
Lambda -> infinity limit, a boundary of the richer model's space, so p = 0.5 P(chi^2_1 > LR) for
one extra parameter; Self & Liang 1987), with the same axial model and the simpler pair's fitted
parameters among the richer's. Parabola and end_wall are not nested (``_models.NOT_NESTED_AXIAL``).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math

import numpy as np

from jaxdrum import InputError

from . import _compare
from ._calibration import Calibration
from ._ensemble import on_cluster, wants_cluster
from ._fit import FitResult, fit
from ._models import NESTED_AZIMUTHAL, NOT_NESTED_AXIAL, label
from ._params import unit

CONVENTION_SIGMA = (
    "Gaussian errors with the profiles' sigma (known): -2 ln L = chi2 + const (the same const for every model), "
    "AIC = chi2 + 2k, BIC = chi2 + k ln n, LR = chi2_simple - chi2_rich"
)
CONVENTION_RSS = (
    "Gaussian errors of one unknown sigma (no sigma column, fitted as RSS/n): -2 ln L = n ln(RSS/n) + const, "
    "AIC = n ln(RSS/n) + 2k, BIC = n ln(RSS/n) + k ln n (the variance parameter, common to all, not counted), "
    "LR = n ln(RSS_simple/RSS_rich)"
)
BOUNDARY_TEST = (
    "simpler model on the boundary of the richer one's space (Lambda -> infinity): LR ~ 0.5 chi2_(q-1) + 0.5 chi2_q "
    "under the simpler model (Self & Liang 1987), q = k_rich - k_simple; p = 0.5 P(chi2_(q-1) >= LR) + 0.5 P(chi2_q >= LR)"
)


@dataclasses.dataclass
class ComparisonResult:
    """The fits of every pair of models and their comparison.

    Attributes:
        calibration: the calibration (its ``comparison`` holds one calibration per pair).
        fits: one ``FitResult`` per pair, in the order of ``[fit] models``.
        rows: per pair, the comparison's numbers (``as_dict()["comparison"]["models"]``).
        tests: likelihood-ratio tests of the nested pairs.
        notes: pairs compared by AIC/BIC only, and why.
        weighted: True when the profiles carry sigma (then chi2 is reported).
    """

    calibration: Calibration
    fits: tuple[FitResult, ...]
    rows: list[dict]
    tests: list[dict]
    notes: list[str]
    weighted: bool

    @property
    def labels(self) -> list[str]:
        return [r["model"] for r in self.rows]

    def best(self) -> FitResult:
        """The fit ranked first (smallest AIC)."""
        return self.fits[[r["rank"] for r in self.rows].index(1)]

    def comparison_dict(self) -> dict:
        order = sorted(range(len(self.rows)), key=lambda i: self.rows[i]["rank"])
        return {
            "convention": CONVENTION_SIGMA if self.weighted else CONVENTION_RSS,
            "ranking": [self.rows[i]["model"] for i in order],
            "ranked_by": "AIC (smallest first); BIC, delta_BIC given alongside",
            "models": self.rows,
            "likelihood_ratio_tests": self.tests,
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
        _compare.information_criteria(n, k, chi2=two_loss)
        if cal.weighted
        else _compare.information_criteria(n, k, rss=two_loss)
    )
    return {
        "model": label(cal.models),
        "azimuthal": cal.models.azimuthal.name,
        "axial": cal.models.axial.name,
        "parameters": {
            f: {"value": _num(v), "stderr": _num(s), "unit": unit(f)}
            for f, v, s in zip(result.parameters, result.value, result.stderr)
        },
        "n": n,
        "k": k,
        "chi2": two_loss if cal.weighted else None,
        "rss_m2": None if cal.weighted else two_loss,
        "rms_residual_m": _num(np.sqrt(np.mean(res_m**2))) if res_m.size else None,
        "aic": _num(ic["aic"]),
        "bic": _num(ic["bic"]),
        "converged": bool(result.converged),
        "warnings": list(result.warnings),
    }


def comparison_rows(fits) -> list[dict]:
    """The comparison's row of each fit, with delta AIC / BIC, Akaike weights and the AIC rank."""
    rows = [_row(f) for f in fits]
    aic = [math.inf if r["aic"] is None else r["aic"] for r in rows]
    bic = [math.inf if r["bic"] is None else r["bic"] for r in rows]
    d_aic, w = _compare.akaike_weights(aic)
    d_bic, _ = _compare.akaike_weights(bic)
    for r, da, db, wi, rank in zip(rows, d_aic, d_bic, w, _compare.ranking(aic)):
        r.update(delta_aic=_num(da), delta_bic=_num(db), akaike_weight=float(wi), rank=int(rank))
    return rows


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
            if fs.calibration.weighted:
                lr = _compare.likelihood_ratio(n, chi2_simple=rows[i]["chi2"], chi2_rich=rows[j]["chi2"])
            else:
                lr = _compare.likelihood_ratio(n, rss_simple=rows[i]["rss_m2"], rss_rich=rows[j]["rss_m2"])
            df = len(extra)
            tests.append(
                {
                    "simple": rows[i]["model"],
                    "rich": rows[j]["model"],
                    "why_nested": reason,
                    "extra_parameters": extra,
                    "df": df,
                    "LR": lr,
                    "p_value": _compare.boundary_lr_pvalue(lr, df),
                    "null_distribution": BOUNDARY_TEST,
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
    rows = comparison_rows(fits)
    tests, notes = nested_tests(fits, rows)
    return ComparisonResult(calibration, tuple(fits), rows, tests, notes, bool(cals[0].weighted))


CSV_COLUMNS = (
    "rank",
    "model",
    "azimuthal",
    "axial",
    "n",
    "k",
    "chi2",
    "rss_m2",
    "rms_residual_m",
    "aic",
    "delta_aic",
    "akaike_weight",
    "bic",
    "delta_bic",
    "converged",
    "parameters",
)


def comparison_csv(result: ComparisonResult) -> str:
    """comparison.csv: one row per pair of models, best first; ``parameters`` as
    ``name=value+-stderr unit`` separated by ``;`` (SI units)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in sorted(result.rows, key=lambda r: r["rank"]):
        params = "; ".join(f"{f}={p['value']!r}+-{p['stderr']!r} {p['unit']}" for f, p in r["parameters"].items())
        w.writerow(["" if r[c] is None else r[c] for c in CSV_COLUMNS[:-1]] + [params])
    return buf.getvalue()


def _g(v, fmt=".5g") -> str:
    return "-" if v is None else format(v, fmt)


def comparison_table(result: ComparisonResult) -> str:
    """The printed comparison: one line per pair (best first), then the tests and notes."""
    stat = "chi2" if result.weighted else "RSS (m^2)"
    head = f"  {'rank':>4}  {'model':<22} {'n':>5} {'k':>2} {stat:>11} {'RMS (m)':>10} {'AIC':>11} {'dAIC':>8} {'weight':>7} {'BIC':>11} {'dBIC':>8}"
    lines = [head]
    for r in sorted(result.rows, key=lambda r: r["rank"]):
        chi = r["chi2"] if result.weighted else r["rss_m2"]
        lines.append(
            f"  {r['rank']:>4}  {r['model']:<22} {r['n']:>5} {r['k']:>2} {_g(chi):>11} {_g(r['rms_residual_m'], '.3g'):>10} "
            f"{_g(r['aic']):>11} {_g(r['delta_aic'], '.3g'):>8} {r['akaike_weight']:>7.3f} {_g(r['bic']):>11} {_g(r['delta_bic'], '.3g'):>8}"
        )
        params = ", ".join(
            f"{f} = {_g(p['value'])}" + ("" if p["stderr"] is None else f" ± {p['stderr']:.3g}") + f" {p['unit']}"
            for f, p in r["parameters"].items()
        )
        lines.append(f"        {params}{'' if r['converged'] else '  (NOT converged)'}")
    for t in result.tests:
        lines.append(
            f"  LR test {t['simple']} within {t['rich']} (+{', '.join(t['extra_parameters'])}): LR = {t['LR']:.4g}, "
            f"p = {t['p_value']:.3g} (50:50 chi2_{t['df'] - 1}:chi2_{t['df']} mixture, boundary)"
        )
    for note in result.notes:
        lines.append(f"  note: {note}")
    lines.append(f"  convention: {CONVENTION_SIGMA if result.weighted else CONVENTION_RSS}")
    return "\n".join(lines)
