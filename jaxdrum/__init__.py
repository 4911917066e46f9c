"""jaxdrum: a differentiable JAX model of the free surface of granular beds in rotating drums.

The cross-sectional surface is the Zik et al. (1994) Eq. [3], solved by a jit-compiled diffrax
shooting solve with the fill-fraction constraint; the axial profile is Eq. [2] of "The geometric
axial surface profiles of granular flows in rotating drums" (with A = 2 pi R L); the Chou & Lee
(2009) Eq. [1] is fitted to it by least squares. SI units throughout; float64 is enabled on import.
"""

from . import _setup  # noqa: F401  (float64 on import)
from ._axial import (
    AXIAL_MODELS,
    AbstractAxialModel,
    EndWall,
    Parabola,
    V_disp,
    axial_profile,
    azimuthal_area,
    chou_lee,
    fit_chou_lee,
)
from ._azimuthal import (
    AZIMUTHAL_MODELS,
    AbstractAzimuthalModel,
    AbstractFluxLaw,
    Chord,
    FlowingLayer,
    Rajchenbach,
    Taberlet,
    Zik,
    azimuthal,
    differentiable_curve,
    layer_profile,
    solve_surface,
    surface_curve,
    surface_curve_at,
)
from ._errors import InputError
from ._execution import BatchedSimulator, Cluster, batched_simulator, run_batched, use_host_devices
from ._inputs import (
    ALIASES,
    GRAVITY,
    INPUT_FIELDS,
    REGIMES,
    Inputs,
    Lambda,
    basal_pressure,
    bulk_density,
    canonical_input,
    critical_speed,
    froude,
    regime,
    speed_from_fraction,
    validate_inputs,
)
from ._outputs import open_results, results_dict, stream_scene, sweep_dataset, write_netcdf, write_results
from ._particles import FreeSurface, ParticleData, extract_free_surface, read_particle_data, write_free_surface
from ._particles.layer import extract_flowing_layer
from ._scene import ACCURACY, Results, Scene, load_scene, parse_scene, resolved_scene, run_scene
from ._sensitivity import (
    SobolOptions,
    SobolResult,
    load_sensitivity_scene,
    plot_sobol,
    scene_model,
    sensitivity_study,
    sobol_indices,
    write_sobol,
)
from ._setup import enable_compilation_cache
from ._simulate import EFFECTS, SENSITIVITY_OUTPUTS, Models, compiled_simulator, models_from_names, simulate
from ._solve import (
    STATUS_NAMES,
    AzimuthalSurface,
    Fallback,
    Primary,
    RootFind,
    SolverSettings,
    Status,
    chord_distance,
    curve_distance,
    slope_from_rhs,
    surface_slope,
)
from ._version import __version__ as __version__

_PLOTS = ("plot_azimuthal", "plot_axial", "plot_sweep", "scene_figures")


def __getattr__(name):  # plotting is imported on first use, so `import jaxdrum` stays light
    if name in _PLOTS:
        from ._outputs import plots as _plots

        return getattr(_plots, name)
    raise AttributeError(f"module 'jaxdrum' has no attribute {name!r}")


__all__ = [
    "AXIAL_MODELS",
    "AZIMUTHAL_MODELS",
    "AbstractAxialModel",
    "AbstractAzimuthalModel",
    "AbstractFluxLaw",
    "Chord",
    "FlowingLayer",
    "Taberlet",
    "layer_profile",
    "extract_flowing_layer",
    "EndWall",
    "Models",
    "Parabola",
    "Rajchenbach",
    "Zik",
    "models_from_names",
    "ACCURACY",
    "ALIASES",
    "AzimuthalSurface",
    "EFFECTS",
    "GRAVITY",
    "INPUT_FIELDS",
    "InputError",
    "Inputs",
    "Lambda",
    "REGIMES",
    "Results",
    "SENSITIVITY_OUTPUTS",
    "STATUS_NAMES",
    "Scene",
    "SolverSettings",
    "Primary",
    "RootFind",
    "Fallback",
    "Status",
    "V_disp",
    "axial_profile",
    "azimuthal",
    "azimuthal_area",
    "basal_pressure",
    "bulk_density",
    "canonical_input",
    "chord_distance",
    "chou_lee",
    "curve_distance",
    "differentiable_curve",
    "compiled_simulator",
    "BatchedSimulator",
    "batched_simulator",
    "use_host_devices",
    "critical_speed",
    "speed_from_fraction",
    "enable_compilation_cache",
    "fit_chou_lee",
    "froude",
    "plot_axial",
    "plot_azimuthal",
    "plot_sweep",
    "scene_figures",
    "load_scene",
    "parse_scene",
    "regime",
    "resolved_scene",
    "results_dict",
    "run_batched",
    "run_scene",
    "simulate",
    "slope_from_rhs",
    "solve_surface",
    "surface_curve",
    "surface_curve_at",
    "surface_slope",
    "validate_inputs",
    "write_results",
    "SobolOptions",
    "SobolResult",
    "load_sensitivity_scene",
    "plot_sobol",
    "scene_model",
    "sensitivity_study",
    "sobol_indices",
    "sweep_dataset",
    "write_netcdf",
    "write_sobol",
    "FreeSurface",
    "ParticleData",
    "extract_free_surface",
    "read_particle_data",
    "write_free_surface",
    "Cluster",
    "open_results",
    "stream_scene",
]
