"""``[cost.final_pose]`` and ``[cost.pose]``: weighted pose errors of one frame (see the package docstring)."""

from __future__ import annotations

from functools import partial

import casadi as ca
import numpy as np

from planner.terms.costs import MECHANICAL, CostTerm, register_term
from planner.dynamics.kinematics import frame_pose_function
from planner.terms.task_space.spec import PoseCost, code_digest, _final_q, robot_of

POSE_FEATURES = 14  # [|p|^2, p (3), vec(R) (9), 1]


def _pose_features(model, q, frame: str):
    R, p = frame_pose_function(model.robot, frame)(q)
    return ca.vertcat(ca.sumsqr(p), p, ca.vec(R), 1)


def _pose_structure(name: str, entry: PoseCost, model):
    """``cost.<name>``'s structure: the frame (checked on the robot) and the code's digest."""
    robot_of(model, f"cost.{name}").frame(entry.frame, f"cost.{name}.frame")
    return (entry.frame, code_digest())


def _pose_coefficients(name: str, entry: PoseCost, model) -> np.ndarray:
    """``cost.<name>``'s coefficients of the :data:`POSE_FEATURES` features, shape (14,)."""
    robot_of(model, f"cost.{name}").frame(entry.frame, f"cost.{name}.frame")
    wp = entry.weight_position if entry.position is not None else 0.0
    rot = entry.orientation()
    wr = entry.weight_orientation if rot is not None else 0.0
    p_t = np.asarray(entry.position if entry.position is not None else np.zeros(3), dtype=float)
    r_t = np.ravel(rot if rot is not None else np.zeros((3, 3)), "F")
    return np.concatenate([[wp], -2.0 * wp * p_t, -2.0 * wr * r_t, [wp * float(p_t @ p_t) + 6.0 * wr]])


# the terms hold the functions with their name bound (``partial``), so that they run at first use
for _term in (
    CostTerm("final_pose", "terminal cost w_p |p(T) - p_t|^2 + w_R |R(T) - R_t|_F^2 of a frame (planner.terms.task_space)",
             models=MECHANICAL, spec=PoseCost, size=lambda model: POSE_FEATURES,
             total=lambda tot, s: _pose_features(tot.model, _final_q(tot), s[0]),
             coefficients=partial(_pose_coefficients, "final_pose"), structure=partial(_pose_structure, "final_pose")),
    CostTerm("pose", "running cost: integral of w_p |p - p_t|^2 + w_R |R - R_t|_F^2 of a frame (planner.terms.task_space)",
             models=MECHANICAL, spec=PoseCost, size=lambda model: POSE_FEATURES,
             integrand=lambda pt, model, s: _pose_features(model, pt.q, s[0]),
             coefficients=partial(_pose_coefficients, "pose"), structure=partial(_pose_structure, "pose")),
):
    register_term(_term)
