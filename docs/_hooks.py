"""Build hooks of the documentation site (mkdocs.yml: ``hooks``) and its griffe extension (``LazyExports``).

- The notebooks (``notebooks/*.ipynb``, committed executed, rendered by mkdocs-jupyter without running them)
  and the benchmark figure (``benchmarks/results/work_precision.png``) enter the site from where they live.
- ``<!-- api: PACKAGE -->`` in a page becomes one ``::: PACKAGE.NAME`` block per name of the package's
  ``__all__`` (read from its ``__init__.py`` without importing it), so the API reference is every public name.
- ``LazyExports``: the names a package imports on first use (fitting's ``_EXPORTS``, jaxdrum's plotting) are
  invisible to griffe's static analysis; each becomes an alias of the one module of the package that defines it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import griffe

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
EXTRA_FILES = [p.relative_to(ROOT).as_posix() for p in NOTEBOOKS] + ["benchmarks/results/work_precision.png"]


def _literals(init: Path) -> dict:
    """Top-level ``NAME = <literal>`` assignments of a module."""
    out = {}
    for node in ast.parse(init.read_text()).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1 and isinstance(node.targets[0], ast.Name):
            name = node.targets[0].id
            try:
                out[name] = ast.literal_eval(node.value)
            except ValueError:
                if name == "__all__":  # e.g. sorted(_EXPORTS)
                    expr = compile(ast.Expression(node.value), str(init), "eval")
                    out[name] = list(eval(expr, {"__builtins__": {"sorted": sorted, "list": list}}, dict(out)))
    return out


def public_names(package: str) -> list[str]:
    """The package's ``__all__``, read statically."""
    return list(_literals(ROOT / package / "__init__.py")["__all__"])


# ---- mkdocs hooks -------------------------------------------------------------------------------------------


def on_files(files, config):
    from mkdocs.structure.files import File

    for path in EXTRA_FILES:
        files.append(
            File(path, src_dir=str(ROOT), dest_dir=config["site_dir"], use_directory_urls=config["use_directory_urls"])
        )
    return files


try:  # run before mkdocs-jupyter's on_files, which turns the notebooks into pages
    from mkdocs.plugins import event_priority

    on_files = event_priority(100)(on_files)
except ImportError:  # pragma: no cover
    pass


def on_page_markdown(markdown, page, config, files):
    lines = []
    for line in markdown.splitlines():
        s = line.strip()
        if s.startswith("<!-- api:") and s.endswith("-->"):
            package = s[len("<!-- api:") : -3].strip()
            for name in public_names(package):
                lines += [f"::: {package}.{name}", ""]
        else:
            lines.append(line)
    return "\n".join(lines) + "\n"


# ---- griffe extension ---------------------------------------------------------------------------------------


def _definitions(module, name, found):
    for member in module.members.values():
        if member.is_alias:
            continue
        if member.is_module:
            _definitions(member, name, found)
    if name in module.members and not module.members[name].is_alias:
        found.append(module.members[name].path)


class LazyExports(griffe.Extension):
    def on_package(self, *, pkg, loader, **kwargs):
        init = ROOT / pkg.name / "__init__.py"
        if not init.exists() or Path(pkg.filepath).resolve() != init.resolve():
            return
        literal = _literals(init)
        exports = literal.get("_EXPORTS", {})
        for name in literal["__all__"]:
            if name in pkg.members:
                continue
            if name in exports:
                target = f"{pkg.path}.{exports[name]}.{name}"
            else:
                found = []
                _definitions(pkg, name, found)
                if len(found) != 1:
                    raise ValueError(
                        f"{pkg.path}.__all__ names {name!r}, defined in {found or 'no module'}: cannot document it"
                    )
                (target,) = found
            pkg.set_member(name, griffe.Alias(name, target, parent=pkg))
