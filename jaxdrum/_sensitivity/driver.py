"""The drum as a model of a Sobol study: a scene's outputs over sampled scene keys, every sample
in one compiled, vmapped batch (``scene_model``), and the study of a sensitivity scene
(``load_sensitivity_scene``, ``sensitivity_study``)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np

from .._errors import InputError
from .._simulate.registry import key_owner, require_selected
from .options import OUTPUTS, SobolOptions, output_name, parse_ranges, parse_sobol
from .sobol import Model, SobolResult, sobol_indices


def scene_model(scene, outputs: tuple[str, ...] | None = None, progress: bool | None = None, cluster=None) -> Model:
    """The drum model of ``scene`` as a ``Model``.

    Its inputs are scene keys (``material.friction``, ``operation.critical_speed_fraction``, ...)
    that replace the scene's values per sample; the other inputs keep the scene's values. All
    samples go through one compiled, vmapped simulator (``batched_simulator`` with only the
    effects the outputs need, no Jacobians), chunked by ``run_batched`` with the scene's
    ``chunk_size`` and solver settings.

    Args:
        scene: the ``Scene``.
        outputs: short or dotted output names (SI units; see ``OUTPUTS``); default: y_mid,
            y_end, then V_disp and alpha_z if the scene's effects include them.
        progress: show a progress bar (default: for several chunks).
        cluster: a connected ``jaxdrum._execution.cluster.Cluster`` to evaluate the chunks on
            (default: in-process).

    Returns:
        The model: ``{scene key: (M,) samples} -> {output: (M,) float64}``; a sample whose solve
        fails (status not ok) is NaN.

    Raises:
        ValueError: an unknown output name.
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
            from .._execution.cluster import run_batched_on
            from .._execution.compute import scene_compute, task_chunk
            from .._execution.tasks import Program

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


def load_sensitivity_scene(path):
    """Read a sensitivity scene: a scene with ``[ranges]`` and an optional ``[sobol]`` table.

    Args:
        path: the scene file.

    Returns:
        ``(scene, ranges, options)``: the ``Scene``, scene key -> (lower, upper) and the
        ``SobolOptions``.

    Raises:
        InputError: one line naming the file and the key, before anything is compiled: any bad
            value, a ``[sweep]`` or ``simulate.sensitivities``, no ``[ranges]``, or a corner of the
            ranges that is not a valid case.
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
    """Sobol indices of a scene's outputs over its ranges.

    Args:
        scene: the ``Scene``.
        ranges: scene key -> (lower, upper), SI units.
        options: the ``[sobol]`` options (samples, outputs, ...).
        progress: show a progress bar (default: for several chunks).
        cluster: a connected ``jaxdrum._execution.cluster.Cluster`` to evaluate the samples on
            (default: in-process).

    Returns:
        The ``SobolResult``.

    Raises:
        InputError: the surface solve failed at a sample inside the ranges.
    """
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
