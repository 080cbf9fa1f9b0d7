"""Re-checking a saved Solution: rebuild its exact time function by its method, then verify it."""

from __future__ import annotations

import numpy as np

from planner.problem.methods import get_method
from planner.problem import Bound, bind
from planner.results.solution import Solution, Trajectory, Verification
from planner.results.trajectory import SampledTrajectory, TimeFunction
from planner.verify import verify

MATCH_RTOL = 1e-9  # a rebuilt function must reproduce the saved samples to this relative tolerance


def matches_samples(fn: TimeFunction, traj: Trajectory) -> bool:
    """True when ``fn`` reproduces the saved samples (duration, q, qd, tau) to ``MATCH_RTOL``."""
    if abs(fn.final_time - float(traj.t[-1])) > MATCH_RTOL * max(1.0, fn.final_time):
        return False
    q, qd, _, tau = fn.evaluate(np.asarray(traj.t, dtype=float))
    for mine, saved in ((q, traj.q), (qd, traj.qd), (tau, traj.tau)):
        saved = np.asarray(saved, dtype=float)
        if saved.shape != mine.shape:
            return False
        if saved.size and np.max(np.abs(saved - mine)) > MATCH_RTOL * max(1.0, float(np.max(np.abs(mine)))):
            return False
    return True


def rebuilt_time_function(bound: Bound, solution: Solution) -> TimeFunction | None:
    """The exact time function of a saved solution, rebuilt by its method (knots and scheme, or a
    retiming's own parameterization); ``None`` when the record cannot be rebuilt or the rebuilt
    function no longer reproduces the saved samples (an edited file)."""
    try:
        fn = get_method(solution.method).rebuild(bound, solution)
    except Exception:  # noqa: BLE001 - an unreadable record is not rebuilt
        return None
    if fn is None or solution.trajectory is None or not matches_samples(fn, solution.trajectory):
        return None
    return fn


def saved_time_function(bound: Bound, solution: Solution) -> TimeFunction:
    """The time function a saved solution stands for: rebuilt exactly where possible
    (:func:`rebuilt_time_function`), otherwise its samples interpolated (cubic Hermite positions and
    velocities, linear efforts)."""
    fn = rebuilt_time_function(bound, solution)
    return fn if fn is not None else SampledTrajectory.from_samples(solution.trajectory)


def check_saved(solution: Solution) -> Verification:
    """Re-run verification on a saved solution (its ``spec`` and ``trajectory``; with ``[feedback]``,
    the closed loop of its saved gains)."""
    if solution.spec is None or solution.trajectory is None:
        return Verification(passed=False, notes=["the solution has no problem spec or no trajectory to check"])
    bound = bind(solution.spec)
    fn = saved_time_function(bound, solution)
    ver = verify(bound, fn)
    if bound.feedback is not None and bound.feedback.check:
        from planner.verify.closed_loop import recheck

        if solution.gains is None:
            ver.passed = False
            ver.notes.append("the problem asks for [feedback] but the solution has no gains to check")
        else:
            try:
                ver.closed_loop = recheck(bound, solution, fn)
            except ValueError as exc:
                ver.passed = False
                ver.notes.append(f"the saved gains cannot be simulated: {exc}")
            else:
                ver.passed = bool(ver.passed and ver.closed_loop.passed)
    return ver


__all__ = ["check_saved", "saved_time_function", "rebuilt_time_function", "matches_samples"]
