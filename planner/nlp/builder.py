"""``obtain(bound)``: the compiled NLP of a problem's structure, as acados_template makes its solver:
generate, build, load.

1. **Load**: the per-process :data:`~planner.nlp.compiled.CACHE` first, then the disk entry of
   the structure (:mod:`planner.nlp.store`): its shared library and the sidecar that holds its
   :class:`~planner.nlp.layout.Shape`, loaded in milliseconds without rebuilding the graph.
2. **Build**: a missing entry is built in memory (:func:`planner.nlp.compiled.build_nlp`) so the
   solve can start at once.
3. **Generate and compile**: the MX graph's C code is generated and compiled into the entry, now
   (``COLLOCATE_COMPILE=sync``, the service's prewarm) or by a detached process (``auto``) whose
   library replaces the in-memory NLP once it exists (:func:`refreshed`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
import uuid
from pathlib import Path
from typing import Callable

import casadi as ca

from planner.dynamics import Model
from planner.nlp.compiled import CACHE, CompiledNLP, DeadlineCallback, build_nlp, in_memory, make_compiled
from planner.nlp.graph import graph_of, point_function
from planner.nlp.key import SOURCE_DIGEST, StructureKey, scheme_of, structure_key
from planner.nlp.layout import Shape
from planner.nlp.store import (NLP_FUNCTIONS, _SHAPE_SUFFIX, compile_entry, compiler_available, digest, discard,
                               entry_path, evict, generate, mode, note_pending, touch, writable_dir)
from planner.problem import Bound, Problem, bind
from planner.transcription import Scheme


def entry_of(key: StructureKey, model: Model, scheme: Scheme, directory: Path | None = None) -> Path:
    """The library file of a structure: named by what its functions depend on (see :func:`digest`)."""
    point = point_function(key, model)
    return entry_path(digest(repr(key), repr(scheme.points), point.serialize(), SOURCE_DIGEST), directory)


def _load(key: StructureKey, scheme: Scheme, shape: Shape, path, solver_options: dict, started: float,
          store_shape: bool = False):
    """The NLP from a disk entry, or ``None`` (a corrupt or stale entry is deleted); with
    ``store_shape`` a loaded entry's sidecar is (re)written from ``shape``."""
    try:
        deadline = DeadlineCallback(shape.layout.size, shape.n_g, shape.n_p)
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
    touch(path)  # used now: the least recently used entries go first (COLLOCATE_CACHE_MAX)
    return make_compiled(key, scheme, shape, solver, x_full, started, "disk", str(path),
                                 solver_options=solver_options, deadline=deadline)


def shape_path(path: Path) -> Path:
    """The sidecar of an NLP entry: its :class:`planner.nlp.layout.Shape` as JSON."""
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
    return _load(key, scheme, graph_of(key, model, scheme, ca.MX).shape, path, solver_options, started,
                 store_shape=True)


def _compile_now(key: StructureKey, model: Model, scheme: Scheme, solver_options: dict, path: Path,
                 started: float) -> CompiledNLP | None:
    """Generate, compile and load the entry of a structure (``None`` when that fails)."""
    gr = graph_of(key, model, scheme, ca.MX)
    solver, x_full, _ = in_memory(key, gr, solver_options)
    w, p = gr.nlp["x"], gr.nlp["p"]
    functions = [ca.Function("nlp", [w, p], [gr.nlp["f"], gr.nlp["g"]], ["x", "p"], ["f", "g"]), x_full]
    functions += [solver.get_function(name) for name in NLP_FUNCTIONS]
    try:
        source = generate(functions, path.parent)
    except (OSError, RuntimeError):
        return None
    compile_entry(source, path, wait=True)
    if not path.exists():
        return None
    evict(path.parent, keep=(path,))
    return _load(key, scheme, gr.shape, path, solver_options, started, store_shape=True)


def load_or_build(key: StructureKey, model: Model, scheme: Scheme, solver_options: dict, wait: bool = False,
                  background: Callable[[Path], bool] | None = None) -> CompiledNLP:
    """The NLP of a structure from the disk cache, or built now.

    ``COLLOCATE_COMPILE=off`` (or no writable cache directory, or no compiler): the in-memory SX
    build of :func:`planner.nlp.compiled.build_nlp`.  A disk entry: loaded (a few ms).  A missing entry:
    ``sync`` (or ``wait``) compiles it now and loads it; ``auto`` builds the MX graph in memory
    for this process and calls ``background()`` to have another process compile the entry (the
    returned NLP's ``pending`` names it, so :func:`refreshed` can swap it in later).

    Why MX, not SX, while the library compiles: the library is generated from that MX graph, and
    CasADi's virtual machine evaluates it to the same bits as the compiled code, so a query
    answered before the compile finished and one answered after it end in the same local optimum
    (from the SX expression they did not: random acrobot starts ended in 57.41 against 61.37 and
    51.57 against 64.00, docs/engineering/performance.md).  It is also the faster first solve where iterations
    are few (the MX graph builds in 0.09-0.15 s against SX's 0.2-0.5 s; each iteration is slower).

    Args:
        wait: compile a missing entry now (the service's prewarm).
        background: starts a detached compile of this structure into the entry it is given;
            returns False when it could not.
    """
    m = mode()
    # fatrop's stage-wise form is lifted from the SX graph: built in memory only, like "off"
    directory = writable_dir() if m != "off" and key.solver != "fatrop" and compiler_available() else None
    if directory is None:
        return build_nlp(key, model, scheme, solver_options, "sx")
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
    nlp = build_nlp(key, model, scheme, solver_options, "mx" if compiling else "sx")
    if compiling and background(path):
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


def obtain(bound: Bound, wait: bool = False, mesh: bool = False) -> tuple[CompiledNLP, bool]:
    """The compiled NLP of a problem's structure, from the caches or built now: ``(nlp, cache hit)``.

    The per-process cache first, then the disk cache (:func:`planner.nlp.builder.load_or_build`); an NLP
    solved in memory while its library was compiling is swapped for the library once it exists.

    Args:
        wait: compile a missing disk entry now instead of in the background (prewarm).
        mesh: the interval fractions are NLP parameters (a refinement round's non-uniform mesh);
            else the uniform mesh's structure, shared with a fixed-mesh solve of the same problem.
    """
    scheme = scheme_of(bound)
    key, opts = structure_key(bound, scheme, mesh)
    nlp, hit = CACHE.get(key, lambda: load_or_build(key, bound.model, scheme, opts, wait=wait,
                                                    background=lambda path: _compile_elsewhere(bound.problem, path,
                                                                                               mesh)))
    if hit and nlp.pending is not None:
        newer = refreshed(nlp, bound.model)
        if newer is not nlp:
            CACHE.put(key, newer)
            nlp = newer
    return nlp, hit


def _compile_elsewhere(problem, target: Path, mesh: bool = False) -> bool:
    """Start a detached process that compiles this problem's structure (``mesh``: the refinement
    rounds' one, see :func:`obtain`) into the disk cache entry ``target`` (marked pending there
    until it exists: :func:`planner.nlp.store.pending`).

    It outlives this process; a model registered only in this process's Python is unknown there,
    so its structure is not compiled (the service's prewarm compiles such models in-process).
    """
    env = dict(os.environ, COLLOCATE_COMPILE="sync")
    code = "from planner.nlp.builder import compile_from_stdin; compile_from_stdin()"
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=env, start_new_session=True)
        proc.stdin.write(json.dumps({"problem": problem.to_data(), "mesh": bool(mesh)}).encode())
        proc.stdin.close()
    except OSError:
        return False
    note_pending(target, proc.pid, f"NLP of {problem.name}")
    return True


def compile_from_stdin() -> None:
    """The detached compile: read ``{"problem": ..., "mesh": ...}`` from stdin and compile that
    structure (no solve)."""
    data = json.loads(sys.stdin.read())
    obtain(bind(Problem.model_validate(data["problem"])), wait=True, mesh=bool(data.get("mesh")))


__all__ = ["obtain", "load_or_build", "refreshed", "entry_of", "shape_path", "compile_from_stdin"]
