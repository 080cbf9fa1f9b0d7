"""The collocation NLP lifted to the stage-wise form a Riccati-based solver (fatrop) takes.

The collocation graph (:mod:`planner.nlp.graph`) holds its variables in blocks (every state, then
every effort, ...), and an interval's rows reach both of its mesh points.  fatrop solves
``min sum_k l_k(x_k, u_k)`` subject to ``x_{k+1} = F_k(x_k, u_k)`` and stage-wise path rows, with
the Lagrangian's Hessian block-diagonal by stage.  :func:`lift` writes the same NLP in that form
without touching the graph's rows:

- stage k's state ``x_k`` is ``[T_k, the variables at mesh point k]`` (``T_k``: the final time,
  copied from stage to stage, when it is free; a fixed one is a parameter);
- stage k's control ``u_k`` is ``[the variables inside interval k, a copy of those at mesh point
  k + 1]``;
- stage k's gap rows are ``x_{k+1} - [T_k, the copy]`` (fatrop's ``x_{k+1} - F(x_k, u_k)``),
  then its path rows: every row of the graph whose variables lie in interval k, read on the copy
  where they touch mesh point k + 1 (a row on mesh point k + 1 alone belongs to stage k + 1);
- the objective is split into its summands, each read the same way on its interval.

The lifted NLP has the same solutions; a row's multiplier is the graph row's.  Every shipped
constraint block and cost term is stage-wise (jerk rows and via-points sit in one interval or on one
mesh point, the L1 cost's slacks are per point); a graph whose rows or objective couple two
intervals (a row tying the first state to the last, a whole-trajectory variable) is not, and
:func:`analyse` raises :class:`NotStagewise` naming the row.
:class:`StagewiseSolver` is called like the graph's IPOPT ``nlpsol`` (standard-layout arguments
and results), so the rest of the pipeline does not know which solver ran.
"""

from __future__ import annotations

import os
import tempfile
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.nlp.graph import Graph

_CWD = threading.Lock()  # casadi's fatrop interface saves nlp_hess_l.casadi to the working directory


class NotStagewise(ValueError):
    """The graph has a row, a summand or a variable that couples two intervals."""


@dataclass
class Lifted:
    """A graph's stage-wise form and the maps between it and the graph's layout.

    Attributes:
        nlp: ``{"x", "p", "f", "g"}`` (SX) of the stage-wise NLP.
        source: for each stage-wise variable, the graph variable it holds (a copy, or the final
            time at every stage, holds the same graph variable as its original).
        home: the stage-wise variables that are originals (where a graph variable's value,
            bounds and multiplier live), shape (n_graph_vars,), -1 for a fixed final time.
        original: per stage-wise variable, whether it is an original (else a copy: unbounded).
        rows: for each stage-wise row, the graph row it is (-1: a gap row).
        structure: fatrop's ``N``, ``nx``, ``nu``, ``ng``.
        T_index: the final time's graph variable.
        fixed_T: the final time is the stage-wise NLP's last parameter.
    """

    nlp: dict
    source: np.ndarray
    home: np.ndarray
    original: np.ndarray
    rows: np.ndarray
    structure: dict
    T_index: int
    fixed_T: bool


def _grid_of_variables(gr: Graph) -> np.ndarray:
    """Each graph variable's grid point (-1: the final time): the states' columns are grid points
    (the compressed form's are the mesh points, ``Layout.columns``), every other block but ``T``
    has a column per collocation point (efforts, accelerations, the L1 cost's slacks).

    Raises:
        NotStagewise: a block that is neither (a whole-trajectory variable).
    """
    lay, grid = gr.layout, gr.grid
    out = np.full(lay.size, -2, dtype=int)
    for name, (start, (rows, cols)) in lay.blocks.items():
        if name == "T":
            out[start] = -1
            continue
        if name == "X":
            cols_grid = lay.columns.get("X", np.arange(cols))
        elif cols == len(grid.f_grid):
            cols_grid = grid.f_grid
        else:
            raise NotStagewise(f"the variable block {name!r} ({rows} x {cols}) is not a per-point variable")
        out[start:start + rows * cols] = np.repeat(np.asarray(cols_grid, dtype=int), rows)
    return out


def _summands(expr: ca.SX, w_points: ca.SX) -> list[ca.SX]:
    """The additive terms of a scalar SX expression: sums are split, and a product or quotient of
    a compound expression and a factor that depends on no per-point variable (a weight, the final
    time, the interval count) is split with that factor distributed over its terms."""
    points = {w_points[i].element_hash() for i in range(int(w_points.numel()))}

    def pointwise(c: ca.SX) -> bool:
        return any(s.element_hash() in points for s in ca.symvar(c))

    def compound(c: ca.SX) -> bool:
        return any(c.is_op(op) for op in (ca.OP_ADD, ca.OP_SUB, ca.OP_NEG, ca.OP_MUL, ca.OP_DIV))

    def times(factor, c: ca.SX) -> ca.SX:
        return c if factor is None else factor * c

    def scaled(e: ca.SX, sign: float, factor) -> ca.SX:
        e = times(factor, e)
        return e if sign > 0 else -e

    out: list[ca.SX] = []
    stack = [(expr, 1.0, None)]
    while stack:
        e, sign, factor = stack.pop()
        if e.is_op(ca.OP_ADD) or e.is_op(ca.OP_SUB):
            stack.append((e.dep(0), sign, factor))
            stack.append((e.dep(1), -sign if e.is_op(ca.OP_SUB) else sign, factor))
        elif e.is_op(ca.OP_NEG):
            stack.append((e.dep(0), -sign, factor))
        elif e.is_op(ca.OP_MUL) or e.is_op(ca.OP_DIV):
            a, b = e.dep(0), e.dep(1)
            if compound(a) and not pointwise(b):  # (sum) * weight, (sum) / N
                stack.append((a, sign, times(factor, b if e.is_op(ca.OP_MUL) else 1 / b)))
            elif e.is_op(ca.OP_MUL) and compound(b) and not pointwise(a):  # weight * (sum)
                stack.append((b, sign, times(factor, a)))
            else:
                out.append(scaled(e, sign, factor))
        elif not (e.is_constant() and float(e) == 0.0):
            out.append(scaled(e, sign, factor))
    return out


def _stages_of(sp: ca.Sparsity, var_grid: np.ndarray, knots: np.ndarray, what: str) -> np.ndarray:
    """The stage of each row of a Jacobian sparsity (rows of ``what``): the interval its variables
    lie in, or the mesh point when it touches only that one."""
    n_rows = sp.size1()
    rows, cols = (np.asarray(a, dtype=int) for a in sp.get_triplet())
    g = var_grid[cols]
    keep = g >= 0
    lo = np.full(n_rows, np.iinfo(int).max)
    hi = np.full(n_rows, -1)
    np.minimum.at(lo, rows[keep], g[keep])
    np.maximum.at(hi, rows[keep], g[keep])
    N = len(knots) - 1
    stage = np.zeros(n_rows, dtype=int)
    has = hi >= 0
    stage[has] = np.searchsorted(knots, lo[has], side="right") - 1
    stage = np.minimum(stage, N)
    end = np.where(stage < N, knots[np.minimum(stage + 1, N)], knots[N])
    bad = np.flatnonzero(has & (hi > end))
    if bad.size:
        r = int(bad[0])
        raise NotStagewise(f"{what} {r} reaches from grid point {lo[r]} to {hi[r]}, across a mesh point")
    return stage


@dataclass
class Analysis:
    """Which stage each graph variable, row and objective summand belongs to (:func:`analyse`)."""

    var_grid: np.ndarray
    T_index: int
    knots: np.ndarray
    row_stage: np.ndarray
    terms: list
    term_stage: np.ndarray


def analyse(gr: Graph) -> Analysis:
    """The stages of a collocation graph's variables, rows and objective summands.

    Raises:
        NotStagewise: a variable block, a row or an objective summand couples intervals.
    """
    w, J, g = gr.nlp["x"], gr.nlp["f"], gr.nlp["g"]
    var_grid = _grid_of_variables(gr)
    T_index = int(np.flatnonzero(var_grid == -1)[0])
    knots = np.append(gr.grid.state_idx[:, 0], gr.grid.M - 1).astype(int)
    row_stage = _stages_of(ca.jacobian_sparsity(g, w), var_grid, knots, "constraint row")
    terms = _summands(J, w[np.flatnonzero(var_grid >= 0).tolist()])
    term_stage = (_stages_of(ca.jacobian_sparsity(ca.vertcat(*terms), w), var_grid, knots, "objective term")
                  if terms else np.zeros(0, dtype=int))
    return Analysis(var_grid, T_index, knots, row_stage, terms, term_stage)


def lift(gr: Graph, fixed_T: bool, an: Analysis | None = None) -> Lifted:
    """The stage-wise form of a collocation graph (SX); see the module docstring.

    Raises:
        NotStagewise: a variable block, a row or an objective summand couples intervals.
    """
    an = analyse(gr) if an is None else an
    w, p, g = gr.nlp["x"], gr.nlp["p"], gr.nlp["g"]
    var_grid, T_index, knots = an.var_grid, an.T_index, an.knots
    N = len(knots) - 1
    at = [np.flatnonzero(var_grid == knots[k]) for k in range(N + 1)]
    inside = [np.flatnonzero((var_grid > knots[k]) & (var_grid < knots[k + 1])) for k in range(N)]
    nT = 0 if fixed_T else 1

    # the stage-wise variables, stage by stage: [T_k, point k] then [inside k, copy of point k + 1]
    source: list[np.ndarray] = []
    is_home: list[np.ndarray] = []
    nx, nu = [], []
    for k in range(N + 1):
        x_part = np.concatenate([[T_index] * nT, at[k]]).astype(int)
        source.append(x_part)
        is_home.append(np.concatenate([[k == 0] * nT, [True] * len(at[k])]).astype(bool))
        nx.append(len(x_part))
        if k < N:
            u_part = np.concatenate([inside[k], at[k + 1]]).astype(int)
            source.append(u_part)
            is_home.append(np.concatenate([[True] * len(inside[k]), [False] * len(at[k + 1])]).astype(bool))
            nu.append(len(u_part))
        else:
            nu.append(0)
    src = np.concatenate(source)
    homes = np.concatenate(is_home)
    v = ca.SX.sym("v", len(src))
    pT = ca.SX.sym("T", 1 if fixed_T else 0)
    home = np.full(gr.layout.size, -1, dtype=int)
    home[src[homes]] = np.flatnonzero(homes)
    offsets = np.concatenate([[0], np.cumsum([a + b for a, b in zip(nx, nu)])]).astype(int)
    ext = ca.vertcat(v, pT)  # a fixed final time reads the parameter (index len(src))

    def view(k: int) -> ca.SX:
        """Stage k's reading of the graph's variables: its own slots, the copy for mesh point k + 1."""
        slots = home.copy()
        if k < N:
            copy = offsets[k] + nx[k] + len(inside[k])
            slots[at[k + 1]] = copy + np.arange(len(at[k + 1]))
        slots[T_index] = len(src) if fixed_T else offsets[k]
        return ext[slots.tolist()]

    g_parts, rows, f_total = [], [], 0
    for k in range(N + 1):
        mine = np.flatnonzero(an.row_stage == k)
        own = [an.terms[i] for i in np.flatnonzero(an.term_stage == k)]
        exprs = [g[mine.tolist()] if mine.size else ca.SX(0, 1), ca.sum1(ca.vertcat(*own)) if own else ca.SX(0)]
        gk, fk = ca.substitute(exprs, [w], [view(k)])
        if k < N:
            o, o1 = offsets[k], offsets[k + 1]
            copy = v[o + nx[k] + len(inside[k]):o + nx[k] + nu[k]]
            g_parts.append(v[o1:o1 + nx[k + 1]] - ca.vertcat(*([v[o]] * nT), copy))
            rows.append(np.full(nx[k + 1], -1))
        g_parts.append(gk)
        rows.append(mine)
        f_total = f_total + fk
    ng = [int(np.sum(an.row_stage == k)) for k in range(N + 1)]
    nlp = {"x": v, "p": ca.vertcat(p, pT), "f": f_total, "g": ca.vertcat(*g_parts)}
    return Lifted(nlp=nlp, source=src, home=home, original=homes, rows=np.concatenate(rows).astype(int),
                  structure={"N": N, "nx": nx, "nu": nu, "ng": ng}, T_index=T_index, fixed_T=fixed_T)


# fatrop's return flag in IPOPT's words (planner.collocation.attempts.status_of); 4 is what an
# infeasible problem (x0 + x1 = 5 in [0, 1]^2) returns
_FATROP_STATUS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded", 4: "Infeasible_Problem_Detected"}


def fatrop_status(flag: int) -> str:
    """fatrop's return flag as an IPOPT return status (another flag keeps its number)."""
    return _FATROP_STATUS.get(int(flag), f"fatrop return flag {int(flag)}")


class StagewiseSolver:
    """fatrop on a lifted graph, called like the graph's own ``nlpsol``: ``solver(x0=, lbx=, ubx=,
    lbg=, ubg=, p=, lam_x0=, lam_g0=)`` in the graph's layout, and ``stats()``.

    A free and a fixed final time are two stage-wise NLPs (a fixed one is a parameter, not a state
    with equal bounds); each is lifted and made at its first use.
    """

    def __init__(self, gr: Graph, options: dict) -> None:
        self._graph = gr
        self._analysis = analyse(gr)  # a graph that is not stage-wise fails here, when it is built
        self._options = dict(options)
        self._made: dict[bool, tuple[Lifted, ca.Function]] = {}
        self._stats: dict = {}
        self._lock = threading.Lock()

    def lifted(self, fixed_T: bool) -> tuple[Lifted, ca.Function]:
        """The lifted NLP and its fatrop solver (made once per fixed / free final time)."""
        with self._lock:
            if fixed_T not in self._made:
                lf = lift(self._graph, fixed_T, self._analysis)
                opts = {"structure_detection": "manual", "print_time": False, **lf.structure,
                        "fatrop": self._options}
                with _CWD:
                    here = os.getcwd()
                    with tempfile.TemporaryDirectory(prefix="collocate-fatrop-") as d:
                        os.chdir(d)
                        try:
                            solver = ca.nlpsol("collocation_fatrop", "fatrop", lf.nlp, opts)
                        finally:
                            os.chdir(here)
                self._made[fixed_T] = (lf, solver)
            return self._made[fixed_T]

    def __call__(self, *, x0, lbx, ubx, lbg, ubg, p, lam_x0=None, lam_g0=None) -> dict:
        x0, lbx, ubx = (np.asarray(a, dtype=float).ravel() for a in (x0, lbx, ubx))
        lbg, ubg, p = (np.asarray(a, dtype=float).ravel() for a in (lbg, ubg, p))
        T = self._analysis.T_index
        lf, solver = self.lifted(bool(lbx[T] == ubx[T]))
        src, rows = lf.source, lf.rows
        copies = ~lf.original
        lo, hi = lbx[src].copy(), ubx[src].copy()
        lo[copies], hi[copies] = -np.inf, np.inf
        gap = rows < 0
        lg = np.where(gap, 0.0, lbg[np.maximum(rows, 0)])
        ug = np.where(gap, 0.0, ubg[np.maximum(rows, 0)])
        ps = np.concatenate([p, [lbx[lf.T_index]]]) if lf.fixed_T else p
        args = dict(x0=x0[src], lbx=lo, ubx=hi, lbg=lg, ubg=ug, p=ps)
        if lam_g0 is not None:
            args["lam_g0"] = np.where(gap, 0.0, np.asarray(lam_g0, dtype=float).ravel()[np.maximum(rows, 0)])
        if lam_x0 is not None:
            lx = np.zeros(len(src))
            lx[~copies] = np.asarray(lam_x0, dtype=float).ravel()[src[~copies]]
            args["lam_x0"] = lx
        res = solver(**args)
        st = dict(solver.stats())
        vx = np.asarray(res["x"]).ravel()
        n_w = len(x0)
        x = np.array(lbx, dtype=float)
        homed = lf.home >= 0
        x[homed] = vx[lf.home[homed]]
        lam_x = np.zeros(n_w)
        lam_x[homed] = np.asarray(res["lam_x"]).ravel()[lf.home[homed]]
        lam_p = np.asarray(res["lam_p"]).ravel()
        if lf.fixed_T:  # a fixed final time's bound multiplier is the parameter's: -dL/dT either way
            lam_x[lf.T_index] = lam_p[-1]
        lam_g = np.zeros(len(lbg))
        g = np.zeros(len(lbg))
        own = ~gap
        lam_g[rows[own]] = np.asarray(res["lam_g"]).ravel()[own]
        g[rows[own]] = np.asarray(res["g"]).ravel()[own]
        flag = int(st.get("fatrop", {}).get("return_flag", -1))
        st["return_status"] = fatrop_status(flag)
        st["success"] = flag == 0
        self._stats = st
        return {"x": ca.DM(x), "f": res["f"], "g": ca.DM(g), "lam_x": ca.DM(lam_x), "lam_g": ca.DM(lam_g),
                "lam_p": ca.DM(lam_p[:len(p)])}

    def stats(self) -> dict:
        """The last solve's statistics (``return_status`` in IPOPT's words where one fits)."""
        return dict(self._stats)


__all__ = ["NotStagewise", "Analysis", "Lifted", "analyse", "lift", "fatrop_status", "StagewiseSolver"]
