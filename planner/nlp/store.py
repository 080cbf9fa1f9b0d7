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
sidecar ``nlp-*.json`` holds the structure's :class:`planner.nlp.layout.Shape` (layout, constraint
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
- Bounded: ``$COLLOCATE_CACHE_MAX`` (a size such as ``512M`` or ``2G``, or bytes; ``0`` or
  ``none``: unbounded; default :data:`DEFAULT_MAX_BYTES`) caps the entries' total size.  Loading an
  entry marks it used (its modification time); after each compile the least recently used entries
  are deleted until the total fits (the new one is kept).  A process that has an entry loaded keeps
  it: a deleted library stays mapped until that process ends.
- Background compiles leave a marker ``pending-*.json`` (the entry, the compiler's pid, what it
  compiles, when it started) until they finish, so :func:`pending` (``collocate cache info``)
  lists the ones still running.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import tempfile
import time
import uuid
from contextlib import contextmanager
from pathlib import Path
from typing import Callable

import casadi as ca

FORMAT = 1  # bump when the generated functions or their order change
COMPILER = os.environ.get("COLLOCATE_CC", "gcc")
CFLAGS = (*os.environ.get("COLLOCATE_CFLAGS", "-O1").split(), "-fPIC", "-shared")  # part of the key
NLP_FUNCTIONS = ("nlp_f", "nlp_g", "nlp_grad", "nlp_grad_f", "nlp_jac_g", "nlp_hess_l")
MODES = ("auto", "sync", "off")
_SUFFIX = ".so"
_SHAPE_SUFFIX = ".json"  # an NLP entry's sidecar (shape_path)
_PREFIXES = ("nlp", "fns")  # NLP entries, function libraries
_compiling: set[Path] = set()  # function libraries this process started a detached compile of
DEFAULT_MAX_BYTES = 512 * 1024 ** 2  # COLLOCATE_CACHE_MAX's default: a few hundred structures (about 1 MB each)
_PENDING = "pending-"  # prefix of a background compile's marker
_SIZE = re.compile(r"\s*(\d+(?:\.\d+)?)\s*([kKmMgGtT]?)i?[bB]?\s*")


_FORCED: list[str] = []  # forced_mode's stack


def mode() -> str:
    """The compile mode from ``$COLLOCATE_COMPILE`` (``auto``, ``sync`` or ``off``; unknown -> ``auto``),
    or the one :func:`forced_mode` sets (never where the environment says ``off``)."""
    m = os.environ.get("COLLOCATE_COMPILE", "auto").strip().lower()
    m = m if m in MODES else "auto"
    return _FORCED[-1] if _FORCED and m != "off" else m


@contextmanager
def forced_mode(m: str):
    """Compile in mode ``m`` inside the block (the service's prewarm: ``sync``, every structure a
    solve visits compiled before the first query); single-threaded callers only."""
    _FORCED.append(m)
    try:
        yield
    finally:
        _FORCED.pop()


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


def max_bytes() -> int | None:
    """The bound on the cache's total size from ``$COLLOCATE_CACHE_MAX`` (``None``: unbounded).

    ``512M``, ``2G``, ``1.5G``, ``800k`` or a number of bytes; ``0``, ``none``, ``off`` or
    ``unbounded`` for no bound; unset or unreadable: :data:`DEFAULT_MAX_BYTES`.
    """
    text = os.environ.get("COLLOCATE_CACHE_MAX")
    if text is None or not text.strip():
        return DEFAULT_MAX_BYTES
    if text.strip().lower() in ("none", "off", "unbounded"):
        return None
    match = _SIZE.fullmatch(text)
    if match is None:
        return DEFAULT_MAX_BYTES
    size = int(float(match.group(1)) * 1024 ** " kmgt".index(match.group(2).lower() or " "))
    return size or None


def _size(path: Path) -> int:
    """Bytes of an entry and its sidecar."""
    total = 0
    for f in (path, path.with_suffix(_SHAPE_SUFFIX)):
        try:
            total += f.stat().st_size
        except OSError:
            pass
    return total


def touch(path: Path) -> None:
    """Mark an entry used now (its modification time), for the least-recently-used bound."""
    try:
        os.utime(path)
    except OSError:
        pass


def evict(directory: Path | None = None, keep: tuple[Path, ...] = ()) -> list[Path]:
    """Delete the least recently used entries until their total fits :func:`max_bytes`.

    Args:
        directory: the cache directory (default: the configured one).
        keep: entries never deleted here (the one just compiled).

    Returns:
        The entries deleted, oldest first.
    """
    bound = max_bytes()
    if bound is None:
        return []
    used = []
    for path in entries(directory):
        try:
            used.append((path.stat().st_mtime, path, _size(path)))
        except OSError:  # another process removed it
            continue
    total = sum(size for _, _, size in used)
    gone = []
    for _, path, size in sorted(used, key=lambda row: row[0]):
        if total <= bound:
            break
        if path in keep:
            continue
        discard(path)
        total -= size
        gone.append(path)
    return gone


def note_pending(target: Path, pid: int, what: str) -> None:
    """Record a background compile of ``target`` (by process ``pid``), until it finishes."""
    marker = target.with_name(f"{_PENDING}{target.stem}.json")
    try:
        marker.write_text(json.dumps({"entry": target.name, "pid": pid, "what": what, "started": time.time()}))
    except OSError:
        pass


def _running(pid: int) -> bool:
    """True while process ``pid`` runs (a zombie, finished but not yet reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return True


def pending(directory: Path | None = None) -> list[dict]:
    """The background compiles still running: ``{entry, pid, what, seconds}`` each, oldest first.

    A marker whose entry exists or whose process is gone is removed.
    """
    d = directory or cache_dir()
    out = []
    for marker in sorted(d.glob(f"{_PENDING}*.json")) if d.is_dir() else []:
        try:
            data = json.loads(marker.read_text())
            entry, pid = d / str(data["entry"]), int(data["pid"])
        except (OSError, ValueError, KeyError, TypeError):
            marker.unlink(missing_ok=True)
            continue
        if entry.exists() or not _running(pid):
            marker.unlink(missing_ok=True)
            continue
        out.append({"entry": entry.name, "pid": pid, "what": str(data.get("what", "")),
                    "seconds": max(0.0, time.time() - float(data.get("started", time.time())))})
    return sorted(out, key=lambda row: -row["seconds"])


def info() -> dict:
    """What ``collocate cache info`` shows: the directory, its entries and their total size, the
    bound (``max_bytes``, ``None`` when unbounded) and the background compiles still running."""
    d = cache_dir()
    files = entries(d)
    existing = next((p for p in (d, *d.parents) if p.exists()), d)
    return {"dir": str(d), "writable": os.access(existing, os.W_OK), "mode": mode(), "compiler": COMPILER,
            "compiler_found": compiler_available(), "flags": " ".join(CFLAGS), "casadi": ca.__version__,
            "entries": len(files), "bytes": sum(_size(f) for f in files), "max_bytes": max_bytes(),
            "pending": pending(d)}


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
        proc = compile_entry(source, path, wait=now)
        if not now:
            if proc is not None:
                note_pending(path, proc.pid, "verification functions")
            return None
        if not path.exists():
            return None
        evict(directory, keep=(path,))
    try:
        out = {name: ca.external(name, str(path)) for name in names}
    except RuntimeError:
        discard(path)
        return None
    touch(path)
    return out


__all__ = ["forced_mode", "function_library", "mode", "cache_dir", "writable_dir", "digest", "entry_path", "generate",
           "compile_entry", "discard", "entries", "info", "clear", "max_bytes", "evict", "touch", "note_pending",
           "pending", "NLP_FUNCTIONS", "CFLAGS", "COMPILER", "DEFAULT_MAX_BYTES"]
