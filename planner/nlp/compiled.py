"""A built NLP: its IPOPT solver, the deadline callback, and the per-process cache of built NLPs."""

from __future__ import annotations

import contextlib
import contextvars
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca

from planner.dynamics import Model
from planner.nlp.graph import Graph, graph_of
from planner.nlp.key import StructureKey
from planner.nlp.layout import Grid, Layout, Shape
from planner.nlp.stagewise import NotStagewise, StagewiseSolver
from planner.errors import ProblemError
from planner.transcription import Scheme


class DeadlineCallback(ca.Callback):
    """IPOPT's per-iteration callback: stops the solve once ``deadline`` (time.monotonic) passes,
    or after ``max_iter`` iterations when that is set (a screening solve of ``solver.screen``).

    Both are set before each call (:meth:`arm`), so one compiled solver serves any time budget
    and iteration cap (neither is a solver option, so neither is part of the cache key).
    """

    def __init__(self, nx: int, ng: int, np_: int) -> None:
        ca.Callback.__init__(self)
        self._sizes = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "lam_p": np_, "f": 1}
        self.deadline = float("inf")
        self.expired = False
        self.max_iter: int | None = None
        self.capped = False  # stopped by max_iter
        self._calls = 0
        self.construct("deadline", {})

    def arm(self, deadline: float, max_iter: int | None = None) -> None:
        """Set the deadline and the iteration cap of the next solve."""
        self.deadline, self.max_iter = deadline, max_iter
        self.expired = self.capped = False
        self._calls = 0

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "stop"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = self._sizes.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.dense(n) if n else ca.Sparsity(0, 0)

    def eval(self, arg):
        if time.monotonic() > self.deadline:
            self.expired = True
            return [1]
        self._calls += 1  # IPOPT calls it at iteration 0, 1, ...
        if self.max_iter is not None and self._calls > self.max_iter:
            self.capped = True
            return [1]
        return [0]


@dataclass
class CompiledNLP:
    """A built NLP: the IPOPT solver Function and what is needed to fill and read it."""

    key: StructureKey
    solver: ca.Function
    layout: Layout
    grid: Grid
    scheme: Scheme
    n_g: int
    g_blocks: dict[str, slice]
    build_time: float
    n_params: int
    deadline: DeadlineCallback
    x_full: ca.Function  # (w, p) -> states at every grid point (nx, M)
    source: str = "sx"  # sx / mx: built in this process; disk: loaded from the disk cache
    pending: Path | None = None  # the disk entry a background compiler is writing
    solver_options: dict = field(default_factory=dict)
    recipe: object = None  # what nlpsol was made from: the graph dict or the library path
    _warm: ca.Function | None = field(default=None, repr=False)

    def warm_solver(self, warm_options: dict) -> ca.Function:
        """A second solver of the same NLP with warm-start options, made once and kept.

        IPOPT's options are fixed when a solver is made, so a primal-dual warm start (its own
        barrier start ``mu_init``) needs its own solver; it shares the deadline callback.  From a
        library it loads the same compiled functions; from an in-memory graph it is given the
        first solver's NLP and derivative functions (gradient, constraint Jacobian, Lagrangian
        Hessian), which CasADi would otherwise derive again: 0.3 s instead of 0.9 s for the
        acrobot at N = 100 (only the multiplier read-out ``nlp_grad`` is still derived).
        """
        if self.key.solver == "fatrop":  # no warm-start options: the same solver, from the given point
            return self.solver
        if self._warm is None:
            opts = dict(self.solver_options, **warm_options, iteration_callback=self.deadline)
            recipe = self.recipe
            if isinstance(recipe, dict) and self.key.solver == "ipopt":
                recipe = self.solver.oracle()
                opts.update(grad_f=self.solver.get_function("nlp_grad_f"), jac_g=self.solver.get_function("nlp_jac_g"),
                            hess_lag=self.solver.get_function("nlp_hess_l"))
            self._warm = ca.nlpsol("collocation_warm", self.key.solver, recipe, opts)
        return self._warm


def make_compiled(key, scheme, shape: Shape, solver, x_full, started: float, source: str, recipe,
                  solver_options=None, deadline=None) -> CompiledNLP:
    """The :class:`CompiledNLP` of a structure's shape and its solver (``build_time`` counts from
    ``started``; ``recipe``: the graph dict or the library path the solver was made from)."""
    return CompiledNLP(key=key, solver=solver, layout=shape.layout, grid=shape.grid, scheme=scheme, n_g=shape.n_g,
                       g_blocks=shape.g_blocks, build_time=time.perf_counter() - started,
                       n_params=shape.n_p, deadline=deadline, x_full=x_full, source=source,
                       solver_options=solver_options or {}, recipe=recipe)


def build_nlp(key: StructureKey, model: Model, scheme: Scheme, solver_options: dict, graph: str = "sx") -> CompiledNLP:
    """Assemble the NLP of a structure (see the module docstring) and create its solver in memory.

    Args:
        key: the structure.
        model: any model of that structure (its parameter values are not used).
        scheme: the collocation scheme.
        solver_options: nlpsol options.
        graph: ``sx``: one scalar expression (the fastest to evaluate uncompiled; its build grows
            with N); ``mx``: mapped functions (a build that does not grow with N, the form that is
            compiled to disk, see :func:`planner.nlp.builder.load_or_build`).
    """
    started = time.perf_counter()
    gr = graph_of(key, model, scheme, ca.SX if graph == "sx" else ca.MX)
    solver, x_full, deadline = in_memory(key, gr, solver_options)
    return make_compiled(key, scheme, gr.shape, solver, x_full, started, graph, gr.nlp, solver_options=solver_options,
                         deadline=deadline)


def in_memory(key: StructureKey, gr: Graph, solver_options: dict):
    """``(solver, x_full, deadline callback)`` of a graph, evaluated by CasADi's virtual machine
    (fatrop: :class:`planner.nlp.stagewise.StagewiseSolver`, which takes no callback).

    Raises:
        ProblemError: ``solver.name`` is fatrop and the graph is not stage-wise.
    """
    w, p = gr.nlp["x"], gr.nlp["p"]
    deadline = DeadlineCallback(gr.layout.size, int(gr.nlp["g"].numel()), int(p.numel()))
    if key.solver == "fatrop":
        if not ca.has_nlpsol("fatrop"):
            raise ProblemError("solver.name", f"this CasADi ({ca.__version__}) has no fatrop plugin; use "
                                              "solver.name = \"ipopt\"")
        try:
            solver = StagewiseSolver(gr, solver_options)
        except NotStagewise as exc:
            raise ProblemError("solver.name", f"fatrop solves stage-wise NLPs only, and this problem's is not "
                                              f"({exc}); use solver.name = \"ipopt\"") from exc
    else:
        solver = ca.nlpsol("collocation", key.solver, gr.nlp, dict(solver_options, iteration_callback=deadline))
    return solver, ca.Function("x_full", [w, p], [gr.X]), deadline


_SOLVE: contextvars.ContextVar[object | None] = contextvars.ContextVar("collocate_solve", default=None)


@contextlib.contextmanager
def one_solve():
    """The extent of one solve (:func:`planner.solve.solve`): an NLP built within it and reused
    by the same solve (the full mesh after a coarse start of the same size, a refinement round on
    an earlier round's structure) is not a cache hit, so ``stats.cache_hit`` says only whether the
    structure came from a cache before this solve began."""
    token = _SOLVE.set(object())
    try:
        yield
    finally:
        _SOLVE.reset(token)


class NLPCache:
    """A per-process LRU cache of compiled NLPs (thread-safe)."""

    def __init__(self, maxsize: int = 32) -> None:
        self.maxsize = maxsize
        self._items: OrderedDict[StructureKey, CompiledNLP] = OrderedDict()
        self._built_in: dict[StructureKey, object | None] = {}  # the solve (one_solve) that built each entry
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: StructureKey, build) -> tuple[CompiledNLP, bool]:
        """The NLP of ``key``, built with ``build()`` on a miss; returns ``(nlp, hit)``, ``hit``
        False for an entry the current solve built itself (see :func:`one_solve`)."""
        current = _SOLVE.get()
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                self.hits += 1
                return self._items[key], current is None or self._built_in.get(key) is not current
        nlp = build()
        with self._lock:
            self.misses += 1
            self._items[key] = nlp
            self._built_in[key] = current
            while len(self._items) > self.maxsize:
                old, _ = self._items.popitem(last=False)
                self._built_in.pop(old, None)
        return nlp, False

    def put(self, key: StructureKey, nlp: CompiledNLP) -> None:
        """Replace the entry of ``key`` (a background compile finished)."""
        with self._lock:
            self._items[key] = nlp

    def clear(self) -> None:
        """Forget every compiled NLP."""
        with self._lock:
            self._items.clear()
            self._built_in.clear()


CACHE = NLPCache()


__all__ = ["DeadlineCallback", "CompiledNLP", "make_compiled", "build_nlp", "in_memory", "NLPCache", "CACHE",
           "one_solve"]
