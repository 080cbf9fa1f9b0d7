"""The symbolic collocation NLP of a structure (:class:`~planner.nlp.key.StructureKey`).

Everything that is not structure (boundary states, limit values, final-time bounds, cost
weights, model parameters, and with ``StructureKey.mesh`` the interval fractions of a refined
mesh) enters as variable bounds, constraint bounds or NLP parameters, so a repeated query only
calls IPOPT.

Decision variables are held in named blocks (:class:`Layout`), never decoded by stride:

- ``X`` (nx, M): states at every grid point (mesh points and interior points),
- ``U`` (nu, Mf): actuator efforts at the collocation points,
- ``Z`` (nq, Mf): accelerations at the collocation points (implicit dynamics only),
- ``T``: final time (fixed problems give it equal bounds).

Dynamics, implicit: ``x' = [qd, z]`` with ``ID(q, qd, z) - B u = 0`` at every point (no mass
matrix solve in the graph).  Explicit: ``x' = [qd, FD(q, qd, u)]`` (a symbolic linear solve).

One graph (:func:`graph_of`), two forms: an SX expression (built in memory, its symbolic
derivatives grow with N) and an MX graph of the per-point function mapped over the mesh (its
size does not grow with N), which :mod:`planner.nlp.store` compiles to a shared library once per
structure and machine (:mod:`planner.nlp.builder`).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.terms.constraints import add_variables, constraint_rows
from planner.terms.costs import Point, Totals, objective, parameter_slices, running_features
from planner.dynamics import Model
from planner.nlp.key import StructureKey
from planner.nlp.layout import Grid, Layout, Shape
from planner.transcription import Scheme


def _bern_rows(matrix: np.ndarray, skip_units: bool) -> np.ndarray:
    """Rows of a Bernstein map that are not already a plain decision value (unit rows)."""
    keep = []
    for i, row in enumerate(matrix):
        is_unit = np.count_nonzero(np.abs(row) > 1e-12) == 1 and abs(row.max() - 1.0) < 1e-12
        if not (skip_units and is_unit) and np.any(np.abs(row) > 1e-12):
            keep.append(i)
    return np.array(keep, dtype=int)


def _cols(start: int, stride: int, count: int) -> slice:
    """Columns ``start, start + stride, ...`` (``count`` of them)."""
    return slice(start, start + stride * (count - 1) + 1, stride)


def _interleave(a, b):
    """Columns a0, b0, a1, b1, ..., a_N from a (r, N + 1) and b (r, N)."""
    r, n = b.shape
    if r == 0:
        return type(a)(0, 2 * n + 1)
    return ca.horzcat(ca.reshape(ca.vertcat(a[:, :-1], b), r, 2 * n), a[:, -1])


def point_times(f_times: np.ndarray, T, fractions, N: int):
    """The times of the collocation points, shape (1, Mf): ``T (c_k + f_k s)`` for a point at local
    time ``s`` of interval ``k``, with ``f`` the interval fractions (``fractions``, an (N, 1) NLP
    parameter, or ``None`` for the uniform mesh) and ``c_k`` their cumulative sum.

    Args:
        f_times: the points' times in units of the mean interval ``T / N`` (``k + s``), shape (Mf,).
    """
    if fractions is None:
        return ca.DM(f_times).T * (T / N)
    k = np.minimum(np.floor(np.asarray(f_times) + 1e-12).astype(int), N - 1)
    s = np.asarray(f_times) - k
    cum = ca.vertcat(0, ca.cumsum(fractions))
    return T * (cum[k.tolist()] + fractions[k.tolist()] * ca.DM(s)).T


@dataclass
class Graph:
    """The symbolic NLP of a structure (SX or MX), before any solver is made of it."""

    nlp: dict
    layout: Layout
    grid: Grid
    g_blocks: dict[str, slice]
    X: object  # states at every grid point (nx, M)
    point: ca.Function  # the per-point function mapped over the mesh

    @property
    def shape(self) -> Shape:
        """Its layout, grid, constraint blocks and sizes (what a loaded library needs besides its functions)."""
        return Shape(layout=self.layout, grid=self.grid, g_blocks=self.g_blocks, n_g=int(self.nlp["g"].numel()),
                     n_p=int(self.nlp["p"].numel()), x_shape=tuple(int(v) for v in self.X.shape))


def point_function(key: StructureKey, model: Model) -> ca.Function:
    """One collocation point: ``(x, u, z, p) -> (x', path equalities, running integrands, qdd)``.

    The running integrands are the registry's (:func:`planner.terms.costs.cost_terms`), in order; a
    term undefined for the model's kind is 0 (its weight is refused by the problem check).
    """
    nq, nu, nx = model.nq, model.nu, model.nx
    mech = model.mechanical
    implicit = mech and key.dynamics == "implicit"
    nz = nq if implicit else 0
    xs, us, zs = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("z", nz)
    ps = ca.SX.sym("p", len(model.param_values))
    if mech:
        q_s, qd_s = xs[:nq], xs[nq:]
        if implicit:
            acc_s = zs
            path_s = model.f_inverse_dynamics(q_s, qd_s, zs, ps) - ca.DM(model.B) @ us
        else:
            acc_s = model.f_forward_dynamics(q_s, qd_s, us, ps)
            path_s = ca.SX.zeros(0, 1)
        f_s = ca.vertcat(qd_s, acc_s)
        pt = Point(x=xs, u=us, q=q_s, qd=qd_s, qdd=acc_s)
    else:
        acc_s = ca.SX.zeros(0, 1)
        path_s = ca.SX.zeros(0, 1)
        f_s = model.f_ode(xs, us, ps)
        pt = Point(x=xs, u=us, q=xs, qd=ca.SX.zeros(0, 1), qdd=ca.SX.zeros(0, 1))
    kind = model.kind
    costs_s = running_features(pt, kind, model, key.cost_terms)  # in registry order (planner.terms.costs)
    return ca.Function("point", [xs, us, zs, ps], [f_s, path_s, costs_s, acc_s])


def graph_of(key: StructureKey, model: Model, scheme: Scheme, Sym) -> Graph:
    """The NLP of a structure as one SX expression or as an MX graph of mapped functions.

    The model's dynamics enter once, as a per-point function mapped over every collocation
    point; defects, limit rows and the quadrature are strided column slices, so the graph has
    a few dozen operations whatever N is.
    """
    N = key.N
    grid = Grid.make(scheme, N)
    nq, nu, nx = model.nq, model.nu, model.nx
    mech = model.mechanical
    implicit = mech and key.dynamics == "implicit"
    nz = nq if implicit else 0
    Mf = len(grid.f_grid)
    compressed = key.compressed
    if compressed and scheme.name != "hermite_simpson":
        raise ValueError("the compressed form exists for hermite_simpson only")
    layout = Layout()
    layout.add("X", nx, N + 1 if compressed else grid.M, grid.state_idx[:, 0].tolist() + [grid.M - 1] if compressed else None)
    layout.add("U", nu, Mf)
    if nz:
        layout.add("Z", nz, Mf)
    layout.add("T", 1, 1)
    added = add_variables(layout, key.extras, model, Mf)
    w = Sym.sym("w", layout.size)
    p_model = Sym.sym("p_model", len(model.param_values))
    p_cost = Sym.sym("p_cost", max(sl.stop for sl in parameter_slices(model).values()))
    p_mesh = Sym.sym("p_mesh", N if key.mesh else 0)
    p = ca.vertcat(p_model, p_cost, p_mesh)
    X, U, T = layout.view(w, "X"), layout.view(w, "U"), layout.view(w, "T")
    h = T / N  # the mean interval (the interval of a uniform mesh)
    h_row = T * p_mesh.T if key.mesh else None  # (1, N): each interval's length

    def times_h(block):
        """``h_k * block[:, k]`` for a (rows, N) block (one column per interval)."""
        if h_row is None:
            return h * block
        return block * ca.repmat(h_row, int(block.shape[0]), 1)

    def integral(row):
        """The scheme's quadrature over [0, T] of a (rows, N) block of per-interval weighted sums."""
        return h * ca.sum2(row) if h_row is None else ca.sum2(times_h(row))

    f_times = grid.grid_s[grid.f_grid]  # the collocation points' times in units of the mean interval
    t_f = point_times(f_times, T, p_mesh if key.mesh else None, N)

    point = point_function(key, model)
    Zarg = layout.view(w, "Z") if nz else Sym(0, Mf)
    if compressed:
        # midpoint states from the knots: x_m = (x_k + x_k+1) / 2 + h / 8 (f_k - f_k+1)
        Fk, pk, ck, ak = point.map(N + 1)(X, U[:, ::2], Zarg[:, ::2], p_model)
        Xm = 0.5 * (X[:, :-1] + X[:, 1:]) + times_h(Fk[:, :-1] - Fk[:, 1:]) / 8
        Fm, pm, cm, am = point.map(N)(Xm, U[:, 1::2], Zarg[:, 1::2], p_model)
        X = _interleave(X, Xm)
        F, path, costs, acc = (_interleave(a, b) for a, b in ((Fk, Fm), (pk, pm), (ck, cm), (ak, am)))
    else:
        Xf = X[:, int(grid.f_grid[0]):int(grid.f_grid[-1]) + 1]  # the f-points are a contiguous range
        F, path, costs, acc = point.map(Mf)(Xf, U, Zarg, p_model)

    g_parts: list = []
    g_blocks: dict[str, slice] = {}

    def add_g(name: str, exprs: list) -> None:
        start = sum(int(e.numel()) for e in g_parts)
        flat = ca.vertcat(*[ca.vec(e) for e in exprs])
        g_parts.append(flat)
        g_blocks[name] = slice(start, start + int(flat.numel()))

    if implicit:
        add_g("dynamics", [path])

    ns = len(scheme.state_points)
    x_stride = ns - 1
    f_stride = int(grid.f_idx[1, 0] - grid.f_idx[0, 0]) if N > 1 else 1
    xcol = [_cols(int(grid.state_idx[0, i]), x_stride, N) for i in range(ns)]
    fcol = [_cols(int(grid.f_idx[0, j]), f_stride, N) for j in range(scheme.n_points)]
    A = scheme.integration_matrix  # (ns-1, s)

    def combo(M_, coeffs: np.ndarray, rows=None):
        """sum_j coeffs[j] * M_[rows, f-points j of every interval] -> (rows, N)."""
        out = 0
        for j, c in enumerate(coeffs):
            if abs(c) > 1e-15:
                block = M_[:, fcol[j]] if rows is None else M_[rows, fcol[j]]
                out = out + float(c) * block
        return out

    X0 = X[:, xcol[0]]
    rows_defect = [ns - 1] if compressed else range(1, ns)  # compressed: the midpoint row is the definition
    add_g("defects", [X[:, xcol[i]] - X0 - times_h(combo(F, A[i - 1])) for i in rows_defect])

    # limits between points: Bernstein coefficients of the scheme's polynomials
    bern_u = scheme.bernstein_of_values()
    rows_u = _bern_rows(bern_u, skip_units=True)
    if key.tau_limited and len(rows_u):
        add_g("tau_between", [combo(U, bern_u[r]) for r in rows_u])
    e_state, D_state = scheme.bernstein_of_state()
    rows_x = _bern_rows(np.hstack([e_state[:, None], D_state]), skip_units=True)
    rows_x = [int(r) for r in rows_x if r != len(e_state) - 1]  # the end is the next knot
    limited_x = list(key.q_limited) + (list(key.qd_limited) if mech else [])
    comps = [i for i, flag in enumerate(limited_x) if flag]
    if comps and rows_x:
        add_g("state_between", [float(e_state[r]) * X0[comps, :] + times_h(combo(F, D_state[r], comps))
                                for r in rows_x])
    if mech and any(key.qdd_limited):
        comps_a = [i for i, flag in enumerate(key.qdd_limited) if flag]
        rows_a = _bern_rows(bern_u, skip_units=implicit)
        add_g("qdd_between", [combo(acc, bern_u[r], comps_a) for r in rows_a])

    # objective: the scheme's quadrature of the running terms, plus the whole-trajectory terms
    totals = Totals(T=T, U=U, f_times=f_times, h=h, h_row=h * ca.DM.ones(1, N) if h_row is None else h_row, t_f=t_f,
                    X=X, F=F, acc=acc, p_model=p_model,
                    fcol=tuple(fcol), state_idx=grid.state_idx, f_idx=grid.f_idx, model=model, scheme=scheme,
                    quadrature=lambda row: integral(combo(row, scheme.quadrature_weights)),
                    blocks={name: layout.view(w, name) for name in added})
    running, J_totals = objective(p_cost, model, key.cost_terms, costs, totals)
    J = integral(combo(running, scheme.quadrature_weights)) + J_totals
    for name, rows in constraint_rows(totals, key.extras):  # planner.terms.constraints: jerk, waypoints, ...
        add_g(name, [rows])

    g = ca.vertcat(*g_parts)
    return Graph(nlp={"x": w, "p": p, "f": J, "g": g}, layout=layout, grid=grid, g_blocks=g_blocks, X=X, point=point)


