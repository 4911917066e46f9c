"""Issue 20: a small long DEM drum (L/d = 20, ~900 spheres, seconds), its cross-section features per
axial slab and a fit of them; interrupting `jaxdrum dem`; the calling directory; a DEM campaign of
two tiny cases on a 2-worker local Dask cluster against the same cases one after the other.

Skipped, with the reason, only where the `lammps` package of the [dem] extra cannot be loaded.
"""

import gzip
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from jaxdrum import load_scene
from jaxdrum._dem.script import lammps_input
from jaxdrum._dem.setup import dem_setup
from jaxdrum.cli import main

ROOT = Path(__file__).resolve().parents[2]

LONG = """
[drum]
radius = 0.012
length = 0.04
[material]
particle_diameter = 0.002
particle_density = 2500.0
solids_fraction = 0.6
[operation]
fill = 0.35
critical_speed_fraction = 0.5
[dem]
youngs_modulus = 5.0e5
wall_friction = 0.6
end_wall_friction = 0.6
settle_revolutions = 1.0
average_revolutions = 1.0
frames_per_revolution = 8
fill_prerun_revolutions = 0
ranks = 1
"""

TINY = """
[drum]
radius = 0.025
length = 0.015
[material]
particle_diameter = 0.003
particle_density = 2500.0
solids_fraction = 0.6
[operation]
fill = 0.3
critical_speed_fraction = 0.5
[dem]
youngs_modulus = 5.0e5
settle_revolutions = 0.25
average_revolutions = 0.25
frames_per_revolution = 8
fill_prerun_revolutions = 0
ranks = 1
"""


def _lammps_or_skip():
    from jaxdrum._dem.lammps import lammps_available

    ok, why = lammps_available()
    if not ok:
        pytest.skip(f'the lammps package of the [dem] extra is not importable ({why}); pip install -e ".[dem]"')


def _rows(path):
    lines = [ln for ln in Path(path).read_text().splitlines() if ln and not ln.startswith("#")]
    head = lines[0].split(",")
    return {h: np.array([float(r.split(",")[i]) for r in lines[1:]]) for i, h in enumerate(head)}


# ------------------------------------------------------------------ the input (no LAMMPS)
def test_domain_split_along_the_longest_dimension_and_the_cheapest_wall(tmp_path):
    long = tmp_path / "long.toml"
    long.write_text(LONG)
    text = lammps_input(dem_setup(load_scene(long)))
    assert "processors 1 1 *" in text.splitlines()  # L = 4 cm > 2 R = 2.4 cm: split along z
    # the end walls have the shell's friction: one closed rotating region, shell and caps
    fixes = [ln for ln in text.splitlines() if ln.startswith("fix w")]
    assert len(fixes) == 1 and "region drum" in fixes[0]
    assert "region drum cylinder z 0.0 0.0 0.012 0.0 0.04 side in units box rotate v_theta 0 0 0 0 0 1" in text
    wide = tmp_path / "wide.toml"
    wide.write_text(TINY.replace("ranks = 1", "end_wall_friction = 0.3"))
    s = dem_setup(load_scene(wide))
    text = lammps_input(s)
    assert "processors * 1 1" in text.splitlines()  # L = 1.5 cm < 2 R = 5 cm: split across
    assert sum(ln.startswith("fix w") for ln in text.splitlines()) == 3
    assert s.dem["ranks"] == len(os.sched_getaffinity(0))  # ranks default: the cores


def test_rough_shell_input(tmp_path):
    """shell_particles = 1: fixed spheres on r = R - d/2 (40 % of that cylinder's area), turned with
    the drum, neither integrated nor pulled by gravity nor touching the walls, not dumped; the bed
    inserted clear of them. (Run on a R = 6 d, L = 20 d drum at 30 %: slip ratio 0.95, where the
    smooth shell of the same friction gave the campaign's long drums 0.50-0.52.)"""
    from jaxdrum._dem.setup import SHELL_COVERAGE, shell_count

    long = tmp_path / "rough.toml"
    long.write_text(LONG + "shell_particles = 1\n")
    s = dem_setup(load_scene(long))
    R, L, d = 0.012, 0.04, 0.002
    n = shell_count(s)
    assert n == round(SHELL_COVERAGE * 2 * math.pi * (R - d / 2) * (L - d) / (math.pi * d * d / 4))
    lines = lammps_input(s).splitlines()
    assert "create_box 2 box" in lines
    assert any(ln.startswith(f"create_atoms 2 random {n} ") and " band " in ln for ln in lines)
    assert "fix integrate bed nve/sphere" in lines and any(ln.startswith("fix grav bed gravity") for ln in lines)
    assert any(ln.startswith("fix spin shell move rotate 0.0 0.0 0.0 0.0 0.0 1.0 ") for ln in lines)
    assert lines[[ln.startswith("neigh_modify") for ln in lines].index(True)].endswith("exclude type 2 2")
    assert all(" bed wall/gran/region " in ln for ln in lines if ln.startswith("fix w"))
    assert any(ln.startswith("dump frames bed custom") for ln in lines)
    inside = next(ln for ln in lines if ln.startswith("region inside cylinder")).split()
    assert float(inside[6]) == pytest.approx(R - 1.02 * d / 2 - d)
    smooth = lammps_input(dem_setup(load_scene(_write(tmp_path / "smooth.toml", LONG)))).splitlines()
    assert "create_box 1 box" in smooth and not any(
        "shell" in ln.split()[1:2] for ln in smooth if ln.startswith("group")
    )


def _write(path, text):
    path.write_text(text)
    return path


# ------------------------------------------------------------------ the long drum
@pytest.fixture(scope="module")
def long_out(tmp_path_factory):
    """`jaxdrum dem` on the long drum in a thread, the calling thread watching os.getcwd() (the
    library run used to change into the run directory and back)."""
    _lammps_or_skip()
    d = tmp_path_factory.mktemp("long")
    path = d / "long.toml"
    path.write_text(LONG)
    out = d / "out"
    cwd0, seen, rc = os.getcwd(), set(), []
    th = threading.Thread(target=lambda: rc.append(main(["dem", str(path), "--out", str(out), "-q"])))
    th.start()
    while th.is_alive():
        seen.add(os.getcwd())
        time.sleep(0.005)
    th.join()
    assert rc == [0]
    assert "error" not in json.loads((out / "provenance.json").read_text())["extraction"]
    return path, out, cwd0, seen


def test_the_calling_directory_is_never_changed(long_out):
    _, out, cwd0, seen = long_out
    assert seen == {cwd0} and os.getcwd() == cwd0
    assert (out / "dump.drum.gz").exists()  # the dump went to the run directory all the same
    log = (out / "log.lammps").read_text()
    other = [ln for ln in log.splitlines() if ln.startswith("Other")]
    # one thread per rank: the loop's "Other" stays small (39-62 % with competing OpenMP threads)
    assert other and all(float(ln.split("|")[-1]) < 15.0 for ln in other), other


def test_long_drum_axial_features_against_the_axial_profile(long_out):
    """The per-slab cross-section features of the long drum against independent numbers: y_mid + R
    per slab against the axial profile (another measurement, the column at the central x_mid), and
    the central slabs' features against the central part's cross-section (surface.json)."""
    path, out, _, _ = long_out
    surf = json.loads((out / "surface.json").read_text())
    assert surf["axial_features"]["file"] == "axial_features.csv"
    f = _rows(out / "axial_features.csv")
    assert list(f)[:7] == ["z", "y_mid", "y_end", "angle", "sigma_y_mid", "sigma_y_end", "sigma_angle"]
    s = dem_setup(load_scene(path))
    R, L, d = s.radius, s.length, s.diameter
    n = len(f["z"])
    assert n == surf["axial_features"]["n_slabs"] == 4  # slabs of max(4 d, L/40) = 1 cm
    assert np.allclose(np.diff(f["z"]), L / n)
    for k in ("y_mid", "y_end", "angle"):
        assert np.all(f[f"sigma_{k}"] > 0)
        assert np.allclose(
            f[f"sigma_{k}"] ** 2,
            f[f"sigma_stat_{k}"] ** 2 + f[f"sigma_level_{k}"] ** 2 + f[f"sigma_grid_{k}"] ** 2,
        )
    ax = _rows(out / "axial_profile.csv")
    for z, y, sy in zip(f["z"], f["y_mid"], f["sigma_y_mid"]):
        near = np.abs(ax["z"] - z) <= 0.5 * L / n
        h, sh = ax["y"][near].mean(), ax["sigma"][near].mean()
        print(f"z = {z * 100:.1f} cm: y_mid + R = {(y + R) * 100:.3f} cm, axial profile {h * 100:.3f} cm")
        assert abs(y + R - h) <= 3.0 * math.hypot(sy, sh) + 0.25 * d, (z, y + R, h, sy, sh)
    mid = np.abs(f["z"] - L / 2) <= L / 4 + 1e-12
    y_c, a_c = surf["inflection"]["y_mid"], surf["repose_angle"]
    assert abs(f["y_mid"][mid].mean() - y_c["value"]) <= 3 * (f["sigma_y_mid"][mid].mean() + y_c["sigma"])
    assert abs(f["angle"][mid].mean() - a_c["value"]) <= 3 * (f["sigma_angle"][mid].mean() + a_c["sigma"])
    assert (out / "axial_features.png").exists()


def test_long_drum_fit_of_the_per_slab_features(long_out, tmp_path):
    """`jaxdrum fit` reads the per-slab y_mid as the axial profile (y_mid + R along z) and fits it."""
    path, out, _, _ = long_out
    calib = tmp_path / "calib.toml"
    calib.write_text(
        (out / "scene.toml").read_text()
        + f"""
[fit]
parameters = ["granular_viscosity"]

[[experiment]]
name = "long"
critical_speed_fraction = 0.5
axial_features = "{out / "axial_features.csv"}"
axial_feature = "y_mid"
"""
    )
    fit_dir = tmp_path / "fit"
    assert main(["fit", str(calib), "--out", str(fit_dir), "-q", "--no-figures"]) == 0
    fit = json.loads((fit_dir / "fit.json").read_text())
    (exp,) = fit["experiments"]
    assert exp["n_points"] == len(_rows(out / "axial_features.csv")["z"])
    bad = tmp_path / "bad.toml"
    bad.write_text(calib.read_text().replace('axial_feature = "y_mid"', 'axial_feature = "angle"'))
    assert main(["fit", str(bad), "--out", str(tmp_path / "f2"), "-q"]) == 2


# ------------------------------------------------------------------ interrupting
def _descendants(pid):
    from jaxdrum._dem.runner import _descendants as desc

    return desc(pid)


def _alive(pid):
    from jaxdrum._dem.runner import _alive as alive

    return alive(pid)


@pytest.mark.parametrize("ranks", [1, 2])
def test_sigterm_stops_lammps_and_leaves_nothing(tmp_path, ranks):
    _lammps_or_skip()
    scene = tmp_path / "s.toml"
    scene.write_text(
        TINY.replace("average_revolutions = 0.25", "average_revolutions = 50.0").replace(
            "ranks = 1", f"ranks = {ranks}"
        )
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    cmd = [sys.executable, "-m", "jaxdrum.cli", "dem", str(scene), "--out", str(tmp_path / "out"), "-q", "--no-extract"]
    p = subprocess.Popen(cmd, env=env, stderr=subprocess.PIPE, text=True)
    t0 = time.time()
    while time.time() - t0 < 120:  # until LAMMPS is stepping
        logs = list(tmp_path.glob(".out.tmp-*/log.lammps"))
        if logs and "Step" in logs[0].read_text(errors="replace"):
            break
        time.sleep(0.1)
    else:
        p.kill()
        pytest.fail("LAMMPS did not start")
    kids = _descendants(p.pid)
    assert (len(kids) >= 2) == (ranks > 1)  # mpirun, its proxy and ranks; none for the library run
    p.send_signal(signal.SIGTERM)
    rc = p.wait(60)
    assert rc != 0 and "interrupted" in p.stderr.read()
    assert not [k for k in kids if _alive(k)], kids  # no rank outlives jaxdrum dem
    assert sorted(x.name for x in tmp_path.iterdir()) == ["s.toml"]  # no output, no staging directory


# ------------------------------------------------------------------ a campaign on the cluster
CAMPAIGN = (
    TINY
    + """
[sweep]
"operation.fill" = [0.25, 0.3]
"""
)


def _dump_bytes(path):
    with gzip.open(path, "rb") as fh:
        return fh.read()


def test_campaign_on_two_workers_is_bit_identical_to_one_after_the_other(tmp_path):
    _lammps_or_skip()
    scene = tmp_path / "campaign.toml"
    scene.write_text(CAMPAIGN)
    seq, par = tmp_path / "seq", tmp_path / "par"
    assert main(["dem", str(scene), "--out", str(seq), "-q", "--no-extract"]) == 0
    # on two workers, one of them killed (SIGKILL) while it runs its case: Dask runs it again
    from jaxdrum import Cluster
    from jaxdrum._dem.campaign import run_campaign
    from jaxdrum._scene.scene import read_toml

    with Cluster(workers=2) as cluster:
        client = cluster.client
        pids = client.run(os.getpid)
        out, err = {}, []

        def run():
            try:
                out["s"] = run_campaign(
                    read_toml(scene), par, source=str(scene), extract=False, progress=False, cluster=cluster
                )
            except BaseException as e:  # noqa: BLE001  (re-raised in the test thread)
                err.append(e)

        thread = threading.Thread(target=run)
        thread.start()
        victim, deadline = None, time.monotonic() + 120
        while victim is None and time.monotonic() < deadline:
            for w, keys in client.processing().items():
                if any(k.startswith("jaxdrum-dem-case") for k in keys) and list(par.glob(".case*.tmp-*/log.lammps")):
                    victim = w
                    break
            time.sleep(0.01)
        assert victim is not None, "no worker got a case"
        os.kill(pids[victim], signal.SIGKILL)
        thread.join(300)
        assert not err, err
        assert pids[victim] not in client.run(os.getpid).values()
    assert sorted(p.name for p in par.iterdir()) == ["campaign.json", "case000", "case001"]  # no staging left
    for case, fill in (("case000", 0.25), ("case001", 0.3)):
        a, b = _dump_bytes(seq / case / "dump.drum.gz"), _dump_bytes(par / case / "dump.drum.gz")
        assert a == b and len(a) > 1000, case
        sc = load_scene(seq / case / "scene.toml")  # the case's own scene, measured fill in it
        assert sc.extra["dem"]["ranks"] == 1 and not sc.sweep
        prov = json.loads((par / case / "provenance.json").read_text())
        assert prov["operation"]["fill_target"] == fill
        # the particle count is the case's own: N = fill pi R^2 L phi / (pi d^3 / 6)
        assert prov["particles"] == round(fill * math.pi * 0.025**2 * 0.015 * 0.6 / (math.pi * 0.003**3 / 6))
    summary = json.loads((par / "campaign.json").read_text())
    assert [c["status"] for c in summary["cases"]] == ["run", "run"]
    # --resume: a finished case is skipped, a missing one is run again
    import shutil

    shutil.rmtree(par / "case001")
    assert main(["dem", str(scene), "--out", str(par), "-q", "--no-extract", "--resume"]) == 0
    summary = json.loads((par / "campaign.json").read_text())
    assert summary["cases"][0]["status"].startswith("skipped") and summary["cases"][1]["status"] == "run"
    assert _dump_bytes(par / "case001" / "dump.drum.gz") == _dump_bytes(seq / "case001" / "dump.drum.gz")


def test_campaign_bad_sweep_key_one_line(tmp_path, capsys):
    scene = tmp_path / "c.toml"
    scene.write_text(TINY + '\n[sweep]\n"dem.frictoin" = [0.2, 0.6]\n')
    assert main(["dem", str(scene), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "dem.frictoin" in err and "dem.friction" in err
    assert not (tmp_path / "o").exists()
