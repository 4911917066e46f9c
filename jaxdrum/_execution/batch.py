"""The host-level batched driver: every local device, and no lockstep penalty.

``compiled_simulator`` is one pure, vmapped XLA program: under ``vmap`` the lanes of a batch run
in lockstep, so the fallback tiers of the shooting solve (``jaxdrum._solve.tiers``),
each a ``lax.while_loop`` that runs while some lane needs it, cost the whole batch as soon as one
lane needs them, and tracing and compiling them costs every scene, hard lanes or not.

``BatchedSimulator`` evaluates a chunk in two programs instead:

1. the **primary program**, ``simulate`` with ``SolverSettings.fallback = False`` (the fixed-step
   tier alone), over the whole chunk;
2. the lanes it leaves with a status other than ``ok`` and ``invalid_input`` (their error
   estimate is above ``tol``, Newton did not converge, an integration or an axial section failed)
   are gathered (``run_batched``: from every chunk of the sweep; a cluster task: from its chunk)
   and re-solved by the **full program** (the same ``simulate`` with the fallback tiers),
   ``HARD_LANES`` lane(s) per device and call, those with the largest primary error estimates
   first, and scattered back.

A hard lane is solved as the full program solves it (it runs tier 0 again, then tiers 1 and 2 as
that lane needs them), and an easy lane's tier-0 answer is the one the full program returns for
it in a batch of the same size (the same code; the tests check it bit for bit), so the results
are those of ``compiled_simulator``: the driver only changes what runs in lockstep with what. A
lane's bits depend on the size of the program it runs in (XLA vectorises by it), never on the
other lanes (``jaxdrum._solve.fields``, lane isolation), so a hard lane re-solved alone agrees with the
pure program's answer to rounding, and with itself wherever it is re-solved. The full program is
traced and compiled when a lane first needs it, so a scene with none never builds it.

**Devices.** Each program is ``jax.shard_map``-ped over the batch axis of every local device
(``jax.local_devices()``): on a CPU those are the host devices set up before JAX starts
(``jaxdrum.use_host_devices``, which ``jaxdrum run`` calls with the number of cores), on a GPU
machine its GPUs. Under ``shard_map`` each device runs its own lanes' while loops, so a device is
not held back by another's slow lane and no device waits on a cross-device reduction per
iteration. Groups left over when the device count does not divide them run one per call.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import os
import typing

import jax
import numpy as np

from .._inputs.params import INPUT_FIELDS, Inputs
from .exported import load_or_compile, load_or_export, named

#: lanes per device in a re-solve of the lanes the primary program left unsolved (one compiled
#: shape). One: no hard lane waits for another (the fastest in benchmarks of 1, 2, 4 and 8 lanes)
HARD_LANES = 1

_STATUS_OK, _STATUS_INVALID = 0, 2

#: lanes of a primary program when a chunk holds more than that per device (and a multiple of it):
#: the scene's default lanes per device (``jaxdrum._scene.parsed.CHUNK_PER_DEVICE``), so that a large
#: cluster task runs the same programs, and gives the same bits, as the in-process default chunks
PROGRAM_LANES = 256

#: calls made in this process per (program, lanes per device, devices per call); the tests and the
#: benchmark read it
CALLS: collections.Counter = collections.Counter()


def use_host_devices(n: int | None = None) -> int:
    """Split the CPU into ``n`` XLA host devices (default: every core this process may use), so
    that the batched calls of jaxdrum (``run_scene``, Sobol, ``batched_simulator``) shard their
    batch over all of them. Opt-in, for library users; ``jaxdrum run`` calls it.

    ``$JAXDRUM_DEVICES``, where set, replaces the default. Must run before JAX starts its CPU backend (before the first array is made); afterwards it
    changes nothing and returns the device count JAX already has. Returns the number of local
    devices. Sets ``jax_num_cpu_devices``, JAX's own option for this (the same as
    ``XLA_FLAGS=--xla_force_host_platform_device_count``).
    """
    if n is None and os.environ.get("JAXDRUM_DEVICES"):
        try:
            n = int(os.environ["JAXDRUM_DEVICES"])
        except ValueError:
            raise ValueError(
                f"JAXDRUM_DEVICES = {os.environ['JAXDRUM_DEVICES']!r}: must be a positive integer"
            ) from None
    if n is None:
        n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise ValueError(f"use_host_devices: n = {n!r} must be a positive integer (number of host devices)")
    from jax._src import xla_bridge

    if not xla_bridge.backends_are_initialized():
        jax.config.update("jax_num_cpu_devices", n)
    return jax.local_device_count()


def _vmapped(effects, sensitivities, settings, n_z, models):
    from .._simulate.simulator import simulate

    return jax.vmap(
        functools.partial(
            simulate, effects=effects, sensitivities=sensitivities, settings=settings, n_z=n_z, models=models
        )
    )


def lane_program(fn, spec, key_parts: tuple, n_devices: int):
    """``fn`` (a function of one pytree argument whose leaves have a leading lane axis, shaped
    like ``spec``: ``jax.ShapeDtypeStruct`` leaves for *one* device's lanes) as a jitted program
    over ``n_devices`` times as many lanes, ``shard_map``-ped over the lane axis of the first
    ``n_devices`` local devices, each device running the same program on its own lanes. The
    compiled program is loaded from the store of compiled programs under ``key_parts`` (the
    static options and shapes; ``jaxdrum._execution.exported.load_or_compile``) where a warm
    process finds it, else compiled from the exported program (loaded, or exported and stored)
    and stored; it takes exactly ``n_devices`` times ``spec``'s lanes. Every device runs the one-device program; for the driver's programs a lane's
    bits were measured not to depend on ``n_devices`` (``tests/test_batch.py``), but XLA compiles
    the ``shard_map``-ped call as a module of its own and need not round alike: ``fitting``'s
    objective gives a Jacobian that differs in the last bits on two devices (measured), so the
    ensembles run it on one. Shared by the driver and by ``fitting``'s ensembles."""
    devices = jax.local_devices()[:n_devices]

    def build(name: str):
        program = named(load_or_export(fn, spec, *key_parts), name)
        if n_devices == 1:
            return jax.jit(program)
        from jax.sharding import Mesh, NamedSharding, PartitionSpec

        mesh = Mesh(np.array(devices), ("batch",))
        part = PartitionSpec("batch")
        sharded = named(jax.shard_map(program, mesh=mesh, in_specs=part, out_specs=part, check_vma=False), name)
        return jax.jit(sharded, in_shardings=NamedSharding(mesh, part), out_shardings=NamedSharding(mesh, part))

    if n_devices == 1:
        call_spec = spec
    else:
        call_spec = jax.tree_util.tree_map(
            lambda s: jax.ShapeDtypeStruct((s.shape[0] * n_devices, *s.shape[1:]), s.dtype), spec
        )
    return load_or_compile(build, call_spec, key_parts, devices)


@functools.cache
def _program(effects, sensitivities, settings, n_z, models, lanes: int, n_devices: int):
    """jit(vmap(simulate)) of ``lanes`` lanes per device, ``shard_map``-ped over the batch axis of
    ``n_devices`` local devices (inputs of (lanes * n_devices,) arrays; ``lane_program``)."""
    vmapped = _vmapped(effects, sensitivities, settings, n_z, models)
    spec = {f: jax.ShapeDtypeStruct((lanes,), np.float64) for f in INPUT_FIELDS}
    key = ("simulate", effects, sensitivities, settings, n_z, models, lanes)
    return lane_program(lambda d: vmapped(Inputs(**d)), spec, key, n_devices)


def _run_groups(program_for, arrays: dict, lanes: int) -> dict:
    """``arrays`` ((groups * lanes,) each) through the ``lanes``-lane program: as many groups per
    call as there are local devices (one group per device, ``shard_map``), the groups left over
    one per call. Every group runs the same per-device program, so the bits do not depend on the
    device count. Returns the output pytree of NumPy arrays."""
    n = next(iter(arrays.values())).shape[0]
    d = jax.local_device_count()
    bulk = (n // (lanes * d)) * lanes * d if d > 1 else 0
    calls = [(lo, lanes * d, d) for lo in range(0, bulk, lanes * d)]
    calls += [(lo, lanes, 1) for lo in range(bulk, n, lanes)]
    pieces = []
    for lo, step, per_call in calls:
        CALLS[(program_for.__name__, lanes, per_call)] += 1
        fn = program_for(lanes, per_call)
        pieces.append(jax.device_get(fn({f: a[lo : lo + step] for f, a in arrays.items()})))
    if len(pieces) == 1:
        return jax.tree_util.tree_map(np.array, pieces[0])
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs), *pieces)


@dataclasses.dataclass(frozen=True)
class BatchedSimulator:
    """``simulate`` over a chunk of cases (``Inputs`` of (chunk,) float64 arrays), returning the
    output pytree as NumPy arrays, with the fallback tiers run only on the lanes that need them
    and the batch sharded over the local devices (module docstring). The static options are those
    of ``compiled_simulator``; ``devices`` is the number of equal parts a chunk is split into, one
    compiled program of chunk / devices lanes each (the local device count of the process that
    planned the job, ``batched_simulator``'s default). Hashable and picklable: a cluster task
    carries it, and a worker with another number of devices runs the same per-device programs, so
    its results are bit-identical to the planning process's.

    Results depend on the lanes per program in the last bits only (XLA vectorises a batch by its
    size): measured on the stress grid, a case solved in a batch of 8 and of 16 lanes agreed to
    5e-12 relative (4e-10 on a toe coordinate near zero); same lanes, same bits."""

    effects: tuple
    sensitivities: tuple
    settings: object
    n_z: int
    models: object
    devices: int = 1
    #: a host-level driver, not one traceable program (``jaxdrum._execution.cluster`` does not export it)
    host_driven: typing.ClassVar[bool] = True

    def _primary_settings(self):
        return dataclasses.replace(self.settings, fallback=False) if self.settings.fallback else self.settings

    def primary(self, lanes: int, n_devices: int = 1):
        """The compiled primary program (the fixed-step tier alone) of ``lanes`` lanes per device
        on ``n_devices`` devices: a function of a dict of (lanes * n_devices,) float64 input arrays
        (``Inputs`` fields) returning the output pytree."""
        args = (self.effects, self.sensitivities, self._primary_settings(), self.n_z, self.models)
        return _program(*args, lanes, n_devices)

    def full(self, lanes: int = HARD_LANES, n_devices: int = 1):
        """The compiled full program (fallback tiers included), as ``primary``."""
        return _program(self.effects, self.sensitivities, self.settings, self.n_z, self.models, lanes, n_devices)

    def lanes(self, n: int) -> int:
        """Lanes per primary program for a chunk of ``n`` cases: ``n / devices``, but at most
        ``PROGRAM_LANES`` where ``n`` is a multiple of it (a chunk of 8192 cases is 32 programs
        of 256 lanes, the programs of 16 in-process chunks of 512 on 2 devices: same bits)."""
        per = n // self.devices if n % self.devices == 0 else n
        return PROGRAM_LANES if per > PROGRAM_LANES and n % PROGRAM_LANES == 0 else per

    def first_pass(self, inputs: Inputs) -> tuple[dict, np.ndarray]:
        """The primary program over a chunk: the output pytree (NumPy) and the lanes (indices into
        the chunk) that the fallback tiers must re-solve (empty where the fallback is off); their
        grouping hint for ``resolve`` is ``hint(out, lanes)``."""
        arrays = _arrays(inputs)
        n = arrays[INPUT_FIELDS[0]].shape[0]
        out = _run_groups(self.primary, arrays, self.lanes(n))
        if not self.settings.fallback:
            return out, np.zeros(0, np.int64)
        status = out["status"]
        return out, np.flatnonzero((status != _STATUS_OK) & (status != _STATUS_INVALID))

    def resolve(self, inputs: Inputs, hint: np.ndarray | None = None) -> dict:
        """The full program (fallback tiers) on the (m,) lanes ``inputs``, in padded groups of
        ``HARD_LANES``: the output pytree of those m lanes. ``hint`` (m,): lanes with larger values
        are grouped together first (the primary tier's error estimate: the lanes likely to need the
        expensive tier 2 share groups, so fewer groups run it). A lane's result does not depend on
        its group or its place in it (the same program; lanes do not interact), so grouping
        changes the cost, never the bits."""
        arrays = _arrays(inputs)
        m = arrays[INPUT_FIELDS[0]].shape[0]
        order = np.arange(m) if hint is None else np.argsort(-np.nan_to_num(hint, nan=np.inf), kind="stable")
        lanes = np.concatenate([order, np.repeat(order[:1], -m % HARD_LANES)])  # pad with a hard lane again
        sub = _run_groups(self.full, {f: a[lanes] for f, a in arrays.items()}, HARD_LANES)
        back = np.empty(m, np.int64)
        back[order] = np.arange(m)
        return jax.tree_util.tree_map(lambda v: v[:m][back], sub)

    @staticmethod
    def hint(out: dict, lanes: np.ndarray) -> np.ndarray:
        """The grouping hint of ``resolve`` for ``lanes`` of the primary outputs ``out``: the
        primary tier's error estimate, and infinity for a lane that did not converge (or failed
        outright: likely tier 2)."""
        err = np.asarray(out["azimuthal"]["solver_error"])[lanes] if "azimuthal" in out else np.zeros(lanes.size)
        failed = np.asarray(out["status"])[lanes] != 4  # 4: inaccurate (converged, error above tol)
        return np.where(failed, np.inf, err)

    def __call__(self, inputs: Inputs) -> dict:
        """One chunk, both passes (what a cluster task runs): the output pytree, NumPy arrays.
        Hard lanes with the same inputs (the padding of a last chunk repeats case 0) are re-solved
        once: a lane's result depends on its inputs only."""
        out, hard = self.first_pass(inputs)
        if hard.size:
            arrays = _arrays(inputs)
            rows = np.stack([arrays[f][hard] for f in INPUT_FIELDS], axis=1).view(np.int64)  # exact bits
            _, first, back = np.unique(rows, axis=0, return_index=True, return_inverse=True)
            uniq = hard[first]
            sub = self.resolve(Inputs(**{f: a[uniq] for f, a in arrays.items()}), self.hint(out, uniq))
            scatter(out, hard, jax.tree_util.tree_map(lambda v: v[back.ravel()], sub))
        return out


def _arrays(inputs: Inputs) -> dict:
    return {f: np.asarray(getattr(inputs, f), np.float64) for f in INPUT_FIELDS}


def scatter(out: dict, lanes: np.ndarray, sub: dict) -> None:
    """Write the re-solved ``sub`` (the output pytree of ``lanes``) into ``out`` in place."""

    def put(o, s):
        o[lanes] = s

    jax.tree_util.tree_map(put, out, sub)


@functools.cache
def batched_simulator(
    effects=None,
    sensitivities=(),
    settings=None,
    n_z: int = 101,
    batched: bool = True,
    models=None,
    devices: int | None = None,
) -> BatchedSimulator:
    """The ``BatchedSimulator`` for these static options (the arguments of ``compiled_simulator``;
    ``batched`` must be True; ``devices``: default the local device count). Cached, so each
    combination is built once per process."""
    from .._simulate.registry import Models
    from .._simulate.simulator import EFFECTS
    from .._solve import SolverSettings

    if not batched:
        raise ValueError("batched_simulator: batched = False; the driver is for batches (use compiled_simulator)")
    if devices is None:
        devices = jax.local_device_count()
    return BatchedSimulator(
        EFFECTS if effects is None else tuple(effects),
        tuple(sensitivities),
        SolverSettings() if settings is None else settings,
        int(n_z),
        Models() if models is None else models,
        int(devices),
    )
