"""The disk cache of compiled NLPs: one shared library per structure, shared by every process.

:func:`load_or_build` is the one entry point (the collocation setup calls it on a per-process
cache miss); :func:`info`, :func:`clear` and :func:`register` are the ``collocate cache`` command.
:func:`function_library` keeps other small functions the same way (verification's integrators
and dense inverse dynamics, ``fns-*`` entries), under the same key, mode and atomic-write rules.

An entry is a shared library compiled (by a C compiler, ``gcc`` by default) from the code CasADi
generates for an NLP's functions (``nlp``, ``nlp_f``, ``nlp_g``, ``nlp_grad``, ``nlp_grad_f``,
``nlp_jac_g``, ``nlp_hess_l`` and the read-out ``x_full``).  IPOPT is then created from the
library (``casadi.nlpsol(name, "ipopt", path)``), so a process that finds the entry skips the
symbolic derivatives and the compilation; the iteration callback stays in Python.  Next to it a
sidecar ``nlp-*.json`` holds the structure's :class:`planner.layout.Shape` (layout, constraint
blocks, sizes), so loading does not rebuild the symbolic graph either (a missing or unreadable
sidecar: the graph is built once and the sidecar written).

- Where: ``$COLLOCATE_CACHE_DIR``, else the user cache directory (``platformdirs`` when
  installed, else ``$XDG_CACHE_HOME/collocate`` or ``~/.cache/collocate``).  A directory that
  cannot be created or written means no disk caching, never a failure.
- Key: a digest of the structure's content, the CasADi version, the compiler (``$COLLOCATE_CC``,
  default ``gcc``) and its flags (``$COLLOCATE_CFLAGS``, default ``-O1``), and :data:`FORMAT`
  (see :func:`digest`).  A new CasADi or other flags name another file.
- Writes are atomic: the compiler writes a file of its own (unique name) in the directory, which is
  then renamed onto the entry; two processes compiling one entry both leave a whole library.
- A corrupt or stale entry (it fails to load, or its sizes do not match the NLP) is deleted and
  rebuilt by the caller.
- When: ``$COLLOCATE_COMPILE`` is ``auto`` (default: a missing entry is compiled by a detached
  process while this one builds the NLP in memory and solves, as without a disk cache), ``sync`` (compile now and wait; the
  service's prewarm does this) or ``off`` (never touch the disk; the tests' default).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
import time
import uuid
from pathlib import Path
from typing import Callable

import casadi as ca

from planner import nlp as nlp_mod
from planner.dynamics import Model
from planner.layout import Shape
from planner.nlp import CompiledNLP, StructureKey
from planner.transcription import Scheme

FORMAT = 1  # bump when the generated functions or their order change
COMPILER = os.environ.get("COLLOCATE_CC", "gcc")
CFLAGS = (*os.environ.get("COLLOCATE_CFLAGS", "-O1").split(), "-fPIC", "-shared")  # part of the key
NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
MODES = ("auto", "sync", "off")
_SUFFIX = ".so"
_SHAPE_SUFFIX = ".json"  # an NLP entry's sidecar (shape_path)
_PREFIXES = ("nlp", "fns")  # NLP entries, function libraries
_compiling: set[Path] = set()  # function libraries this process started a detached compile of


def mode() -> str:
    """The compile mode from ``$COLLOCATE_COMPILE`` (``auto``, ``sync`` or ``off``; unknown -> ``auto``)."""
    m = os.environ.get("COLLOCATE_COMPILE", "auto").strip().lower()
    return m if m in MODES else "auto"


def default_dir() -> Path:
    """The cache directory a user gets without ``$COLLOCATE_CACHE_DIR``."""
    try:
        import platformdirs  # optional: used when installed
        return Path(platformdirs.user_cache_dir("collocate"))
    except ImportError:
        base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
        return Path(base) / "collocate"


def cache_dir() -> Path:
    """The configured cache directory (it may not exist or be writable)."""
    env = os.environ.get("COLLOCATE_CACHE_DIR")
    return Path(env).expanduser() if env else default_dir()


def writable_dir() -> Path | None:
    """The cache directory, created if needed, or ``None`` when it cannot be written."""
    d = cache_dir()
    try:
        d.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=d, prefix=".probe-"):
            pass
    except OSError:
        return None
    return d


def compiler_available() -> bool:
    """True when the C compiler is on the PATH."""
    return shutil.which(COMPILER) is not None


def digest(*parts: str) -> str:
    """The entry name of a structure: a hash of its content parts, the CasADi version and the flags."""
    h = hashlib.sha256()
    for part in (f"format {FORMAT}", ca.__version__, COMPILER, " ".join(CFLAGS), *parts):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:32]


def entry_path(name: str, directory: Path | None = None, prefix: str = "nlp") -> Path:
    """The library file of entry ``name`` (``prefix``: ``nlp`` or ``fns``, see :data:`_PREFIXES`)."""
    return (directory or cache_dir()) / f"{prefix}-{name}{_SUFFIX}"


def generate(functions: list[ca.Function], directory: Path) -> Path:
    """Write the C code of ``functions`` to a uniquely named file in ``directory``; returns its path."""
    stem = f"gen_{uuid.uuid4().hex}"
    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": False})
    for f in functions:
        cg.add(f)
    return Path(cg.generate(str(directory) + os.sep))


def compile_entry(source: Path, target: Path, wait: bool) -> subprocess.Popen | None:
    """Compile ``source`` into ``target`` atomically (unique temporary name, then rename); ``source`` is removed.

    Args:
        source: the generated C file.
        target: the entry's library path.
        wait: wait for the compiler; otherwise it runs detached (it outlives this process).

    Returns:
        The compiler process (``None`` when it could not be started).
    """
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    script = '"$0" "$@" -o "$T" "$S" && mv -f "$T" "$D"; rm -f "$S" "$T"'
    env = dict(os.environ, S=str(source), T=str(tmp), D=str(target))
    try:
        proc = subprocess.Popen(["sh", "-c", script, COMPILER, *CFLAGS], env=env, stdin=subprocess.DEVNULL,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=not wait)
    except OSError:
        source.unlink(missing_ok=True)
        return None
    if wait:
        proc.wait()
    return proc


def discard(path: Path) -> None:
    """Remove a corrupt or stale entry and its sidecar (another process may have removed them first)."""
    for f in (path, path.with_suffix(_SHAPE_SUFFIX)):
        try:
            f.unlink()
        except OSError:
            pass


def entries(directory: Path | None = None, prefixes: tuple[str, ...] = _PREFIXES) -> list[Path]:
    """The library files in the cache directory (``prefixes``: ``("nlp",)`` for the NLPs only)."""
    d = directory or cache_dir()
    return sorted(p for prefix in prefixes for p in d.glob(f"{prefix}-*{_SUFFIX}")) if d.is_dir() else []


def info() -> dict:
    """What ``collocate cache info`` shows: the directory, its entries and their total size."""
    d = cache_dir()
    files = entries(d)
    existing = next((p for p in (d, *d.parents) if p.exists()), d)
    return {"dir": str(d), "writable": os.access(existing, os.W_OK), "mode": mode(), "compiler": COMPILER,
            "compiler_found": compiler_available(), "flags": " ".join(CFLAGS), "casadi": ca.__version__,
            "entries": len(files), "bytes": sum(f.stat().st_size for f in files)}


def clear() -> int:
    """Delete every entry (and leftover temporary files); returns how many entries were removed."""
    d = cache_dir()
    n = 0
    entry_prefixes = tuple(f"{p}-" for p in _PREFIXES)
    if d.is_dir():
        for f in d.iterdir():
            if f.name.startswith((*entry_prefixes, *(f".{p}" for p in entry_prefixes), "gen_")):
                is_entry = f.name.startswith(entry_prefixes) and f.name.endswith(_SUFFIX)
                try:
                    f.unlink()
                    n += is_entry
                except OSError:
                    pass
    return n


def entry_of(key: StructureKey, model: Model, scheme: Scheme, directory: Path | None = None) -> Path:
    """The library file of a structure: named by what its functions depend on (see :func:`digest`)."""
    point = nlp_mod.point_function(key, model)
    return entry_path(digest(repr(key), repr(scheme.points), point.serialize(), nlp_mod.SOURCE_DIGEST), directory)


def _load(key: StructureKey, scheme: Scheme, shape: Shape, path, solver_options: dict, started: float,
          store_shape: bool = False):
    """The NLP from a disk entry, or ``None`` (a corrupt or stale entry is deleted); with
    ``store_shape`` a loaded entry's sidecar is (re)written from ``shape``."""
    try:
        deadline = nlp_mod.DeadlineCallback(shape.layout.size, shape.n_g, shape.n_p)
        solver = ca.nlpsol("collocation", key.solver, str(path), dict(solver_options, iteration_callback=deadline))
        x_full = ca.external("x_full", str(path))
        ok = (solver.size_in("x0") == (shape.layout.size, 1) and solver.size_in("p") == (shape.n_p, 1)
              and solver.size_in("lbg") == (shape.n_g, 1) and x_full.size_out(0) == shape.x_shape)
    except RuntimeError:
        ok = False
    if not ok:
        discard(path)
        return None
    if store_shape:
        _write_shape(path, shape)
    return nlp_mod.make_compiled(key, scheme, shape, solver, x_full, started, "disk", str(path),
                                 solver_options=solver_options, deadline=deadline)


def shape_path(path: Path) -> Path:
    """The sidecar of an NLP entry: its :class:`planner.layout.Shape` as JSON."""
    return path.with_suffix(_SHAPE_SUFFIX)


def _read_shape(path: Path, scheme: Scheme, N: int) -> Shape | None:
    """The shape stored next to an entry, or ``None`` (missing or unreadable: the caller rebuilds the graph)."""
    try:
        return Shape.from_data(json.loads(shape_path(path).read_text()), scheme, N)
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return None


def _write_shape(path: Path, shape: Shape) -> None:
    """Store a shape next to an entry, atomically (unique temporary name, then rename); a failed write is ignored."""
    target = shape_path(path)
    tmp = target.with_name(f".{target.name}.{uuid.uuid4().hex}.tmp")
    try:
        tmp.write_text(json.dumps(shape.to_data()))
        os.replace(tmp, target)
    except OSError:
        tmp.unlink(missing_ok=True)


def _load_entry(key: StructureKey, model: Model, scheme: Scheme, path: Path, solver_options: dict, started: float):
    """:func:`_load` of an existing entry with its stored shape, or with the graph's (then stored)."""
    shape = _read_shape(path, scheme, key.N)
    if shape is not None:  # sizes that do not match delete both files: the caller rebuilds the entry
        return _load(key, scheme, shape, path, solver_options, started)
    return _load(key, scheme, nlp_mod.graph_of(key, model, scheme, ca.MX).shape, path, solver_options, started,
                 store_shape=True)


def _compile_now(key: StructureKey, model: Model, scheme: Scheme, solver_options: dict, path: Path,
                 started: float) -> CompiledNLP | None:
    """Generate, compile and load the entry of a structure (``None`` when that fails)."""
    gr = nlp_mod.graph_of(key, model, scheme, ca.MX)
    solver, x_full, _ = nlp_mod.in_memory(key, gr, solver_options)
    w, p = gr.nlp["x"], gr.nlp["p"]
    functions = [ca.Function("nlp", [w, p], [gr.nlp["f"], gr.nlp["g"]], ["x", "p"], ["f", "g"]), x_full]
    functions += [solver.get_function(name) for name in NLP_FUNCTIONS]
    try:
        source = generate(functions, path.parent)
    except (OSError, RuntimeError):
        return None
    compile_entry(source, path, wait=True)
    return _load(key, scheme, gr.shape, path, solver_options, started, store_shape=True) if path.exists() else None


def load_or_build(key: StructureKey, model: Model, scheme: Scheme, solver_options: dict, wait: bool = False,
                  background: Callable[[], bool] | None = None) -> CompiledNLP:
    """The NLP of a structure from the disk cache, or built now.

    ``COLLOCATE_COMPILE=off`` (or no writable cache directory, or no compiler): the in-memory SX
    build of :func:`planner.nlp.build_nlp`.  A disk entry: loaded (a few ms).  A missing entry:
    ``sync`` (or ``wait``) compiles it now and loads it; ``auto`` builds the MX graph in memory
    for this process and calls ``background()`` to have another process compile the entry (the
    returned NLP's ``pending`` names it, so :func:`refreshed` can swap it in later).

    Why MX, not SX, while the library compiles: the library is generated from that MX graph, and
    CasADi's virtual machine evaluates it to the same bits as the compiled code, so a query
    answered before the compile finished and one answered after it end in the same local optimum
    (from the SX expression they did not: random acrobot starts ended in 57.41 against 61.37 and
    51.57 against 64.00, docs/performance.md).  It is also the faster first solve where iterations
    are few (the MX graph builds in 0.09-0.15 s against SX's 0.2-0.5 s; each iteration is slower).

    Args:
        wait: compile a missing entry now (the service's prewarm).
        background: starts a detached compile of this structure; returns False when it could not.
    """
    m = mode()
    directory = writable_dir() if m != "off" and compiler_available() else None
    if directory is None:
        return nlp_mod.build_nlp(key, model, scheme, solver_options, "sx")
    started = time.perf_counter()
    path = entry_of(key, model, scheme, directory)
    if path.exists():
        nlp = _load_entry(key, model, scheme, path, solver_options, started)
        if nlp is not None:
            return nlp
    if wait or m == "sync":
        nlp = _compile_now(key, model, scheme, solver_options, path, started)
        if nlp is not None:
            return nlp
    compiling = m == "auto" and not wait and background is not None
    nlp = nlp_mod.build_nlp(key, model, scheme, solver_options, "mx" if compiling else "sx")
    if compiling and background():
        nlp.pending = path
    return nlp


def refreshed(nlp: CompiledNLP, model: Model) -> CompiledNLP:
    """``nlp`` itself, or its compiled library once a background compile of it has finished."""
    if nlp.pending is None or not nlp.pending.exists():
        return nlp
    loaded = _load_entry(nlp.key, model, nlp.scheme, nlp.pending, nlp.solver_options, time.perf_counter())
    if loaded is None:
        nlp.pending = None
        return nlp
    return loaded


def function_library(parts: tuple[str, ...], names: tuple[str, ...], make: Callable[[], list[ca.Function]],
                     wait: bool = False) -> dict[str, ca.Function] | None:
    """Small functions compiled into one library entry, ``{name: function}``, or ``None`` (use your own).

    The entry is named by :func:`digest` of ``parts`` (which must name everything the functions
    depend on).  Found: loaded (an entry that fails to load is deleted, ``None``).  Missing:
    compiled now when ``wait`` or in ``sync`` mode; in ``auto`` mode the C code is written now and
    compiled by a detached compiler (once per process), and this call returns ``None``.  ``off``,
    no writable directory or no compiler: ``None``.

    Args:
        parts: the content the functions depend on (e.g. serialized CasADi functions, a format).
        names: the functions' names, as ``make`` names them.
        make: builds the functions (called only when the entry must be generated).
        wait: compile a missing entry now (a service worker's prewarm).
    """
    m = mode()
    directory = writable_dir() if m != "off" and compiler_available() else None
    if directory is None:
        return None
    path = entry_path(digest(*parts), directory, prefix="fns")
    if not path.exists():
        now = wait or m == "sync"
        if path in _compiling and not now:
            return None
        try:
            source = generate(make(), directory)
        except (OSError, RuntimeError):
            return None
        _compiling.add(path)
        compile_entry(source, path, wait=now)
        if not now or not path.exists():
            return None
    try:
        return {name: ca.external(name, str(path)) for name in names}
    except RuntimeError:
        discard(path)
        return None


def _command(args) -> int:
    if args.cache_action == "clear":
        print(f"removed {clear()} entries from {cache_dir()}")
        return 0
    for k, v in info().items():
        print(f"{k}: {v}")
    return 0


def register(subparsers) -> None:
    """Add ``cache info|clear`` to an argparse subparsers object (the ``collocate`` command)."""
    p = subparsers.add_parser("cache", help="the disk cache of compiled NLPs: info or clear")
    p.add_argument("cache_action", choices=["info", "clear"], help="show the cache, or delete its entries")
    p.set_defaults(func=_command)


__all__ = ["load_or_build", "refreshed", "function_library", "entry_of", "mode", "cache_dir", "writable_dir", "digest", "entry_path", "generate",
           "compile_entry", "discard", "entries", "info", "clear", "register", "NLP_FUNCTIONS", "CFLAGS", "COMPILER"]
