"""Statistics for comparing surface models fitted to the same data: AIC, BIC, Akaike weights and
the likelihood-ratio test of nested models with a parameter on the boundary, and their
overdispersion-corrected forms (QAIC, QBIC, the F-form of the nested test), which are the ones
ranked and printed.

Pure functions of numbers (no JAX, no fits), so that every formula can be checked by hand.

Conventions (n data, k fitted parameters, Gaussian errors):

* With known sigma (the profiles carry a sigma column) the log-likelihood is
  ln L = -chi^2 / 2 - sum ln(sigma_i sqrt(2 pi)), and the last term is the same for every model
  fitted to the same data. We drop it: AIC = chi^2 + 2 k and BIC = chi^2 + k ln n (Akaike 1974;
  Schwarz 1978), so differences between models are exact, absolute values are not -2 ln L.
* With sigma unknown (no sigma column; every point of equal weight) the noise variance is fitted
  too, s^2 = RSS / n, and -2 ln L = n ln(RSS / n) + n (1 + ln 2 pi). Again dropping what every
  model shares (the constant and the variance parameter's own 2 resp. ln n):
  AIC = n ln(RSS / n) + 2 k, BIC = n ln(RSS / n) + k ln n.
* Delta AIC_i = AIC_i - min AIC; the Akaike weights w_i = exp(-Delta_i / 2) / sum_j exp(-Delta_j / 2)
  (Burnham & Anderson 2002, Sect. 2.9) are the relative likelihoods of the models, normalised.
* Likelihood ratio of nested models (the simpler one a special case of the richer):
  LR = 2 (ln L_rich - ln L_simple) = chi^2_simple - chi^2_rich with sigma, n ln(RSS_simple /
  RSS_rich) without. When the simpler model is reached with ONE parameter of the richer on the
  boundary of its space (chord = the Lambda -> infinity limit of zik and of rajchenbach, i.e.
  1 / Lambda -> 0 from above) and the q - 1 others free, Wilks' chi^2_q does not apply: under the
  simpler model LR follows the 50:50 mixture of chi^2_(q-1) and chi^2_q (Self & Liang 1987,
  Case 5; Chernoff 1954), chi^2_0 being the point mass at 0. So
  p = 0.5 P(chi^2_(q-1) >= LR) + 0.5 P(chi^2_q >= LR); for q = 1, p = 0.5 P(chi^2_1 >= LR) for
  LR > 0 and p = 1 at LR = 0. A (numerically) negative LR, the richer fit ending slightly worse
  than its own limit, is taken as 0.

Overdispersion (the scatter about every model larger than the stated sigmas say: chi^2 / dof >> 1,
as for DEM cross-sections, where the raw criteria above call any difference of misfit decisive):

* c-hat = max(1, chi^2 / dof) of the largest model compared (the most fitted parameters; of
  several with as many, the one with the smallest chi^2 / dof), Burnham & Anderson 2002,
  *Model Selection and Multimodel Inference*, Sect. 2.5: QAIC = chi^2 / c-hat + 2 K and
  QBIC = chi^2 / c-hat + K ln n, with K = k + 1 when c-hat > 1 (c-hat is then an estimated
  parameter; the +1 is common to all models and drops out of every difference) and K = k at
  c-hat = 1, where QAIC = AIC. The QAIC weights are the Akaike weights of QAIC. Without a sigma
  column the noise variance is already fitted (n ln(RSS / n)): c-hat = 1.
* Nested models: the F-form of the test (the variance estimated from the richer model's residuals
  instead of taken from the sigmas), F = (Delta chi^2 / q) / (chi^2_rich / dof_rich), q the extra
  parameters, with RSS in place of chi^2 without sigma (the classic extra-sum-of-squares F test).
  Inside the parameter space p = P(F_(q, dof_rich) >= F) (``scipy.stats.f.sf``); with one extra
  parameter on the boundary (the chord limit), the boundary mixture of the chi^2 test with each
  chi^2_j / j replaced by F_(j, dof_rich): p = 0.5 P(F_(q-1, dof) >= q F / (q - 1)) + 0.5 P(F_(q, dof) >= F)
  (the first term 0 for q = 1 and F > 0, 1 at F = 0).
* Goodness of fit of each model: p = P(chi^2_dof >= chi^2); every model with p < 0.01 is rejected
  by the data, and a ranking of rejected models says which misfit is smaller, not that one fits.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy import stats


def information_criteria(n: int, k: int, *, chi2: float | None = None, rss: float | None = None) -> dict:
    """AIC and BIC of one fit (conventions in the module docstring).

    Args:
        n: number of data (points); k: number of fitted parameters.
        chi2: sum of squared weighted residuals (with known sigma), or
        rss: residual sum of squares (sigma unknown; any unit, the same for every model compared).
            Exactly one of chi2 and rss.

    Returns:
        {"aic": ..., "bic": ..., "minus2_log_likelihood": the part of -2 ln L that differs between
        models (chi2, or n ln(RSS / n))}.
    """
    if (chi2 is None) == (rss is None):
        raise ValueError("give exactly one of chi2 (known sigma) and rss (sigma unknown)")
    if not (isinstance(n, int | np.integer) and n > 0 and isinstance(k, int | np.integer) and k >= 0):
        raise ValueError(f"n = {n!r}, k = {k!r}: need integers n > 0, k >= 0")
    if chi2 is not None:
        m2ll = float(chi2)
    else:
        m2ll = n * math.log(float(rss) / n) if rss > 0 else -math.inf
    return {"aic": m2ll + 2.0 * k, "bic": m2ll + k * math.log(n), "minus2_log_likelihood": m2ll}


def akaike_weights(aic: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """(Delta AIC, Akaike weights) of a list of AIC values; a non-finite AIC (a fit that failed)
    gets Delta = inf and weight 0."""
    a = np.asarray(aic, np.float64)
    ok = np.isfinite(a)
    delta = np.full(a.shape, np.inf)
    w = np.zeros(a.shape)
    if ok.any():
        delta[ok] = a[ok] - a[ok].min()
        e = np.exp(-0.5 * delta[ok])
        w[ok] = e / e.sum()
    return delta, w


def ranking(values: Sequence[float]) -> np.ndarray:
    """Rank of each value, 1 for the smallest (ties in input order); non-finite values last."""
    a = np.asarray(values, np.float64)
    key = np.where(np.isfinite(a), a, np.inf)
    order = np.argsort(key, kind="stable")
    rank = np.empty(a.size, int)
    rank[order] = np.arange(1, a.size + 1)
    return rank


def likelihood_ratio(n: int, *, chi2_simple=None, chi2_rich=None, rss_simple=None, rss_rich=None) -> float:
    """LR = 2 (ln L_rich - ln L_simple) >= 0 from the chi^2 (known sigma) or the RSS (sigma
    unknown) of the two fits (module docstring); clipped at 0."""
    if chi2_simple is not None and chi2_rich is not None:
        lr = float(chi2_simple) - float(chi2_rich)
    elif rss_simple is not None and rss_rich is not None:
        lr = n * math.log(float(rss_simple) / float(rss_rich))
    else:
        raise ValueError("give chi2_simple and chi2_rich, or rss_simple and rss_rich")
    return max(lr, 0.0)


def boundary_lr_pvalue(lr: float, df: int = 1) -> float:
    """p-value of LR when the simpler model lies on the boundary in one of the ``df`` extra
    parameters: P(T >= LR) for T ~ 0.5 chi^2_(df-1) + 0.5 chi^2_df (Self & Liang 1987)."""
    if not (isinstance(df, int | np.integer) and df >= 1):
        raise ValueError(f"df = {df!r}: need an integer >= 1")
    lr = max(float(lr), 0.0)
    lower = (1.0 if lr <= 0.0 else 0.0) if df == 1 else float(stats.chi2.sf(lr, df - 1))
    return 0.5 * lower + 0.5 * float(stats.chi2.sf(lr, df))


def wilks_lr_pvalue(lr: float, df: int) -> float:
    """p-value of LR for nested models with the simpler one inside the parameter space:
    P(chi^2_df >= LR) (Wilks 1938)."""
    return float(stats.chi2.sf(max(float(lr), 0.0), df))


#: goodness-of-fit p-value below which a model counts as rejected by the data
REJECT_P = 0.01


def goodness_of_fit(chi2: float, dof: int) -> float | None:
    """P(chi^2_dof >= chi2), the goodness-of-fit p-value of one weighted fit (None for dof <= 0)."""
    return float(stats.chi2.sf(float(chi2), dof)) if dof > 0 else None


def c_hat(chi2: Sequence[float], k: Sequence[int], n: int) -> tuple[float, int]:
    """(c-hat, index): the overdispersion factor max(1, chi^2 / dof) of the largest model (most
    parameters k; ties: the smallest chi^2 / dof), and which model it came from (module docstring).
    Non-finite chi^2 (a failed fit) is skipped; (1.0, -1) if none is usable."""
    best = None
    for i, (c, ki) in enumerate(zip(chi2, k)):
        dof = n - ki
        if c is None or not math.isfinite(float(c)) or dof <= 0:
            continue
        key = (-ki, float(c) / dof)
        if best is None or key < best[0]:
            best = (key, i)
    if best is None:
        return 1.0, -1
    return max(1.0, best[0][1]), best[1]


def quasi_criteria(n: int, k: int, chi2: float, c: float) -> dict:
    """QAIC and QBIC of one fit with overdispersion factor c (>= 1; module docstring)."""
    if not c >= 1.0:
        raise ValueError(f"c_hat = {c!r}: need c_hat >= 1")
    K = k + (1 if c > 1.0 else 0)
    q = float(chi2) / c
    return {"qaic": q + 2.0 * K, "qbic": q + K * math.log(n), "K": K}


def f_test(stat_simple: float, stat_rich: float, q: int, dof_rich: int, boundary: bool = True) -> tuple[float, float]:
    """(F, p) of nested fits from their chi^2 (or RSS): F = ((simple - rich) / q) / (rich / dof_rich),
    clipped at 0; p from the F distribution, with the boundary mixture when ``boundary`` (module
    docstring)."""
    if not (isinstance(q, int | np.integer) and q >= 1 and isinstance(dof_rich, int | np.integer) and dof_rich >= 1):
        raise ValueError(f"q = {q!r}, dof_rich = {dof_rich!r}: need integers >= 1")
    F = max(float(stat_simple) - float(stat_rich), 0.0) / q / (float(stat_rich) / dof_rich)
    if not boundary:
        return F, float(stats.f.sf(F, q, dof_rich))
    lower = (1.0 if F <= 0.0 else 0.0) if q == 1 else float(stats.f.sf(q * F / (q - 1), q - 1, dof_rich))
    return F, 0.5 * lower + 0.5 * float(stats.f.sf(F, q, dof_rich))
