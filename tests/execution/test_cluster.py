"""Batched jobs on a Dask cluster (jaxdrum._execution.cluster) and streamed, resumable output (jaxdrum._outputs.stream).

The reference is the in-process run of the same scene (``run_scene`` without a cluster, the
path every other test checks against SciPy): cluster and streamed results must equal it bit for
bit, in case order, whatever the finishing order of the chunks and with a worker process killed
mid-sweep. One local cluster of two worker processes serves the module; the sweep is Table I
with only the azimuthal effect, 24 cases in chunks of 8 (three tasks), so each worker loads one
small exported program.
"""

import dataclasses
import json
import os
import signal
import threading
import time

import jax
import numpy as np
import pytest

import jaxdrum
import jaxdrum.cli
from jaxdrum._execution import cluster as _cluster
from jaxdrum._execution import compute as _compute
from jaxdrum._execution import tasks as _tasks
from jaxdrum._execution.batch import batched_simulator
from jaxdrum._execution.cluster import Cluster, run_batched_on
from jaxdrum._execution.compute import parse_compute
from jaxdrum._execution.tasks import Program
from jaxdrum._outputs.stream import open_results, stream_dir, stream_scene
from jaxdrum._scene.run import simulator_args

pytest.importorskip("distributed")
pytest.importorskip("zarr")

SCENE = """
[simulate]
effects = ["azimuthal"]
chunk_size = 8
[sweep]
mode = "grid"
"operation.critical_speed_fraction" = [0.05, 0.2, 0.35, 0.5, 0.65, 0.8]
"operation.fill" = [0.25, 0.35, 0.45, 0.55]
"""


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("cluster") / "sweep.toml"
    path.write_text(SCENE)
    return path


@pytest.fixture(scope="module")
def scene(scene_file):
    return jaxdrum.load_scene(scene_file)


@pytest.fixture(scope="module")
def reference(scene):
    """The in-process run."""
    return jaxdrum.run_scene(scene, progress=False)


@pytest.fixture(scope="module")
def cluster():
    with Cluster(workers=2) as c:
        yield c


def _program(scene):
    return Program(batched_simulator, simulator_args(scene))


def _assert_identical(a, b):
    assert list(a.outputs) == list(b.outputs)
    for k in a.outputs:
        assert a.outputs[k].dtype == b.outputs[k].dtype and a.outputs[k].tobytes() == b.outputs[k].tobytes(), k
    assert a.status.tolist() == b.status.tolist()
    assert a.regime.tolist() == b.regime.tolist()


def test_reference_is_a_real_sweep(reference):
    # the comparison below is between 24 distinct, solved cases (not 24 copies of one)
    assert reference.n_cases == 24 and (reference.status == "ok").all()
    assert len(np.unique(reference.outputs["azimuthal.y_end"])) == 24


def test_cluster_bit_identical_and_compiles_once_per_worker(scene, reference, cluster):
    before = cluster.client.run(lambda: dict(_tasks.CHUNKS_EVALUATED))
    got = jaxdrum.run_scene(scene, progress=False, cluster=cluster)
    _assert_identical(reference, got)
    after = cluster.client.run(lambda: dict(_tasks.CHUNKS_EVALUATED))
    built = cluster.client.run(lambda: len(_tasks._PROGRAMS))
    done = sum(sum(v.values()) for v in after.values()) - sum(sum(v.values()) for v in before.values())
    assert done == 3  # three chunks, each evaluated once
    assert all(n <= 1 for n in built.values())  # one compiled program per worker process, reused
    # a second run reuses the workers' programs: nothing is built again
    _assert_identical(reference, jaxdrum.run_scene(scene, progress=False, cluster=cluster))
    assert cluster.client.run(lambda: len(_tasks._PROGRAMS)) == built


def _set_program_lanes(n):
    from jaxdrum._execution import batch as _batch

    _batch.PROGRAM_LANES = n


def test_worker_holding_two_devices(scene, monkeypatch):
    """A worker process started with ``$JAXDRUM_DEVICES = 2`` holds two host devices and shards a
    task over them (a task of 16 cases as two 8-lane programs, one per device, with
    ``PROGRAM_LANES = 8`` set on the worker): the bits of the in-process run of the same
    programs one after the other on one device."""
    from jaxdrum._execution import batch as _batch

    monkeypatch.setattr(_batch, "PROGRAM_LANES", 8)
    program = Program(batched_simulator, simulator_args(scene))
    reference = jaxdrum.run_batched(program.build(), scene.inputs(), 16, progress=False)
    monkeypatch.setenv("JAXDRUM_DEVICES", "2")
    with Cluster(workers=1) as c:
        c.client.run(_set_program_lanes, 8)
        got = run_batched_on(c, program, scene.inputs(), 16, progress=False)
        devices = c.client.run(lambda: __import__("jax").local_device_count())
        calls = c.client.run(lambda: dict(__import__("jaxdrum._execution.batch", fromlist=["CALLS"]).CALLS))
    assert list(devices.values()) == [2]
    assert next(iter(calls.values())).get(("primary", 8, 2), 0) == 2  # two tasks, each one sharded call
    for a, b in zip(jax.tree_util.tree_leaves(reference), jax.tree_util.tree_leaves(got)):
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()


class _Reversed:
    """A stand-in cluster that evaluates chunks in-process and returns them in reverse order."""

    def map_chunks(self, program, chunks, n_chunks, progress=None, desc="", chunk=None):
        done = [(c, program.build()(jaxdrum.Inputs(**arrays))) for c, arrays in chunks]
        return iter(done[::-1])


def test_finishing_order_does_not_matter(scene, reference):
    raw = run_batched_on(_Reversed(), _program(scene), scene.inputs(), scene.chunk_cases)
    for k, v in reference.outputs.items():
        group, _, name = k.rpartition(".")
        got = raw[group][name] if group else raw[name]
        assert np.asarray(got).tobytes() == v.tobytes(), k


def test_worker_killed_mid_sweep(scene, reference, cluster):
    client = cluster.client
    pids = client.run(os.getpid)
    victim = sorted(pids)[0]
    out, err = {}, []

    def run():
        try:
            out["results"] = jaxdrum.run_scene(scene, progress=False, cluster=cluster)
        except BaseException as e:  # noqa: BLE001  (re-raised in the test thread)
            err.append(e)

    # the workers forget their compiled program, so the victim is busy loading it again when killed
    client.run(lambda: _tasks._PROGRAMS.clear())
    thread = threading.Thread(target=run)
    thread.start()
    deadline, busy = time.monotonic() + 60, False
    while time.monotonic() < deadline and not busy:
        busy = any(k.startswith("jaxdrum-chunk") for k in client.processing().get(victim, ()))
        if not busy:
            time.sleep(0.005)
    assert busy, "the victim worker never got a chunk"
    os.kill(pids[victim], signal.SIGKILL)
    thread.join(120)
    assert not err, err
    _assert_identical(reference, out["results"])  # no case lost, none duplicated, same bits
    assert pids[victim] not in client.run(os.getpid).values()


def test_unreachable_scheduler(scene_file, tmp_path, capsys, monkeypatch):
    import socket

    monkeypatch.setattr(_cluster, "CONNECT_TIMEOUT", 1.0)

    with socket.socket() as s:  # a port with nobody listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    out = tmp_path / "out"
    t0 = time.monotonic()
    code = jaxdrum.cli.main(["run", str(scene_file), "--scheduler", address, "--out", str(out), "-q"])
    assert code == 2 and time.monotonic() - t0 < 30
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and address in err[0] and "cannot reach" in err[0]
    assert not out.exists() and not any(tmp_path.iterdir())


SOBOL_SCENE = """
[simulate]
effects = ["azimuthal"]
chunk_size = 8
[ranges]
eta = [0.004, 0.008]
"operation.fill" = [0.25, 0.45]
[sobol]
samples = 8
outputs = ["y_end", "y_mid"]
resamples = 50
"""


def test_sensitivity_command_on_a_running_scheduler(cluster, tmp_path):
    """`jaxdrum sensitivity --scheduler ADDRESS` (the module's cluster, as a user's running
    scheduler): the Sobol samples' chunks run as tasks, and sobol.json is the in-process one, bit
    for bit (the same programs as the sweep above: 8-lane chunks, the azimuthal effect)."""
    scene = tmp_path / "sobol.toml"
    scene.write_text(SOBOL_SCENE)
    here, there = tmp_path / "here", tmp_path / "there"
    assert jaxdrum.cli.main(["sensitivity", str(scene), "--out", str(here), "-q", "--no-figures"]) == 0
    before = cluster.client.run(lambda: sum(_tasks.CHUNKS_EVALUATED.values()))
    address = cluster.client.scheduler.address
    code = jaxdrum.cli.main(
        ["sensitivity", str(scene), "--scheduler", address, "--out", str(there), "-q", "--no-figures"]
    )
    assert code == 0
    after = cluster.client.run(lambda: sum(_tasks.CHUNKS_EVALUATED.values()))
    assert sum(after.values()) - sum(before.values()) == 8 * 4 // 8  # N (k + 2) samples in chunks of 8
    a, b = (json.loads((d / "sobol.json").read_text()) for d in (here, there))
    a.pop("seconds"), b.pop("seconds")  # (wall times)
    assert a == b
    assert (here / "sobol.csv").read_bytes() == (there / "sobol.csv").read_bytes()


def test_task_chunk_defaults_to_the_in_process_programs(scene):
    """A cluster task holds CLUSTER_CHUNK cases by default, a multiple of the in-process chunk
    (whose programs it then runs: ``test_batch.test_large_chunks_run_the_default_programs``);
    a chunk size the user gives is kept."""
    default = dataclasses.replace(scene, chunk_size=None)
    c = _compute.task_chunk(default, parse_compute(None))
    assert c % default.chunk_cases == 0 and c >= _compute.CLUSTER_CHUNK // 2
    assert _compute.task_chunk(scene, parse_compute(None)) == 8  # [simulate] chunk_size = 8
    assert _compute.task_chunk(default, parse_compute({"chunk_size": 100})) == 100


def test_compute_table_errors():
    assert parse_compute({"workers": 3, "chunk_size": 64}).workers == 3
    for table, text in [
        ({"worker": 2}, "did you mean 'workers'"),
        ({"workers": 0}, "compute.workers = 0"),
        ({"scheduler": "tcp://a:1", "workers": 2}, "not both"),
        ({"stream": 1}, "true or false"),
    ]:
        with pytest.raises(jaxdrum.InputError, match=text):
            parse_compute(table)
    with pytest.raises(jaxdrum.InputError, match="compute.chunk_size"):
        jaxdrum.parse_scene({"compute": {"chunk_size": -1}})


def _assert_store_equals(reference, path):
    ds = open_results(path)
    for k, v in reference.outputs.items():
        assert ds[k].shape == reference.scene.grid_shape
        assert np.asarray(ds[k].values).reshape(-1).tobytes() == v.tobytes(), k
        assert ds[k].attrs["units"] == jaxdrum._outputs.netcdf.output_units(k)
    assert ds["status"].values.reshape(-1).tolist() == reference.status.tolist()
    for k in reference.scene.sweep:
        assert ds[k].values.tolist() == reference.scene.sweep[k]


def test_streamed_interrupt_and_resume(scene, reference, tmp_path):
    out = tmp_path / "streamed"
    with pytest.raises(KeyboardInterrupt):  # as Ctrl-C after the first chunk
        stream_scene(scene, out, block_chunks=1, max_chunks=1, progress=False)
    assert not out.exists()  # no partial output directory ...
    staged = stream_dir(out)
    assert (staged / "blocks_done.txt").read_text().split() == ["0"]  # ... only the resumable store
    evaluated = []
    original = _tasks.Program.build

    def counting(self):
        fn = original(self)
        return lambda x: (evaluated.append(1), fn(x))[1]

    _tasks.Program.build = counting
    try:
        summary = stream_scene(scene, out, block_chunks=1, resume=True, progress=False)
    finally:
        _tasks.Program.build = original
    assert len(evaluated) == 2  # only the two chunks not on disk
    assert summary["status_counts"] == {"ok": 24} and not staged.exists()
    assert sorted(p.name for p in out.iterdir()) == [".jaxdrum-output", "results.csv", "results.json", "results.zarr"]
    _assert_store_equals(reference, out)
    # a resume of another scene is refused
    with pytest.raises(KeyboardInterrupt):
        stream_scene(scene, out, block_chunks=1, max_chunks=1, progress=False)
    other = jaxdrum.parse_scene({**_toml(SCENE), "drum": {"radius": 0.3}})
    with pytest.raises(jaxdrum.InputError, match="another scene"):
        stream_scene(other, out, block_chunks=1, resume=True, progress=False)


def _toml(text):
    import tomllib

    return tomllib.loads(text)


def test_streamed_on_cluster_from_cli(scene_file, reference, cluster, tmp_path, monkeypatch):
    # the command line with --stream; the module's cluster stands in for --workers 2
    monkeypatch.setattr(_cluster, "connect", lambda compute, quiet=False: _Borrowed(cluster))
    out = tmp_path / "cli"
    assert jaxdrum.cli.main(["run", str(scene_file), "--workers", "2", "--stream", "--out", str(out), "-q"]) == 0
    _assert_store_equals(reference, out)


class _Borrowed:
    def __init__(self, cluster):
        self.cluster = cluster

    def __enter__(self):
        return self.cluster

    def __exit__(self, *exc):
        return None
