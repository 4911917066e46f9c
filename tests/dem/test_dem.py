"""`jaxdrum dem`: the [dem] table, the LAMMPS input writer, and a short LAMMPS drum run.

The cheap tests need no LAMMPS; the run test (a few hundred particles, seconds to a minute) is
skipped, with the reason, only where the `lammps` package of the [dem] extra cannot be loaded.
"""

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from jaxdrum import load_scene, parse_scene
from jaxdrum._dem.script import lammps_input
from jaxdrum._dem.setup import DEM_KEYS, dem_setup, parse_dem_table, rayleigh_time
from jaxdrum.cli import main

SMALL = """
[drum]
radius = 0.025
length = 0.015
[material]
particle_diameter = 0.003
particle_density = 2500.0
solids_fraction = 0.6
[operation]
fill = 0.35
critical_speed_fraction = 0.5
[dem]
youngs_modulus = 5.0e5
wall_friction = 0.6
end_wall_friction = 0.3
settle_revolutions = 1.0
average_revolutions = 1.5
frames_per_revolution = 8
ranks = 1
"""
# ranks = 1 (the library in-process; the default is now the cores): the checks below were set on
# this trajectory. A 2-rank run of the same drum (another trajectory) found its first pre-run's
# toe end cut at x = -0.5 cm and continued up the shell to y = +1.1 cm (fill 0.54 against 0.41 for
# a bed of the same mean height): the extraction's toe continuation in a drum of R / d = 8 is fragile


def _scene(tmp_path, text=SMALL, name="small.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


# ------------------------------------------------------------------ validation (no LAMMPS)
@pytest.mark.parametrize(
    "line, words",
    [
        ("frictoin = 0.3", ["dem.frictoin", "unknown key", "did you mean 'friction'"]),
        ("restitution = 1.5", ["dem.restitution = 1.5", "(0, 1]"]),
        ("youngs_modulus = -1.0", ["dem.youngs_modulus", "Pa"]),
        ("frames_per_revolution = 2.5", ["dem.frames_per_revolution = 2.5", "integer"]),
        ('seed = "x"', ["dem.seed", "integer"]),
        ("poisson_ratio = 0.5", ["dem.poisson_ratio = 0.5", "[0, 0.5)"]),
    ],
)
def test_bad_dem_key_one_line_exit_2_nothing_written(tmp_path, capsys, line, words):
    key = line.split("=")[0].strip()
    text = "\n".join(ln for ln in SMALL.splitlines() if ln.split("=")[0].strip() != key)
    path = _scene(tmp_path, text.replace("[dem]\n", f"[dem]\n{line}\n"))
    out = tmp_path / "out"
    assert main(["dem", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(path) in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists() and [p.name for p in tmp_path.iterdir()] == [path.name]


def test_sweep_is_a_campaign_and_its_keys_are_checked(tmp_path, capsys):
    """A [sweep] makes a campaign (tests/test_dem_long.py runs one); a key no DEM scene has is refused."""
    path = _scene(tmp_path, SMALL + '\n[sweep]\n"operation.fil" = [0.3, 0.4]\n')
    assert main(["dem", str(path), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert 'sweep."operation.fil"' in err and "operation.fill" in err


def test_run_accepts_dem_table(tmp_path):
    """`jaxdrum run` reads the same file: the [dem] table is not an unknown table (kept raw)."""
    scene = load_scene(_scene(tmp_path))
    assert scene.extra["dem"]["youngs_modulus"] == 5.0e5
    with pytest.raises(Exception, match="unknown table"):
        parse_scene({"dme": {}})


def test_defaults_and_ranges_consistent():
    table = parse_dem_table({})
    for key, spec in DEM_KEYS.items():
        if spec.default is not None:
            assert spec.range.contains(spec.default), key
        assert table[key] == spec.default


def test_rayleigh_time_hand_value():
    # E = 1e7 Pa, nu = 0.25: G = 4e6 Pa; r = 1 mm, rho = 2500: pi * 1e-3 * 0.025 / (0.1631*0.25 + 0.8766)
    expected = math.pi * 1e-3 * math.sqrt(2500 / 4e6) / (0.040775 + 0.8766)
    assert rayleigh_time(2e-3, 2500.0, 1e7, 0.25) == pytest.approx(expected, rel=1e-14)


def test_setup_counts_at_the_scene_solids_fraction_and_whole_revolutions(tmp_path):
    s = dem_setup(load_scene(_scene(tmp_path)))
    # N = fill * pi R^2 L * phi / (pi d^3 / 6)
    n = 0.35 * math.pi * 0.025**2 * 0.015 * 0.6 / (math.pi * 0.003**3 / 6)
    assert s.n_particles == round(n)
    omega = 0.5 * math.sqrt(9.81 / 0.025)
    assert s.omega == pytest.approx(omega, rel=1e-12)
    # a revolution is a whole number of frames of whole steps, at or below the requested step
    assert s.frames_per_revolution * s.steps_per_frame * s.time_step == pytest.approx(2 * math.pi / omega, rel=1e-12)
    t_r = rayleigh_time(0.003, 2500.0, 5e5, 0.3)
    assert 0.15 * t_r / (1 + 1 / s.steps_per_frame) < s.time_step <= 0.15 * t_r
    assert s.settle_steps == 8 * s.steps_per_frame and s.average_steps == 12 * s.steps_per_frame


def test_input_script_walls_rotation_and_friction(tmp_path):
    s = dem_setup(load_scene(_scene(tmp_path)))
    text = lammps_input(s)
    lines = text.splitlines()
    wall = {ln.split()[1]: ln for ln in lines if ln.startswith("fix w")}
    assert set(wall) == {"wshell", "wend0", "wend1"}
    assert "mindlin NULL 1.0 0.6 " in wall["wshell"] and "region shell" in wall["wshell"]
    assert all("mindlin NULL 1.0 0.3 " in wall[k] for k in ("wend0", "wend1"))
    assert any(
        ln.startswith("pair_coeff * * hertz/material 500000.0 0.6 0.3 tangential mindlin NULL 1.0 0.4 ") for ln in lines
    )
    # all walls turn together about +z at omega (counter-clockwise from +z: the bed rises at x > 0)
    assert f"variable theta equal {s.omega!r}*time" in lines
    assert sum(ln.endswith("rotate v_theta 0 0 0 0 0 1") for ln in lines if ln.startswith("region")) == 3
    assert "gravity 9.81 vector 0 -1 0" in text
    assert f"run {s.settle_steps}" in lines and f"run {s.average_steps}" in lines
    assert "custom" in text and "id x y z radius vx vy vz" in text


# ------------------------------------------------------------------ a short LAMMPS run
def _lammps_or_skip():
    from jaxdrum._dem.lammps import lammps_available

    ok, why = lammps_available()
    if not ok:
        pytest.skip(f'the lammps package of the [dem] extra is not importable ({why}); pip install -e ".[dem]"')


def _frames(path):
    frames = []
    with gzip.open(path, "rt") as fh:
        lines = fh.read().splitlines()
    i = 0
    while i < len(lines):
        assert lines[i] == "ITEM: TIMESTEP"
        n = int(lines[i + 3])
        assert lines[i + 8] == "ITEM: ATOMS id x y z radius vx vy vz"
        frames.append(np.array([[float(v) for v in ln.split()] for ln in lines[i + 9 : i + 9 + n]]))
        i += 9 + n
    return frames


@pytest.fixture(scope="module")
def dem_out(tmp_path_factory):
    _lammps_or_skip()
    d = tmp_path_factory.mktemp("dem")
    path = _scene(d)
    out = d / "out"
    assert main(["dem", str(path), "--out", str(out), "-q"]) == 0
    return path, out


def test_dem_run_outputs(dem_out):
    path, out = dem_out
    setup = dem_setup(load_scene(path))
    prov = json.loads((out / "provenance.json").read_text())
    assert "not a measurement" in prov["label"]
    n = prov["particles"]
    assert prov["particle_count"]["preruns"] and prov["particle_count"]["preruns"][0]["particles"] == setup.n_particles
    assert prov["lammps_version"].startswith("22 Jul 2025")
    # provenance against what LAMMPS itself wrote: its log (version, atoms, steps, time step) and in.drum
    log = (out / "log.lammps").read_text()
    assert f"LAMMPS ({prov['lammps_version']})" in log
    loops = [ln.split() for ln in log.splitlines() if ln.startswith("Loop time of")]
    assert sum(int(w[w.index("for") + 1]) for w in loops) == prov["steps"] == setup.total_steps
    assert all(int(w[w.index("with") + 1]) == n for w in loops)
    assert f"timestep {prov['time_step_s']!r}" in log
    assert f"create_atoms 1 random {n} " in (out / "in.drum").read_text()
    frames = _frames(out / "dump.drum.gz")
    assert len(frames) == setup.average_frames + 1 == prov["frames"]  # the window's first step and each frame after
    R, L, d = setup.radius, setup.length, setup.diameter
    for f in frames:
        assert f.shape == (prov["particles"], 8)
        assert np.array_equal(f[:, 0], np.arange(1, prov["particles"] + 1))
        r = np.hypot(f[:, 1], f[:, 2])
        # every sphere inside the drum, up to a small Hertz overlap (10 % of d: 5.8 % was seen in a collision)
        assert r.max() <= R - 0.4 * d and f[:, 3].min() >= 0.4 * d and f[:, 3].max() <= L - 0.4 * d
        assert np.allclose(f[:, 4], d / 2)
    # counter-clockwise seen from +z carries the bed up on the x > 0 side: the bed's centre of mass
    # lies right of the axis and its top surface is higher on the right (the jaxdrum convention)
    xyz = np.concatenate(frames)[:, 1:3]
    assert xyz[:, 0].mean() > 0.1 * R
    top = [xyz[(xyz[:, 0] > lo) & (xyz[:, 0] < lo + 3 * d), 1].max() for lo in (-0.6 * R, 0.3 * R)]
    assert top[1] > top[0] + 2 * d


def test_dem_extracts_surfaces_then_surface_and_fit_chain(dem_out, tmp_path):
    """The whole chain on the DEM output: jaxdrum dem wrote the extracted surfaces itself;
    jaxdrum surface on its dump gives the same surface; jaxdrum fit reads its axial profile as it is."""
    path, out = dem_out
    prov = json.loads((out / "provenance.json").read_text())
    assert "error" not in prov["extraction"], prov["extraction"]
    for name in ("azimuthal_profile.csv", "axial_profile.csv", "surface.json"):
        assert (out / name).exists()
        assert "DEM output" in (out / name).read_text()
    surf_dir = tmp_path / "surface"
    assert (
        main(
            [
                "surface",
                str(out / "dump.drum.gz"),
                "--drum",
                str(path),
                "--out",
                str(surf_dir),
                "-q",
                "--no-figures",
                "--origin",
                "DEM output (LAMMPS simulation), not a measurement",
            ]
        )
        == 0
    )
    a, b = (json.loads((d / "surface.json").read_text()) for d in (out, surf_dir))
    assert a["inflection"] == b["inflection"] and a["fill"] == b["fill"]
    # the dynamic angle against an independent estimate: an ordinary least-squares line through
    # the middle third (by index, the points are even in arc length) of the profile the CSV holds
    xy = np.array(
        [
            [float(v) for v in ln.split(",")[:2]]
            for ln in (out / "azimuthal_profile.csv").read_text().splitlines()
            if ln and not ln.startswith("#") and ln[0] in "-0123456789."
        ]
    )
    k = len(xy)
    mid = xy[k // 3 : 2 * k // 3 + 1]
    angle = math.degrees(math.atan(np.polyfit(mid[:, 0], mid[:, 1], 1)[0]))
    assert abs(prov["extraction"]["repose_angle_deg"] - angle) < 1.0, (prov["extraction"]["repose_angle_deg"], angle)
    calib = tmp_path / "calib.toml"
    calib.write_text(
        (out / "scene.toml").read_text()  # the scene with the DEM bed's measured solids fraction
        + f"""
[fit]
parameters = ["granular_viscosity", "friction"]

[[experiment]]
name = "dem"
critical_speed_fraction = 0.5
fill = {prov["extraction"]["fill"]!r}
profile = "{out / "axial_profile.csv"}"
azimuthal_profile = "{out / "azimuthal_profile.csv"}"
"""
    )
    fit_dir = tmp_path / "fit"
    assert main(["fit", str(calib), "--out", str(fit_dir), "-q", "--no-figures"]) == 0
    fit = json.loads((fit_dir / "fit.json").read_text())
    rows = [ln for ln in (out / "axial_profile.csv").read_text().splitlines() if ln and not ln.startswith("#")][1:]
    (exp,) = fit["experiments"]
    assert exp["n_points"] == len(rows) >= 2  # the profiles were read as the extraction wrote them
    az_lines = (out / "azimuthal_profile.csv").read_text().splitlines()
    az_rows = [ln for ln in az_lines if ln and not ln.startswith("#")][1:]
    measured = [r for r in az_rows if r.rsplit(",", 1)[1] == "0"]  # the fit leaves the continued points out
    assert exp["n_azimuthal_points"] == len(measured) >= 5
    assert math.isfinite(exp["rms_residual_by_profile"]["azimuthal"]["particle_diameters"])
    # the fitted Zik surface describes this DEM cross-section to within a grain (RMS of the distances)
    assert exp["rms_residual_by_profile"]["azimuthal"]["particle_diameters"] < 1.0, exp["rms_residual_by_profile"]


def _phi_central(frames, L, d):
    """The test's own count: mean number of centres in |z - L/2| <= L/4 per frame, times the sphere volume."""
    return np.mean([np.sum(np.abs(f[:, 3] - L / 2) <= L / 4) for f in frames]) * math.pi * d**3 / 6


def test_dem_fill_meets_the_target_and_records_the_bed_solids_fraction(dem_out):
    """Item 5: the count is placed so that the settled bed fills the target within 0.01; the bed's
    solids fraction is recorded and is the one scene.toml gives for rho_b."""
    path, out = dem_out
    prov = json.loads((out / "provenance.json").read_text())
    setup = dem_setup(load_scene(path))
    R, L, d = setup.radius, setup.length, setup.diameter
    phi = prov["bed_solids_fraction"]["value"]
    frames = _frames(out / "dump.drum.gz")
    # fill from the dumped positions: the spheres' volume at the recorded packing over the drum's section
    fill = _phi_central(frames, L, d) / (phi * math.pi * R**2 * L / 2)
    assert abs(fill - 0.35) <= 0.01, fill
    # and the extraction's own contour (a different measurement of the same bed) meets it too
    assert abs(prov["extraction"]["fill"] - 0.35) <= 0.01, prov["extraction"]["fill"]
    assert prov["fill"]["measured"] == prov["extraction"]["fill"]
    # the old count (material.solids_fraction = 0.6) overfilled this drum: the first pre-run says by how much
    first = prov["particle_count"]["preruns"][0]
    assert first["particles"] == setup.n_particles and first["fill"] > 0.36, first
    assert 0.45 < phi < 0.65 and prov["particles"] < setup.n_particles
    scene = load_scene(out / "scene.toml")
    assert scene.values["material.solids_fraction"] == round(phi, 4)
    assert scene.values["drum.radius"] == R and scene.extra["dem"] == load_scene(path).extra["dem"]


def test_dem_shell_drives_the_bed(dem_out):
    """Item 10: the slip of the particles on the shell, from the dumped velocities, recomputed here
    (centres within 1 d of the shell in the arc provenance names) against the provenance's figure;
    the shell drives the contact layer (it moves with the shell, faster than the grains 2 d further
    in). In this small drum (R / d = 8, smooth shell, no rolling resistance) the contact layer
    moves at about 0.6 of omega r: the grains roll on the shell, so it is not a no-slip wall."""
    path, out = dem_out
    prov = json.loads((out / "provenance.json").read_text())
    slip = prov["shell_slip"]
    setup = dem_setup(load_scene(path))
    R, d, om = setup.radius, setup.diameter, setup.omega
    F = np.concatenate(_frames(out / "dump.drum.gz"))
    x, y, vx, vy = F[:, 1], F[:, 2], F[:, 5], F[:, 6]
    r, th = np.hypot(x, y), np.degrees(np.arctan2(y, x))
    a, b = slip["arc_deg"]
    in_arc = np.mod(th - a, 360.0) <= b - a
    vt = (x * vy - y * vx) / r
    shell = in_arc & (r >= R - d)
    ratio = vt[shell].mean() / (om * r[shell].mean())
    assert slip["n"] == shell.sum() and abs(slip["slip_ratio"] - ratio) < 1e-9, (slip, ratio)
    inner = in_arc & (r < R - 2 * d) & (r >= R - 3 * d)
    print(
        f"slip ratio {ratio:.3f} +- {slip['slip_ratio_sem']:.3f}; 2-3 d in: {vt[inner].mean() / (om * r[inner].mean()):.3f}"
    )
    assert 0.4 < ratio < 1.05, ratio
    assert vt[shell].mean() / r[shell].mean() > vt[inner].mean() / r[inner].mean()


def _readme_dem_rows():
    text = (Path(__file__).resolve().parents[2] / "docs" / "dem.md").read_text()
    table = text.split("| case | fill (target / measured) |", 1)[1].split("\n\n", 1)[0]
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in table.splitlines()[2:] if ln.startswith("|")]


def test_readme_dem_table_is_the_committed_data():
    """Every row of the DEM dataset table (docs/dem.md, once the README's) against fitting/data/dem/<case>/ (provenance.json,
    surface.json, the dump's size), to the printed digits."""
    dem = Path(__file__).resolve().parents[2] / "fitting" / "data" / "dem"
    rows = _readme_dem_rows()
    import tomllib

    cases = [p.stem for p in dem.glob("*.toml") if "sweep" not in tomllib.loads(p.read_text())]  # not campaigns
    assert sorted(r[0].strip("`") for r in rows) == sorted(cases)
    for case, fills, speed, n, dt, revs, frames, wall, rate, mb, ys, angle in rows:
        d = dem / case.strip("`")
        prov = json.loads((d / "provenance.json").read_text())
        surf = json.loads((d / "surface.json").read_text())
        target, measured = (float(v) for v in fills.split("/"))
        assert target == prov["operation"]["fill_target"] and measured == round(surf["fill"]["value"], 3), case
        assert float(speed) == round(prov["operation"]["critical_speed_fraction"], 2), case
        assert int(n) == prov["particles"] and float(dt) == float(f"{prov['time_step_s']:.3g}"), case
        settle, avg = (float(v) for v in revs.split("+"))
        assert (settle, avg) == (prov["revolutions"]["settle"], prov["revolutions"]["average"]), case
        assert int(frames) == prov["frames"], case
        assert float(wall) == round(prov["wall_time_s"] / 60, 1), case
        assert float(rate) == float(f"{prov['particle_steps_per_s']:.3g}"), case
        assert float(mb) == round((d / "dump.drum.gz").stat().st_size / 1e6, 2), case
        y_mid, y_end = (float(v) for v in ys.split(","))
        assert (y_mid, y_end) == (
            round(surf["inflection"]["y_mid"]["value"] * 100, 2),
            round(surf["shoulder"]["y_end"]["value"] * 100, 2),
        ), case
        assert float(angle) == round(surf["repose_angle"]["value"], 1), case


def test_mpirun_child_finds_the_wheel_mpi_library():
    """For ranks > 1 the `lmp` child gets the mpich wheel's library folder on its LD_LIBRARY_PATH."""
    from jaxdrum._dem.lammps import mpi_library_dir, mpirun_command

    d = mpi_library_dir()
    if d is None:
        pytest.skip("the mpich wheel of the [dem] extra is not installed")
    cmd, env = mpirun_command(2)
    assert cmd[1:3] == ["-np", "2"] and cmd[0].endswith("mpirun") and cmd[3].endswith("lmp")
    assert (d / "libmpi.so.12").exists() and str(d) in env["LD_LIBRARY_PATH"].split(":")
