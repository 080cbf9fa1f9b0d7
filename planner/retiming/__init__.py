"""Retiming: time parameterization of joint-space motions with toppra and ruckig.

Three methods, registered in :mod:`planner.problem.methods`, each as ``solve(bound, warm_start=None,
deadline_at=None) -> Solution`` and ``rebuild(bound, solution) -> TimeFunction | None`` (the exact
time function of a saved solution, ``None`` when its samples no longer match):

* ``toppra`` (:func:`solve_toppra`, :func:`rebuild_toppra`): the time-optimal timing of a fixed
  path (``path.waypoints``, or the straight line from ``initial.q`` to ``final.q``) under torque
  limits from the model's inverse dynamics, plus velocity and acceleration limits;
* ``ruckig`` (:func:`solve_ruckig`, :func:`rebuild_ruckig`): the time-optimal (or fixed-duration)
  state-to-state motion under velocity, acceleration and jerk limits;
* ``collocation+toppra`` (:func:`solve_collocation_toppra`, :func:`rebuild_toppra`): solve by
  collocation, then retime its geometric path with toppra.

Each returns the same :class:`~planner.results.solution.Solution` as collocation, verified by
:func:`planner.verify.verify`.  toppra and ruckig themselves are imported only when used.
"""

from __future__ import annotations

from planner.problem.methods import Method, register_method
from planner.retiming.common import RetimedTrajectory
from planner.retiming.ruckig_adapter import rebuild_ruckig, solve_ruckig
from planner.retiming.toppra_adapter import rebuild_toppra, solve_collocation_toppra, solve_toppra

for _method in (
    Method("toppra", "time-optimal retiming of a joint-space path under torque, velocity and acceleration limits",
           solve=solve_toppra, rebuild=rebuild_toppra),
    Method("ruckig", "jerk-limited time-optimal (or fixed-duration) state-to-state motion",
           solve=solve_ruckig, rebuild=rebuild_ruckig),
    Method("collocation+toppra", "collocation's path, retimed by toppra",
           solve=solve_collocation_toppra, rebuild=rebuild_toppra, transcribes=True),
):
    register_method(_method)

__all__ = ["solve_toppra", "solve_ruckig", "solve_collocation_toppra", "rebuild_toppra", "rebuild_ruckig",
           "RetimedTrajectory"]
