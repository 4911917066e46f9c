"""Free surfaces from particle data (``jaxdrum surface``) against known answers.

The known answer is a solved Zik surface (``jaxdrum.solve_surface`` + ``surface_curve_at``, one
compiled solve for the module): particle clouds, a tracer trajectory and a photo are generated
from it independently of the extraction (rejection sampling under the curve, ``skimage.draw``),
and the extraction must recover the curve, y_mid and y_end to a fifth of a particle diameter
(photo: two pixels). Bad input goes through the CLI: exit status 2, one line, nothing written.
"""

from __future__ import annotations

import gzip
import json

import jax
import numpy as np
import pytest
from scipy.spatial import cKDTree

import jaxdrum
from jaxdrum._outputs.results import MARKER  # the output directory's marker file
from jaxdrum.cli import main

pytest.importorskip("skimage")

R, L, D = 0.05, 0.04, 0.002  # drum radius and length, particle diameter (m)
LAM, MU, FILL = 0.3, 0.5, 0.35
TOL = D / 5


@pytest.fixture(scope="module")
def known():
    """The solved Zik surface in metres: features and a dense curve (toe -> shoulder)."""

    def solve(lam, mu, fill):
        s = jaxdrum.solve_surface(lam, mu, fill)
        return s, jaxdrum.surface_curve_at(s.inflection_distance, lam, mu, n_points=801)

    s, pts = jax.jit(solve)(np.float64(LAM), np.float64(MU), np.float64(FILL))
    assert int(s.status) == 0 and int(s.fallback) == 0
    curve = np.asarray(pts) * R
    t = np.linspace(0, 1, len(curve))
    tt = np.linspace(0, 1, 40001)
    dense = np.c_[np.interp(tt, t, curve[:, 0]), np.interp(tt, t, curve[:, 1])]
    # the bed: inside the shell, below the curve where it runs (it rises monotonically in x from a
    # toe in the lower-left quadrant), the whole column right of the shoulder (x > x_end)
    assert np.all(np.diff(curve[:, 0]) > 0) and curve[0, 0] < 0 and curve[0, 1] < 0 and curve[-1, 0] > 0
    bed = (curve[:, 0], curve[:, 1])
    feats = {k: float(getattr(s, k)) * R for k in ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")}
    return dict(curve=curve, tree=cKDTree(dense), bed=bed, fill=float(s.fill), **feats)


def _in_bed(known, P):
    cx, cy = known["bed"]
    x, y = P[:, 0], P[:, 1]
    below = np.where(x > cx[-1], True, (x >= cx[0]) & (y < np.interp(x, cx, cy)))
    return below & (np.hypot(P[:, 0], P[:, 1]) < R - D / 2) & (P[:, 2] > D / 2) & (P[:, 2] < L - D / 2)


def _packing(known, rng, n_frames=8):
    """Frames of a random packing at solids fraction 0.6 under the known curve: per axial layer, a
    square lattice with a random offset and rotation, every centre jittered by 0.1 d."""
    s = D * (np.pi / 6 / 0.6) ** (1 / 3)
    frames = []
    for _ in range(n_frames):
        layers = []
        for z in np.arange(rng.uniform(0, s), L, s):
            off, th = rng.uniform(0, s, 2), rng.uniform(0, np.pi)
            g = np.arange(-1.5 * R, 1.5 * R, s)
            X, Y = np.meshgrid(g + off[0], g + off[1])
            X, Y = X.ravel(), Y.ravel()
            layers.append(np.c_[np.cos(th) * X - np.sin(th) * Y, np.sin(th) * X + np.cos(th) * Y, np.full(X.size, z)])
        P = np.vstack(layers)
        P += rng.normal(0, 0.1 * D, P.shape)
        frames.append(P[_in_bed(known, P)])
    return frames


def _data(frames, kind="lammps"):
    pos = np.vstack(frames)
    frame = np.concatenate([np.full(len(f), i) for i, f in enumerate(frames)])
    return jaxdrum.ParticleData(
        kind, None, pos, frame, np.arange(len(frames), dtype=float), radius=np.full(len(pos), D / 2)
    )


def _write_dump(path, frames, columns="id x y z radius", opener=open):
    with opener(path, "wt") as fh:
        for f, P in enumerate(frames):
            fh.write(f"ITEM: TIMESTEP\n{1000 * f}\nITEM: NUMBER OF ATOMS\n{len(P)}\n")
            fh.write(f"ITEM: BOX BOUNDS ff ff ff\n{-R} {R}\n{-R} {R}\n0 {L}\nITEM: ATOMS {columns}\n")
            cols = columns.split()
            table = {
                "id": np.arange(1, len(P) + 1),
                "x": P[:, 0],
                "y": P[:, 1],
                "z": P[:, 2],
                "radius": np.full(len(P), D / 2),
            }
            np.savetxt(fh, np.column_stack([table[c] for c in cols]), fmt=["%d" if c == "id" else "%.7g" for c in cols])


@pytest.fixture(scope="module")
def scene():
    return jaxdrum.parse_scene({"drum": {"radius": R, "length": L}, "material": {"particle_diameter": D}})


@pytest.fixture(scope="module")
def scene_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("scene") / "drum.toml"
    p.write_text(f"[drum]\nradius = {R}\nlength = {L}\n[material]\nparticle_diameter = {D}\n[dem]\nrevolutions = 2\n")
    return p


@pytest.fixture(scope="module")
def frames(known):
    return _packing(known, np.random.default_rng(20261215))


def _read_csv(path):
    """Header and columns of a CSV with # comments (an independent reader of the outputs)."""
    lines = [ln for ln in path.read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    return lines[0].split(","), np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])


def _errors(known, surf):
    dist, _ = known["tree"].query(np.c_[surf.x, surf.y])
    return dist, {k: getattr(surf, k) - known[k] for k in ("x_mid", "y_mid", "x_end", "y_end", "x_start", "y_start")}


def test_cloud_recovers_known_surface(known, frames, scene):
    surf = jaxdrum.extract_free_surface(_data(frames), scene)
    dist, err = _errors(known, surf)
    print(
        f"profile: max {dist.max() / D:.3f} d, rms {np.sqrt(np.mean(dist**2)) / D:.3f} d; "
        + ", ".join(f"{k} {v / D:+.3f} d" for k, v in err.items())
        + f"; fill {surf.fill - known['fill']:+.5f}"
    )
    assert dist.max() < TOL
    for k in ("y_mid", "y_end", "x_end", "y_start", "x_start"):
        assert abs(err[k]) < TOL, k
    assert abs(surf.fill - known["fill"]) < 0.005  # area below the surface, from the recovered curve
    assert surf.n_frames == len(frames) == surf.n_used
    assert np.all(surf.sigma > 0) and np.all(surf.sigma < TOL)
    assert 0.55 < surf.bulk < 0.65  # the packing's solids fraction, 0.6 less the wall-excluded edge cells
    # the surface is the same at every z (the cloud is a prism): the axial profile is flat at y_mid + R
    assert surf.z.size >= 8 and np.all((surf.z > 0) & (surf.z < L))
    # thin slabs (2 d) through the steep middle are noisy: the heights must scatter within their
    # sigma about y_mid + R and agree with it on average
    e_ax = surf.y_axial - (known["y_mid"] + R)
    print(f"axial: errors {np.round(e_ax / D, 3)} d, sigma {np.round(surf.sigma_axial / D, 3)} d")
    assert np.all(np.abs(e_ax) < 4 * surf.sigma_axial) and abs(e_ax.mean()) < TOL
    assert np.median(surf.sigma_axial) < 2 * TOL
    # the repose angle is the mean slope of the known curve's middle third (by arc length)
    c = known["curve"]
    s = np.r_[0, np.cumsum(np.hypot(*np.diff(c, axis=0).T))]
    mid = c[(s >= s[-1] / 3) & (s <= 2 * s[-1] / 3)]
    u = np.linalg.svd(mid - mid.mean(axis=0))[2][0]
    assert abs(surf.repose_angle - np.degrees(np.arctan(u[1] / u[0]))) < 1.0


def _wall_layer(known, rng, n_frames):
    """A sparse layer carried up the rough shell above the bed, independent of the extraction: per
    frame, centres touching the shell (r = R - d/2, jittered 0.05 d inwards) at solids fraction 0.3
    of the first layer and a second, looser row out to 1.5 d from the shell (0.1), from the known
    shoulder's polar angle to 75 deg further round (counter-clockwise, the way the shell moves)."""
    th0 = np.arctan2(known["y_end"], known["x_end"])
    span = np.radians(75.0)
    vol = np.pi * D**3 / 6
    out = []
    for _ in range(n_frames):
        parts = []
        for phi, r_in, r_out in ((0.3, R - D / 2 - 0.05 * D, R - D / 2), (0.1, R - 1.5 * D, R - D / 2 - 0.05 * D)):
            n = int(phi * span * (R - D / 2) * D * (L - D) / vol)  # phi of a layer 1 d thick
            th = rng.uniform(th0, th0 + span, n)
            r = np.sqrt(rng.uniform(r_in**2, r_out**2, n))
            parts.append(np.c_[r * np.cos(th), r * np.sin(th), rng.uniform(D / 2, L - D / 2, n)])
        out.append(np.vstack(parts))
    return out


def test_wall_layer_above_shoulder(known, frames, scene):
    """A sparse layer of particles hugging the shell above the shoulder (DEM with a rough shell)
    leaves the shoulder where the bed's surface meets the shell (to a fifth of a diameter), and the
    shell correction keeps the solids fraction physical (below the bulk packing plus noise, not > 1)."""
    layer = _wall_layer(known, np.random.default_rng(11), len(frames))
    surf = jaxdrum.extract_free_surface(_data([np.vstack([P, W]) for P, W in zip(frames, layer)]), scene)
    dist, err = _errors(known, surf)
    print(
        f"wall layer ({len(layer[0])} particles a frame): profile max {dist.max() / D:.3f} d; "
        + ", ".join(f"{k} {v / D:+.3f} d" for k, v in err.items())
        + f"; field max {surf.field.max():.3f}"
    )
    for k in ("x_end", "y_end", "y_mid", "x_start", "y_start"):
        assert abs(err[k]) < TOL, k
    assert dist.max() < TOL
    assert surf.field.max() < 0.8 and 0.55 < surf.bulk < 0.65  # the packing is 0.6, the layer sparser


def test_mirror(known, frames, scene, tmp_path):
    """A drum turning clockwise (bed rising left) gives the same surface once mirrored, says so,
    and is refused without --clockwise."""
    mirrored = [P * np.array([-1.0, 1.0, 1.0]) for P in frames]
    ref = jaxdrum.extract_free_surface(_data(frames), scene)
    surf = jaxdrum.extract_free_surface(_data(mirrored), scene, clockwise=True)
    assert surf.mirrored and not ref.mirrored
    np.testing.assert_allclose(np.c_[surf.x, surf.y], np.c_[ref.x, ref.y], atol=1e-12)
    assert abs(surf.y_end - ref.y_end) < 1e-12 and surf.x_end > 0 > surf.x_start
    files = jaxdrum.write_free_surface(surf, tmp_path / "out", figures=False)
    assert json.loads((tmp_path / "out" / "surface.json").read_text())["mirrored"] is True
    assert "# mirrored: yes" in (tmp_path / "out" / "azimuthal_profile.csv").read_text()
    # (a drum 20 d long: the per-slab cross-section features too)
    assert {f.name for f in files} == {
        "azimuthal_profile.csv",
        "axial_profile.csv",
        "surface.json",
        "axial_features.csv",
    }
    with pytest.raises(jaxdrum.InputError, match="rises to the left.*--clockwise"):
        jaxdrum.extract_free_surface(_data(mirrored), scene)


def test_cli_lammps_gz_and_csv(known, frames, scene_file, tmp_path, capsys):
    """The CLI end to end on a gzipped LAMMPS dump and on CSV snapshots; fit's reader takes the
    axial profile as it is."""
    from fitting._problem.profiles import read_profile

    dump = tmp_path / "dump.drum.gz"
    _write_dump(dump, frames[:4], opener=gzip.open)
    out = tmp_path / "out"
    assert main(["surface", str(dump), "--drum", str(scene_file), "--out", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir() if p.name != MARKER)
    assert names == [
        "axial.png",
        "axial_features.csv",
        "axial_features.png",
        "axial_profile.csv",
        "azimuthal.png",
        "azimuthal_profile.csv",
        "surface.json",
    ]
    prof = read_profile(out / "axial_profile.csv")
    assert prof.sigma is not None and np.all((prof.z >= 0) & (prof.z <= L))
    e_ax = prof.y - (known["y_mid"] + R)
    assert np.all(np.abs(e_ax) < 4 * prof.sigma) and abs(e_ax.mean()) < TOL
    head, az = _read_csv(out / "azimuthal_profile.csv")
    assert head == ["x", "y", "sigma", "sigma_stat", "sigma_level", "sigma_grid", "continued"]
    assert az[0, -1] == 1 and az[-1, -1] == 1 and az[len(az) // 2, -1] == 0  # the ends on the shell are continued
    assert known["tree"].query(az[:, :2])[0].max() < TOL
    js = json.loads((out / "surface.json").read_text())
    assert js["n_frames"] == 4 and js["mirrored"] is False and js["units"]["length"] == "m"
    assert abs(js["inflection"]["y_mid"]["value"] - known["y_mid"]) < TOL and js["inflection"]["y_mid"]["sigma"] > 0
    # the same particles as CSV snapshots (t,id,x,y,z, no radius: the scene's diameter)
    csv = tmp_path / "snap.csv"
    rows = np.vstack([np.c_[np.full(len(P), 0.1 * f), np.arange(len(P)), P] for f, P in enumerate(frames[:4])])
    np.savetxt(csv, rows, delimiter=",", header="t,id,x,y,z", comments="# DEM snapshots\n", fmt="%.7g")
    out2 = tmp_path / "out2"
    assert main(["surface", str(csv), "--drum", str(scene_file), "--out", str(out2), "--no-figures", "-q"]) == 0
    js2 = json.loads((out2 / "surface.json").read_text())
    assert abs(js2["shoulder"]["y_end"]["value"] - js["shoulder"]["y_end"]["value"]) < 1e-6


def test_tracer_occupancy(known, scene, tmp_path):
    """One tracer visiting the bed uniformly in time: occupancy replaces the particle count."""
    rng = np.random.default_rng(7)
    P = np.c_[rng.uniform(-R, R, (1_400_000, 2)), rng.uniform(0, L, 1_400_000)]
    P = P[_in_bed(known, P)][:300_000]  # 5 minutes of PEPT at 1 kHz
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, len(P)))  # irregular sampling: residence times differ
    path = tmp_path / "pept.csv"
    np.savetxt(path, np.c_[t, P], delimiter=",", header="t,x,y,z", comments="# PEPT, one tracer\n", fmt="%.8g")
    data = jaxdrum.read_particle_data(path, n_blocks=6)
    assert data.kind == "tracer" and data.n_frames == 6
    assert abs(data.weight.sum() / (t[-1] - t[0]) - 1) < 1e-6  # residence times add up to the run
    surf = jaxdrum.extract_free_surface(data, scene)
    dist, err = _errors(known, surf)
    print(
        f"tracer: profile max {dist.max() / D:.3f} d, y_mid {err['y_mid'] / D:+.3f} d, y_end {err['y_end'] / D:+.3f} d, "
        f"kernel {surf.settings['kernel_radius_m'] / D:.2f} d"
    )
    assert surf.unit == "time blocks" and surf.n_frames == 6
    # counting noise of single locations (a kernel holds ~300): the inflection point to d/5, the
    # whole profile and the shoulder (continued to the shell) to d/3, and within 4 sigma
    assert abs(err["y_mid"]) < TOL and dist.max() < D / 3 and abs(err["y_end"]) < D / 3
    assert abs(err["y_end"]) < 4 * surf.sigmas["y_end"] and np.all(dist < 4 * surf.sigma)


def test_photo_two_pixels(known, scene_file, tmp_path):
    """A rendered photo of the known bed (skimage.draw, blurred, noisy, saved as PNG) through the CLI."""
    from skimage import draw, filters, io

    H, W, cx, cy, rpx = 520, 600, 297.3, 254.6, 230.0
    s = R / rpx
    rng = np.random.default_rng(3)
    img = np.full((H, W), 0.9)  # the end-wall frame around the drum
    rr, cc = draw.disk((cy, cx), rpx, shape=img.shape)
    img[rr, cc] = 0.15  # air seen through the wall
    c = known["curve"]
    te, ts = np.arctan2(c[-1, 1], c[-1, 0]), np.arctan2(c[0, 1], c[0, 0])
    while ts > te:
        ts -= 2 * np.pi
    arc = np.linspace(te, ts, 800)
    poly = np.vstack([c, np.c_[R * np.cos(arc), R * np.sin(arc)]])
    rr, cc = draw.polygon(cy - poly[:, 1] / s, cx + poly[:, 0] / s, shape=img.shape)
    img[rr, cc] = 0.7  # the bed
    img = np.clip(filters.gaussian(img, 1.0) + rng.normal(0, 0.03, img.shape), 0, 1)
    png = tmp_path / "drum.png"
    io.imsave(png, (img * 255).astype(np.uint8), check_contrast=False)
    out = tmp_path / "out"
    assert (
        main(
            [
                "surface",
                str(png),
                "--drum",
                str(scene_file),
                "--out",
                str(out),
                "--centre",
                str(cx),
                str(cy),
                "--radius-px",
                str(rpx),
                "-q",
            ]
        )
        == 0
    )
    dist = known["tree"].query(_read_csv(out / "azimuthal_profile.csv")[1][:, :2])[0] / s
    js = json.loads((out / "surface.json").read_text())
    e_mid = abs(js["inflection"]["y_mid"]["value"] - known["y_mid"]) / s
    e_end = abs(js["shoulder"]["y_end"]["value"] - known["y_end"]) / s
    print(
        f"photo: profile max {dist.max():.2f} px, rms {np.sqrt(np.mean(dist**2)):.2f} px, y_mid {e_mid:.2f} px, y_end {e_end:.2f} px"
    )
    assert dist.max() < 2.0 and e_mid < 2.0 and e_end < 2.0
    assert not (out / "axial_profile.csv").exists()  # a photo through the end wall shows no axial profile
    assert sorted(p.name for p in out.iterdir() if p.name != MARKER) == [
        "azimuthal.png",
        "azimuthal_profile.csv",
        "surface.json",
    ]


# --------------------------------------------------------------------------- bad input
def _bad_cases(tmp_path, frames):
    P = frames[0][:300]
    cases = {}
    (tmp_path / "empty.dump").write_text("")
    cases["empty dump"] = (tmp_path / "empty.dump", [], "empty file")
    full = tmp_path / "full.dump"
    _write_dump(full, [P, P])
    lines = full.read_text().splitlines(keepends=True)
    (tmp_path / "trunc.dump").write_text("".join(lines[:-50]))
    cases["truncated dump"] = (
        tmp_path / "trunc.dump",
        [],
        r"frame 1 \(line \d+\): truncated: NUMBER OF ATOMS says 300, found 250",
    )
    raw = gzip.compress(full.read_bytes())
    (tmp_path / "trunc.dump.gz").write_bytes(raw[: len(raw) // 2])
    cases["truncated gz"] = (tmp_path / "trunc.dump.gz", [], "truncated or corrupt gzip")
    _write_dump(tmp_path / "noz.dump", [P], columns="id x y radius")
    cases["dump missing column"] = (tmp_path / "noz.dump", [], r"frame 0 \(line 9\): ITEM: ATOMS lacks column z")
    np.savetxt(
        tmp_path / "noz.csv",
        np.c_[np.zeros(len(P)), np.arange(len(P)), P[:, :2]],
        delimiter=",",
        header="t,id,x,y",
        comments="",
    )
    cases["csv missing column"] = (tmp_path / "noz.csv", [], "line 1: missing column z")
    _write_dump(tmp_path / "mm.dump", [P * 1000.0])
    cases["no particles in the drum"] = (tmp_path / "mm.dump", [], "no particles inside the drum")
    np.savetxt(tmp_path / "short.csv", np.c_[np.arange(50.0), P[:50]], delimiter=",", header="t,x,y,z", comments="")
    cases["tracer too short"] = (tmp_path / "short.csv", [], "50 tracer locations, too few")
    from skimage import io

    io.imsave(tmp_path / "small.png", np.full((100, 120), 128, np.uint8), check_contrast=False)
    cases["circle outside image"] = (
        tmp_path / "small.png",
        ["--centre", "60", "50", "--radius-px", "55"],
        "drum circle .* lies outside",
    )
    return cases


def test_bad_input_cli(frames, scene_file, tmp_path, capsys):
    for name, (path, extra, pattern) in _bad_cases(tmp_path, frames).items():
        out = tmp_path / f"out-{name.replace(' ', '-')}"
        rc = main(["surface", str(path), "--drum", str(scene_file), "--out", str(out), *extra])
        err = capsys.readouterr().err.strip().splitlines()
        assert rc == 2, name
        assert len(err) == 1, (name, err)
        assert path.name in err[0] and __import__("re").search(pattern, err[0]), (name, err[0])
        assert not out.exists(), name
        assert not list(tmp_path.glob(f".{out.name}.tmp-*")), name
