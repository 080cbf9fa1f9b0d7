"""Constraint blocks of the collocation NLP as named objects, in the spirit of :mod:`planner.terms.costs`.

Each :class:`ConstraintBlock` knows its name and three things:

* ``structure(bound, scheme)``: the hashable part of the problem that shapes its rows (``None``
  when the problem does not use it); it goes into the NLP's cache key;
* ``rows(totals, value)``: its rows as one SX column (and ``variables``: decision blocks it adds);
* ``bounds(bound, value, n_rows)``: ``(lower, upper)`` of those rows, in the same order;
* optionally ``check(problem, model)``: refuse bad input when the problem is bound (every method),
  and ``dense_check(bound, t, q)``: what verification measures on its dense grid.

Numbers that are not bounds (a target orientation, an obstacle's centre) can enter as a decision
block fixed by equal bounds (``variables``/``variable_bounds``): IPOPT removes fixed variables
(``fixed_variable_treatment = make_parameter``), so a new value needs no recompilation.

The blocks:

``jerk``
    ``limits.jerk_max`` on the scheme's acceleration polynomial: ``qdd`` is the Lagrange polynomial
    of the accelerations at the collocation points, so its time derivative on an interval is a
    polynomial of degree s - 2 whose Bernstein coefficients bound it everywhere in the interval
    (convex hull), the way the effort limits hold between points.  Lobatto schemes only
    (trapezoidal, hermite_simpson): Radau's accelerations jump at mesh points.
``waypoints``
    Via-points ``{t, q, qd, tol}``.  A fixed ``t`` (needs a fixed ``horizon.T``) constrains the
    scheme's state interpolant at ``t``: ``x(t) = x_k + h sum_j a_j(s) f_j`` on the interval ``k``
    holding ``t``, with ``a_j(s) = integral_0^s l_j``; no mesh change is needed.  A free ``t``
    (``"free"``) binds the waypoint to a mesh point chosen by the order of the list: free
    waypoints between two anchors (the start, a fixed waypoint, the end) take the mesh points
    nearest to an even split of that stretch.  With a free final time the waypoint's time is then
    ``k T / N``: free in seconds, but at a fixed fraction of the motion (a multi-phase mesh would
    free the fraction too).  ``tol`` widens the equality to ``|x - target| <= tol``.
``l1_slack``
    The slacks ``S >= |U|`` of the ``effort_l1`` cost term (a decision block ``S`` (nu, Mf)).
``path``
    Custom path constraints ``g(t, x, u, p) <= 0`` registered on a model from Python
    (:func:`register_path_constraint`), imposed at every collocation point.
"""

from __future__ import annotations

import dataclasses

import math
from dataclasses import dataclass
from typing import Annotated, Any, Callable, Literal

import casadi as ca
import numpy as np
from numpy.polynomial import polynomial as P
from pydantic import BaseModel, ConfigDict, Field

from planner.terms.costs import Totals, model_costs
from planner.errors import ProblemError
from planner.terms.path_constraints import PathConstraint, path_constraints, path_function, register_path_constraint
from planner.transcription import get_scheme
from planner.transcription.base import bernstein_from_monomial

Number = Annotated[float, Field(allow_inf_nan=False)]
Entry = Number | Literal["free"] | None


class Waypoint(BaseModel):
    """A via-point: joint positions (and optionally velocities) to reach at a time, or at a free time."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    t: Number | Literal["free"] = Field(
        description='time in s (0 < t < horizon.T, fixed horizon), or "free" (placed by the order of the list)')
    q: list[Entry] | None = Field(default=None, description="positions (the state of an ODE model); free/null: any")
    qd: list[Entry] | None = Field(default=None, description="velocities; free/null: any")
    tol: Number = Field(default=0.0, ge=0, description="reach each given entry within +-tol")


@dataclass(frozen=True)
class ConstraintBlock:
    """One named constraint block (see the module docstring).

    Attributes:
        name: the block's name (its rows' name in the NLP's ``g_blocks``).
        doc: what it imposes.
        structure: ``structure(bound, scheme) -> hashable | None``; raises ProblemError on bad input.
        rows: ``rows(totals, value) -> SX column``.
        bounds: ``bounds(bound, value, n_rows) -> (lower, upper)``, each shape (n_rows,).
        variables: ``variables(layout, value, model, Mf) -> [block names]`` it adds, or ``None``.
        variable_bounds: ``variable_bounds(layout, value, bound) -> {block: (lower, upper)}`` of those blocks.
        check: ``check(problem, model)``, raising ProblemError/ModelError naming the field, or ``None``.
        dense_check: ``dense_check(bound, t, q) -> [DenseCheck]`` on verification's dense grid
            (``t`` (m,), ``q`` (m, nq)), or ``None``.
        uniform_mesh: ``uniform_mesh(value) -> bool``: its rows (with this structure value) assume
            the uniform mesh, so a refined problem keeps its mesh uniform (raises N); ``None``: the
            rows take each interval's length and time from :class:`~planner.terms.costs.Totals`
            (``h_row``, ``t_f``) and refine like everything else.
        mesh_pins: ``mesh_pins(bound, scheme, N, N0) -> [(knot, fraction)]``: the mesh points a
            non-uniform mesh of N intervals must place at the given fractions of T for the rows of
            N's structure to hold (the problem's own mesh has ``N0`` intervals).  A block with pins
            refines non-uniformly between them (:func:`planner.nlp.key.mesh_pins`).
    """

    name: str
    doc: str
    structure: Callable[[Any, Any], Any]
    rows: Callable[[Totals, Any], ca.SX]
    bounds: Callable[[Any, Any, int], tuple[np.ndarray, np.ndarray]]
    variables: Callable | None = None
    variable_bounds: Callable | None = None
    check: Callable | None = None
    dense_check: Callable | None = None
    uniform_mesh: Callable[[Any], bool] | None = None
    mesh_pins: Callable | None = None


@dataclass(frozen=True)
class DenseCheck:
    """One measurement of a constraint block on verification's dense grid.

    Attributes:
        name: its key in ``verification.limit_violations`` (e.g. ``obstacles``, ``goals[0].position``).
        violation: how far it is exceeded (0 when it holds), in the constraint's unit (m, rad).
        note: a sentence for ``verification.notes`` (which obstacle, which link, the distance), or ``None``.
    """

    name: str
    violation: float
    note: str | None = None


_BLOCKS: dict[str, ConstraintBlock] = {}


def register_block(block: ConstraintBlock) -> ConstraintBlock:
    """Add a constraint block (names are unique)."""
    if block.name in _BLOCKS:
        raise ValueError(f"a constraint block named {block.name!r} is already registered")
    _BLOCKS[block.name] = block
    return block


def constraint_blocks() -> tuple[ConstraintBlock, ...]:
    """Every registered block, in registration order."""
    return tuple(_BLOCKS.values())


# --- jerk --------------------------------------------------------------------------------------

def jerk_bernstein(scheme) -> np.ndarray:
    """Map from accelerations at the points to the Bernstein coefficients of ``d qdd / ds``, shape (s - 1, s)."""
    basis = scheme.basis
    s = basis.shape[0]
    d = basis[:, 1:] * np.arange(1, s)[None, :]  # derivative coefficients, (s, s - 1)
    return bernstein_from_monomial(s - 2) @ d.T


def _jerk_structure(bound, scheme):
    comps = tuple(int(i) for i in np.flatnonzero(np.isfinite(bound.jerk_max)))
    if not comps:
        return None
    if not bound.model.mechanical:
        raise ProblemError("limits.jerk_max", f"model {bound.model.name} is a first-order ODE: it has no joint jerk")
    if not scheme.includes_start:
        raise ProblemError("limits.jerk_max", f"{scheme.name}'s accelerations jump at mesh points, so its jerk is "
                                              "unbounded there; use transcription.method = \"hermite_simpson\" or "
                                              "\"trapezoidal\"")
    return comps


def _jerk_rows(tot: Totals, comps) -> ca.SX:
    D = jerk_bernstein(tot.scheme)
    rows = []
    for r in range(D.shape[0]):
        out = 0
        for j, cols in enumerate(tot.fcol):
            if abs(D[r, j]) > 1e-15:
                out = out + float(D[r, j]) * tot.acc[list(comps), cols]
        rows.append(ca.vec(out / ca.repmat(tot.h_row, len(comps), 1)))
    return ca.vertcat(*rows)


def _jerk_bounds(bound, comps, n: int):
    lim = bound.jerk_max[list(comps)]
    return np.tile(-lim, n // len(comps)), np.tile(lim, n // len(comps))


# --- waypoints ---------------------------------------------------------------------------------

def check_waypoints(problem, model) -> None:
    """Check ``waypoints`` against the model and the horizon (lengths, times, order).

    Raises:
        ProblemError: ``waypoints[i].<field>``.
    """
    if not problem.waypoints:
        return
    nq = model.nq
    mech = model.mechanical
    hz = problem.horizon
    last = 0.0
    for i, wp in enumerate(problem.waypoints):
        where = f"waypoints[{i}]"
        if wp.q is None and wp.qd is None:
            raise ProblemError(where, "give q or qd (or both)")
        if wp.qd is not None and not mech:
            raise ProblemError(f"{where}.qd", f"model {model.name} is a first-order ODE: give its state as q only")
        for key in ("q", "qd"):
            vec = getattr(wp, key)
            if vec is not None and len(vec) != nq:
                raise ProblemError(f"{where}.{key}", f"expected {nq} values for model {model.name}, got {len(vec)}")
        if wp.t != "free":
            if hz is None or hz.T is None:
                raise ProblemError(f"{where}.t", "a fixed waypoint time needs a fixed horizon.T "
                                                 "(with a free final time give t = \"free\")")
            if not last < wp.t < hz.T:
                raise ProblemError(f"{where}.t", f"{wp.t} must lie in ({last:.6g}, horizon.T = {hz.T:.6g}) "
                                                 "(after the previous fixed waypoint)")
            last = float(wp.t)


def _targets(wp, model) -> list[tuple[int, float]]:
    """``(state index, value)`` of every given entry of a waypoint."""
    out = []
    for key, offset in (("q", 0), ("qd", model.nq)):
        vec = getattr(wp, key)
        for k, v in enumerate(vec or []):
            if v is not None and v != "free":
                out.append((offset + k, float(v)))
    return out


def _free_knots(anchors: list[tuple[float, list[int]]], N: int, field_of) -> dict[int, int]:
    """Mesh points of the free waypoints between anchors: ``{waypoint index: knot}``."""
    out = {}
    for (a, _), (b, run) in zip(anchors[:-1], anchors[1:]):
        if not run:
            continue
        avail = [k for k in range(math.floor(a) + 1, math.ceil(b)) if a < k < b]
        m = len(run)
        if len(avail) < m:
            raise ProblemError(field_of(run[0]), f"{m} free waypoint(s) between mesh positions {a:.3g} and {b:.3g} "
                                                 f"need as many mesh points in between; raise transcription.N")
        chosen, lo = [], 0
        for n, _i in enumerate(run):
            ideal = a + (b - a) * (n + 1) / (m + 1)
            hi = len(avail) - (m - n)  # leave room for the rest
            k = min(range(lo, hi + 1), key=lambda c: abs(avail[c] - ideal))
            chosen.append(avail[k])
            lo = k + 1
        out.update(dict(zip(run, chosen)))
    return out


def waypoint_placement(bound, scheme, N: int | None = None) -> tuple:
    """Where each waypoint's rows sit: ``((interval k, a_j(s) per point, state indices), ...)``,
    on the uniform mesh of ``N`` intervals (default ``transcription.N``).

    A free waypoint's ``a_j`` are all 0 (it is the mesh point at the start of interval k).
    """
    pr = bound.problem
    wps = pr.waypoints
    if not wps:
        return ()
    N = pr.transcription.N if N is None else int(N)
    hz = pr.horizon
    anchors: list[tuple[float, list[int]]] = [(0.0, [])]
    run: list[int] = []
    for i, wp in enumerate(wps):
        if wp.t == "free":
            run.append(i)
        else:
            anchors.append((float(wp.t) / hz.T * N, run))
            run = []
    anchors.append((float(N), run))
    knots = _free_knots(anchors, N, lambda i: f"waypoints[{i}].t")
    out = []
    for i, wp in enumerate(wps):
        comps = tuple(k for k, _ in _targets(wp, bound.model))
        if wp.t == "free":
            out.append((knots[i], (0.0,) * scheme.n_points, comps))
            continue
        pos = float(wp.t) / hz.T * N
        k = min(int(math.floor(pos)), N - 1)
        s = pos - k
        a = tuple(float(P.polyval(s, row)) if s > 1e-12 else 0.0 for row in scheme.integrated_basis)
        out.append((k, a, comps))
    return tuple(out)


def waypoint_pins(bound, scheme, N: int, N0: int) -> list[tuple[int, float]]:
    """The mesh points a non-uniform mesh of ``N`` intervals must hold for the waypoint rows of
    ``N``'s placement: ``[(knot, fraction of T)]`` (:func:`planner.nlp.key.mesh_pins` adds the
    ends, merges and checks them).

    A free via-point is its placement's mesh point, held at the fraction of T the problem's own
    uniform mesh of ``N0`` intervals gives it (so refining does not move it: a free via-point's
    time is its mesh point's, and moving the point lengthened the arm's T from 1.45 to 4.60 s).  A
    fixed-time one's rows read its interval's polynomial at the uniform mesh's local time: that
    interval keeps its uniform ends.
    """
    placement, own = waypoint_placement(bound, scheme, N), waypoint_placement(bound, scheme, N0)
    pins = []
    for wp, (k, a, _c), (k0, _a0, _c0) in zip(bound.problem.waypoints, placement, own):
        pins += [(k, k0 / N0)] if wp.t == "free" else [(k, k / N)] + ([(k + 1, (k + 1) / N)] if any(a) else [])
    return pins


def _waypoint_rows(tot: Totals, placement) -> ca.SX:
    rows = []
    for k, a, comps in placement:
        comps = list(comps)
        x = tot.X[comps, int(tot.state_idx[k, 0])]
        for j, aj in enumerate(a):
            if aj:
                x = x + tot.h_row[k] * aj * tot.F[comps, int(tot.f_idx[k, j])]
        rows.append(x)
    return ca.vertcat(*rows)


def _waypoint_bounds(bound, placement, n: int):
    lo, hi = [], []
    for wp in bound.problem.waypoints:
        for _, v in _targets(wp, bound.model):
            lo.append(v - wp.tol)
            hi.append(v + wp.tol)
    return np.array(lo), np.array(hi)


def waypoint_times(bound, final_time: float, breakpoints=None) -> list[float]:
    """The time each waypoint is imposed at in a solution of duration ``final_time``, s.

    Args:
        breakpoints: the solution's mesh points, s (a refined solution's N and mesh); default the
            problem's uniform mesh of ``transcription.N`` intervals.
    """
    tr = bound.problem.transcription
    if breakpoints is not None and len(breakpoints) - 1 != tr.N:
        problem = bound.problem.model_copy(deep=True)
        problem.transcription.N = len(breakpoints) - 1
        bound = dataclasses.replace(bound, problem=problem)
        tr = problem.transcription
    knots = (np.arange(tr.N + 1) * final_time / tr.N if breakpoints is None
             else np.asarray(breakpoints, dtype=float) * final_time / float(breakpoints[-1]))
    placement = waypoint_placement(bound, get_scheme(tr.method, tr.degree))
    out = []
    for wp, (k, _a, _c) in zip(bound.problem.waypoints or [], placement):
        out.append(float(wp.t) if wp.t != "free" else float(knots[k]))
    return out


# --- boundary accelerations ---------------------------------------------------------------------

def _boundary_acc(bound) -> list[tuple[int, int, float]]:
    """``(end 0 | 1, joint, value)`` of every given entry of ``initial.qdd`` / ``final.qdd``."""
    out = []
    for end, side in ((0, bound.problem.initial), (1, bound.problem.final)):
        for k, v in enumerate(side.qdd or []):
            if v is not None and v != "free":
                out.append((end, k, float(v)))
    return out


def check_boundary_acceleration(problem, model) -> None:
    """Check ``initial.qdd`` / ``final.qdd`` against the model and the method.

    Raises:
        ProblemError: ``initial.qdd`` or ``final.qdd``.
    """
    for side in ("initial", "final"):
        vec = getattr(problem, side).qdd
        if vec is None:
            continue
        if not model.mechanical:
            raise ProblemError(f"{side}.qdd", f"model {model.name} is a first-order ODE: it has no accelerations")
        if len(vec) != model.nq:
            raise ProblemError(f"{side}.qdd", f"expected {model.nq} values for model {model.name}, got {len(vec)}")


def _boundary_acc_structure(bound, scheme):
    entries = _boundary_acc(bound)
    return tuple((end, k) for end, k, _ in entries) or None


def _boundary_acc_rows(tot: Totals, ends) -> ca.SX:
    """The acceleration polynomial at t = 0 (first interval, s = 0) and t = T (last interval, s = 1)."""
    values = [np.array([P.polyval(s, row) for row in tot.scheme.basis]) for s in (0.0, 1.0)]
    N = tot.f_idx.shape[0]
    rows = []
    for end, k in ends:
        interval = 0 if end == 0 else N - 1
        rows.append(sum(float(c) * tot.acc[k, int(tot.f_idx[interval, j])]
                        for j, c in enumerate(values[end]) if abs(c) > 1e-15))
    return ca.vertcat(*rows)


def _boundary_acc_bounds(bound, ends, n: int):
    v = np.array([value for _, _, value in _boundary_acc(bound)])
    return v, v


# --- L1 slacks ---------------------------------------------------------------------------------

def _l1_structure(bound, scheme):
    return True if bound.problem.cost.effort_l1 else None


def _l1_variables(layout, value, model, Mf) -> list[str]:
    layout.add("S", model.nu, Mf)
    return ["S"]


def _l1_variable_bounds(layout, value, bound) -> dict:
    start, (r, c) = layout.blocks["S"]
    return {"S": (np.zeros(r * c), np.full(r * c, np.inf))}


def _l1_rows(tot: Totals, value) -> ca.SX:
    S = tot.blocks["S"]
    return ca.vertcat(ca.vec(S - tot.U), ca.vec(S + tot.U))


def _l1_bounds(bound, value, n: int):
    return np.zeros(n), np.full(n, np.inf)


# --- custom path constraints -------------------------------------------------------------------

def _path_structure(bound, scheme):
    names = tuple(c.name for c in path_constraints(bound.model.name))
    costs = tuple(c.name for c in model_costs(bound.model.name))
    return (bound.model.name, names, costs) if names or costs else None


def _path_rows(tot: Totals, value) -> ca.SX:
    f = path_function(tot.model)
    if f is None:
        return type(tot.T)(0, 1)
    Mf = tot.U.shape[1]
    M = tot.X.shape[1]
    return ca.vec(f.map(Mf)(tot.t_f, tot.X[:, M - Mf:], tot.U, tot.p_model))


def _path_bounds(bound, value, n: int):
    return np.full(n, -np.inf), np.zeros(n)


for _block in (
    ConstraintBlock("jerk", "|d qdd/dt| <= limits.jerk_max on the acceleration polynomial (Bernstein bounds)",
                    _jerk_structure, _jerk_rows, _jerk_bounds),
    ConstraintBlock("waypoints", "via-points at fixed times (interpolant) or free times (mesh points)",
                    lambda bound, scheme: waypoint_placement(bound, scheme) or None, _waypoint_rows, _waypoint_bounds,
                    # fixed times sit inside the uniform mesh's intervals, and a free via-point's time
                    # is its mesh point's fraction of T: a refined mesh holds those points (waypoint_pins)
                    mesh_pins=waypoint_pins),
    ConstraintBlock("boundary_acceleration", "initial.qdd and final.qdd on the acceleration polynomial",
                    _boundary_acc_structure, _boundary_acc_rows, _boundary_acc_bounds),
    ConstraintBlock("l1_slack", "S >= |tau| for the effort_l1 cost term", _l1_structure, _l1_rows, _l1_bounds,
                    variables=_l1_variables, variable_bounds=_l1_variable_bounds),
    ConstraintBlock("path", "custom g(t, x, u, p) <= 0 of the model at the collocation points",
                    _path_structure, _path_rows, _path_bounds),
):
    register_block(_block)


# --- what the NLP and its bounds call ----------------------------------------------------------

def structure_extras(bound, scheme) -> tuple:
    """The constraint blocks a problem uses, ``((name, structure), ...)``, for the NLP's cache key."""
    out = []
    for block in _BLOCKS.values():
        value = block.structure(bound, scheme)
        if value is not None:
            out.append((block.name, value))
    return tuple(out)


def mesh_dependent(extras: tuple) -> list[str]:
    """The blocks of ``structure_extras`` whose rows assume the uniform mesh."""
    return [name for name, value in extras
            if _BLOCKS[name].uniform_mesh is not None and _BLOCKS[name].uniform_mesh(value)]


def pinning_blocks(extras: tuple) -> list[ConstraintBlock]:
    """The blocks of ``structure_extras`` that hold mesh points of a refined mesh (via-points)."""
    return [_BLOCKS[name] for name, _value in extras if _BLOCKS[name].mesh_pins is not None]


def add_variables(layout, extras: tuple, model, Mf: int) -> list[str]:
    """Add the decision blocks of the used constraint blocks to a layout; returns their names."""
    names = []
    for name, value in extras:
        block = _BLOCKS[name]
        if block.variables is not None:
            names += block.variables(layout, value, model, Mf)
    return names


def constraint_rows(totals: Totals, extras: tuple) -> list[tuple[str, ca.SX]]:
    """``[(block name, rows)]`` of the used constraint blocks."""
    return [(name, _BLOCKS[name].rows(totals, value)) for name, value in extras]


def fill_bounds(bound, nlp, lo: np.ndarray, hi: np.ndarray, lbg: np.ndarray, ubg: np.ndarray) -> None:
    """Write the bounds of the used constraint blocks' rows (``lbg``/``ubg``) and of the decision
    blocks they add (``lo``/``hi``) in place."""
    g_blocks, extras = nlp.g_blocks, nlp.key.extras
    for name, value in extras:
        if _BLOCKS[name].variable_bounds is not None:
            for var, (low, high) in _BLOCKS[name].variable_bounds(nlp.layout, value, bound).items():
                start, (r, c) = nlp.layout.blocks[var]
                lo[start:start + r * c] = low
                hi[start:start + r * c] = high
        sl = g_blocks[name]
        row_lo, row_hi = _BLOCKS[name].bounds(bound, value, sl.stop - sl.start)
        if sl.stop - sl.start != len(row_lo):
            raise RuntimeError(f"constraint block {name}: {sl.stop - sl.start} rows but {len(row_lo)} bounds")
        lbg[sl] = row_lo
        ubg[sl] = row_hi


def check_blocks(problem, model) -> None:
    """Run every block's ``check`` (task-space goals, obstacles) on a problem and its model.

    Raises:
        ProblemError / ModelError: naming the field.
    """
    for block in _BLOCKS.values():
        if block.check is not None:
            block.check(problem, model)


def dense_checks(bound, t: np.ndarray, q: np.ndarray) -> list[DenseCheck]:
    """Every block's measurements on verification's dense grid (``t`` (m,), ``q`` (m, nq))."""
    out: list[DenseCheck] = []
    for block in _BLOCKS.values():
        if block.dense_check is not None:
            out.extend(block.dense_check(bound, t, q))
    return out


__all__ = ["ConstraintBlock", "DenseCheck", "constraint_blocks", "check_blocks", "dense_checks", "Waypoint", "PathConstraint",
           "register_block", "register_path_constraint", "path_constraints", "path_function", "check_waypoints", "check_boundary_acceleration", "waypoint_placement", "waypoint_pins", "pinning_blocks",
           "waypoint_times", "jerk_bernstein", "structure_extras", "add_variables", "constraint_rows", "fill_bounds"]
