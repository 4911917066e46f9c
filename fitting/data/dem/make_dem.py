"""Regenerate the DEM dataset (DEM output from LAMMPS, not measurements).

Runs ``jaxdrum dem CASE.toml --out CASE/`` for each committed scene in this folder (all of them, or
the names given), one after another; each case writes in.drum, log.lammps, provenance.json and
dump.drum.gz (and the extracted surfaces where the extraction is installed). Needs the [dem]
extra: ``pip install -e ".[dem]"``.

    python fitting/data/dem/make_dem.py                 # every case (about an hour on 2 busy cores)
    python fitting/data/dem/make_dem.py fill35_crit60   # one case
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(names: list[str]) -> int:
    cases = names or sorted(p.stem for p in HERE.glob("*.toml"))
    for name in cases:
        scene = HERE / f"{name}.toml"
        if not scene.exists():
            print(f"make_dem: no scene {scene}", file=sys.stderr)
            return 2
        print(f"make_dem: {name}", flush=True)
        rc = subprocess.call([sys.executable, "-m", "jaxdrum.cli", "dem", str(scene), "--out", str(HERE / name)])
        if rc != 0:
            print(f"make_dem: {name} failed (exit status {rc})", file=sys.stderr)
            return rc
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
