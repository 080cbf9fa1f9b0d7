"""The objective's error estimate of a collocation answer, per mesh interval.

The dynamics defect (:mod:`planner.verify`) says how well the returned trajectory obeys the
dynamics; it cannot see an objective that is off while the trajectory is consistent (Bryson–
Denham's state-constrained arc, a bang-bang switch on a mesh point: defects of 1e-16, objectives
1e-5 off), nor how much a passing defect costs the objective.  Three estimates, in the
objective's own units, look at the objective directly:

1. **Quadrature**: the NLP integrates the running cost with the scheme's own quadrature at the
   collocation points (trapezoid, Simpson, Radau); the returned polynomials' running cost
   integrated exactly (Gauss–Legendre with :data:`GAUSS_POINTS` points per interval) differs by
   the quadrature error, interval by interval.
2. **Conservative limits**: limits between collocation points bound the Bernstein coefficients of
   the interpolating polynomials (so they hold everywhere), which is tighter than the limit itself
   where a polynomial approaches it (a constrained arc's junction, a saturated effort's corner).
   Where such a row is active, its multiplier times the room it wastes (the limit minus the
   polynomial's true extreme on that interval) is, to first order, the objective a tighter mesh
   there would recover.
3. **Dynamics** (:func:`dynamics_error`): each interval's local integration error (verification's
   own local simulation), priced by the multiplier of its continuity constraint (a dual-weighted
   residual).

A third estimate needs two rounds: a bang-bang switch bracketed by mesh points changes the
objective from one round to the next by about the previous round's error
(:mod:`planner.collocation.refine` uses that change).  The estimates are relative to
``max(1, |J|)`` where compared with ``transcription.objective_tol``.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from planner.collocation.setup import state_box
from planner.nlp.compiled import CompiledNLP
from planner.nlp.graph import _bern_rows
from planner.numeric import call
from planner.problem import Bound
from planner.results.solution import Solution
from planner.results.trajectory import CollocationTrajectory
from planner.terms.constraints import jerk_bernstein
from planner.terms.costs import running_integrand, weights
from planner.transcription.base import bernstein_from_monomial
from planner.verify.integrators import _mapped

GAUSS_POINTS = 12  # per interval: exact for polynomials of degree 23 (Radau 9's effort squared is 16)
EXTREME_POINTS = 41  # local points per interval where a polynomial's extreme is sought (plus its end points)


@dataclass
class ObjectiveError:
    """The objective's estimated error, per mesh interval, in the objective's units.

    Attributes:
        quadrature: |the scheme's quadrature - the exact integral| of the running cost, shape (N,).
        limits: multipliers times wasted room of the between-point limits, shape (N,).
        dynamics: the dual-weighted local errors of the dynamics, signed, shape (N,).
        scale: ``max(1, |J|)``, what ``transcription.objective_tol`` is relative to.
    """

    quadrature: np.ndarray
    limits: np.ndarray
    dynamics: np.ndarray
    scale: float

    @property
    def per_interval(self) -> np.ndarray:
        """The three estimates' magnitudes summed per interval, shape (N,): where the error is."""
        return self.quadrature + self.limits + np.abs(self.dynamics)

    @property
    def total(self) -> float:
        """The whole estimate, in the objective's units: the dynamics' signed contributions summed
        first (they cancel between intervals, as the errors themselves do), the others' magnitudes."""
        return float(np.sum(self.quadrature) + np.sum(self.limits) + abs(np.sum(self.dynamics)))

    @property
    def relative(self) -> float:
        """The whole estimate relative to ``max(1, |J|)``."""
        return self.total / self.scale


@lru_cache(maxsize=8)
def _gauss(n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def _points(fn: CollocationTrajectory, s: np.ndarray, mech: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States, efforts and accelerations of every interval at local times ``s``, each shape (N * len(s), n)."""
    q = fn.q_poly.local(s)
    parts = [q, fn.qd_poly.local(s)] if mech else [q]
    x = np.concatenate(parts, axis=2)
    a = fn.qd_poly.local(s, 1) if mech else np.zeros(q.shape[:2] + (0,))
    u = fn.tau_poly.local(s)
    m = x.shape[0] * x.shape[1]  # (N, m, n) -> (N * m, n), interval-major
    return x.reshape(m, x.shape[2]), u.reshape(m, u.shape[2]), a.reshape(m, a.shape[2])


def quadrature_error(bound: Bound, nlp: CompiledNLP, fn: CollocationTrajectory) -> np.ndarray:
    """Per interval, |the scheme's quadrature of the running cost - its Gauss–Legendre integral|, shape (N,)."""
    model = bound.model
    N = len(fn.breakpoints) - 1
    f = running_integrand(model, nlp.key.cost_terms)
    if f is None:
        return np.zeros(N)
    scheme = nlp.scheme
    p_cost = weights(bound.problem.cost, model)
    h = np.diff(np.asarray(fn.breakpoints, dtype=float))
    mech = model.mechanical
    out = []
    for s, w in ((np.asarray(scheme.points, dtype=float), np.asarray(scheme.quadrature_weights, dtype=float)),
                 _gauss(GAUSS_POINTS)):
        x, u, a = _points(fn, s, mech)
        (L,) = call(_mapped(f, x.shape[0]), x.T, u.T, a.T, p_cost)
        L = L.reshape(N, len(s))
        out.append(h * (L @ w))
    return np.abs(out[0] - out[1])


def _block_rows(nlp: CompiledNLP, sol: Solution, name: str, n_rows: int, n_comps: int) -> np.ndarray | None:
    """The multipliers of a between-point limit block as (rows, N, components), or ``None``."""
    sl = nlp.g_blocks.get(name)
    if sl is None or sol.multipliers is None or n_comps == 0:
        return None
    lam = np.asarray(sol.multipliers.lam_g, dtype=float)[sl]
    N = nlp.grid.state_idx.shape[0]
    if lam.size != n_rows * N * n_comps:
        return None
    return lam.reshape(n_rows, N, n_comps)


def _coeffs(poly, comps: list[int], derivative: int = 0) -> np.ndarray:
    """Monomial coefficients in local time of the components ``comps`` (of the time derivative),
    shape (N, degree + 1, len(comps))."""
    c = poly.coeffs[:, :, comps]
    if derivative:
        h = np.diff(poly.breaks)[:, None, None]
        c = c[:, 1:, :] * np.arange(1, c.shape[1])[None, :, None] / h
    return c


def limit_error(bound: Bound, nlp: CompiledNLP, sol: Solution, fn: CollocationTrajectory) -> np.ndarray:
    """Per interval, the objective the conservative between-point limits cost: the sum over their
    active rows of |multiplier| times the room between the limit and the polynomial's true extreme
    on that interval, shape (N,).

    A row is active where its Bernstein coefficient is within the solver's precision of the limit
    (an interior-point method leaves a multiplier of about ``mu / slack`` on every other row, which
    summed over a fine mesh would look like an error that grows with N).
    """
    model = bound.model
    N = len(fn.breakpoints) - 1
    out = np.zeros(N)
    key, scheme = nlp.key, nlp.scheme
    s = np.linspace(0.0, 1.0, EXTREME_POINTS)
    slack = max(ACTIVE_SLACK, ACTIVE_TOL_FACTOR * bound.problem.solver.tol)
    bern_u = scheme.bernstein_of_values()
    mech = model.mechanical
    blocks = []  # (block, Bernstein rows, components, monomial coefficients (N, d + 1, c), lower, upper)
    if key.tau_limited:
        cols = list(range(model.nu))
        blocks.append(("tau_between", _bern_rows(bern_u, skip_units=True), cols, _coeffs(fn.tau_poly, cols),
                       bound.tau_min, bound.tau_max))
    e_state, D_state = scheme.bernstein_of_state()
    rows_x = np.array([r for r in _bern_rows(np.hstack([e_state[:, None], D_state]), skip_units=True)
                       if r != len(e_state) - 1], dtype=int)
    limited = list(key.q_limited) + (list(key.qd_limited) if mech else [])
    comps = [i for i, flag in enumerate(limited) if flag]
    if comps and len(rows_x):
        nq = model.nq
        parts = [_coeffs(fn.q_poly, [c for c in comps if c < nq or not mech])]
        if mech:
            parts.append(_coeffs(fn.qd_poly, [c - nq for c in comps if c >= nq]))
        lo, hi = state_box(bound)
        blocks.append(("state_between", rows_x, comps, np.concatenate(parts, axis=2), lo, hi))
    if mech and any(key.qdd_limited):
        comps_a = [i for i, flag in enumerate(key.qdd_limited) if flag]
        blocks.append(("qdd_between", _bern_rows(bern_u, skip_units=key.dynamics == "implicit"), comps_a,
                       _coeffs(fn.qd_poly, comps_a, derivative=1), -bound.qdd_max, bound.qdd_max))
    for name, rows, cols, c, lo, hi in blocks:
        lam = _block_rows(nlp, sol, name, len(rows), len(cols))
        if lam is None:
            continue
        bern = np.einsum("ik,nkc->nic", bernstein_from_monomial(c.shape[1] - 1), c)[:, rows, :]  # (N, r, c)
        bern = bern.transpose(1, 0, 2)  # (rows, N, c), as the multipliers
        v = np.einsum("sp,npc->nsc", s[:, None] ** np.arange(c.shape[1])[None, :], c)  # (N, m, c)
        hi_c, lo_c = np.asarray(hi, dtype=float)[cols], np.asarray(lo, dtype=float)[cols]
        tol_hi, tol_lo = slack * np.maximum(1.0, np.abs(hi_c)), slack * np.maximum(1.0, np.abs(lo_c))
        upper = (lam > 0) & (hi_c[None, None, :] - bern <= tol_hi[None, None, :])
        lower = (lam < 0) & (bern - lo_c[None, None, :] <= tol_lo[None, None, :])
        room = np.where(upper, (hi_c[None, :] - v.max(axis=1))[None], 0.0)
        room = np.where(lower, (v.min(axis=1) - lo_c[None, :])[None], room)
        room = np.where(np.isfinite(room), np.maximum(room, 0.0), 0.0)
        out += np.sum(np.abs(lam) * room, axis=(0, 2))
    return out


ACTIVE_SLACK = 1e-7  # a bound is active at a point within this of it (relative to max(1, |limit|)) ...
ACTIVE_TOL_FACTOR = 10.0  # ... or within this many times solver.tol, when that is looser
# accelerations and jerks are limited through rows, not variable bounds, and IPOPT leaves them
# farther from an active limit: the arm's qdd = 10 arc at 4e-6 to 9e-6 below it, the ramp's next
# point 0.25 below
ACTIVE_SLACK_RATES = 1e-5


def _runs(t: np.ndarray, v: np.ndarray, lo: float, hi: float, slack: float) -> list[tuple[float, float]]:
    """Brackets of the grid points around every point where a bound's activity begins or ends.

    A point is active where ``v`` is within ``slack * max(1, |limit|)`` of a finite limit; each
    maximal run of active points inside the horizon gives, at each of its ends, the bracket from
    the point before to the point after that end (an isolated touch gives one bracket around it).
    """
    act = np.zeros(len(v), dtype=bool)
    for limit, room in ((hi, hi - v), (lo, v - lo)):
        if np.isfinite(limit):
            act |= room <= slack * max(1.0, abs(float(limit)))
    out = []
    n = len(v)
    for i in np.flatnonzero(act):
        starts = i == 0 or not act[i - 1]
        ends = i == n - 1 or not act[i + 1]
        if (starts and i > 0) or (ends and i < n - 1):
            out.append((float(t[max(i - 1, 0)]), float(t[min(i + 1, n - 1)])))
    return out


def junctions(bound: Bound, nlp: CompiledNLP, sol: Solution, fractions: np.ndarray | None) -> list[tuple[float, float]]:
    """Where a limit's arc begins or ends (or a state touches its limit), as brackets of grid
    points, fractions of T, merged where they overlap.

    A point is on a limit where the NLP's own answer is within the solver's precision of it
    (:func:`_runs`): the efforts at their collocation points, the limited states at the grid
    points (the first and last states, fixed by the boundary conditions, are left out), and, with
    implicit dynamics, the limited accelerations at their collocation points and the jerk's
    Bernstein coefficients at their abscissae (a jerk-limited motion switches its jerk between the
    limits inside intervals: the arm's rest-to-rest minimum time ended 1.3e-3 above ruckig's with
    an estimated error of 6e-7 before these were bracketed).  The
    solver's multipliers would say more than the slack does, but an interior-point method leaves
    small ones on every nearly active point (Bryson–Denham: 1e-3 at points 1e-6 below the limit,
    2.2 at the one that touches it).  A junction inside an interval costs the objective far more
    than its defect shows: Bryson–Denham at N = 50 is 4.7e-5 off, 2e-7 with its junctions on mesh
    points.

    Args:
        fractions: the mesh's interval fractions, shape (N,) (``None``: uniform).
    """
    if sol.multipliers is None:
        return []
    lay, grid = nlp.layout, nlp.grid
    w = np.asarray(sol.multipliers.x, dtype=float)
    if w.size != lay.size:
        return []
    slack = max(ACTIVE_SLACK, ACTIVE_TOL_FACTOR * bound.problem.solver.tol)
    times = grid.times(fractions)
    found: list[tuple[float, float]] = []
    U = lay.view(w, "U")
    t_f = times[grid.f_grid]
    for a in range(U.shape[0]):
        found += _runs(t_f, U[a], bound.tau_min[a], bound.tau_max[a], slack)
    X = lay.view(w, "X")
    t_x = times if X.shape[1] == len(times) else times[np.append(grid.state_idx[:, 0], grid.M - 1)]
    lo, hi = state_box(bound)
    if X.shape[1] > 2:
        for i in np.flatnonzero(np.isfinite(lo) | np.isfinite(hi)):
            found += _runs(t_x[1:-1], X[i, 1:-1], lo[i], hi[i], slack)
    if "Z" in lay.blocks:
        found += _acceleration_runs(bound, nlp, w, times, max(slack, ACTIVE_SLACK_RATES))
    return merged_brackets(found)


def _acceleration_runs(bound: Bound, nlp: CompiledNLP, w: np.ndarray, times: np.ndarray,
                       slack: float) -> list[tuple[float, float]]:
    """:func:`_runs` of the limited accelerations (implicit dynamics' ``Z`` at the collocation
    points) and of the limited jerks (the Bernstein coefficients of each interval's d qdd / dt,
    placed at their abscissae), times as fractions of T."""
    lay, grid = nlp.layout, nlp.grid
    Z = lay.view(w, "Z")
    t_f = times[grid.f_grid]
    found: list[tuple[float, float]] = []
    for j in np.flatnonzero(np.isfinite(bound.qdd_max[:Z.shape[0]])):
        found += _runs(t_f, Z[j], -bound.qdd_max[j], bound.qdd_max[j], slack)
    comps = dict(nlp.key.extras).get("jerk")
    if comps:
        D = jerk_bernstein(nlp.scheme)  # (degree + 1, points): accelerations -> coefficients of d qdd / ds
        starts = times[grid.state_idx[:, 0]]
        h = np.diff(np.append(starts, 1.0))
        T = float(lay.view(w, "T")[0, 0])
        deg = D.shape[0] - 1
        at = (starts[:, None] + h[:, None] * (np.arange(deg + 1) / max(deg, 1) if deg else np.array([0.5]))[None, :])
        for j in comps:
            acc = Z[j][grid.f_idx]  # (N, points)
            jerk = (acc @ D.T) / (h[:, None] * T)  # (N, degree + 1)
            found += _runs(at.ravel(), jerk.ravel(), -bound.jerk_max[j], bound.jerk_max[j], slack)
    return found


def merged_brackets(brackets: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """Overlapping brackets ``(a, b)`` merged, in order."""
    out: list[list[float]] = []
    for a, b in sorted(brackets):
        if out and a <= out[-1][1]:
            out[-1][1] = max(out[-1][1], b)
        else:
            out.append([a, b])
    return [(a, b) for a, b in out]


def dynamics_error(bound: Bound, nlp: CompiledNLP, sol: Solution, fn: CollocationTrajectory) -> np.ndarray:
    """Per interval, the objective the dynamics' discretization error costs, to first order, shape (N,).

    The dual-weighted residual (Becker and Rannacher): each interval integrated from its returned
    start state with its returned effort polynomial ends at a state (verification's local
    simulation, :mod:`planner.verify.simulate`, ``Verification._interval_ends``); the gap ``e_k``
    between that and the returned end state is what the continuity constraint at the interval's
    end would have to give for the true dynamics, and the constraint's multiplier ``nu_k`` prices
    it: ``|nu_k . e_k|``.  It sees what the quadrature cannot, e.g. a minimum time whose dynamics
    are 4e-4 off (the bang-bang arm: 4e-6 of T at a passing defect).  Zero where the answer was not
    simulated or has no multipliers.
    """
    model = bound.model
    N, nx = len(fn.breakpoints) - 1, model.nx
    sl = nlp.g_blocks.get("defects")
    integrated = getattr(getattr(sol, "verification", None), "_interval_ends", None)
    if sl is None or sol.multipliers is None or integrated is None or np.shape(integrated) != (N, nx):
        return np.zeros(N)
    lam = np.asarray(sol.multipliers.lam_g, dtype=float)[sl]
    if lam.size % (nx * N):
        return np.zeros(N)
    nu_end = lam.reshape(-1, N, nx)[-1]  # the rows of each interval's end state, (N, nx)
    one = np.array([1.0])
    ends = [fn.q_poly.local(one)] + ([fn.qd_poly.local(one)] if model.mechanical else [])
    e = np.asarray(integrated, dtype=float) - np.concatenate(ends, axis=2)[:, 0, :]
    out = -np.sum(nu_end * e, axis=1)  # signed: J(true dynamics) - J, to first order
    return np.where(np.isfinite(out), out, 0.0)


def objective_error(bound: Bound, nlp: CompiledNLP, sol: Solution, fn: CollocationTrajectory) -> ObjectiveError:
    """The per-interval estimates of a converged answer (see the module docstring)."""
    J = sol.objective if sol.objective is not None else 0.0
    return ObjectiveError(quadrature=quadrature_error(bound, nlp, fn), limits=limit_error(bound, nlp, sol, fn),
                          dynamics=dynamics_error(bound, nlp, sol, fn), scale=max(1.0, abs(float(J))))


__all__ = ["ObjectiveError", "objective_error", "quadrature_error", "limit_error", "dynamics_error", "junctions", "merged_brackets", "GAUSS_POINTS", "ACTIVE_SLACK"]
