"""The multi-start of a calibration (``[fit] starts = N``): the fit from many starting points.

The starting points are the file's own starting guess and ``N`` points of a scrambled Sobol
sample (Owen-scrambled Sobol' points, ``scipy.stats.qmc.Sobol``, seed ``[fit] seed``) of the
parameter box (``[fit.box]`` bounds per parameter, SI units; default: a decade either side of the
file's starting guess for a positive parameter, the middle 90 % of its interval for a bounded
one), sampled uniformly in the logarithm of a positive parameter and in the value of a bounded
one. They are fitted as batched fits (``dispatch.fit_lanes``). The converged fits are grouped
into distinct minima by their predictions: two fits are the same minimum when their residual
vectors differ by less than ``SAME_MINIMUM`` in chi^2 units (|r_a - r_b|^2 / s^2, s^2 the residual
variance of the best fit; with a sigma column c-hat = max(1, chi^2 / dof), the Birge ratio of
``_least_squares.uncertainty``, so that the thresholds, like the standard errors, are in units of
the actual scatter about the model; the "another minimum within Delta chi^2 < 3.84" test divides
by the same), so a flat valley of the loss (eta and omega from one speed) is one minimum with a
range of parameter values, not many. The reported fit is the usual one (``fit``: L-BFGS then
Levenberg-Marquardt, Gauss-Newton standard errors) from the best minimum.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .._least_squares.objective import FEATURES, pack
from .._problem.parameters import FITTABLE, physical_numpy, to_unconstrained
from .dispatch import fit_lanes, lanes_of
from .lane_optimiser import EXTRA_ITERATIONS

#: |r_a - r_b|^2 / s^2 below which two converged fits are the same minimum
SAME_MINIMUM = 1e-2
_F = {name: i for i, name in enumerate(FEATURES)}


def default_box(field: str, start: float) -> tuple[float, float]:
    """The default search box of a parameter (SI units): start / 10 .. start * 10 for a positive
    parameter, the middle 90 % of the interval of a bounded one."""
    lo, hi, _ = FITTABLE[field]
    if hi is None:
        return start / 10.0, start * 10.0
    return lo + 0.05 * (hi - lo), hi - 0.05 * (hi - lo)


def start_points(cal) -> np.ndarray:
    """The ensemble's starting points (N + 1, p) in the unconstrained coordinates: the file's
    starting guess first, then ``cal.starts`` scrambled Sobol points of the box (module docstring)."""
    from scipy.stats import qmc

    p = len(cal.parameters)
    box = dict(cal.box)
    lo = np.empty(p)
    hi = np.empty(p)
    logs = np.zeros(p, bool)
    for j, (f, s) in enumerate(zip(cal.parameters, cal.start)):
        a, b = box.get(f, default_box(f, float(s)))
        logs[j] = FITTABLE[f][1] is None
        lo[j], hi[j] = (math.log(a), math.log(b)) if logs[j] else (a, b)
    m = max(1, math.ceil(math.log2(max(cal.starts, 1))))
    sobol = qmc.Sobol(p, scramble=True, seed=cal.seed).random_base2(m)[: cal.starts]
    values = lo + sobol * (hi - lo)
    values = np.where(logs, np.exp(values), values)
    U = [[to_unconstrained(f, s) for f, s in zip(cal.parameters, cal.start)]]
    U += [[to_unconstrained(f, v) for f, v in zip(cal.parameters, row)] for row in values]
    return np.array(U)


@dataclasses.dataclass
class Minimum:
    """A distinct minimum of the multi-start: its best fit's parameters (SI units) and loss, how
    many starts reached it, the range of the parameters over those fits (a flat valley shows as a
    wide range at one loss), and the Lambda of each experiment."""

    value: np.ndarray
    loss: float
    starts: int
    low: np.ndarray
    high: np.ndarray
    Lambda: np.ndarray
    u: np.ndarray
    from_file_start: bool


def group_minima(lanes: dict, fields, s2: float) -> list[Minimum]:
    """Group the converged lanes into distinct minima by their predictions (module docstring),
    best first. ``s2``: the residual variance that scales |r_a - r_b|^2."""
    good = np.flatnonzero(lanes["ok"] & lanes["converged"])
    good = good[np.argsort(lanes["loss"][good], kind="stable")]
    groups: list[list[int]] = []
    for k in good:
        for g in groups:
            dr = lanes["r"][k] - lanes["r"][g[0]]
            if float(dr @ dr) / s2 < SAME_MINIMUM:
                g.append(k)
                break
        else:
            groups.append([k])
    out = []
    for g in groups:
        vals = np.array([physical_numpy(fields, lanes["u"][k]) for k in g])
        out.append(
            Minimum(
                value=vals[0],
                loss=float(lanes["loss"][g[0]]),
                starts=len(g),
                low=vals.min(axis=0),
                high=vals.max(axis=0),
                Lambda=lanes["features"][g[0]][:, _F["Lambda"]],
                u=lanes["u"][g[0]],
                from_file_start=0 in g,
            )
        )
    return out


def _residual_variance(cal, loss: float) -> float:
    """The unit of Delta chi^2 in the multi-start's thresholds: c-hat = max(1, chi^2 / dof) with a
    sigma column (the Birge ratio of ``_least_squares.uncertainty``, as the standard errors), RSS / dof without."""
    dof = max(cal.n_points - len(cal.parameters), 1)
    return max(1.0, 2.0 * loss / dof) if cal.weighted else max(2.0 * loss / dof, 1e-300)


def multistart(cal, cluster=None, progress=None) -> dict:
    """``[fit] starts``: fit from every starting point (``start_points``) as batched fits; returns
    the lanes' results and the distinct minima (``group_minima``)."""
    U0 = start_points(cal)
    data = pack(cal)
    lanes = fit_lanes(cal, U0, lanes_of(data, len(U0)), cluster, progress)
    best = float(np.min(lanes["loss"])) if np.any(np.isfinite(lanes["loss"])) else math.inf
    minima = group_minima(lanes, cal.parameters, _residual_variance(cal, best)) if math.isfinite(best) else []
    # the reported fit starts from the best minimum; where no fit converged (a parameter running
    # to a bound of its range never meets the tolerances), from the best fit that solves
    best_u = minima[0].u if minima else (lanes["u"][int(np.argmin(lanes["loss"]))] if math.isfinite(best) else None)
    return {"lanes": lanes, "minima": minima, "n": len(U0), "best_u": best_u}


def starts_report(cal, ens: dict, final_loss: float) -> tuple[dict, list[str]]:
    """fit.json's ``starts`` entry and the warnings of a multi-start."""
    lanes, minima = ens["lanes"], ens["minima"]
    s2 = _residual_variance(cal, final_loss)
    warnings = []
    file_min = next((m for m in minima if m.from_file_start), None)
    if not minima:
        warnings.append(
            f"multi-start: none of the {ens['n']} fits converged within {cal.max_iterations + EXTRA_ITERATIONS} "
            "Levenberg-Marquardt iterations (a parameter running to a bound of its range does not); "
            "the reported fit starts from the best of them"
        )
    if minima and (file_min is None or file_min is not minima[0]):
        where = "does not converge" if file_min is None else f"stops in a local minimum (loss {file_min.loss:.6g})"
        warnings.append(
            f"multi-start: the fit from the file's starting guess {where}; "
            f"the best of {ens['n']} starts (loss {minima[0].loss:.6g}, reached from {minima[0].starts}) is reported"
        )
    solved = lanes["loss"][np.isfinite(lanes["loss"])]
    if minima and solved.size and 2.0 * (minima[0].loss - float(solved.min())) / s2 > 3.841:
        warnings.append(
            f"multi-start: a fit that did not converge reached loss {float(solved.min()):.6g}, below the best "
            f"converged minimum ({minima[0].loss:.6g}; Delta chi^2 > 3.84): a parameter may run to a bound of its range"
        )
    close = [m for m in minima[1:] if 2.0 * (m.loss - minima[0].loss) / s2 < 3.841]
    if close:
        warnings.append(
            f"multi-start: {len(close)} other minim{'um' if len(close) == 1 else 'a'} within Delta chi^2 < 3.84 of the best "
            f"(95 %): the data do not choose between them; see fit.json starts.minima"
        )

    def num(v):
        v = float(v)
        return v if math.isfinite(v) else None

    report = {
        "n_starts": ens["n"],
        "converged": int(np.sum(lanes["ok"] & lanes["converged"])),
        "failed": int(np.sum(~lanes["ok"])),
        "box": {f: list(dict(cal.box).get(f, default_box(f, float(s)))) for f, s in zip(cal.parameters, cal.start)},
        "seed": cal.seed,
        "minima": [
            {
                "loss": m.loss,
                "delta_chi2": 2.0 * (m.loss - minima[0].loss) / s2,
                "starts": m.starts,
                "from_file_start": m.from_file_start,
                "parameters": {
                    f: {"value": num(v), "low": num(a), "high": num(b)}
                    for f, v, a, b in zip(cal.parameters, m.value, m.low, m.high)
                },
                "Lambda": {e.name: num(v) for e, v in zip(cal.experiments, m.Lambda)},
            }
            for m in minima
        ],
    }
    return report, warnings
