"""Compiled entry points kept on disk as ``jax.export`` programs, so that a warm process skips
tracing.

Without it a warm ``jaxdrum run`` spends most of its time tracing diffrax and optimistix again: the
persistent compilation cache skips XLA's compile, not JAX's trace, which has to run to produce the program whose hash is the
cache key. ``jax.export`` serialises the traced and lowered program (StableHLO, with its input
and output pytrees) [jax docs, "Exporting and serializing staged-out computations"]; a process
that finds it on disk deserialises it and calls ``Exported.call``, whose lowering is a call of the
stored module, and the XLA compile of that module is then a hit in the persistent cache.

Programs are stored next to the persistent compilation cache (``jax_compilation_cache_dir``, see
``jaxdrum.enable_compilation_cache``), in ``jaxdrum-exported/``, one file per program, named by
the SHA-256 of everything the program depends on: the source of every module of the installed
jaxdrum (not only its version, so that an edited checkout never loads a stale program), the
versions of jax, jaxlib, equinox, diffrax, optimistix and lineax, the platform, the static
options (effects, sensitivities, ``SolverSettings``, models, axial points) and the input shapes.
A model class that is not jaxdrum's own (a user's flux law) is in the key by its code
(``code_digest``): the bytecode and constants of every method of each class of its MRO outside
the libraries, and the values of the globals and closure variables they read, recursively
through the user's own helper functions, so two laws of the same name and fields but different
code (``(s - mu)(1 + s^2)^p`` at p = 1 and 2, in two processes sharing one cache) never share a
program. A law whose code cannot be digested (a global whose value has no stable
representation) is traced every time, never stored. The static fields are in the key through
the tree structure (their ``repr``).
Without a compilation cache directory nothing is stored: the function is traced and exported in
the process, every time.
Files are written atomically (a temporary file renamed into place), so concurrent processes (the
workers of a cluster sharing a file system) never read a partial program; an unreadable file is
traced and written again.

**Compiled programs** (``load_or_compile``). Loading an exported program still costs its lowering
(the stored module is parsed and inlined into a new one, whose hash is the persistent cache's
key: 0.5-0.9 s for the primary program) before the cache returns the executable. So the XLA
executable compiled from it is stored too, in ``jaxdrum-exported/executables/``
(``jax.experimental.serialize_executable``), named by the program's key, the devices it runs on
and the host's CPU (the model name and instruction-set flags of ``/proc/cpuinfo``: an executable
holds machine code for the CPU that compiled it, and a cache shared by the workers of a cluster
may be read by another CPU); a warm process deserialises it (about 0.1-0.4 s) and skips the
lowering and the cache lookup (first registering the LAPACK kernels of XLA's CPU custom calls,
which JAX otherwise does while lowering). CPU devices only: the GPU path was never measured
here, and runs as before. Only executables compiled in this process are stored: XLA's CPU
client serialises an executable that was itself read from the persistent cache without its
kernels, so the compile that stores one names its module by the stored file (another key in the
persistent cache, the same program), and one that hits the persistent cache all the same is not
stored. The bits are those of the
same compile (one executable, serialised and read back). Like the persistent cache, the store
is trusted: an executable file holds machine code (and a pickle), so a cache directory must not
be writable by anyone one would not let run code.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import os
import pickle
import sys
import tempfile
import threading
import types
from collections.abc import Callable
from pathlib import Path

import jax

#: the subdirectory of the compilation cache holding the exported programs
SUBDIR = "jaxdrum-exported"
_PACKAGES = ("jax", "jaxlib", "equinox", "diffrax", "optimistix", "lineax")

#: what this process did per program key: "loaded" (from disk), "exported" (traced and stored),
#: "traced" (no store) or "not exportable" (run as traced); the tests and the benchmark read it
EVENTS: dict[str, str] = {}
#: what this process did per compiled program (``load_or_compile``), by its file name stem:
#: "loaded" (an executable from disk), "compiled" (compiled and stored) or "not stored" (compiled,
#: where it cannot be serialised or written)
EXECUTABLES: dict[str, str] = {}
#: the subdirectory of ``SUBDIR`` holding the compiled programs
EXEC_SUBDIR = "executables"


@functools.cache
def _source_digest() -> str:
    """SHA-256 of the source of every module of the installed jaxdrum package and of the
    versions of the packages its programs are built from."""
    from importlib.metadata import PackageNotFoundError, version

    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent  # the jaxdrum package
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    for pkg in _PACKAGES:
        try:
            h.update(f"{pkg}={version(pkg)}".encode())
        except PackageNotFoundError:
            h.update(f"{pkg}=?".encode())
    return h.hexdigest()


def store_dir() -> Path | None:
    """The directory of exported programs, or None where no compilation cache is enabled."""
    cache = jax.config.jax_compilation_cache_dir
    return Path(cache) / SUBDIR if cache else None


#: packages whose code is versioned (jaxdrum by its source digest, the others by their version or
#: the Python version): their functions and classes enter a key by name only
_LIBRARIES = frozenset({"jaxdrum", *_PACKAGES, "numpy", "scipy", "builtins"}) | frozenset(sys.stdlib_module_names)
#: most functions and classes one key walks into (a user's law and its helpers: a few dozen)
_MAX_CODE = 2000


class _Undigestable(Exception):
    """A value read by a user's model code that has no stable representation."""


def _is_library(module) -> bool:
    return isinstance(module, str) and module.split(".", 1)[0] in _LIBRARIES


def _code(code: types.CodeType, h, seen: dict) -> set[str]:
    """Hash a code object (bytecode, constants, names; nested code objects too); returns every
    name it and its nested code objects read (the candidates for globals)."""
    h.update(code.co_code)
    h.update(repr((code.co_names, code.co_varnames, code.co_freevars, code.co_argcount)).encode())
    names = set(code.co_names)
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            names |= _code(c, h, seen)
        else:
            _value(c, h, seen)
    return names


def _function(f: types.FunctionType, h, seen: dict) -> None:
    if id(f) in seen:
        h.update(f"seen:{seen[id(f)]}".encode())
        return
    seen[id(f)] = len(seen)
    if len(seen) > _MAX_CODE:
        raise _Undigestable(f"more than {_MAX_CODE} functions and classes")
    h.update(f"fn:{f.__module__}.{f.__qualname__}".encode())
    names = _code(f.__code__, h, seen)
    _value(f.__defaults__, h, seen)
    _value(f.__kwdefaults__, h, seen)
    for cell in f.__closure__ or ():
        try:
            _value(cell.cell_contents, h, seen)
        except ValueError:  # an empty cell
            h.update(b"empty cell")
    g = f.__globals__
    for name in sorted(names):
        if name in g:
            h.update(f"global:{name}".encode())
            _value(g[name], h, seen)


def _class(cls: type, h, seen: dict) -> None:
    """Hash a class outside the libraries: its non-dunder attributes (methods by their code) and
    ``__call__``; dataclass- and equinox-generated dunders are not the model's code (its fields
    are in the key through the tree structure)."""
    if id(cls) in seen:
        h.update(f"seen:{seen[id(cls)]}".encode())
        return
    seen[id(cls)] = len(seen)
    h.update(f"cls:{cls.__module__}.{cls.__qualname__}".encode())
    for name, value in sorted(vars(cls).items()):
        if (name.startswith("__") and name != "__call__") or name == "_abc_impl":
            continue
        h.update(f"attr:{name}".encode())
        _value(value, h, seen)


def _value(v, h, seen: dict) -> None:
    """Hash a value a model's code reads: plain data by value, code by ``_function`` /
    ``_class``, library objects by name; anything else raises ``_Undigestable``."""
    import numpy as np

    if v is None or isinstance(v, (bool, int, float, complex, str, bytes)):
        h.update(f"{type(v).__name__}:{v!r}".encode())
    elif isinstance(v, (tuple, list)):
        h.update(f"{type(v).__name__}[{len(v)}]".encode())
        for x in v:
            _value(x, h, seen)
    elif isinstance(v, (set, frozenset)):
        h.update(f"set[{len(v)}]".encode())
        for d in sorted(_digest_of(x, seen) for x in v):
            h.update(d.encode())
    elif isinstance(v, dict):
        h.update(f"dict[{len(v)}]".encode())
        for k in sorted(v, key=repr):
            _value(k, h, seen)
            _value(v[k], h, seen)
    elif isinstance(v, (np.ndarray, np.generic, jax.Array)):
        a = np.asarray(v)
        h.update(f"array:{a.dtype}{a.shape}".encode())
        h.update(np.ascontiguousarray(a).tobytes())
    elif isinstance(v, types.ModuleType):
        h.update(f"module:{v.__name__}".encode())
    elif isinstance(v, (staticmethod, classmethod)):
        h.update(type(v).__name__.encode())
        _value(v.__func__, h, seen)
    elif isinstance(v, property):
        for f in (v.fget, v.fset, v.fdel):
            _value(f, h, seen)
    elif isinstance(v, functools.partial):
        h.update(b"partial")
        _value(v.func, h, seen)
        _value(v.args, h, seen)
        _value(v.keywords, h, seen)
    elif isinstance(v, types.FunctionType):
        if _is_library(v.__module__):
            h.update(f"libfn:{v.__module__}.{v.__qualname__}".encode())
        else:
            _function(v, h, seen)
    elif isinstance(v, type):
        if _is_library(v.__module__):
            h.update(f"libcls:{v.__module__}.{v.__qualname__}".encode())
        else:
            _class(v, h, seen)
    elif isinstance(v, types.MethodType):
        _value(v.__func__, h, seen)
        _value(v.__self__, h, seen)
    elif hasattr(v, "__wrapped__") and not _is_library(getattr(v.__wrapped__, "__module__", None)):
        h.update(f"wrapped:{type(v).__module__}.{type(v).__qualname__}".encode())  # a jitted user function
        _value(v.__wrapped__, h, seen)
    elif callable(v) and _is_library(getattr(v, "__module__", None)) and hasattr(v, "__qualname__"):
        h.update(f"libcallable:{v.__module__}.{v.__qualname__}".encode())  # jnp.sin, np.exp, math.tanh
    elif dataclasses.is_dataclass(v):
        _value(type(v), h, seen)
        for f in dataclasses.fields(v):
            h.update(f"field:{f.name}".encode())
            _value(getattr(v, f.name, None), h, seen)
    else:
        r = repr(v)
        if " at 0x" in r or not _is_library(type(v).__module__):
            raise _Undigestable(f"{type(v).__module__}.{type(v).__qualname__}")
        h.update(f"{type(v).__module__}.{type(v).__qualname__}:{r}".encode())


def _digest_of(v, seen: dict) -> str:
    h = hashlib.sha256()
    _value(v, h, seen)
    return h.hexdigest()


def _objects(x, out: list, depth: int = 0) -> None:
    """Every object in the key parts ``x``: items of tuples, lists and dicts, fields of
    dataclasses (``Models``, ``SolverSettings``, a model's own fields)."""
    if depth > 32:
        return
    out.append(x)
    if isinstance(x, (tuple, list)):
        for y in x:
            _objects(y, out, depth + 1)
    elif isinstance(x, dict):
        for k, y in x.items():
            _objects(k, out, depth + 1)
            _objects(y, out, depth + 1)
    elif dataclasses.is_dataclass(x) and not isinstance(x, type):
        for f in dataclasses.fields(x):
            _objects(getattr(x, f.name, None), out, depth + 1)


def code_digest(*parts) -> str | None:
    """SHA-256 of the code of every class of an object in ``parts`` that is not a library's
    (jaxdrum's own models, equinox's ``Module``, ... add nothing, so their keys stay cheap): ""
    where there is none, None where that code reads a value with no stable representation (its
    program must not be stored)."""
    objs: list = []
    _objects(parts, objs)
    foreign = []
    for o in objs:
        for cls in type(o).__mro__:
            if not _is_library(cls.__module__) and cls not in foreign:
                foreign.append(cls)
    if not foreign:
        return ""
    h = hashlib.sha256(sys.version.encode())  # bytecode is the interpreter's
    seen: dict = {}
    try:
        for cls in foreign:
            _class(cls, h, seen)
    except (_Undigestable, RecursionError):
        return None
    return h.hexdigest()


def program_key(*parts) -> str | None:
    """The file name stem of a program: SHA-256 of the sources, versions, platform and ``parts``
    (the static options and shapes, by their ``repr``) and of the code of every model class in
    them that is not jaxdrum's (``code_digest``); None where that code cannot be digested (the
    program is then not stored)."""
    import numpy as np

    code = code_digest(*parts)
    if code is None:
        return None
    h = hashlib.sha256(_source_digest().encode())
    h.update(jax.default_backend().encode())
    h.update(code.encode())
    # the tree structure names every static field (SolverSettings, the models' class variables
    # are in their source); array leaves, if any, by their bytes
    leaves, treedef = jax.tree_util.tree_flatten(parts)
    h.update(str(treedef).encode())
    for leaf in leaves:
        a = np.asarray(leaf)
        h.update(f"{a.dtype}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()[:32]


def load_or_export(fn: Callable, args_spec, *key_parts) -> Callable:
    """A callable equal to ``fn`` on inputs shaped like ``args_spec`` (a pytree of
    ``jax.ShapeDtypeStruct``, passed as one positional argument): ``Exported.call`` of the program
    stored under ``key_parts`` if there is one, else of ``fn`` exported now (and stored where a
    compilation cache is enabled; without one, or where a model's code cannot be digested
    (``program_key`` None), exported and not stored). Not jitted: wrap it
    (``jax.jit``, ``jax.shard_map``)."""
    key = program_key(*key_parts)
    d = store_dir()
    path = d / f"{key}.jaxexport" if d is not None and key is not None else None
    if key is None:  # a user's model whose code has no digest: traced here, never stored
        key = "undigested:" + hashlib.sha256(repr(key_parts).encode()).hexdigest()[:32]
    if path is not None and path.is_file():
        try:
            exp = jax.export.deserialize(bytearray(path.read_bytes()))
            EVENTS[key] = "loaded"
            return exp.call
        except Exception:  # noqa: BLE001 - a truncated or foreign file: trace and write it again
            pass
    # exported even where it is not stored: ``jax.shard_map`` then wraps an opaque call, not the
    # model (traced under shard_map's manual axes, equinox's closure conversion inside optimistix
    # rejects its own arguments: "Closure-converted function called with different dynamic
    # arguments")
    try:
        exp = jax.export.export(jax.jit(fn))(args_spec)
    except Exception:  # noqa: BLE001 - what jax.export cannot serialise (a host callback, ...) runs as traced
        EVENTS[key] = "not exportable"
        return fn
    if path is None:
        EVENTS[key] = "traced"
        return exp.call
    _write_atomic(path, exp.serialize(), key)
    EVENTS[key] = "exported"
    return exp.call


def _write_atomic(path: Path, blob: bytes, stem: str) -> bool:
    """Write ``blob`` to ``path`` through a temporary file renamed into place; False on failure."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{stem}.")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
        return True
    except OSError:
        Path(tmp).unlink(missing_ok=True)
        return False


def named(fn: Callable, name: str) -> Callable:
    """``fn`` under another ``__name__`` (what ``jax.jit`` names its module by)."""

    def call(*args, **kwargs):
        return fn(*args, **kwargs)

    call.__name__ = call.__qualname__ = name
    return call


class _Hits(threading.local):
    n = 0


@functools.cache
def _cache_hits() -> _Hits:
    """Persistent-cache hits per thread (``jax.monitoring``'s ``cache_hits`` events, which JAX
    records in the compiling thread)."""
    hits = _Hits()

    def listen(event: str, **kwargs) -> None:
        if event == "/jax/compilation_cache/cache_hits":
            hits.n += 1

    jax.monitoring.register_event_listener(listen)
    return hits


@functools.cache
def _host_digest() -> str:
    """The CPU an executable's machine code is for: the model name and instruction-set flags of
    ``/proc/cpuinfo`` (where there is one) and the machine type."""
    import platform

    h = hashlib.sha256(platform.machine().encode())
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = platform.processor()
    for line in text.splitlines():
        if line.startswith(("model name", "flags", "Features", "CPU part")):
            h.update(line.encode())
            if line.startswith(("flags", "Features")):
                break  # (one core's: every core of a host reports the same)
    return h.hexdigest()


def load_or_compile(build: Callable[[str], Callable], call_spec, key_parts: tuple, devices) -> Callable:
    """The compiled program ``build(name)`` (a jitted function of one positional argument shaped
    like ``call_spec``, a pytree of ``jax.ShapeDtypeStruct``, whose module is named ``name``: jit
    ``named(fn, name)``) running on ``devices``: the executable
    stored under ``key_parts`` (the key of ``program_key``) and the devices where a warm process
    finds it (no trace, no lowering), else ``build()`` lowered and compiled now (bypassing the
    persistent cache, module docstring) and stored. ``build`` runs only where nothing is stored.
    Without a compilation cache directory, or where the key cannot be digested, returns
    ``build``'s jitted function itself (compiled on its first call). The result takes exactly the
    shapes of ``call_spec``."""
    key = program_key(*key_parts)
    d = store_dir()
    devices = tuple(devices)
    if key is None or d is None or any(dv.platform != "cpu" for dv in devices):
        return build("jaxdrum_program")
    h = hashlib.sha256(key.encode())
    h.update(_host_digest().encode())
    h.update(repr([(dv.platform, dv.device_kind, dv.id) for dv in devices]).encode())
    h.update(os.environ.get("XLA_FLAGS", "").encode())  # (compile options)
    stem = h.hexdigest()[:32]
    path = d / EXEC_SUBDIR / f"{stem}.xlaexec"
    from jax.experimental import serialize_executable

    if path.is_file():
        try:
            from jax._src.lax import linalg

            # the LAPACK kernels of XLA's CPU custom calls (lineax's LU), which JAX registers
            # when it lowers a program; an executable run before that crashes
            linalg.initialize_lapack()
            blob, in_tree, out_tree = pickle.loads(path.read_bytes())
            compiled = serialize_executable.deserialize_and_load(
                blob, in_tree, out_tree, execution_devices=list(devices)
            )
            EXECUTABLES[stem] = "loaded"
            EVENTS.setdefault(key, "loaded")
            return compiled
        except Exception:  # noqa: BLE001 - a truncated or foreign file: compile and write it again
            pass
    # a fresh executable (module docstring): a module named by the stored program's name makes the
    # persistent cache's key another than a plain jit's of the same program and than that of any
    # other source tree; a hit all the same (this program compiled by a process whose store write
    # failed) is run, not stored
    jitted = build(f"jaxdrum_{stem}")
    hits = _cache_hits()
    before = hits.n
    compiled = jitted.lower(call_spec).compile()
    if hits.n != before:
        EXECUTABLES[stem] = "not stored"
        return compiled
    try:
        blob = pickle.dumps(serialize_executable.serialize(compiled), protocol=pickle.HIGHEST_PROTOCOL)
    except Exception:  # noqa: BLE001 - what XLA cannot serialise runs as compiled, not stored
        EXECUTABLES[stem] = "not stored"
        return compiled
    EXECUTABLES[stem] = "compiled" if _write_atomic(path, blob, stem) else "not stored"
    return compiled
