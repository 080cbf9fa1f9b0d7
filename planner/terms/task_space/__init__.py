"""Task-space terms of a URDF robot: terminal pose goals, obstacle clearance and pose costs.

Everything here is written in the robot's named frames (:mod:`planner.dynamics.kinematics`) and its
link capsules (:mod:`planner.dynamics.geometry`), in the base frame of the chain (REP 103: metres,
radians; orientations as URDF ``rpy`` = fixed-axis roll about X, pitch about Y, yaw about Z, or a
unit quaternion ``[x, y, z, w]`` as in ROS).

Two constraint blocks (registered in :mod:`planner.terms.constraints`; :mod:`.goals`, :mod:`.obstacles`):

``goals``
    ``[[goals]]``: the pose of a frame at t = T.  Position: exactly (three equality rows) or within
    ``position_tol`` (``|p(T) - p_t|^2 <= tol^2``, one row).  Orientation: exactly (the three
    entries of the skew part of ``R_t^T R(T)``) or within ``orientation_tol`` of rotation angle
    (``trace(R_t^T R(T)) - 3 >= 2 cos(tol) - 2``, one row).  The tolerance rows are divided by their
    slope at the tolerance (``2 tol`` and ``2 sin(tol)``, entered through the fixed block) and their
    bounds are small numbers, so the solver's constraint tolerance and its relative bound
    relaxation (1e-8) are ones of length and of angle, well inside verification's
    :data:`CHECK_ATOL`, while the rows stay smooth (a square root would not be at the target).
``obstacles``
    ``[obstacles]``: spheres and boxes in the base frame, kept at least ``margin`` away from every
    moving link capsule at every collocation point.  Sphere: the point-to-segment distance
    ``>= r_capsule + r_sphere + margin`` (exact).  Box: the box's signed distance at points spaced
    ``d`` (at most the capsule radius) along the capsule's segment, each ``>= sqrt((r + margin)^2
    + d^2 / 4)``: for a convex obstacle that guarantees the whole segment stays ``r + margin``
    away (the nearest box point k to any segment point lies at least that far from the two samples
    around it, and ``|m - k|^2 >= rho^2 - d^2 / 4`` between them).

Targets, obstacle centres and box orientations enter as decision blocks fixed by equal bounds
(IPOPT removes them), radii, tolerances and the margin as row bounds, so a new goal or a moved
obstacle reuses the compiled NLP; which frames, how many obstacles and which links are structure.
Verification measures both on its dense grid (:func:`planner.terms.constraints.dense_checks`):
the final pose error against the tolerances, and the exact least signed distance of every
capsule to every obstacle against the margin.

Two cost terms (registered in :mod:`planner.terms.costs`; :mod:`.pose_costs`), ``[cost.final_pose]`` (at t = T) and
``[cost.pose]`` (integrated over [0, T]): ``w_p |p - p_t|^2 + w_R |R - R_t|_F^2`` of one frame, where
``|R - R_t|_F^2 = 4 (1 - cos angle)`` (about ``2 angle^2`` near the target).  Linear in their
coefficients over the features ``[|p|^2, p, vec(R), 1]``, so a new target needs no recompilation.
"""

from planner.terms.task_space import goals, obstacles, pose_costs  # noqa: F401 - importing registers the blocks and terms
from planner.terms.task_space.goals import pose_errors
from planner.terms.task_space.obstacles import obstacle_clearance
from planner.terms.task_space.spec import (CHECK_ATOL, Box, Obstacles, PoseCost, PoseGoal, PoseTarget, Sphere,
                                     quaternion_matrix, robot_of, rpy_matrix)

__all__ = ["PoseTarget", "PoseGoal", "PoseCost", "Sphere", "Box", "Obstacles", "robot_of", "pose_errors",
           "obstacle_clearance", "rpy_matrix", "quaternion_matrix", "CHECK_ATOL"]
