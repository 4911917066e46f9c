"""Regenerate the DEM dataset (DEM output from LAMMPS, not measurements).

Runs ``jaxdrum dem CASE.toml --out CASE`` (in this folder) for each committed scene here (all of
them, or the names given), one after another; each case writes in.drum (the LAMMPS input used),
log.lammps, provenance.json, dump.drum.gz (the averaged window's frames) and the surfaces extracted
from it (azimuthal_profile.csv, axial_profile.csv, surface.json, figures). Needs the [dem] extra:
``pip install -e ".[dem]"``.

    python fitting/data/dem/make_dem.py                  # every case (about an hour on 2 busy cores)
    python fitting/data/dem/make_dem.py fill35_crit60    # one case
    python fitting/data/dem/make_dem.py --surfaces       # only re-extract the surfaces from the dumps
    python fitting/data/dem/make_dem.py --campaign long.toml --workers 2   # a campaign scene ([sweep])

A campaign scene (a ``[sweep]`` over DEM scenes, ``jaxdrum dem``'s campaigns) runs into the folder
named after it, one case per directory, resumed (finished cases are skipped), on a local Dask
cluster with ``--workers N``. long.toml (the long drums of notebooks/axial_validation.ipynb) is one:
its dumps are not committed (.gitignore), the rest of each case is; a case not yet in long/ is one
this command has still to run (``nice -n 19`` on a shared machine), and
``python long_analysis.py --write`` then refits the closure of ``jaxdrum predict``.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def surfaces(name: str) -> None:
    """Extract the surfaces of an existing case (as ``jaxdrum dem`` does) and note them in provenance.json."""
    from jaxdrum import load_scene
    from jaxdrum._internal import extract_surfaces

    case = HERE / name
    prov_path = case / "provenance.json"
    prov = json.loads(prov_path.read_text())
    prov["scene"] = f"{name}.toml"
    prov["extraction"] = extract_surfaces(case / "dump.drum.gz", load_scene(HERE / f"{name}.toml"), case)
    prov_path.write_text(json.dumps(prov, indent=2))
    ex = prov["extraction"]
    print(
        f"make_dem: {name}: y_mid = {ex['y_mid_m']:.5f} m, y_end = {ex['y_end_m']:.5f} m, "
        f"angle = {ex['repose_angle_deg']:.2f} deg, fill = {ex['fill']:.4f}",
        flush=True,
    )


def campaign(scene: str, workers: str | None) -> int:
    """``jaxdrum dem SCENE --out STEM --resume [--workers N]`` in this folder."""
    name = Path(scene).name
    if not (HERE / name).exists():
        print(f"make_dem: no campaign scene {HERE / name}", file=sys.stderr)
        return 2
    cmd = [sys.executable, "-m", "jaxdrum.cli", "dem", name, "--out", Path(name).stem, "--resume"]
    if workers is not None:
        cmd += ["--workers", workers]
    print(f"make_dem: campaign {name}", flush=True)
    return subprocess.call(cmd, cwd=HERE)


def main(args: list[str]) -> int:
    if "--campaign" in args:
        i = args.index("--campaign")
        workers = args[args.index("--workers") + 1] if "--workers" in args else None
        return campaign(args[i + 1], workers)
    only_surfaces = "--surfaces" in args
    names = [a for a in args if a != "--surfaces"]
    import tomllib

    cases = names or sorted(p.stem for p in HERE.glob("*.toml") if "sweep" not in tomllib.loads(p.read_text()))
    for name in cases:
        if not (HERE / f"{name}.toml").exists():
            print(f"make_dem: no scene {HERE / name}.toml", file=sys.stderr)
            return 2
        if only_surfaces:
            surfaces(name)
            continue
        print(f"make_dem: {name}", flush=True)
        rc = subprocess.call([sys.executable, "-m", "jaxdrum.cli", "dem", f"{name}.toml", "--out", name], cwd=HERE)
        if rc != 0:
            print(f"make_dem: {name} failed (exit status {rc})", file=sys.stderr)
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
