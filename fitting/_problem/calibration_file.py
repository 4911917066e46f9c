"""Calibration files: a jaxdrum scene with a ``[fit]`` table and ``[[experiment]]`` tables.

```toml
[drum]
radius = 0.238
length = 0.476
[material]
granular_viscosity = 0.003    # starting guess of a fitted parameter
friction = 0.3                # starting guess
[fit]
parameters = ["granular_viscosity", "friction"]   # any continuous scene inputs (or eta, mu, omega)
max_iterations = 100          # optional: L-BFGS iterations before the Levenberg-Marquardt polish
starts = 64                   # optional: multi-start from 64 Sobol points of the box (+ the guess)
bootstrap = 200               # optional: 200 refits on resampled residuals (percentile intervals)
seed = 0                      # optional: of the Sobol scrambling and the resampling
[fit.box]                     # optional: the multi-start box (SI units; default: a decade either
granular_viscosity = [1e-4, 1e-1]  # side of a positive guess, the middle 90 % of a bounded range)
[[experiment]]
critical_speed_fraction = 0.3 # any scene input key (flat) except the fitted ones
fill = 0.4
profile = "exp1.csv"          # axial profile z, y[, sigma] (m), relative to this file
azimuthal_profile = "xs1.csv" # and/or a cross-section x, y[, sigma] (m, origin on the axis)
name = "slow"                 # optional label (default: the CSV file's stem)
mirror = true                 # optional: flip the cross-section's x -> -x (a bed rising to the left)
include_continued = true      # optional: fit the points marked continued (to the shell) too
plane = "end_wall"            # optional: the cross-section is the end-wall surface (a photo), or "mid"
# axial_features = "axial_features.csv"  # instead of profile: a long drum's per-slab features
# axial_feature = "y_mid"                  # (jaxdrum surface); y_mid + R fitted as the height along z
# layer_profile = "layer_profile.csv"      # flowing_layer / taberlet only: the DEM's flowing layer
# fields = ["h", "u_surface"]              # (jaxdrum surface) fitted with the model's; default ["h"]
```

The surface models are the scene's (``[model] azimuthal = "rajchenbach"``, ``axial = "end_wall"``,
their parameters' starting guesses in ``[model.<name>]`` tables; default zik + parabola), and a
model's parameters are fitted like any input (``parameters = ["flux_coefficient", "mu"]``); a
parameter of a model that is not selected is an error. ``[fit] models = [...]`` compares models on
the same data instead (``comparison_file``).

The ensembles (``starts``, ``bootstrap``: ``fitting._ensemble``) run in-process (on one device),
or on a Dask cluster with ``--workers N`` / ``--scheduler ADDRESS`` or a ``[compute]`` table
(``scheduler`` or ``workers``).

The base scene, the experiments and their cross-section keys: ``single_pair_file``. Everything
is validated here, before anything is compiled.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from jaxdrum import InputError
from jaxdrum._internal import read_toml

from .calibration import Calibration
from .comparison_file import parse_comparison
from .profiles import ProfileError
from .single_pair_file import parse_single_pair


def parse_calibration(data: dict, *, base_dir: str | os.PathLike = ".", source: str | None = None) -> Calibration:
    """Validate a calibration given as a dict (the parsed TOML).

    ``profile`` of an experiment may be a path (relative to ``base_dir``) or a ``Profile``.
    Raises ``InputError`` (one line) on any problem.
    """
    if "sweep" in data:
        raise InputError(
            "[sweep]: a calibration file takes no sweep; give one [[experiment]] table per measured profile instead"
        )
    if isinstance(data.get("simulate"), dict) and "sensitivities" in data["simulate"]:
        raise InputError(
            "simulate.sensitivities: not used by a calibration (standard errors are reported instead); remove it"
        )
    for key in ("effects", "axial_points", "chunk_size"):  # the fit solves the surface and Eq. [2] at the measured z
        if isinstance(data.get("simulate"), dict) and key in data["simulate"]:
            raise InputError(
                f"simulate.{key}: not used by a calibration (the fit evaluates the azimuthal solve and "
                "Eq. [2] at the measured points, all experiments in one batch); remove it"
            )
    if isinstance(data.get("fit"), dict) and "models" in data["fit"]:
        return parse_comparison(data, base_dir=base_dir, source=source)
    return parse_single_pair(data, base_dir=base_dir, source=source)


def load_calibration(path: str | os.PathLike) -> Calibration:
    """Read and validate a calibration TOML file (profiles relative to it). Raises ``InputError``
    with a one-line message naming the file (and the CSV file and line for data problems)."""
    p = Path(path)
    data: dict[str, Any] = read_toml(p, "calibration")
    try:
        return parse_calibration(data, base_dir=p.parent, source=str(p))
    except ProfileError as err:
        raise ProfileError(str(err)) from None  # already names the CSV file and line
    except InputError as err:
        raise InputError(f"{p}: {err}") from None
