"""Global sensitivity: Sobol first-order and total indices over user-given input ranges (the
SALib adapter).

SALib draws the samples (scrambled Sobol sequence, Saltelli's scheme) and estimates the indices
with bootstrap confidence intervals; this module only connects it to a model. The model is a
parameter: any callable mapping ``{input name: (M,) samples}`` to ``{output name: (M,) values}``.
``jaxdrum._sensitivity.driver.scene_model`` is the drum model (all M samples as one compiled,
vmapped batch, chunked by ``jaxdrum.run_batched``). The tests check the sampling / evaluation / analysis path on the analytic
Ishigami function (``tests/ishigami.py``), whose indices are known.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

#: A model for ``sobol_indices``: {input name: (M,) float64} -> {output name: (M,) float64}.
Model = Callable[[Mapping[str, np.ndarray]], Mapping[str, np.ndarray]]


@dataclasses.dataclass(frozen=True)
class SobolResult:
    """Sobol indices of each output over the given input ranges.

    Attributes:
        names: input names, in the order of the index arrays.
        bounds: (lower, upper) of each input (its own units; samples are uniform on it).
        outputs: output names.
        S1, S1_conf, ST, ST_conf: output -> (D,) first-order and total indices (dimensionless)
            and the half-widths of their bootstrap confidence intervals at ``conf_level``.
        S2, S2_conf: output -> (D, D) second-order indices (only with ``second_order``).
        n_base: SALib's base sample count N; n_samples: model evaluations, N (D + 2), or
            N (2 D + 2) with second-order indices.
        conf_level: confidence level of the intervals; num_resamples: bootstrap resamples.
        seconds: wall time of sampling, evaluation and analysis (s).
        mean, std: output -> mean and standard deviation over the samples (output units).
    """

    names: tuple[str, ...]
    bounds: tuple[tuple[float, float], ...]
    outputs: tuple[str, ...]
    S1: dict[str, np.ndarray]
    S1_conf: dict[str, np.ndarray]
    ST: dict[str, np.ndarray]
    ST_conf: dict[str, np.ndarray]
    n_base: int
    n_samples: int
    conf_level: float
    num_resamples: int
    seconds: dict[str, float]
    mean: dict[str, float]
    std: dict[str, float]
    S2: dict[str, np.ndarray] | None = None
    S2_conf: dict[str, np.ndarray] | None = None

    def rows(self) -> list[dict[str, Any]]:
        """One row per (output, input): S1, S1_conf, ST, ST_conf and the interval bounds."""
        rows = []
        for o in self.outputs:
            for i, n in enumerate(self.names):
                s1, c1, st, ct = (float(d[o][i]) for d in (self.S1, self.S1_conf, self.ST, self.ST_conf))
                rows.append(
                    {
                        "output": o,
                        "input": n,
                        "S1": s1,
                        "S1_conf": c1,
                        "ST": st,
                        "ST_conf": ct,
                        "S1_low": s1 - c1,
                        "S1_high": s1 + c1,
                        "ST_low": st - ct,
                        "ST_high": st + ct,
                    }
                )
        return rows

    def dominant(self, output: str, index: str = "ST") -> str:
        """The input with the largest ``index`` (``"S1"`` or ``"ST"``) for ``output``."""
        return self.names[int(np.argmax(getattr(self, index)[output]))]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready content: ranges, sample sizes, timing, and the indices by output and input."""
        out: dict[str, Any] = {
            "ranges": {n: list(b) for n, b in zip(self.names, self.bounds)},
            "n_base": self.n_base,
            "n_samples": self.n_samples,
            "conf_level": self.conf_level,
            "num_resamples": self.num_resamples,
            "seconds": self.seconds,
            "indices": {},
        }
        for o in self.outputs:
            d = {"mean": self.mean[o], "std": self.std[o]}
            for key in ("S1", "S1_conf", "ST", "ST_conf"):
                d[key] = {n: _finite_or_none(v) for n, v in zip(self.names, getattr(self, key)[o])}
            if self.S2 is not None:
                d["S2"] = {
                    f"{a}:{b}": _finite_or_none(self.S2[o][i, j])
                    for i, a in enumerate(self.names)
                    for j, b in enumerate(self.names)
                    if j > i
                }
                d["S2_conf"] = {
                    f"{a}:{b}": _finite_or_none(self.S2_conf[o][i, j])
                    for i, a in enumerate(self.names)
                    for j, b in enumerate(self.names)
                    if j > i
                }
            out["indices"][o] = d
        return out


def _finite_or_none(v):
    v = float(v)
    return v if np.isfinite(v) else None


def sobol_sample(ranges: Mapping[str, tuple[float, float]], n_base: int, second_order: bool = False, seed: int = 0):
    """SALib problem and sample matrix (scrambled Sobol sequence, Saltelli's scheme).

    Args:
        ranges: input name -> (lower, upper), in the input's own units.
        n_base: SALib's base sample count N (a power of 2).
        second_order: rows for second-order indices too.
        seed: seed of the scrambling.

    Returns:
        The SALib problem dict and X, float64 of shape (N (D + 2), D), or (N (2 D + 2), D) with
        ``second_order``, D the number of inputs.
    """
    from SALib.sample import sobol as sobol_sampler

    problem = {"num_vars": len(ranges), "names": list(ranges), "bounds": [list(map(float, b)) for b in ranges.values()]}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # SALib's "N should be a power of 2" is checked by callers
        X = sobol_sampler.sample(problem, int(n_base), calc_second_order=second_order, scramble=True, seed=seed)
    return problem, np.asarray(X, np.float64)


def sobol_indices(
    model: Model,
    ranges: Mapping[str, tuple[float, float]],
    n_base: int = 1024,
    *,
    outputs: tuple[str, ...] | None = None,
    second_order: bool = False,
    num_resamples: int = 100,
    conf_level: float = 0.95,
    seed: int = 0,
) -> SobolResult:
    """Sobol first-order and total indices of ``model``'s outputs over uniform input ``ranges``.

    Args:
        model: callable ``{input: (M,) samples} -> {output: (M,) values}``; it gets every sample
            in one call (``scene_model`` evaluates them as one compiled vmapped batch).
        ranges: input name -> (lower, upper), in the input's own units.
        n_base: SALib's base sample count N (a power of 2); the model is evaluated N (D + 2)
            times (N (2 D + 2) with ``second_order``).
        outputs: outputs to analyse (default: all the model returns).
        second_order: also estimate second-order indices S2.
        num_resamples: bootstrap resamples for the confidence intervals.
        conf_level: confidence level of the intervals (in (0, 1)).
        seed: seed of the sequence's scrambling and of the bootstrap.

    Returns:
        The ``SobolResult``; an output that does not vary gets NaN indices (with a warning).

    Raises:
        ValueError: no ranges, a range that is not finite lower < upper, an output of the wrong
            shape, or an output that is not finite at some sample (naming the first such sample:
            the estimators need every evaluation).
    """
    from SALib.analyze import sobol as sobol_analyzer

    if len(ranges) < 1:
        raise ValueError("sobol_indices: give at least one input range")
    for name, (lo, hi) in ranges.items():
        if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
            raise ValueError(f"ranges[{name!r}] = [{lo!r}, {hi!r}]: need finite lower < upper")
    t0 = time.perf_counter()
    problem, X = sobol_sample(ranges, n_base, second_order, seed)
    t1 = time.perf_counter()
    Y = dict(model({n: X[:, i] for i, n in enumerate(problem["names"])}))
    t2 = time.perf_counter()
    outputs = tuple(Y) if outputs is None else tuple(outputs)
    S1, S1c, ST, STc, S2, S2c, mean, std = {}, {}, {}, {}, {}, {}, {}, {}
    for o in outputs:
        y = np.asarray(Y[o], np.float64)
        if y.shape != (X.shape[0],):
            raise ValueError(f"model output {o!r} has shape {y.shape}, expected ({X.shape[0]},)")
        bad = np.nonzero(~np.isfinite(y))[0]
        if bad.size:
            at = ", ".join(f"{n} = {X[bad[0], i]:.6g}" for i, n in enumerate(problem["names"]))
            raise ValueError(f"output {o!r} is not finite at {bad.size} of {y.size} samples (first at {at})")
        mean[o], std[o] = float(y.mean()), float(y.std())
        if std[o] == 0.0:
            warnings.warn(
                f"output {o!r} does not vary over the ranges; its Sobol indices are undefined (NaN)", stacklevel=2
            )
            nan = np.full(len(ranges), np.nan)
            S1[o], S1c[o], ST[o], STc[o] = nan, nan, nan, nan
            S2[o] = S2c[o] = np.full((len(ranges),) * 2, np.nan)
            continue
        with np.errstate(divide="ignore", invalid="ignore"):
            si = sobol_analyzer.analyze(
                problem,
                y,
                calc_second_order=second_order,
                num_resamples=num_resamples,
                conf_level=conf_level,
                print_to_console=False,
                # SALib seeds its bootstrap only for a truthy seed (``if seed:``): seed 0 would give
                # unseeded, irreproducible confidence intervals; 2^32 (outside the valid seeds
                # [0, 2^32)) stands for it
                seed=seed if seed else 2**32,
            )
        S1[o], S1c[o], ST[o], STc[o] = (np.asarray(si[k], float) for k in ("S1", "S1_conf", "ST", "ST_conf"))
        if second_order:
            S2[o], S2c[o] = np.asarray(si["S2"], float), np.asarray(si["S2_conf"], float)
    t3 = time.perf_counter()
    return SobolResult(
        names=tuple(problem["names"]),
        bounds=tuple(tuple(b) for b in problem["bounds"]),
        outputs=outputs,
        S1=S1,
        S1_conf=S1c,
        ST=ST,
        ST_conf=STc,
        n_base=int(n_base),
        n_samples=int(X.shape[0]),
        conf_level=float(conf_level),
        num_resamples=int(num_resamples),
        seconds={"sample": t1 - t0, "evaluate": t2 - t1, "analyze": t3 - t2},
        mean=mean,
        std=std,
        S2=S2 if second_order else None,
        S2_conf=S2c if second_order else None,
    )
