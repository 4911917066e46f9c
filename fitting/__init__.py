"""fitting: calibration of jaxdrum's hard-to-measure parameters (granular viscosity eta, friction
mu, hence Lambda) against measured axial surface profiles and cross-sections (azimuthal profiles).

A calibration file is a jaxdrum scene with a ``[fit]`` table naming the fitted inputs and one
``[[experiment]]`` table per measured profile (a CSV of z, y and optionally sigma, in metres).
``fit`` minimises the squared misfit between every profile and Eq. [2] of the forward model,
over all experiments jointly (one vmapped, compiled objective; gradients by reverse mode through
the shooting solve; optax L-BFGS, then a Levenberg-Marquardt polish), and reports each parameter
with its Gauss-Newton standard error, the fitted Lambda of each experiment, and plain warnings
when the data cannot identify a parameter. The surface models are the calibration file's
(``[model]``, a ``jaxdrum.Models``; default Zik + Eq. [2]); ``[fit] models = [...]`` fits several
pairs to the same data and ``compare`` ranks them (AIC, BIC, Akaike weights, likelihood-ratio
tests of nested pairs: ``_comparison``). ``[fit] starts = N`` and ``[fit] bootstrap = B`` add a
Sobol multi-start (distinct minima) and a residual bootstrap (percentile intervals), run as
batched, vmapped fits in-process or on a Dask cluster (``_ensemble``). ``jaxdrum fit CALIB.toml``
runs it from the command line. jaxdrum itself never imports this package.

The public names below are imported on first use, so that loading the ``jaxdrum fit`` command
(``fitting.cli``) keeps ``jaxdrum --help`` and ``jaxdrum run`` fast.

Layout (private subpackages, lowest layer first; a module imports only from its own layer or
lower ones):

- ``_problem``: the calibration problem: fitted parameters and their coordinates, profile CSVs,
  model pairs, the ``Calibration`` type and the calibration file's parsers.
- ``_least_squares``: one least-squares fit's numerics: the compiled objective, the optimiser,
  the Gauss-Newton uncertainty.
- ``_ensemble``: batched fits: the lane program, the per-lane optimiser, where chunks run,
  the multi-start and the bootstrap.
- ``_fit``: ``fit`` and ``FitResult``, the Lambda-only-bounded test, ``paper_target_eta``.
- ``_comparison``: ``compare``: the criteria, the ranking and nested tests, the result, the table.
- ``_forward``: the model at given parameters: predictions, synthetic data, uncertainty bands.
- ``_outputs``: fit.json and the figures.
"""

import importlib

_EXPORTS = {
    "parameter_draws": "_forward.bands",
    "profile_band": "_forward.bands",
    "Calibration": "_problem.calibration",
    "Experiment": "_problem.calibration",
    "load_calibration": "_problem.calibration_file",
    "parse_calibration": "_problem.calibration_file",
    "FitResult": "_fit.fit_result",
    "fit": "_fit.fit",
    "ProblemData": "_least_squares.objective",
    "compiled_loss": "_least_squares.objective",
    "compiled_objective": "_least_squares.objective",
    "pack": "_least_squares.objective",
    "write_fit": "_outputs.write",
    "write_comparison": "_outputs.write",
    "ComparisonResult": "_comparison.comparison_result",
    "compare": "_comparison.compare_pairs",
    "comparison_table": "_comparison.comparison_table",
    "DEFAULT_PARAMETERS": "_problem.model_pairs",
    "FITTABLE": "_problem.parameters",
    "Profile": "_problem.profiles",
    "ProfileError": "_problem.profiles",
    "check_profile": "_problem.profiles",
    "read_profile": "_problem.profiles",
    "AzimuthalProfile": "_problem.profiles",
    "check_azimuthal_profile": "_problem.profiles",
    "read_azimuthal_profile": "_problem.profiles",
    "model_heights": "_forward.predict",
    "predict": "_forward.predict",
    "synthetic_heights": "_forward.synthetic",
    "model_cross_sections": "_forward.predict",
    "sample_cross_section": "_forward.synthetic",
    "PAPER_TABLE1": "_fit.paper_target",
    "TargetResult": "_fit.paper_target",
    "paper_target_eta": "_fit.paper_target",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f"{__name__}.{_EXPORTS[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(list(globals()) + __all__)
