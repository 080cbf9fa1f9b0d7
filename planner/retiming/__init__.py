"""Retiming: time parameterization of joint-space motions with toppra and ruckig.

``solve_retiming(bound)`` dispatches on ``problem.method``:

* ``toppra``: the time-optimal timing of a fixed path (``path.waypoints``, or the straight line
  from ``initial.q`` to ``final.q``) under torque limits from the model's inverse dynamics, plus
  velocity and acceleration limits;
* ``ruckig``: the time-optimal (or fixed-duration) state-to-state motion under velocity,
  acceleration and jerk limits;
* ``collocation+toppra``: solve by collocation, then retime its geometric path with toppra.

Each returns the same :class:`~planner.solution.Solution` as collocation, verified by
:func:`planner.verify.verify`.  toppra and ruckig are imported only when used.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from planner.problem import Bound
    from planner.solution import Solution


def solve_retiming(bound: "Bound", warm_start: "Solution | None" = None,
                   deadline_at: float | None = None) -> "Solution":
    """Solve a bound problem whose method is ``toppra``, ``ruckig`` or ``collocation+toppra``.

    Args:
        bound: the problem bound to its model.
        warm_start: a previous solution (used by the collocation stage of ``collocation+toppra``).
        deadline_at: a ``time.monotonic()`` instant for the collocation stage.

    Returns:
        The :class:`Solution`; never ``None``.

    Raises:
        ProblemError: the problem does not suit the method (naming the field).
    """
    from planner.errors import ProblemError

    method = bound.problem.method
    if method == "toppra":
        from planner.retiming.toppra_adapter import solve_toppra
        return solve_toppra(bound)
    if method == "ruckig":
        from planner.retiming.ruckig_adapter import solve_ruckig
        return solve_ruckig(bound)
    if method == "collocation+toppra":
        from planner.retiming.toppra_adapter import solve_collocation_toppra
        return solve_collocation_toppra(bound, warm_start=warm_start, deadline_at=deadline_at)
    raise ProblemError("method", f"not a retiming method: {method!r}")


def trajectory_from_solution(bound: "Bound", solution: "Solution"):
    """The exact time function of a saved retiming solution, for re-verification.

    toppra solutions carry their path spline and path-velocity profile in
    ``extra["toppra"]["rebuild"]``; ruckig is deterministic and is simply run again.  Returns
    ``None`` (the caller falls back to the samples) when the solution is not a retiming one,
    cannot be rebuilt, or its saved samples disagree with the rebuilt function (e.g. edited).
    """
    import numpy as np

    fn = None
    try:
        if solution.method in ("toppra", "collocation+toppra"):
            from planner.retiming.toppra_adapter import rebuild
            info = solution.extra.get("toppra", {})
            fn = rebuild(bound, info) if "rebuild" in info else None
        elif solution.method == "ruckig":
            from planner.retiming.ruckig_adapter import rebuild
            fn = rebuild(bound)
    except Exception:  # noqa: BLE001 - an unreadable record falls back to the samples
        return None
    if fn is None or solution.trajectory is None:
        return None
    tr = solution.trajectory
    if abs(fn.final_time - float(tr.t[-1])) > 1e-9 * max(1.0, fn.final_time):
        return None
    q, qd, _, tau = fn.evaluate(np.asarray(tr.t, dtype=float))
    for mine, saved in ((q, tr.q), (qd, tr.qd), (tau, tr.tau)):
        saved = np.asarray(saved, dtype=float)
        if saved.shape != mine.shape or np.max(np.abs(saved - mine)) > 1e-9 * max(1.0, float(np.max(np.abs(mine)))):
            return None
    return fn


__all__ = ["solve_retiming", "trajectory_from_solution"]
