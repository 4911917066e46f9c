"""``ComparisonResult``: the fits of every pair of models and their comparison, as fit.json writes it.

The conventions (``CONVENTION_*``) are the sentences fit.json's ``comparison`` carries beside its
numbers; the statistics behind them are ``criteria``'s.
"""

from __future__ import annotations

import dataclasses

from .._fit.fit_result import FitResult
from .._problem.calibration import Calibration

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
REJECTED_ALL = "every model is rejected by the data"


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
