"""Global sensitivity: Sobol first-order and total indices over user-given input ranges.

SALib draws the samples (scrambled Sobol sequence, Saltelli's scheme) and estimates the indices
with bootstrap confidence intervals; this module only connects it to a model. The model is a
parameter: any callable mapping ``{input name: (M,) samples}`` to ``{output name: (M,) values}``.
``scene_model`` is the drum model (all M samples as one compiled, vmapped batch, chunked by
``jaxdrum.run_batched``). The tests check the sampling / evaluation / analysis path on the analytic
Ishigami function (``tests/ishigami.py``), whose indices are known.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from .._errors import InputError, closest, did_you_mean
from .._inputs.units import OUTPUT_UNITS, spelled
from .._simulate.registry import key_owner, require_selected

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

    Returns (problem dict, X of shape (N (D + 2), D)), or N (2 D + 2) rows with second order.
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

    Raises ``ValueError`` if any output is not finite at some sample (naming the first such
    sample), since the estimators need every evaluation.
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


# --------------------------------------------------------------------------- the drum model
#: Output name -> (effect group, units). Dotted names ``group.name`` are accepted too.
_GROUPS = {
    "y_mid": "azimuthal",
    "y_end": "azimuthal",
    "x_mid": "azimuthal",
    "x_end": "azimuthal",
    "x_start": "azimuthal",
    "y_start": "azimuthal",
    "V_disp": "axial",
    "y_center": "axial",
    "y_c": "chou_lee",
    "alpha_z": "chou_lee",
    "Lambda": None,
}
OUTPUTS = {name: (group, spelled(OUTPUT_UNITS[name], "-")) for name, group in _GROUPS.items()}


def output_name(name: str) -> str:
    """Short output name for a short or dotted name (``axial.V_disp`` -> ``V_disp``); ValueError if unknown."""
    short = name.split(".", 1)[1] if "." in name else name
    group = name.split(".", 1)[0] if "." in name else None
    if short in OUTPUTS and (group is None or OUTPUTS[short][0] == group):
        return short
    raise ValueError(
        f"unknown output {name!r}{did_you_mean(name, OUTPUTS, cutoff=0.6)}; valid outputs: {', '.join(OUTPUTS)}"
    )


def scene_model(scene, outputs: tuple[str, ...] | None = None, progress: bool | None = None, cluster=None) -> Model:
    """The drum model of ``scene`` as a ``Model``: inputs are scene keys (``material.friction``,
    ``operation.critical_speed_fraction``, ...) that replace the scene's values per sample; the
    other inputs keep the scene's values. All samples go through one compiled, vmapped
    simulator (``batched_simulator`` with only the effects the outputs need, no Jacobians),
    chunked by ``run_batched`` with the scene's ``chunk_size`` and solver settings.

    Outputs (short names, SI units): y_mid, y_end, ..., V_disp, alpha_z (see ``OUTPUTS``);
    default: y_mid, y_end, then V_disp and alpha_z if the scene's effects include them.
    Samples whose solve fails (status not ok) come back as NaN. ``cluster``: a connected
    ``jaxdrum._execution.cluster.Cluster`` to evaluate the chunks on (default: in-process).
    """
    import jax

    from .._execution.batch import batched_simulator
    from .._simulate.simulator import sensitivity_outputs

    outputs = tuple(output_name(o) for o in (outputs or sensitivity_outputs(scene.effects)))
    groups = {OUTPUTS[o][0] for o in outputs}
    effects = ["azimuthal"] + [
        e for e in ("axial", "chou_lee") if e in groups or (e == "axial" and "chou_lee" in groups)
    ]
    fn_args = (tuple(effects), (), scene.settings, scene.axial_points, True, scene.models, jax.local_device_count())
    fn = batched_simulator(*fn_args) if cluster is None else None

    def model(samples: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        from .._execution.sweep import run_batched

        cases = dataclasses.replace(
            scene, sweep={k: np.asarray(v, np.float64) for k, v in samples.items()}, sweep_mode="zip"
        )
        if cluster is None:
            raw = run_batched(fn, cases.inputs(), scene.chunk_cases, progress)
        else:
            from .._execution.cluster import Program, run_batched_on, scene_compute, task_chunk

            chunk = task_chunk(scene, scene_compute(scene))
            raw = run_batched_on(cluster, Program(batched_simulator, fn_args), cases.inputs(), chunk, progress)
        ok = np.asarray(raw["status"]) == 0
        out = {}
        for o in outputs:
            group = OUTPUTS[o][0]
            v = np.asarray(raw[o] if group is None else raw[group][o], np.float64)
            out[o] = np.where(ok, v, np.nan)
        return out

    return model


# --------------------------------------------------------------------------- scenes: [ranges], [sobol]
SOBOL_KEYS = ("samples", "outputs", "second_order", "resamples", "conf_level", "seed")


@dataclasses.dataclass(frozen=True)
class SobolOptions:
    """The ``[sobol]`` table: samples (base N, a power of 2), outputs, second_order, resamples
    (bootstrap), conf_level, seed."""

    samples: int = 1024
    outputs: tuple[str, ...] | None = None
    second_order: bool = False
    resamples: int = 100
    conf_level: float = 0.95
    seed: int = 0


def parse_ranges(table) -> dict[str, tuple[float, float]]:
    """Validate a ``[ranges]`` table: scene key (or input alias such as ``eta``) -> [lower, upper].

    Returns scene key -> (lower, upper); raises ``InputError`` with a one-line message.
    """
    from .._inputs.params import canonical_input
    from .._inputs.validate import SCENE_KEY, check_value, number
    from .._scene.scene import INPUT_KEYS, SWEEPABLE

    if not isinstance(table, dict) or not table:
        raise InputError(
            '[ranges]: must be a non-empty table of "table.key" = [lower, upper], e.g. "material.granular_viscosity" = [0.003, 0.009]'
        )
    out: dict[str, tuple[float, float]] = {}
    for key, value in table.items():
        if key in SWEEPABLE:
            skey = key
        else:
            try:
                skey = SCENE_KEY[canonical_input(key)]
            except ValueError:
                by_name = {k.rsplit(".", 1)[1]: k for k in SWEEPABLE}
                close = closest(key, SWEEPABLE, cutoff=0.6) or by_name.get(
                    closest(key.rsplit(".", 1)[-1], by_name, cutoff=0.6)
                )
                hint = f" (did you mean {close!r}?)" if close else ""
                raise InputError(
                    f'ranges."{key}": not an input{hint}; valid keys: {", ".join(SWEEPABLE)} or aliases such as eta, mu'
                ) from None
        if skey in out:
            raise InputError(f'ranges."{key}": {skey} is given twice')
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)
        ):
            raise InputError(f'ranges."{key}" = {value!r}: must be [lower, upper], two numbers')
        lo, hi = (number(f'ranges."{key}"[{i}]', v) for i, v in enumerate(value))
        if not lo < hi:
            raise InputError(f'ranges."{key}" = {value!r}: lower must be below upper')
        table_name, name = skey.rsplit(".", 1)
        for i, v in enumerate((lo, hi)):
            label = f'ranges."{key}"[{i}]'
            if name == "critical_speed_fraction":
                if not 0 < v < 1:
                    raise InputError(
                        f"{label} = {v!r}: out of range, valid range is (0, 1); at or above 1 the charge centrifuges"
                    )
            else:
                check_value(INPUT_KEYS[table_name][name], v, label)
        out[skey] = (lo, hi)
    if "operation.speed" in out and "operation.critical_speed_fraction" in out:
        raise InputError('ranges: give either "operation.speed" or "operation.critical_speed_fraction", not both')
    return out


def parse_sobol(table) -> SobolOptions:
    """Validate a ``[sobol]`` table into ``SobolOptions``; raises ``InputError`` (one line)."""
    if table is None:
        return SobolOptions()
    if not isinstance(table, dict):
        raise InputError(f"sobol = {table!r}: must be a table [sobol]")
    kw: dict[str, Any] = {}
    for key, v in table.items():
        if key not in SOBOL_KEYS:
            raise InputError(
                f"sobol.{key}: unknown key{did_you_mean(key, SOBOL_KEYS)}; valid keys: {', '.join(SOBOL_KEYS)}"
            )
        if key == "samples":
            if isinstance(v, bool) or not isinstance(v, int) or not (2 <= v <= 1 << 20) or v & (v - 1):
                near = (
                    1 << max(1, round(np.log2(v)))
                    if isinstance(v, (int, float)) and not isinstance(v, bool) and v > 0
                    else 1024
                )
                raise InputError(
                    f"sobol.samples = {v!r}: must be a power of 2 in [2, 1048576] (SALib's base sample count N; e.g. {near})"
                )
        elif key == "outputs":
            if isinstance(v, str):
                v = [v]
            if not isinstance(v, list) or not v or not all(isinstance(o, str) for o in v):
                raise InputError(f"sobol.outputs = {v!r}: must be a list of output names from {', '.join(OUTPUTS)}")
            try:
                v = tuple(output_name(o) for o in v)
            except ValueError as err:
                raise InputError(f"sobol.outputs: {err}") from None
            if len(set(v)) != len(v):
                raise InputError(f"sobol.outputs = {list(v)!r}: names the same output twice")
        elif key == "second_order":
            if not isinstance(v, bool):
                raise InputError(f"sobol.second_order = {v!r}: must be true or false")
        elif key in ("resamples", "seed"):
            lo, hi = (10, 100000) if key == "resamples" else (0, 2**32 - 1)
            if isinstance(v, bool) or not isinstance(v, int) or not (lo <= v <= hi):
                raise InputError(f"sobol.{key} = {v!r}: must be an integer in [{lo}, {hi}]")
        elif key == "conf_level":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (0 < v < 1):
                raise InputError(f"sobol.conf_level = {v!r}: must be a number in (0, 1)")
            v = float(v)
        kw[key] = v
    return SobolOptions(**kw)


def load_sensitivity_scene(path):
    """Read a scene with ``[ranges]`` and optional ``[sobol]`` tables; returns (scene, ranges, options).

    Raises ``InputError`` (one line, naming the file and key) before anything is compiled.
    """
    from .._scene.scene import load_scene

    scene = load_scene(path, extra_tables=("ranges", "sobol"))
    try:
        if scene.sweep:
            raise InputError("[sweep]: a sensitivity scene samples its [ranges]; remove the [sweep] table")
        if scene.sensitivities:
            raise InputError(
                "simulate.sensitivities: not used by jaxdrum sensitivity (it computes Sobol indices over "
                "[ranges], no local derivatives); remove it, or use jaxdrum run for local sensitivities"
            )
        if "ranges" not in scene.extra:
            raise InputError(
                '[ranges]: missing; give the uncertain inputs as "table.key" = [lower, upper], e.g. "material.granular_viscosity" = [0.003, 0.009]'
            )
        ranges = parse_ranges(scene.extra["ranges"])
        for key in ranges:
            require_selected(f'ranges."{key}"', key_owner(key), scene.models)
        options = parse_sobol(scene.extra.get("sobol"))
        _check_corners(scene, ranges)
    except InputError as err:
        raise InputError(f"{path}: {err}") from None
    return scene, ranges, options


def _check_corners(scene, ranges) -> None:
    """Every corner of the ranges box is a valid case (e.g. speeds below critical for every radius)."""
    import itertools

    corners = np.array(list(itertools.product(*ranges.values())), float)
    cases = dataclasses.replace(scene, sweep={k: corners[:, i] for i, k in enumerate(ranges)}, sweep_mode="zip")
    try:
        cases.inputs()
    except InputError as err:
        raise InputError(f"ranges: at a corner of the ranges, {str(err).replace('sweep.', '')}") from None


def sensitivity_study(
    scene, ranges, options: SobolOptions = SobolOptions(), progress: bool | None = None, cluster=None
) -> SobolResult:
    """Sobol indices of a scene's outputs over ``ranges`` (scene key -> (lower, upper)); the
    samples are evaluated on ``cluster`` (a connected ``jaxdrum._execution.cluster.Cluster``) if given."""
    model = scene_model(scene, options.outputs, progress, cluster)
    try:
        return sobol_indices(
            model,
            ranges,
            options.samples,
            outputs=None,
            second_order=options.second_order,
            num_resamples=options.resamples,
            conf_level=options.conf_level,
            seed=options.seed,
        )
    except ValueError as err:  # a failed solve inside the ranges: say so in one line
        if isinstance(err, InputError) or "not finite" not in str(err):
            raise
        raise InputError(f"ranges: the surface solve failed inside the ranges: {err}; narrow the ranges") from None


# --------------------------------------------------------------------------- output
_SCALE = {"m": (100.0, "cm"), "1/m": (1.0, "1/m"), "-": (1.0, "-")}


def _figsize(result: SobolResult) -> tuple[float, float]:
    return (max(4.5, 0.9 * len(result.names) + 1.8) * len(result.outputs), 4.2)


def plot_sobol(result: SobolResult, axes=None):
    """Bar chart of S1 and ST (with bootstrap intervals) per input, one panel per output.
    Returns the axes (one per output)."""
    if axes is None:
        import matplotlib.pyplot as plt

        axes = plt.subplots(1, len(result.outputs), figsize=_figsize(result), squeeze=False)[1][0]
    x = np.arange(len(result.names))
    labels = [k.split(".")[-1] for k in result.names]
    for ax, o in zip(axes, result.outputs):
        ax.bar(x - 0.2, result.S1[o], 0.4, yerr=result.S1_conf[o], capsize=3, label="first order $S_1$")
        ax.bar(x + 0.2, result.ST[o], 0.4, yerr=result.ST_conf[o], capsize=3, label="total $S_T$")
        ax.set_xticks(x, labels, rotation=30, ha="right")
        ax.set_ylim(min(0.0, float(np.nanmin(result.S1[o] - result.S1_conf[o]))) - 0.02, 1.05)
        ax.axhline(0, color="0.5", lw=0.6)
        ax.set_ylabel("Sobol index (-)")
        unit = _SCALE.get(OUTPUTS.get(o, (None, "-"))[1], (1.0, "-"))
        ax.set_title(
            f"{o}: mean {result.mean[o] * unit[0]:.4g} {unit[1]}, sd {result.std[o] * unit[0]:.3g} {unit[1]}",
            fontsize=9,
        )
        ax.legend(fontsize=8)
    axes[0].figure.suptitle(
        f"Sobol indices ({result.n_samples} samples, {int(result.conf_level * 100)} % bootstrap intervals)", fontsize=10
    )
    axes[0].figure.tight_layout()
    return axes


def write_sobol(result: SobolResult, out_dir, scene=None, figures: bool = True) -> list:
    """Write sobol.csv (one row per output and input), sobol.json and sobol.png into ``out_dir``
    (all or nothing)."""
    import csv
    import json
    from pathlib import Path

    from .._outputs.results import atomic_output_dir
    from .._scene.scene import resolved_scene

    with atomic_output_dir(out_dir) as tmp:
        rows = result.rows()
        with open(tmp / "sobol.csv", "w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            for r in rows:
                w.writerow({k: repr(v) if isinstance(v, float) else v for k, v in r.items()})
        content = result.to_dict()
        if scene is not None:
            content = {"scene": resolved_scene(scene), **content}
        with open(tmp / "sobol.json", "w") as fh:
            json.dump(content, fh, indent=2)
        if figures:
            from matplotlib.figure import Figure  # no pyplot: works under any backend

            fig = Figure(figsize=_figsize(result))
            plot_sobol(result, fig.subplots(1, len(result.outputs), squeeze=False)[0])
            fig.savefig(tmp / "sobol.png", dpi=120)
        names = sorted(p.name for p in tmp.iterdir())
    return [Path(out_dir) / n for n in names]
