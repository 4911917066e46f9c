"""The comparison of models for people: comparison.csv and the printed table (best first, by QAIC)."""

from __future__ import annotations

import csv
import io

from .comparison_result import CONVENTION_Q, CONVENTION_Q_RSS, REJECTED_ALL, ComparisonResult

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
