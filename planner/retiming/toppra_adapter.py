"""The toppra methods: ``toppra`` (a given path) and ``collocation+toppra`` (a collocation's path).

Time-optimal retiming of a joint-space path under torque (and velocity/acceleration) limits:

* the path (:mod:`planner.retiming.path`) is a cubic spline in joint space over its chord length
  ``s``: through ``path.waypoints``, the straight line ``initial.q -> final.q``, or a collocation
  solution's geometric path;
* the torque limits (:mod:`planner.retiming.constraints`) come from the model's own inverse
  dynamics, vectorized over the grid;
* the timing (:mod:`planner.retiming.timing`) follows the constant path acceleration rule between
  grid points, checked on a fine grid and tightened where a limit is exceeded between grid points.

Each method exposes ``solve_*(bound, warm_start=None, deadline_at=None) -> Solution`` and the
toppra rebuild ``rebuild_toppra(bound, solution) -> TimeFunction | None``.
"""

from __future__ import annotations

import numpy as np

from planner.collocation import solve_collocation, trajectory_from_knots
from planner.terms.costs import check_terms
from planner.errors import CollocateError, ProblemError
from planner.problem import Bound
from planner.results.solution import Solution, Stats, Status

from planner.retiming.common import (Budget, RetimedTrajectory, check_samples, failure, finish, horizon_window,
                                     knots_at, require_mechanical)
from planner.retiming.constraints import torque_coefficients
from planner.retiming.path import JointPath, as_toppra_path, path_leaves_limits, path_speed, problem_path
from planner.retiming.timing import ConstAccelTiming, RetimeResult, retime, retimed_function


def require_retimable(bound: Bound, method: str) -> None:
    """A toppra method needs a fully actuated mechanical model, no jerk limit and no viscous damping."""
    require_mechanical(bound, method, fully_actuated=True)
    if np.isfinite(bound.jerk_max).any():
        raise ProblemError("limits.jerk_max", f"{method} cannot limit jerk (toppra's constraints are on path "
                                              "velocity and acceleration); use method = \"ruckig\"")
    model = bound.model
    q = np.linspace(0.3, 1.1, model.nq)
    qd = np.linspace(1.0, -0.7, model.nq)
    damping = model.bias(q, qd) - model.coriolis(q, qd) - model.gravity(q)
    if np.max(np.abs(damping)) > 1e-12:
        raise ProblemError("model.params", f"{method}: model {model.name} has viscous damping, which is linear in "
                                           "the path speed and has no place in toppra's second-order form "
                                           "(quadratic in speed); set the damping to 0 or use method = "
                                           "\"collocation\"")


def _package(bound: Bound, path: JointPath, res: RetimeResult, *, solver: str, extra: dict, budget: Budget,
             base: Stats | None = None) -> Solution:
    """The Solution of a retiming: stats, ``extra["toppra"]`` (with what a rebuild needs), verification.

    A timing found without the time left to sample and verify it is answered ``timeout``.
    """
    stats = Stats(solver=solver, iterations=res.passes, build_time=res.build_time, solve_time=res.solve_time,
                  return_status=res.return_code)
    if base is not None:
        stats.iterations = (base.iterations or 0)
        stats.build_time += base.build_time
        stats.solve_time += base.solve_time
        stats.cache_hit = base.cache_hit
        stats.n_variables, stats.n_constraints = base.n_variables, base.n_constraints
    info = {"path": path.kind, "path_length": path.length, "grid_points": int(len(res.grid)) if res.grid is not None
            else None, "passes": res.passes, "return_code": res.return_code,
            "time_optimal_duration": res.time_optimal_duration, "first_pass_excess": res.first_pass_excess,
            "tightened_limits": res.tightened}
    if res.timing is not None:  # enough to rebuild the exact time function of a saved solution
        info["rebuild"] = {"grid": res.timing.grid.tolist(), "sd": res.timing.sd.tolist(),
                           "path_s": path.s_knots.tolist(), "path_q": path.q_knots.tolist()}
    extra = {**extra, "toppra": info}
    if not res.status.ok or res.fn is None:
        return failure(bound, res.status, res.message, stats=stats, extra=extra)
    return finish(bound, res.fn, method=bound.problem.method, status=res.status, message=res.message,
                  knots=knots_at(res.fn, res.timing.t, "toppra"), stats=stats, extra=extra, budget=budget)


def solve_toppra(bound: Bound, warm_start: Solution | None = None, deadline_at: float | None = None) -> Solution:
    """Solve a ``method = "toppra"`` problem: retime the waypoint path (or the straight line).

    Boundary velocities must lie along the path's tangent (free entries mean rest).  A horizon,
    when given, bounds the duration: fixed ``T`` or ``[T_min, T_max]`` (slower than time-optimal
    only where ``T_min`` asks for it).

    Args:
        bound: the problem bound to its model.
        warm_start: unused (toppra has no starting point); accepted for the method interface.
        deadline_at: a ``time.monotonic()`` instant after which the solve stops with ``timeout``.

    Returns:
        A :class:`Solution` (status ``infeasible`` with the reason when no timing exists).

    Raises:
        ProblemError: the problem does not suit toppra (naming the field).
    """
    budget = Budget.of(bound, deadline_at)
    require_retimable(bound, "toppra")
    check_terms(bound.model, bound.problem.cost, retiming_method="toppra")
    window = horizon_window(bound)
    if window is not None:
        check_samples(bound, window[0], exact=False)
    path = problem_path(bound)
    nq = bound.model.nq
    sd0 = path_speed(bound.x0[nq:], path(0.0, 1), "initial.qd")
    sd1 = path_speed(bound.xf[nq:], path(path.length, 1), "final.qd")
    leaves = path_leaves_limits(bound, path)
    if leaves is not None:
        return failure(bound, Status.INFEASIBLE, leaves, stats=Stats(solver="toppra"), extra={})
    res = retime(bound, path, sd_start=sd0, sd_end=sd1, window=window, budget=budget)
    return _package(bound, path, res, solver="toppra", extra={"toppra_duration": res.fn.final_time if res.fn else None},
                    budget=budget)


def solve_collocation_toppra(bound: Bound, warm_start: Solution | None = None,
                             deadline_at: float | None = None) -> Solution:
    """Solve by collocation, then retime the collocation's geometric path time-optimally with toppra.

    The collocation stage solves the problem as stated (its cost, horizon and limits); the toppra
    stage keeps its path and its boundary velocities and finds the fastest timing under the same
    torque, velocity and acceleration limits.  Both durations are in ``extra``.

    Args:
        bound: the problem bound to its model.
        warm_start: a previous solution for the collocation stage.
        deadline_at: a ``time.monotonic()`` instant after which the solve stops with ``timeout``.

    Raises:
        ProblemError: the problem does not suit this method (naming the field).
    """
    if bound.problem.horizon is None:
        raise ProblemError("horizon", "collocation+toppra solves the collocation problem first: give a horizon "
                                      "(T, or T_min and T_max)")
    require_retimable(bound, "collocation+toppra")
    budget = Budget.of(bound, deadline_at)  # one budget for both stages
    coll = solve_collocation(bound, warm_start=warm_start, deadline_at=budget.deadline)
    summary = {"status": coll.status.value, "message": coll.message, "objective": coll.objective,
               "final_time": coll.final_time, "iterations": coll.stats.iterations,
               "solve_time": coll.stats.solve_time, "verification_passed": coll.verification.passed}
    extra = {"collocation_duration": coll.final_time, "collocation": summary}
    if not coll.ok or coll.knots is None:
        return failure(bound, coll.status, f"collocation stage: {coll.message}", stats=coll.stats, extra=extra)
    fn = trajectory_from_knots(bound, coll.knots)
    try:
        path = JointPath.from_time_function(fn)
    except ValueError as exc:
        return failure(bound, Status.ERROR, f"collocation stage: {exc}", stats=coll.stats, extra=extra)
    _, qd_ends, _, _ = fn.evaluate(np.array([0.0, fn.final_time]))
    sd0 = path_speed(qd_ends[0], path(0.0, 1), "initial.qd", strict=False)
    sd1 = path_speed(qd_ends[1], path(path.length, 1), "final.qd", strict=False)
    res = retime(bound, path, sd_start=sd0, sd_end=sd1, budget=budget)
    extra["toppra_duration"] = res.fn.final_time if res.fn is not None else None
    sol = _package(bound, path, res, solver=f"{coll.stats.solver}+toppra", extra=extra, budget=budget,
                   base=coll.stats)
    if sol.ok:
        sol.message = (f"collocation ({coll.final_time:.6g} s, {coll.status.value}) retimed by toppra to "
                       f"{sol.final_time:.6g} s: {res.message}")
    return sol


def toppra_time_function(bound: Bound, info: dict) -> RetimedTrajectory:
    """The time function recorded in a toppra solution's ``extra["toppra"]`` (its ``rebuild`` entry)."""
    data = info["rebuild"]
    path = JointPath(np.asarray(data["path_s"], dtype=float), np.asarray(data["path_q"], dtype=float),
                     info.get("path", "saved"))
    return retimed_function(bound, path, ConstAccelTiming(np.asarray(data["grid"], dtype=float),
                                                          np.asarray(data["sd"], dtype=float)))


def rebuild_toppra(bound: Bound, solution: Solution) -> RetimedTrajectory | None:
    """The exact time function of a saved ``toppra`` or ``collocation+toppra`` solution, for re-verification.

    Rebuilt from the path spline and path-velocity profile in ``extra["toppra"]["rebuild"]``.

    Returns:
        The time function, or ``None`` when the record is missing or unreadable (whether it still
        reproduces the saved samples is :mod:`planner.verify.saved`'s test).
    """
    info = solution.extra.get("toppra")
    if not isinstance(info, dict) or "rebuild" not in info or solution.trajectory is None:
        return None
    try:
        return toppra_time_function(bound, info)
    except (KeyError, TypeError, ValueError, IndexError, CollocateError):
        return None  # an unreadable record: the samples are checked instead


__all__ = ["solve_toppra", "solve_collocation_toppra", "rebuild_toppra", "toppra_time_function",
           "require_retimable",
           # the pieces, from their own modules (kept importable from here)
           "JointPath", "as_toppra_path", "problem_path", "ConstAccelTiming", "RetimeResult", "retime",
           "retimed_function", "torque_coefficients"]
