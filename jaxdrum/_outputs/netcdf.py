"""Sweep results as an xarray Dataset with named dimensions, written to netCDF.

A grid sweep becomes an N-dimensional Dataset with one dimension per swept scene key (named by
the key, e.g. ``operation.fill``, its coordinate the swept values), so users can slice
(``ds.sel({"operation.fill": 0.4})``) and plot it; a zip sweep has one dimension ``case`` with the
swept keys as coordinates along it. Written with xarray's SciPy engine (netCDF3, no extra
dependencies): 64-bit integers are stored as 32-bit, strings as character arrays.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from .._inputs.params import ALIASES
from .._inputs.units import INPUT_UNITS, OUTPUT_UNITS
from .._inputs.validate import SCENE_KEY

#: Units of the scene keys (the dimension coordinates of a sweep), of input fields and aliases, and of outputs.
KEY_UNITS = {
    key: INPUT_UNITS[key.rsplit(".", 1)[1]] for key in (*SCENE_KEY.values(), "operation.critical_speed_fraction")
}
_FIELD_UNITS = INPUT_UNITS
_ALIAS_UNITS = {alias: INPUT_UNITS[field] for alias, field in ALIASES.items()}
_OUTPUT_UNITS = OUTPUT_UNITS


def output_units(name: str) -> str:
    """Units of a dotted output path (``axial.V_disp`` -> ``m``,
    ``sensitivities.V_disp.eta`` -> ``m / (Pa s)``, elasticities -> ``1``)."""
    parts = name.split(".")
    if parts[0] == "elasticities":
        return "1"
    if parts[0] == "sensitivities" and len(parts) == 3:
        num = _OUTPUT_UNITS.get(parts[1], "?")
        den = _FIELD_UNITS.get(parts[2], _ALIAS_UNITS.get(parts[2], "?"))
        return num if den == "1" else f"{num} / ({den})"
    return _OUTPUT_UNITS.get(parts[-1], "?")


def sweep_dataset(results):
    """The results of a scene as an ``xarray.Dataset``.

    Grid sweep: dimensions are the swept keys in scene order (coordinates: their values), every
    output (dotted name, e.g. ``axial.V_disp``, SI units in its ``units`` attribute) and
    ``status`` / ``regime`` are arrays over them. Zip sweep: one dimension ``case``. One case:
    scalars. The resolved scene is stored as JSON in the ``scene`` attribute.
    """
    import xarray as xr

    from .._scene.scene import resolved_scene
    from .._version import __version__

    scene = results.scene
    if scene.sweep and scene.sweep_mode == "grid":
        dims = tuple(scene.sweep)
        shape = scene.grid_shape
        coords = {k: (k, np.asarray(scene.sweep[k], np.float64), {"units": KEY_UNITS.get(k, "?")}) for k in dims}
    elif scene.sweep:
        dims, shape = ("case",), (results.n_cases,)
        coords = {"case": ("case", np.arange(results.n_cases, dtype=np.int32))}
        coords.update(
            {
                k: ("case", np.asarray(v, np.float64), {"units": KEY_UNITS.get(k, "?")})
                for k, v in results.varying.items()
            }
        )
    else:
        dims, shape, coords = (), (), {}

    def shaped(a):
        a = np.asarray(a)
        if a.dtype.kind in "iu":
            a = a.astype(np.int32)
        elif a.dtype.kind == "O":
            a = a.astype(str)
        return a.reshape(shape)

    data = {name: (dims, shaped(v), {"units": output_units(name)}) for name, v in results.outputs.items()}
    data["status"] = (
        dims,
        shaped(results.status),
        {
            "long_name": "solver status (ok, not_converged, inaccurate, integration_failed, invalid_input, "
            "non_finite, derivative_non_finite)"
        },
    )
    data["regime"] = (
        dims,
        shaped(results.regime),
        {"long_name": "Froude regime (approximate bounds, jaxdrum.REGIMES)"},
    )
    case_warnings = getattr(results, "warnings", None)
    if case_warnings:
        data["warnings"] = (
            dims,
            shaped(np.array([";".join(w) for w in case_warnings], dtype=object)),
            {"long_name": "warning codes of each case, ';'-separated (see results.json warning_text)"},
        )
    attrs = {
        "title": "jaxdrum results",
        "source": f"jaxdrum {__version__}",
        "sweep_mode": scene.sweep_mode if scene.sweep else "none",
        "scene": json.dumps(resolved_scene(scene)),
        "unsolved_features": (
            "last iterate (simulate.keep_unsolved)"
            if scene.keep_unsolved
            else "NaN where status is not ok or derivative_non_finite"
        ),
    }
    if scene.source:
        attrs["scene_file"] = str(scene.source)
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_netcdf(results, path: str | os.PathLike) -> Path:
    """Write ``sweep_dataset(results)`` to ``path`` as netCDF3 (xarray's SciPy engine).

    Returns:
        ``path``.
    """
    path = Path(path)
    sweep_dataset(results).to_netcdf(path, engine="scipy")
    return path
