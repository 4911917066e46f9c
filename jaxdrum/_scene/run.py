"""Run a scene: resolve its cases, evaluate them in one compiled batch, collect named results."""

from __future__ import annotations

import dataclasses

import numpy as np

from .._execution.batch import batched_simulator
from .._execution.sweep import run_batched
from .._inputs.params import regime, validity_warnings
from .._solve import STATUS_NAMES
from .scene import Scene, load_scene


@dataclasses.dataclass
class Results:
    """Results of a scene, one entry per case (NumPy arrays of shape (N,), SI units).

    Attributes:
        scene: the scene that produced them.
        outputs: dotted output path -> (N,) array, e.g. ``azimuthal.y_mid`` (m),
            ``axial.V_disp`` (m), ``sensitivities.V_disp.eta`` (m / (Pa s)).
        varying: swept scene key -> (N,) input values.
        status: (N,) solver status names (``ok``, ``not_converged``, ...).
        regime: (N,) Froude regime names.
        warnings: per case, a tuple of validity-warning codes (``jaxdrum._inputs.params.WARNINGS``).
    """

    scene: Scene
    outputs: dict[str, np.ndarray]
    varying: dict[str, np.ndarray]
    status: np.ndarray
    regime: np.ndarray
    warnings: list = dataclasses.field(default_factory=list)

    @property
    def n_cases(self) -> int:
        return len(self.status)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.outputs[key]


def flatten(tree, prefix="") -> dict[str, np.ndarray]:
    out = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = np.asarray(v)
    return out


#: statuses of a lane whose features are a solution (derivative_non_finite: the surface solved, only
#: its derivatives, already NaN, did not)
SOLVED = ("ok", "derivative_non_finite")
#: outputs kept for every lane: functions of the inputs alone, and the solve's diagnostics (they
#: say why a lane did not solve)
KEPT_FOR_UNSOLVED = (
    "Lambda",
    "omega",
    "froude",
    "azimuthal.newton_steps",
    "azimuthal.solver_tier",
    "azimuthal.solver_error",
    "azimuthal.fill_residual",
)


def unsolved(status: np.ndarray) -> np.ndarray:
    """(N,) bool: the lanes whose status (names) is not a solution (``SOLVED``)."""
    return ~np.isin(np.asarray(status, dtype=object), SOLVED)


def withhold_unsolved(flat: dict[str, np.ndarray], status: np.ndarray) -> dict[str, np.ndarray]:
    """``flat`` (dotted output -> (N,)) with every feature of an unsolved lane (status not ``ok``:
    not_converged, inaccurate, integration_failed, non_finite, invalid_input) set to NaN, so that
    the last iterate of a failed solve is never read as a result; the inputs' functions and the
    diagnostics (``KEPT_FOR_UNSOLVED``) and the status stay."""
    bad = unsolved(status)
    if not bad.any():
        return flat
    out = {}
    for k, v in flat.items():
        if k not in KEPT_FOR_UNSOLVED and v.dtype.kind == "f":
            v = np.where(bad, np.nan, v)
        out[k] = v
    return out


def simulator_args(scene: Scene) -> tuple:
    """The arguments of ``batched_simulator`` for a scene: those of ``compiled_simulator`` and the
    number of devices this process splits a chunk over (one place, shared by the in-process,
    cluster and streamed paths, so that all three run the same per-device programs)."""
    import jax

    return (
        scene.effects,
        scene.sensitivities,
        scene.settings,
        scene.axial_points,
        True,
        scene.models,
        jax.local_device_count(),
    )


def run_scene(scene: Scene | str | None = None, progress: bool | None = None, cluster=None) -> Results:
    """Evaluate every case of a scene.

    The features of a lane whose solve did not succeed are NaN (``withhold_unsolved``) unless
    the scene keeps them (``Scene.keep_unsolved``); its status says why.

    Args:
        scene: a ``Scene``, a scene file's path, or None for Table I.
        progress: show a progress bar (default: for more than 4 chunks).
        cluster: a connected ``jaxdrum._execution.cluster.Cluster`` to run the chunks on; None runs
            them in-process, or on the cluster of the scene's ``[compute]`` table if it names one.

    Returns:
        The ``Results``: every output per case, in case order (SI units).

    Raises:
        InputError: a scene file that cannot be read or holds a bad value (one line).
    """
    if not isinstance(scene, Scene):
        scene = load_scene(scene)
    inputs = scene.inputs()
    fn_args = simulator_args(scene)
    if cluster is None and "compute" in scene.extra:
        from .._execution.cluster import Cluster
        from .._execution.compute import scene_compute

        compute = scene_compute(scene)
        if not compute.in_process:
            with Cluster.from_compute(compute) as c:
                return run_scene(scene, progress, c)
    if cluster is None:
        raw = run_batched(batched_simulator(*fn_args), inputs, scene.chunk_cases, progress)
    else:
        from .._execution.cluster import run_batched_on
        from .._execution.compute import scene_compute, task_chunk
        from .._execution.tasks import Program

        chunk = task_chunk(scene, scene_compute(scene))
        raw = run_batched_on(cluster, Program(batched_simulator, fn_args), inputs, chunk, progress)
    status_codes = raw.pop("status").astype(int)
    flat = flatten(raw)
    status = np.array([STATUS_NAMES.get(int(s), "unknown") for s in status_codes], dtype=object)
    if not scene.keep_unsolved:
        flat = withhold_unsolved(flat, status)
    return Results(
        scene=scene,
        outputs=flat,
        varying=scene.swept_values(),
        status=status,
        regime=regime(flat["froude"]),
        warnings=validity_warnings(inputs),
    )
