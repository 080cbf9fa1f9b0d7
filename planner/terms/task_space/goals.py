"""``[[goals]]``: the pose of named frames at t = T, exactly or within tolerances (see the package docstring)."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from planner.terms.constraints import ConstraintBlock, DenseCheck, register_block
from planner.terms.costs import Totals
from planner.dynamics.kinematics import frame_pose_function
from planner.terms.task_space.spec import CHECK_ATOL, code_digest, PoseTarget, _final_q, robot_of

def _check_goals(problem, model) -> None:
    if not problem.goals:
        return
    robot = robot_of(model, "goals")
    for i, goal in enumerate(problem.goals):
        robot.frame(goal.frame, f"goals[{i}].frame")


def _goal_structure(bound, scheme):
    goals = bound.problem.goals
    if not goals:
        return None
    rows = tuple((g.frame, g.position is not None, g.position_tol == 0, g.orientation() is not None,
                  g.orientation_tol == 0) for g in goals)
    return (code_digest(), rows)


def _goal_variables(layout, value, model, Mf) -> list[str]:
    layout.add("G_goals", 14, len(value[1]))
    return ["G_goals"]


def _goal_variable_bounds(layout, value, bound) -> dict:
    cols = []
    for g in bound.problem.goals:
        rot = g.orientation()
        c = 1.0 / _rotation_scale(g.orientation_tol)
        rot = np.eye(3) if rot is None else c * rot
        scale = 1.0 / _length_scale(g.position_tol)
        cols.append(np.concatenate([g.position or np.zeros(3), np.ravel(rot, "F"), [scale, 3.0 * c]]))
    fixed = np.concatenate(cols)
    return {"G_goals": (fixed, fixed)}


def _length_scale(tol: float) -> float:
    """``2 tol``: ``|d|^2 / (2 tol)`` changes like ``|d|`` at ``|d| = tol`` (1 for an exact goal)."""
    return 2.0 * tol if tol > 0 else 1.0


def _rotation_scale(tol: float) -> float:
    """``2 sin(tol)``: ``trace(R_t^T R) / (2 sin tol)`` changes like the angle at the tolerance (1 when exact)."""
    return 2.0 * math.sin(tol) if tol > 0 else 1.0


def _vee(m):
    """The axis part of a rotation's skew part: ``sin(angle) * axis`` of ``m`` (3, 1)."""
    return 0.5 * ca.vertcat(m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1])


def _goal_rows(tot: Totals, value):
    G = tot.blocks["G_goals"]
    robot = tot.model.robot
    qT = _final_q(tot)
    rows = []
    for i, (frame, has_pos, pos_exact, has_rot, rot_exact) in enumerate(value[1]):
        R, p = frame_pose_function(robot, frame)(qT)
        if has_pos:
            d = p - G[0:3, i]
            rows.append(d if pos_exact else G[12, i] * ca.sumsqr(d))
        if has_rot:
            m = ca.reshape(G[3:12, i], 3, 3).T @ R
            rows.append(_vee(m) if rot_exact else ca.trace(m) - G[13, i])
    return ca.vertcat(*rows)


def _goal_bounds(bound, value, n: int):
    lo, hi = [], []
    for g in bound.problem.goals:
        if g.position is not None:
            if g.position_tol == 0:
                lo += [0.0] * 3
                hi += [0.0] * 3
            else:
                lo.append(-np.inf)
                hi.append(g.position_tol ** 2 / _length_scale(g.position_tol))
        if g.orientation() is not None:
            if g.orientation_tol == 0:
                lo += [0.0] * 3
                hi += [0.0] * 3
            else:
                lo.append(-2.0 * (1.0 - math.cos(g.orientation_tol)) / _rotation_scale(g.orientation_tol))
                hi.append(np.inf)
    return np.array(lo), np.array(hi)


def pose_errors(robot, frame: str, q: np.ndarray, target: PoseTarget) -> tuple[float | None, float | None]:
    """``(|p - p_t| in m, rotation angle to the target in rad)`` of a frame at ``q`` (None: no target)."""
    R, p = (np.array(v, dtype=float) for v in frame_pose_function(robot, frame)(np.asarray(q, dtype=float)))
    pos = float(np.linalg.norm(p.ravel() - np.asarray(target.position))) if target.position is not None else None
    rot_t = target.orientation()
    angle = None
    if rot_t is not None:
        angle = float(math.acos(min(1.0, max(-1.0, (float(np.trace(rot_t.T @ R)) - 1.0) / 2.0))))
    return pos, angle


def _goal_dense_check(bound, t: np.ndarray, q: np.ndarray) -> list[DenseCheck]:
    goals = bound.problem.goals
    if not goals:
        return []
    out = []
    for i, g in enumerate(goals):
        pos, angle = pose_errors(bound.model.robot, g.frame, q[-1], g)
        for key, err, tol, unit in (("position", pos, g.position_tol, "m"), ("orientation", angle, g.orientation_tol,
                                                                             "rad")):
            if err is None:
                continue
            excess = max(0.0, err - tol - CHECK_ATOL)
            note = (f"goals[{i}].{key}: frame {g.frame} ends {err:.3g} {unit} from its target "
                    f"(goals[{i}].{key}_tol = {tol:.3g} {unit})") if excess > 0 else None
            out.append(DenseCheck(f"goals[{i}].{key}", excess, note))
    return out


register_block(ConstraintBlock(
    "goals", "task-space pose of named frames at t = T (exact or within tolerances)",
    _goal_structure, _goal_rows, _goal_bounds, variables=_goal_variables,
    variable_bounds=_goal_variable_bounds, check=_check_goals, dense_check=_goal_dense_check))
