"""The public API a user can trust (issue 13, item 12): no test helpers or instrumentation in it,
one "did you mean" helper, one table of units, one place a critical-speed fraction becomes omega,
and ``fitting`` on jaxdrum's public API plus the one documented internal module ``jaxdrum._internal``;
and an acyclic import graph (issue 22): no import circles and no module importing another module's
underscore names, over every import of jaxdrum/ and fitting/ (those inside functions included).

The structural checks read the source with ``ast`` (so they fail when a second copy is written);
the numerical ones compare ``critical_speed`` on floats, NumPy and (traced) JAX arrays bit for bit.
"""

from __future__ import annotations

import ast
import math
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fitting
import jaxdrum

ROOT = Path(__file__).resolve().parents[1]
SOURCES = sorted((ROOT / "jaxdrum").rglob("*.py")) + sorted((ROOT / "fitting").rglob("*.py"))


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _imported_modules(tree: ast.Module) -> set[str]:
    mods = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            mods |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            mods.add("." * node.level + node.module)
    return mods


def test_no_test_helpers_or_instrumentation_in_the_public_api():
    for name in ("ishigami_model", "ishigami_indices", "TRACE_COUNTS"):
        assert name not in jaxdrum.__all__ and not hasattr(jaxdrum, name), name
    for mod in (jaxdrum, fitting):
        assert all(not n.startswith("_") for n in mod.__all__)
        assert all(hasattr(mod, n) for n in mod.__all__)


def test_fitting_uses_only_the_public_api_and_jaxdrum_internal():
    for path in sorted((ROOT / "fitting").rglob("*.py")):
        private = {m for m in _imported_modules(_tree(path)) if m.startswith("jaxdrum._")}
        assert private <= {"jaxdrum._internal"}, (path.name, private)
        assert "jaxdrum._" not in path.read_text().replace("jaxdrum._internal", ""), path.name


def _import_graph(root: Path) -> tuple[dict[str, set[str]], list[str]]:
    """The import graph of jaxdrum/ and fitting/ under ``root`` (module -> modules it imports, every
    ``import`` and ``from`` of the file, those inside functions included, relative ones resolved),
    and the private cross-imports (``importer <- module.name``: an underscore name of another module;
    a package importing from its own submodules, as an ``__init__`` re-exporting, is fine)."""
    files = {}
    for pkg in ("jaxdrum", "fitting"):
        for path in sorted((root / pkg).rglob("*.py")):
            parts = path.relative_to(root).with_suffix("").parts
            if parts[:2] == ("fitting", "data"):  # scripts that regenerate the data sets
                continue
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            files[name] = path
    edges: dict[str, set[str]] = {m: set() for m in files}
    private = []
    for mod, path in files.items():
        package = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
        for node in ast.walk(_tree(path)):
            if isinstance(node, ast.Import):
                for a in node.names:
                    parts = a.name.split(".")
                    for k in range(len(parts), 0, -1):  # import a.b.c: the deepest module we hold
                        if ".".join(parts[:k]) in files:
                            edges[mod].add(".".join(parts[:k]))
                            break
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in files:  # from package import submodule
                        edges[mod].add(sub)
                    elif target in files:
                        edges[mod].add(target)
                        own = path.name == "__init__.py" and target.startswith(mod + ".")
                        if a.name.startswith("_") and not a.name.startswith("__") and target != mod and not own:
                            private.append(f"{mod} <- {target}.{a.name}")
    edges = {m: t - {m} for m, t in edges.items()}
    return edges, private


def _circles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm, iterative), less
    the normal idiom of a package and one of its own submodules importing each other."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter[0]
        counter[0] += 1
        stack.append(start)
        on.add(start)
        while work:
            v, it = work[-1]
            w = next(it, None)
            if w is not None:
                if w not in index:
                    index[w] = low[w] = counter[0]
                    counter[0] += 1
                    stack.append(w)
                    on.add(w)
                    work.append((w, iter(sorted(edges[w]))))
                elif w in on:
                    low[v] = min(low[v], index[w])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[v])
            if low[v] == index[v]:
                comp = []
                while True:
                    w = stack.pop()
                    on.discard(w)
                    comp.append(w)
                    if w == v:
                        break
                if len(comp) > 2 or (len(comp) == 2 and not any(a.startswith(b + ".") for a in comp for b in comp)):
                    out.append(sorted(comp))
    return out


def test_import_graph_has_no_circles_and_no_private_cross_imports():
    edges, private = _import_graph(ROOT)
    assert len(edges) > 60 and "jaxdrum._azimuthal.zik" in edges, sorted(edges)  # it read the whole tree
    assert not _circles(edges), _circles(edges)
    assert not private, private
    # the layers: the solve knows no model family, the model families no driver
    solve = {t for m, ts in edges.items() if m.startswith("jaxdrum._solve") for t in ts}
    assert not {t for t in solve if not t.startswith(("jaxdrum._solve", "jaxdrum._errors"))}, solve


def test_the_import_graph_check_can_fail(tmp_path):
    """The check finds a circle through a lazy import and a private name imported across modules."""
    pkg = tmp_path / "jaxdrum"
    (pkg / "_sub").mkdir(parents=True)
    (tmp_path / "fitting").mkdir()
    (pkg / "__init__.py").write_text("from ._a import f\n")
    (pkg / "_a.py").write_text("def f():\n    from ._sub.b import _g\n    return _g()\n")
    (pkg / "_sub" / "__init__.py").write_text("from .b import h\n")
    (pkg / "_sub" / "b.py").write_text("from .. import _a\n\ndef _g():\n    return 1\n\ndef h():\n    return _a\n")
    edges, private = _import_graph(tmp_path)
    assert _circles(edges) == [["jaxdrum._a", "jaxdrum._sub.b"]]
    assert private == ["jaxdrum._a <- jaxdrum._sub.b._g"]


def test_one_did_you_mean_helper():
    users = [str(p.relative_to(ROOT)) for p in SOURCES if "difflib" in _imported_modules(_tree(p))]
    assert users == ["jaxdrum/_errors.py"], users
    from jaxdrum._internal import did_you_mean

    assert did_you_mean("viscosty", ["granular_viscosity", "friction"]) == " (did you mean 'granular_viscosity'?)"
    assert did_you_mean("mu", ["friction"], {"mu": "friction"}) == " (did you mean 'friction'?)"
    assert did_you_mean("zzz", ["friction"]) == ""


def _string_dict_values(tree: ast.Module) -> set[str]:
    return {
        v.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Dict)
        for v in node.values
        if isinstance(v, ast.Constant) and isinstance(v.value, str)
    } | {
        e.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Dict)
        for v in node.values
        if isinstance(v, ast.Tuple)
        for e in v.elts
        if isinstance(e, ast.Constant) and isinstance(e.value, str)
    }


def test_one_table_of_units():
    """Unit strings as dict values (a units table) appear in jaxdrum/_inputs/units.py only, and every
    table that shows units agrees with it."""
    for path in SOURCES:
        if path != ROOT / "jaxdrum" / "_inputs" / "units.py":
            hits = _string_dict_values(_tree(path)) & {"kg/m^3", "Pa s", "m/s^2", "rad/s"}
            assert not hits, (path.name, hits)
    from jaxdrum._inputs.units import INPUT_UNITS, OUTPUT_UNITS
    from jaxdrum._inputs.validate import RANGES
    from jaxdrum._outputs.netcdf import KEY_UNITS, output_units

    assert set(INPUT_UNITS) == set(jaxdrum.INPUT_FIELDS) | {"critical_speed_fraction"}
    for f in jaxdrum.INPUT_FIELDS:
        assert KEY_UNITS[jaxdrum._internal.SCENE_KEY[f]] == INPUT_UNITS[f]
        assert fitting._problem.parameters.FITTABLE[f][2] in (INPUT_UNITS[f], "-", "degrees")
        assert RANGES[f].unit in (INPUT_UNITS[f], "", "degrees")
    assert RANGES["granular_viscosity"].unit == "Pa s" and RANGES["fill"].unit == ""
    assert output_units("sensitivities.V_disp.eta") == "m / (Pa s)" and output_units("axial.V_disp") == "m"
    assert set(OUTPUT_UNITS) >= {k.split(".")[-1] for k in ("azimuthal.y_end", "axial.V_disp", "chou_lee.alpha_z")}


def _sqrt_of_gravity_over_radius(tree: ast.Module) -> list[int]:
    """Lines with sqrt(<gravity-ish> / <radius-ish>) written out."""

    def name(n) -> str:
        if isinstance(n, ast.Name):
            return n.id
        if isinstance(n, ast.Attribute):
            return n.attr
        if isinstance(n, ast.Subscript) and isinstance(n.slice, ast.Constant):
            return str(n.slice.value)
        return ""

    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and name(node.func) == "sqrt" and node.args:
            a = node.args[0]
            if isinstance(a, ast.Call) and a.args:  # float(x.gravity) / float(x.radius)
                a = a.args[0]
            if isinstance(a, ast.BinOp) and isinstance(a.op, ast.Div):
                num, den = (
                    name(x.args[0]) if isinstance(x, ast.Call) and x.args else name(x) for x in (a.left, a.right)
                )
                if num in ("g", "gravity", "GRAVITY") and (den in ("R", "radius") or den.startswith("radius")):
                    lines.append(node.lineno)
                if isinstance(a.right, ast.Constant) and num in ("g", "gravity", "GRAVITY"):
                    lines.append(node.lineno)
    return lines


def test_one_place_turns_a_critical_speed_fraction_into_omega():
    found = {str(p.relative_to(ROOT)): _sqrt_of_gravity_over_radius(_tree(p)) for p in SOURCES}
    found = {k: v for k, v in found.items() if v}
    assert list(found) == ["jaxdrum/_inputs/params.py"] and len(found["jaxdrum/_inputs/params.py"]) == 1, found


@pytest.mark.parametrize("R,g", [(0.238, 9.81), (0.1, 3.7), (0.731, 9.81), (1e-3, 24.79), (3.0, 1.62)])
def test_critical_speed_is_bit_identical_on_floats_numpy_and_traced_jax(R, g):
    ref = math.sqrt(g / R)  # correctly rounded division and square root (IEEE 754)
    as_float = float(jaxdrum.critical_speed(R, g))
    as_numpy = jaxdrum.critical_speed(np.array([R, R]), np.array([g, g]))
    as_jax = jaxdrum.critical_speed(jnp.asarray(R), jnp.asarray(g))
    traced = jax.jit(jaxdrum.critical_speed)(jnp.asarray(R), jnp.asarray(g))
    vmapped = jax.jit(jax.vmap(jaxdrum.critical_speed))(jnp.array([R, R]), jnp.array([g, g]))
    assert isinstance(jaxdrum.critical_speed(R, g), np.floating) and isinstance(as_jax, jax.Array)
    for v in (as_float, *as_numpy, float(as_jax), float(traced), *np.asarray(vmapped)):
        assert v == ref, (v, ref)
    frac = 0.6
    w = frac * ref
    assert float(jaxdrum.speed_from_fraction(frac, R, g)) == w
    assert float(jax.jit(jaxdrum.speed_from_fraction)(frac, jnp.asarray(R), jnp.asarray(g))) == w
    grad = jax.grad(lambda r: jaxdrum.speed_from_fraction(frac, r, g))(jnp.asarray(R))
    assert np.isclose(float(grad), -0.5 * w / R, rtol=1e-14)  # d omega / dR = -omega / (2 R)


def test_import_does_not_start_the_backend():
    """Importing jaxdrum and fitting starts no XLA backend (no jnp array at module level), so
    ``use_host_devices()`` after the import still gives a process several host devices."""
    code = "import jax, jaxdrum, fitting\njaxdrum.use_host_devices()\nprint(jax.local_device_count())\n"
    env = dict(os.environ, JAXDRUM_DEVICES="2", JAX_PLATFORMS="cpu")
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr[-2000:]
    assert res.stdout.strip().splitlines()[-1] == "2"
