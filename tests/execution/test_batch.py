"""The host-level batched driver (``jaxdrum._execution.batch``) and the store of exported programs
(``jaxdrum._execution.exported``).

The driver runs the primary (fixed-step) tier on a whole chunk and re-solves only the lanes it
leaves unsolved with the fallback tiers; the reference is the pure, in-graph program
(``compiled_simulator``) on the same batch, which runs every tier in lockstep. The batch mixes
easy lanes with lanes of the stress grid (``test_stress.py``) that need tier 1 (three times the
steps) and tier 2 (the adaptive implicit scheme), and two invalid lanes.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest
from test_stress import IDS, SETTINGS, _physical_inputs

import jaxdrum
from jaxdrum._execution import batch as _batch
from jaxdrum._execution import exported as _exported
from jaxdrum._inputs.params import INPUT_FIELDS, Inputs

ROOT = Path(__file__).resolve().parents[2]
EFFECTS = ("azimuthal",)
#: stress-grid lanes: easy ones around two that need tier 1 and two that need tier 2, and the two
#: invalid lanes (fill = 1.5, speed = NaN)
TIER1 = [IDS.index("L0.0001-mu1-a0.1-R0.238"), IDS.index("L0.001-mu0-a0.5-R0.238")]
TIER2 = [IDS.index("L1e-05-mu0-a0.5-R1"), IDS.index("L0.01-mu0-a0.25-R1")]
EASY = [i for i, c in enumerate(IDS) if c.startswith(("L1-", "L10-", "L1000-"))][:10]
LANES = EASY[:6] + TIER1 + TIER2 + [len(IDS), len(IDS) + 1] + EASY[6:10]


def _subset(x: Inputs, lanes) -> dict:
    return {f: np.asarray(getattr(x, f))[lanes] for f in INPUT_FIELDS}


@pytest.fixture(scope="module")
def batch():
    assert len(LANES) == 16
    return Inputs(**_subset(_physical_inputs(), LANES))


@pytest.fixture(scope="module")
def reference(batch):
    """The full, in-graph program on the whole batch (every tier in lockstep)."""
    return jax.device_get(jaxdrum.compiled_simulator(EFFECTS, (), SETTINGS, 101, True)(batch))


@pytest.fixture(scope="module")
def driver():
    return jaxdrum.batched_simulator(EFFECTS, (), SETTINGS, 101, True, None, 1)


@pytest.fixture(scope="module")
def driven(batch, driver):
    return driver(batch)


def test_batch_holds_every_tier(reference):
    tier = np.asarray(reference["azimuthal"]["solver_tier"])
    status = np.asarray(reference["status"])
    assert tier[6:8].tolist() == [1, 1] and tier[8:10].tolist() == [2, 2], tier
    assert status[10:12].tolist() == [2, 2] and (status[:10] == 0).all() and (status[12:] == 0).all(), status


def test_driver_matches_the_full_program(batch, reference, driven):
    ra, da = reference["azimuthal"], driven["azimuthal"]
    np.testing.assert_array_equal(driven["status"], reference["status"])
    np.testing.assert_array_equal(da["solver_tier"], ra["solver_tier"])
    np.testing.assert_array_equal(da["newton_steps"], ra["newton_steps"])
    easy = np.asarray(ra["solver_tier"]) == 0
    R = np.asarray(batch.radius)
    for k in ("y_mid", "x_mid", "y_end", "x_end", "x_start", "y_start", "inflection_distance", "fill"):
        a, b = np.asarray(ra[k]), np.asarray(da[k])
        # tier-0 lanes: the same code in a batch of the same size, the same bits
        assert a[easy].tobytes() == b[easy].tobytes(), k
        # re-solved lanes ran in a batch of HARD_LANES: XLA vectorises by batch size, last bits
        scale = 1.0 if k == "fill" else R[~easy]
        np.testing.assert_allclose(b[~easy], a[~easy], rtol=0, atol=1e-11 * np.nanmax(scale), equal_nan=True, err_msg=k)
    for k in ("Lambda", "omega", "froude"):
        np.testing.assert_array_equal(driven[k], reference[k])


def test_whole_batch_gathering_equals_chunk_by_chunk(batch, driver, driven):
    """``run_batched`` gathers the hard lanes of every chunk into shared groups; a cluster task
    re-solves its own chunk's (``driver(chunk)``). Same bits: a lane's result does not depend on
    its group or its place in it, only on the program's size."""
    whole = jaxdrum.run_batched(driver, batch, chunk_size=8, progress=False)
    by_chunk = [
        driver(Inputs(**{f: np.asarray(getattr(batch, f))[lo : lo + 8] for f in INPUT_FIELDS})) for lo in (0, 8)
    ]
    assert (np.asarray(whole["azimuthal"]["solver_tier"]) > 0).sum() == 4
    for (path, a), *parts in zip(
        jax.tree_util.tree_leaves_with_path(whole), *(jax.tree_util.tree_leaves(p) for p in by_chunk)
    ):
        assert np.asarray(a).tobytes() == np.concatenate(parts).tobytes(), jax.tree_util.keystr(path)


def test_large_chunks_run_the_default_programs(batch, driver, driven, monkeypatch):
    """A chunk of more than ``PROGRAM_LANES`` cases per device (a cluster task's default) runs as
    programs of ``PROGRAM_LANES`` lanes: the same bits as the default chunks (here with
    ``PROGRAM_LANES = 8``, so the 16-lane chunk is two 8-lane programs, as the 8-lane chunks)."""
    monkeypatch.setattr(_batch, "PROGRAM_LANES", 8)

    def groups():  # 8-lane primary programs run (a call on d devices runs d of them)
        return sum(n * k[2] for k, n in _batch.CALLS.items() if k[:2] == ("primary", 8))

    before = groups()
    whole = jaxdrum.run_batched(driver, batch, chunk_size=16, progress=False)
    assert groups() - before == 2
    by_eight = jaxdrum.run_batched(driver, batch, chunk_size=8, progress=False)
    assert groups() - before == 4
    for a, b in zip(jax.tree_util.tree_leaves(whole), jax.tree_util.tree_leaves(by_eight)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


def test_padding_copies_of_a_hard_lane_are_resolved_once(batch, driver, driven):
    """A cluster task's last chunk is padded with copies of case 0: a hard case 0 is re-solved
    once, and every copy gets its result."""
    lanes = [TIER1[0]] * 5 + EASY[:3]
    chunk = Inputs(**_subset(_physical_inputs(), lanes))
    before = _batch.CALLS[("full", 1, 1)]
    out = driver(chunk)
    assert _batch.CALLS[("full", 1, 1)] - before == 1
    k = LANES.index(TIER1[0])
    for a, b in zip(jax.tree_util.tree_leaves(out), jax.tree_util.tree_leaves(driven)):
        assert (np.asarray(a)[:5] == np.asarray(b)[k]).all()


def test_no_fallback_program_without_hard_lanes(batch, driver, monkeypatch):
    easy = Inputs(**{f: np.asarray(getattr(batch, f))[np.r_[0:6, 12:16, 0:6]] for f in INPUT_FIELDS})

    def refuse(*a, **k):
        raise AssertionError("the fallback program was built for a batch without hard lanes")

    monkeypatch.setattr(type(driver), "full", refuse)
    out = driver(easy)
    assert (out["status"] == 0).all() and (out["azimuthal"]["solver_tier"] == 0).all()


def test_fallback_switched_off_runs_the_primary_program_alone(batch, driven):
    import dataclasses

    off = jaxdrum.batched_simulator(EFFECTS, (), dataclasses.replace(SETTINGS, fallback=False), 101, True, None, 1)
    out = off(batch)
    # the lanes the fallback re-solves are left as the primary tier reports them
    hard = np.asarray(driven["azimuthal"]["solver_tier"]) > 0
    assert (out["status"][hard] != 0).all() and (out["azimuthal"]["solver_tier"] == 0).all()
    assert out["azimuthal"]["y_end"][~hard].tobytes() == driven["azimuthal"]["y_end"][~hard].tobytes()


_CHILD = r"""
import json, sys
import numpy as np
import jaxdrum
n = jaxdrum.use_host_devices()
jaxdrum.enable_compilation_cache(sys.argv[1])
from jaxdrum._execution import batch as _batch
from jaxdrum._execution import exported as _exported
from jaxdrum._trace import TRACE_COUNTS as _TRACE_COUNTS
from jaxdrum._solve.settings import SolverSettings
x = dict(np.load(sys.argv[2]))
settings = SolverSettings(**json.loads(sys.argv[3]))
out = jaxdrum.batched_simulator(("azimuthal",), (), settings, 101, True, None, 2)(jaxdrum.Inputs(**x))
np.savez(sys.argv[4], status=out["status"], **{k: v for k, v in out["azimuthal"].items()})
print(json.dumps({"devices": n, "calls": [list(k) + [v] for k, v in _batch.CALLS.items()],
                  "events": sorted(set(_exported.EVENTS.values())), "traced": dict(_TRACE_COUNTS)}))
"""


def test_host_devices_shard_the_batch_with_the_same_bits(batch, tmp_path):
    """A process with two host devices (``use_host_devices``, as ``jaxdrum run`` starts) runs each
    program sharded over both (``shard_map``); the same per-device programs run here, on one
    device, one group after the other: the bits are the same. The child finds every program in
    the store of exported programs that this process wrote, so it traces nothing."""
    two = jaxdrum.batched_simulator(EFFECTS, (), SETTINGS, 101, True, None, 2)
    here = two(batch)
    np.savez(tmp_path / "x.npz", **{f: np.asarray(getattr(batch, f)) for f in INPUT_FIELDS})
    fields = {
        f: getattr(SETTINGS, f)
        for f in ("n_steps", "tol")
        if getattr(SETTINGS, f) != getattr(jaxdrum.SolverSettings(), f)
    }
    cache = jax.config.jax_compilation_cache_dir
    env = dict(os.environ, JAXDRUM_DEVICES="2", JAX_PLATFORMS="cpu")
    child = [
        sys.executable,
        "-c",
        _CHILD,
        cache,
        str(tmp_path / "x.npz"),
        json.dumps(fields),
        str(tmp_path / "out.npz"),
    ]
    res = subprocess.run(child, env=env, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    info = json.loads(res.stdout.strip().splitlines()[-1])
    assert info["devices"] == 2
    # primary: one call of 8 lanes on each of the 2 devices; the 4 hard lanes: one per device
    assert ["primary", 8, 2, 1] in info["calls"] and [
        "full",
        _batch.HARD_LANES,
        2,
        4 // (2 * _batch.HARD_LANES),
    ] in info["calls"], info
    assert info["events"] == ["loaded"] and "azimuthal" not in info["traced"], info
    got = np.load(tmp_path / "out.npz")
    assert got["status"].tobytes() == here["status"].tobytes()
    for k, v in here["azimuthal"].items():
        assert got[k].tobytes() == np.asarray(v).tobytes(), k


# --------------------------------------------------------------------------- exported programs
def test_program_key_names_what_the_program_depends_on(monkeypatch):
    k = _exported.program_key("simulate", SETTINGS, 8)
    assert k == _exported.program_key("simulate", SETTINGS, 8)
    assert k != _exported.program_key("simulate", SETTINGS, 16)
    assert k != _exported.program_key("simulate", jaxdrum.SolverSettings(tol=1e-7), 8)
    assert k != _exported.program_key("simulate", SETTINGS, 8, jaxdrum.Models(azimuthal=jaxdrum.Rajchenbach()))
    # an edited source tree (or another jax) is another program
    monkeypatch.setattr(_exported, "_source_digest", lambda: "edited")
    assert k != _exported.program_key("simulate", SETTINGS, 8)


def test_store_round_trip_and_a_corrupt_file(tmp_path, monkeypatch):
    monkeypatch.setattr(_exported, "store_dir", lambda: tmp_path)
    spec = {"x": jax.ShapeDtypeStruct((3,), np.float64)}
    x = {"x": np.array([1.0, 2.0, 3.0])}
    f = lambda a: {"y": a["x"] ** 2 + 1.0}  # noqa: E731
    first = _exported.load_or_export(f, spec, "test-square")
    key = _exported.program_key("test-square")
    assert _exported.EVENTS[key] == "exported" and (tmp_path / f"{key}.jaxexport").is_file()
    again = _exported.load_or_export(f, spec, "test-square")
    assert _exported.EVENTS[key] == "loaded"
    np.testing.assert_array_equal(jax.jit(again)(x)["y"], [2.0, 5.0, 10.0])
    np.testing.assert_array_equal(jax.jit(first)(x)["y"], [2.0, 5.0, 10.0])
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary file left
    (tmp_path / f"{key}.jaxexport").write_bytes(b"truncated")
    third = _exported.load_or_export(f, spec, "test-square")
    assert _exported.EVENTS[key] == "exported"
    np.testing.assert_array_equal(jax.jit(third)(x)["y"], [2.0, 5.0, 10.0])


def test_without_a_cache_nothing_is_stored(monkeypatch, tmp_path):
    monkeypatch.setattr(_exported, "store_dir", lambda: None)
    monkeypatch.chdir(tmp_path)
    f = lambda a: a * 2  # noqa: E731
    g = _exported.load_or_export(f, jax.ShapeDtypeStruct((2,), np.float64), "test-none")
    assert _exported.EVENTS[_exported.program_key("test-none")] == "traced" and not list(tmp_path.iterdir())
    np.testing.assert_array_equal(jax.jit(g)(np.array([1.0, 2.0])), [2.0, 4.0])


_LAW_SOURCE = """
import jaxdrum

P = {p}


class MyLaw(jaxdrum.AbstractFluxLaw):
    name = "mine"

    def lumped(self, inputs):
        return jaxdrum.Lambda(inputs)

    def flux(self, s, mu, k):
        return (s - mu) * (1 + s * s) ** {literal}

    def slope(self, c, mu, k):
        return mu + c
"""


def _user_law(p: int = 1, literal: str = "P"):
    """A user's ``MyLaw`` (name "mine") with flux (s - mu)(1 + s^2)^p, defined in a module of its
    own as a user script would (``p`` a module global, or ``literal`` written into the code)."""
    import types

    module = types.ModuleType("user_law_script")
    exec(compile(_LAW_SOURCE.format(p=p, literal=literal), "user_law_script.py", "exec"), module.__dict__)
    return module.MyLaw


def _closure_law(p: int):
    """The same class body, its exponent a closure variable of the function that defines it."""

    class MyLaw(jaxdrum.AbstractFluxLaw):
        name = "mine"

        def lumped(self, inputs):
            return jaxdrum.Lambda(inputs)

        def flux(self, s, mu, k):
            return (s - mu) * (1 + s * s) ** p

        def slope(self, c, mu, k):
            return mu + c

    return MyLaw


def test_same_named_user_laws_get_their_own_stored_programs(tmp_path, monkeypatch):
    """Two user laws named alike with equal (no) fields but other code, one store: each gets its
    own program and its own answer (against the flux formula in NumPy). Before, the key was the
    tree structure (class name and fields), so the second law loaded the first's program."""
    monkeypatch.setattr(_exported, "store_dir", lambda: tmp_path)
    s = np.linspace(0.6, 1.4, 5)
    spec = {"s": jax.ShapeDtypeStruct(s.shape, np.float64)}
    variants = [
        ("global", [_user_law(1), _user_law(2)]),
        ("literal", [_user_law(literal="1"), _user_law(literal="2")]),
        ("closure", [_closure_law(1), _closure_law(2)]),
    ]
    for how, laws in variants:
        keys = []
        for p, cls in zip((1, 2), laws):
            law = cls()
            models = jaxdrum.Models(azimuthal=law)
            parts = ("simulate-test-law", how, EFFECTS, (), SETTINGS, 101, models, s.size)
            fn = _exported.load_or_export(lambda a, law=law: law.flux(a["s"], 0.5, None), spec, *parts)
            keys.append(_exported.program_key(*parts))
            np.testing.assert_allclose(np.asarray(jax.jit(fn)({"s": s})), (s - 0.5) * (1 + s * s) ** p, rtol=1e-15)
            assert _exported.EVENTS[keys[-1]] == "exported", (how, p)
        assert keys[0] != keys[1], how
        assert len(set(str(jaxdrum.Models(azimuthal=c())) for c in laws)) == 1  # the old key could not tell
    # jaxdrum's own models add nothing to the key: cheap, and unchanged by this
    assert _exported.code_digest(jaxdrum.Models(jaxdrum.Rajchenbach()), SETTINGS) == ""
    # the same law defined again (another process) finds its program
    again = _exported.program_key("x", jaxdrum.Models(azimuthal=_user_law(2)()))
    assert again == _exported.program_key("x", jaxdrum.Models(azimuthal=_user_law(2)()))


def test_a_user_law_without_a_code_digest_is_not_stored(tmp_path, monkeypatch):
    """A law whose code reads a value with no stable representation (an object printed by its
    address) is traced every time and never written to the store."""
    monkeypatch.setattr(_exported, "store_dir", lambda: tmp_path)
    helper = object()

    class Opaque(jaxdrum.AbstractFluxLaw):
        name = "opaque"

        def lumped(self, inputs):
            return jaxdrum.Lambda(inputs)

        def flux(self, s, mu, k):
            assert helper is not None
            return s - mu

        def slope(self, c, mu, k):
            return mu + c

    law = Opaque()
    parts = ("test-opaque", jaxdrum.Models(azimuthal=law))
    assert _exported.program_key(*parts) is None
    fn = _exported.load_or_export(lambda x: law.flux(x, 0.5, None), jax.ShapeDtypeStruct((2,), np.float64), *parts)
    np.testing.assert_array_equal(np.asarray(jax.jit(fn)(np.array([1.0, 2.0]))), [0.5, 1.5])
    assert [v for k, v in _exported.EVENTS.items() if k.startswith("undigested:")] == ["traced"]
    assert not list(tmp_path.iterdir())


def test_use_host_devices_rejects_bad_counts(monkeypatch):
    with pytest.raises(ValueError, match="positive integer"):
        jaxdrum.use_host_devices(0)
    monkeypatch.setenv("JAXDRUM_DEVICES", "two")
    with pytest.raises(ValueError, match="JAXDRUM_DEVICES"):
        jaxdrum.use_host_devices()
    monkeypatch.delenv("JAXDRUM_DEVICES")
    # the backend of this process is running: nothing changes, the count is reported
    assert jaxdrum.use_host_devices(4) == jax.local_device_count()


# --------------------------------------------------------------------------- compiled executables
_EXEC_CHILD = r"""
import json, sys
import jax
import jax.numpy as jnp
import numpy as np
import jaxdrum
from jaxdrum._execution import exported as _exported

_exported.store_dir = lambda: __import__("pathlib").Path(sys.argv[1])
spec = {"a": jax.ShapeDtypeStruct((3, 3), np.float64), "b": jax.ShapeDtypeStruct((3,), np.float64)}
f = lambda d: {"x": jnp.linalg.solve(d["a"], d["b"])}  # LAPACK's LU: a custom call
prog = _exported.load_or_compile(lambda name: jax.jit(_exported.named(f, name)), spec, ("test-solve",), jax.devices()[:1])
a = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
x = np.asarray(prog({"a": a, "b": np.array([1.0, 2.0, 3.0])})["x"])
print(json.dumps({"x": x.tolist(), "events": sorted(_exported.EXECUTABLES.values())}))
"""


def test_compiled_executables_are_stored_and_loaded_by_another_process(tmp_path):
    """``load_or_compile`` stores the executable it compiles; a second process deserialises it
    (no trace, no lowering) and runs it, a LAPACK custom call included (whose kernels JAX
    registers only while lowering), with the same bits; a corrupt file is compiled again."""
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    run = lambda: json.loads(  # noqa: E731
        subprocess.run(
            [sys.executable, "-c", _EXEC_CHILD, str(tmp_path)],
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
            cwd=ROOT,
            check=True,
        ).stdout.splitlines()[-1]
    )
    first, second = run(), run()
    assert first["events"] == ["compiled"] and second["events"] == ["loaded"], (first, second)
    assert first["x"] == second["x"]
    a = np.array([[4.0, 1.0, 0.0], [1.0, 3.0, 1.0], [0.0, 1.0, 2.0]])
    np.testing.assert_allclose(a @ np.array(second["x"]), [1.0, 2.0, 3.0], rtol=1e-14)
    (stored,) = (tmp_path / _exported.EXEC_SUBDIR).iterdir()
    stored.write_bytes(b"truncated")
    assert run()["events"] == ["compiled"]
