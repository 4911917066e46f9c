"""The documentation site (mkdocs.yml, docs/) builds strictly: any warning fails.

`mkdocs build --strict` fails on a link to a missing page or anchor, a page left out of the nav, a
``::: name`` that griffe cannot resolve, a docstring argument that is not in the signature and a cross-
reference whose target does not exist. The API reference is read statically (griffe, no import of
jaxdrum), and the notebooks are rendered as committed (mkdocs-jupyter, not executed).
"""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs"))
from _hooks import public_names  # noqa: E402


def _build(config: Path, site: Path, cwd: Path) -> subprocess.CompletedProcess:
    env = os.environ | {"NO_MKDOCS_2_WARNING": "1"}
    cmd = [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(config), "-d", str(site)]
    # run outside the repository, so nothing the build writes lands in it
    return subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=300)


def test_site_builds_strictly(tmp_path):
    site = tmp_path / "site"
    run = _build(ROOT / "mkdocs.yml", site, tmp_path)
    log = run.stdout + run.stderr
    assert run.returncode == 0, log[-4000:]
    assert not re.search(r"^WARNING", log, re.M), log[-4000:]
    for package in ("jaxdrum", "fitting"):
        html = (site / "api" / package / "index.html").read_text()
        missing = [n for n in public_names(package) if f'id="{package}.{n}"' not in html]
        assert not missing, f"{package}: public names not in the API reference: {missing}"
    for nb in sorted((ROOT / "notebooks").glob("*.ipynb")):
        assert (site / "notebooks" / nb.stem / "index.html").stat().st_size > 10_000, nb.name
    speed = (site / "speed" / "index.html").read_text()
    for results in sorted((ROOT / "benchmarks" / "results").glob("*.md")):  # included as written, not copied
        numbers = set(re.findall(r"\d+\.\d+(?:e[-+]\d+)?", results.read_text()))
        assert numbers and not [x for x in numbers if x not in speed], results.name
    assert (site / "benchmarks" / "results" / "work_precision.png").exists()
    readme = (ROOT / "README.md").read_text()
    for link in re.findall(r"\]\((docs/[^)#]+)", readme):  # the README's links into the docs
        assert (ROOT / link).exists(), link


def test_a_broken_api_reference_fails_the_build(tmp_path):
    """The same configuration over a copy of docs/ whose first page names a public name that does not
    exist: the build stops with an error (it stops at that page, so this costs little)."""
    shutil.copytree(ROOT / "docs", tmp_path / "docs")
    index = tmp_path / "docs" / "index.md"
    index.write_text(index.read_text() + "\n::: jaxdrum.no_such_name\n")
    config = tmp_path / "mkdocs.yml"
    text = (ROOT / "mkdocs.yml").read_text()
    text = text.replace("paths: [.]", f"paths: [{ROOT}]")
    text = text.replace("base_path: [!relative $config_dir]", f"base_path: [{ROOT}]")
    config.write_text(text)
    run = _build(config, tmp_path / "site", tmp_path)
    assert run.returncode != 0 and "jaxdrum.no_such_name" in run.stdout + run.stderr, (run.stdout + run.stderr)[-3000:]


def test_table_i_numbers_agree_between_readme_and_method():
    """The Table I numbers the README quotes are docs/method.md's (test_core.py checks them against the solve)."""
    pattern = r"y_mid = \**(-?[\d.]+) cm\**.*?y_end = \**([\d.]+) cm\**.*?V_disp = ([\d.]+) cm"
    flat = lambda p: " ".join((ROOT / p).read_text().split())
    readme, method = (re.search(pattern, flat(p)) for p in ("README.md", "docs/method.md"))
    assert readme and method and readme.groups() == method.groups() == ("-1.908", "16.72", "1.482")
