"""Task-space terms of a URDF robot: terminal pose goals, obstacle clearance and pose costs.

Everything here is written in the robot's named frames (:mod:`planner.dynamics.kinematics`) and its
link capsules (:mod:`planner.dynamics.geometry`), in the base frame of the chain (REP 103: metres,
radians; orientations as URDF ``rpy`` = fixed-axis roll about X, pitch about Y, yaw about Z, or a
unit quaternion ``[x, y, z, w]`` as in ROS).

Two constraint blocks (registered in :mod:`planner.constraints`):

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
Verification measures both on its dense grid (:func:`planner.constraints.dense_checks`):
the final pose error against the tolerances, and the exact least signed distance of every
capsule to every obstacle against the margin.

Two cost terms (registered in :mod:`planner.costs`), ``[cost.final_pose]`` (at t = T) and
``[cost.pose]`` (integrated over [0, T]): ``w_p |p - p_t|^2 + w_R |R - R_t|_F^2`` of one frame, where
``|R - R_t|_F^2 = 4 (1 - cos angle)`` (about ``2 angle^2`` near the target).  Linear in their
coefficients over the features ``[|p|^2, p, vec(R), 1]``, so a new target needs no recompilation.
"""

from __future__ import annotations

import hashlib
import math
from functools import lru_cache
from pathlib import Path
from typing import Annotated

import casadi as ca
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from planner.constraints import ConstraintBlock, DenseCheck, register_block
from planner.costs import MECHANICAL, CostTerm, Totals, register_term
from planner.dynamics.geometry import (box_point_distance, segment_box_distance, segment_point_distance,
                                       segment_point_distance_np)
from planner.dynamics.kinematics import frame_pose_function
from planner.errors import ProblemError

Number = Annotated[float, Field(allow_inf_nan=False)]
Vec3 = Annotated[list[Number], Field(min_length=3, max_length=3)]
CHECK_ATOL = 1e-6  # m and rad: a goal or a clearance counts as held within this on the dense grid


def _code_digest() -> str:
    """A hash of the code that writes these rows (the NLP's disk cache key must change with it)."""
    here = Path(__file__).resolve().parent
    h = hashlib.sha256()
    for f in (here / "task_space.py", here / "dynamics" / "kinematics.py", here / "dynamics" / "geometry.py"):
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


CODE_DIGEST = _code_digest()


# --- schema -------------------------------------------------------------------------------------

class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def rpy_matrix(rpy) -> np.ndarray:
    """URDF ``rpy``: ``Rz(yaw) Ry(pitch) Rx(roll)``, shape (3, 3)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def quaternion_matrix(quat) -> np.ndarray:
    """A quaternion ``[x, y, z, w]`` (normalized here) as a rotation matrix, shape (3, 3)."""
    x, y, z, w = np.asarray(quat, dtype=float) / np.linalg.norm(quat)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class PoseTarget(_Spec):
    """A frame and where it should be: a position, an orientation, or both (base frame)."""

    frame: str = Field(description="URDF link name (a frame riding on the chain, e.g. tool0)")
    position: Vec3 | None = Field(default=None, description="target origin of the frame, m")
    rpy: Vec3 | None = Field(default=None, description="target orientation, URDF roll-pitch-yaw, rad")
    quaternion: Annotated[list[Number], Field(min_length=4, max_length=4)] | None = Field(
        default=None, description="target orientation as a quaternion [x, y, z, w] (ROS order; normalized)")

    @field_validator("quaternion")
    @classmethod
    def _unit(cls, v):
        if v is not None and not np.linalg.norm(v) > 1e-9:
            raise ValueError("a rotation quaternion must have a nonzero norm")
        return v

    @model_validator(mode="after")
    def _one_orientation(self):
        if self.rpy is not None and self.quaternion is not None:
            raise ValueError("give the orientation as rpy or as quaternion, not both")
        if self.position is None and self.orientation() is None:
            raise ValueError("give a position, an orientation (rpy or quaternion) or both")
        return self

    def orientation(self) -> np.ndarray | None:
        """The target rotation matrix (base -> frame), or ``None``."""
        if self.rpy is not None:
            return rpy_matrix(self.rpy)
        if self.quaternion is not None:
            return quaternion_matrix(self.quaternion)
        return None


class PoseGoal(PoseTarget):
    """A terminal constraint on a frame's pose at t = T (collocation)."""

    position_tol: Number = Field(default=0.0, ge=0, description="|p(T) - position| <= tol, m (0: exact)")
    orientation_tol: Number = Field(default=0.0, ge=0, le=math.pi,
                                    description="angle between R(T) and the target orientation <= tol, rad (0: exact)")


class PoseCost(PoseTarget):
    """``w_p |p - position|^2 + w_R |R - R_t|_F^2`` of one frame (``|R - R_t|_F^2 = 4 (1 - cos angle)``)."""

    weight_position: Number = Field(default=1.0, ge=0, description="w_p, 1/m^2")
    weight_orientation: Number = Field(default=1.0, ge=0, description="w_R (unused without an orientation target)")


class Sphere(_Spec):
    """A ball in the base frame."""

    name: str | None = Field(default=None, description="label in notes (default obstacles.spheres[i])")
    center: Vec3 = Field(description="m")
    radius: Number = Field(gt=0, description="m")


class Box(_Spec):
    """A box in the base frame (centre, full edge lengths, optional URDF rpy orientation)."""

    name: str | None = Field(default=None, description="label in notes (default obstacles.boxes[i])")
    center: Vec3 = Field(description="m")
    size: Annotated[list[Annotated[float, Field(gt=0, allow_inf_nan=False)]], Field(min_length=3, max_length=3)] = \
        Field(description="edge lengths along the box's x, y, z, m (as URDF <box size>)")
    rpy: Vec3 | None = Field(default=None, description="orientation, URDF roll-pitch-yaw, rad (default: axis-aligned)")


class Obstacles(_Spec):
    """Obstacles every moving link capsule keeps ``margin`` away from (collocation points, dense-grid check)."""

    margin: Number = Field(default=0.0, ge=0, description="least signed distance kept, m")
    link_radius: Number | None = Field(default=None, gt=0, description="radius of the link-length capsules "
                                       "(links without primitive collision geometry), m (default 0.05)")
    links: list[str] | None = Field(default=None, description="URDF links checked (default: every moving link)")
    buffer: Number = Field(default=0.0, ge=0, description="extra distance asked at the collocation points only, m: "
                           "between them the interpolated motion can pass closer than at them, and verification "
                           "checks the margin on its dense grid")
    spheres: list[Sphere] = Field(default_factory=list)
    boxes: list[Box] = Field(default_factory=list)


# --- what the blocks share ----------------------------------------------------------------------

def robot_of(model, field: str):
    """The URDF robot of a model (its frames and capsules).

    Raises:
        ProblemError: (``field``) the model has no URDF.
    """
    robot = getattr(model, "robot", None)
    if robot is None:
        raise ProblemError(field, f"task-space terms need a URDF robot (model.robot, model.urdf or model.urdf_text); "
                                  f"model {model.name} has no named frames")
    return robot


def _final_q(tot: Totals):
    return tot.X[:tot.model.nq, -1]


# --- goals ----------------------------------------------------------------------------------------

def _check_goals(problem, model) -> None:
    if not problem.goals:
        return
    if problem.method != "collocation":
        raise ProblemError("goals", f"task-space goals are for method = \"collocation\" ({problem.method} follows "
                                    "a joint-space path)")
    robot = robot_of(model, "goals")
    for i, goal in enumerate(problem.goals):
        robot.frame(goal.frame, f"goals[{i}].frame")


def _goal_structure(bound, scheme):
    goals = bound.problem.goals
    if not goals:
        return None
    rows = tuple((g.frame, g.position is not None, g.position_tol == 0, g.orientation() is not None,
                  g.orientation_tol == 0) for g in goals)
    return (CODE_DIGEST, rows)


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


# --- obstacles ------------------------------------------------------------------------------------

def _obstacle_names(obs) -> list[str]:
    return ([s.name or f"obstacles.spheres[{j}]" for j, s in enumerate(obs.spheres)]
            + [b.name or f"obstacles.boxes[{j}]" for j, b in enumerate(obs.boxes)])


def _radius(cap, obs) -> float:
    return float(obs.link_radius) if obs.link_radius is not None and cap.source == "length" else float(cap.radius)


def _checked(robot, obs) -> tuple[int, ...]:
    """Indices (into ``robot.capsules``) of the moving capsules the problem checks."""
    wanted = set(obs.links) if obs.links is not None else None
    return tuple(k for k, c in enumerate(robot.capsules) if c.joint >= 0 and (wanted is None or c.link in wanted))


def _samples(cap, radius: float) -> int:
    """Points along a capsule's segment for the box rows: spaced at most the capsule radius."""
    length = float(np.linalg.norm(cap.b - cap.a))
    return 1 if length < 1e-12 else max(2, int(math.ceil(length / radius)) + 1)


def _box_frame(box: Box) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rot = rpy_matrix(box.rpy) if box.rpy is not None else np.eye(3)
    return np.asarray(box.center, dtype=float), rot, 0.5 * np.asarray(box.size, dtype=float)


def _clearances(robot, obs, indices, q: np.ndarray) -> np.ndarray:
    """Exact signed distances minus capsule radii, shape (m, n_obstacles, n_capsules), m."""
    a, b = _capsule_ends(robot, indices, np.atleast_2d(q))  # (m, k, 3) each
    radii = np.array([_radius(robot.capsules[k], obs) for k in indices])
    out = []
    for s in obs.spheres:
        c = np.asarray(s.center, dtype=float)
        out.append(segment_point_distance_np(a, b, c) - radii[None, :] - s.radius)
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        d = segment_box_distance(a.reshape(-1, 3), b.reshape(-1, 3), center, rot, half).reshape(a.shape[:2])
        out.append(d - radii[None, :])
    return np.stack(out, axis=1) if out else np.zeros((len(q), 0, len(indices)))


def _capsule_ends(robot, indices, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """End points in the base frame of the capsules ``indices`` at each row of ``q``: (m, k, 3) each."""
    f = _ends_function(robot.digest, robot.base, robot.tip, indices, robot)
    A, B = (np.array(v, dtype=float) for v in f.map(len(q))(q.T))  # (3, k * m)
    k = len(indices)
    return A.T.reshape(len(q), k, 3), B.T.reshape(len(q), k, 3)


@lru_cache(maxsize=64)
def _ends_function(digest, base, tip, indices: tuple, robot) -> ca.Function:
    q = ca.SX.sym("q", robot.n)
    poses = robot.chain.link_poses(q)
    ends = [_in_base(robot.capsules[k], poses) for k in indices]
    return ca.Function("capsule_ends", [q], [ca.horzcat(*[e[0] for e in ends]), ca.horzcat(*[e[1] for e in ends])])


def _in_base(cap, poses):
    rot, pos = poses[cap.joint]
    return pos + rot @ ca.DM(cap.a.reshape(3, 1)), pos + rot @ ca.DM(cap.b.reshape(3, 1))


def _check_obstacles(problem, model) -> None:
    obs = problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return
    if problem.method != "collocation":
        raise ProblemError("obstacles", f"obstacle avoidance is for method = \"collocation\" ({problem.method} "
                                        "follows a joint-space path)")
    robot = robot_of(model, "obstacles")
    links = {c.link for c in robot.capsules}
    for i, name in enumerate(obs.links or []):
        if name not in links:
            raise ProblemError(f"obstacles.links[{i}]", f"no capsule on link {name!r} (links with capsules: "
                                                        f"{', '.join(sorted(links))})")
    indices = _checked(robot, obs)
    if not indices:
        raise ProblemError("obstacles.links", "none of these links moves: nothing to keep clear")
    fixed = tuple(k for k, c in enumerate(robot.capsules) if c.joint < 0 and (obs.links is None or c.link in obs.links))
    if fixed:  # a link that never moves and touches an obstacle: no motion can help
        names = _obstacle_names(obs)
        d = _base_clearances(robot, obs, fixed)
        j, i = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[j, i] < obs.margin:
            raise ProblemError(_field_of(obs, j), f"{names[j]} is {d[j, i]:.3g} m from link "
                                                  f"{robot.capsules[fixed[i]].link}, which does not move "
                                                  f"(margin {obs.margin:g} m)")
    q0 = problem.initial.q
    if q0 is not None and all(isinstance(v, (int, float)) for v in q0) and len(q0) == model.nq:
        d = _clearances(robot, obs, indices, np.array(q0, dtype=float))[0]
        j, i = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[j, i] < obs.margin:
            raise ProblemError("initial.q", f"the start is in collision: link {robot.capsules[indices[i]].link} is "
                                            f"{d[j, i]:.3g} m from {_obstacle_names(obs)[j]} (margin {obs.margin:g} m)")


def _field_of(obs, j: int) -> str:
    ns = len(obs.spheres)
    return f"obstacles.spheres[{j}]" if j < ns else f"obstacles.boxes[{j - ns}]"


def _base_clearances(robot, obs, fixed) -> np.ndarray:
    """Clearances (n_obstacles, k) of capsules riding on the base (their points are already in the base frame)."""
    a = np.array([[robot.capsules[k].a for k in fixed]])
    b = np.array([[robot.capsules[k].b for k in fixed]])
    radii = np.array([_radius(robot.capsules[k], obs) for k in fixed])
    rows = [segment_point_distance_np(a, b, np.asarray(s.center))[0] - radii - s.radius for s in obs.spheres]
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        rows.append(segment_box_distance(a[0], b[0], center, rot, half) - radii)
    return np.array(rows)


def _obstacle_structure(bound, scheme):
    obs = bound.problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return None
    robot = bound.model.robot
    indices = _checked(robot, obs)
    samples = tuple(_samples(robot.capsules[k], _radius(robot.capsules[k], obs)) for k in indices)
    return (CODE_DIGEST, indices, len(obs.spheres), len(obs.boxes), samples)


def _obstacle_variables(layout, value, model, Mf) -> list[str]:
    _, _, ns, nb, _ = value
    layout.add("G_obstacles", 3 * ns + 15 * nb, 1)
    return ["G_obstacles"]


def _obstacle_variable_bounds(layout, value, bound) -> dict:
    obs = bound.problem.obstacles
    parts = [np.asarray(s.center, dtype=float) for s in obs.spheres]
    for box in obs.boxes:
        center, rot, half = _box_frame(box)
        parts += [center, np.ravel(rot, "F"), half]
    fixed = np.concatenate(parts)
    return {"G_obstacles": (fixed, fixed)}


@lru_cache(maxsize=64)
def _obstacle_function(value, robot) -> ca.Function:
    """``rows(q, G)`` at one configuration: sphere distances, then box distances at the samples."""
    _, indices, ns, nb, samples = value
    q = ca.SX.sym("q", robot.n)
    G = ca.SX.sym("G", 3 * ns + 15 * nb)
    poses = robot.chain.link_poses(q)
    ends = [_in_base(robot.capsules[k], poses) for k in indices]
    rows = []
    for j in range(ns):
        c = G[3 * j:3 * j + 3]
        rows += [segment_point_distance(a, b, c) for a, b in ends]
    for j in range(nb):
        o = 3 * ns + 15 * j
        center, rot, half = G[o:o + 3], ca.reshape(G[o + 3:o + 12], 3, 3), G[o + 12:o + 15]
        for (a, b), n in zip(ends, samples):
            for s in (np.linspace(0.0, 1.0, n) if n > 1 else [0.0]):
                rows.append(box_point_distance(a + float(s) * (b - a), center, rot, half))
    return ca.Function("obstacle_rows", [q, G], [ca.vertcat(*rows)])


def _obstacle_rows(tot: Totals, value):
    f = _obstacle_function(value, tot.model.robot)
    Mf = tot.U.shape[1]
    M = tot.X.shape[1]
    return ca.vec(f.map(Mf)(tot.X[:tot.model.nq, M - Mf:], tot.blocks["G_obstacles"]))


def _obstacle_bounds(bound, value, n: int):
    _, indices, ns, nb, samples = value
    obs = bound.problem.obstacles
    robot = bound.model.robot
    radii = [_radius(robot.capsules[k], obs) for k in indices]
    lo = []
    keep = obs.margin + obs.buffer
    for s in obs.spheres:
        lo += [r + s.radius + keep for r in radii]
    for _box in obs.boxes:
        for k, r, m in zip(indices, radii, samples):
            length = float(np.linalg.norm(robot.capsules[k].b - robot.capsules[k].a))
            spacing = length / (m - 1) if m > 1 else 0.0
            lo += [math.sqrt((r + keep) ** 2 + spacing ** 2 / 4.0)] * m
    per = np.array(lo)
    reps = n // len(per)
    return np.tile(per, reps), np.full(n, np.inf)


def obstacle_clearance(bound, q: np.ndarray) -> tuple[np.ndarray, list[str], list[str]]:
    """Exact clearances of a motion: ``(d (m, n_obstacles, n_links), obstacle names, link names)``, m.

    ``d`` is the least signed distance between each obstacle and each checked capsule (radii
    subtracted: negative means overlap) at every row of ``q`` (m, nq).
    """
    obs = bound.problem.obstacles
    robot = bound.model.robot
    indices = _checked(robot, obs)
    return (_clearances(robot, obs, indices, q), _obstacle_names(obs),
            [robot.capsules[k].link for k in indices])


def _obstacle_dense_check(bound, t: np.ndarray, q: np.ndarray) -> list[DenseCheck]:
    obs = bound.problem.obstacles
    if obs is None or not (obs.spheres or obs.boxes):
        return []
    d, names, links = obstacle_clearance(bound, q)
    worst = d.min(axis=0)  # (n_obstacles, n_links)
    j, i = np.unravel_index(int(np.argmin(worst)), worst.shape)
    k = int(np.argmin(d[:, j, i]))
    notes = [f"obstacle clearance: least signed distance {worst[j, i]:.4g} m (margin {obs.margin:g} m), "
             f"{names[j]} and link {links[i]} at t = {t[k]:.4g} s on the dense grid"]
    for jj, ii in zip(*np.nonzero(worst < obs.margin - CHECK_ATOL)):
        kk = int(np.argmin(d[:, jj, ii]))
        notes.append(f"obstacle {names[jj]} and link {links[ii]}: signed distance {worst[jj, ii]:.4g} m is below "
                     f"the margin {obs.margin:g} m at t = {t[kk]:.4g} s on the dense grid")
    excess = float(max(0.0, obs.margin - worst[j, i] - CHECK_ATOL))
    return [DenseCheck("obstacles", excess, " ; ".join(notes))]


for _block in (
    ConstraintBlock("goals", "task-space pose of named frames at t = T (exact or within tolerances)",
                    _goal_structure, _goal_rows, _goal_bounds, variables=_goal_variables,
                    variable_bounds=_goal_variable_bounds, check=_check_goals, dense_check=_goal_dense_check),
    ConstraintBlock("obstacles", "signed distance of the link capsules to spheres and boxes >= margin at the "
                                 "collocation points", _obstacle_structure, _obstacle_rows, _obstacle_bounds,
                    variables=_obstacle_variables, variable_bounds=_obstacle_variable_bounds,
                    check=_check_obstacles, dense_check=_obstacle_dense_check),
):
    register_block(_block)


# --- pose costs -----------------------------------------------------------------------------------

POSE_FEATURES = 14  # [|p|^2, p (3), vec(R) (9), 1]


def _pose_features(model, q, frame: str):
    R, p = frame_pose_function(model.robot, frame)(q)
    return ca.vertcat(ca.sumsqr(p), p, ca.vec(R), 1)


def _pose_structure(name: str):
    def structure(entry: PoseCost, model):
        robot_of(model, f"cost.{name}").frame(entry.frame, f"cost.{name}.frame")
        return (entry.frame, CODE_DIGEST)
    return structure


def _pose_coefficients(name: str):
    def coefficients(entry: PoseCost, model) -> np.ndarray:
        robot_of(model, f"cost.{name}").frame(entry.frame, f"cost.{name}.frame")
        wp = entry.weight_position if entry.position is not None else 0.0
        rot = entry.orientation()
        wr = entry.weight_orientation if rot is not None else 0.0
        p_t = np.asarray(entry.position if entry.position is not None else np.zeros(3), dtype=float)
        r_t = np.ravel(rot if rot is not None else np.zeros((3, 3)), "F")
        return np.concatenate([[wp], -2.0 * wp * p_t, -2.0 * wr * r_t, [wp * float(p_t @ p_t) + 6.0 * wr]])
    return coefficients


for _term in (
    CostTerm("final_pose", "terminal cost w_p |p(T) - p_t|^2 + w_R |R(T) - R_t|_F^2 of a frame (planner.task_space)",
             models=MECHANICAL, spec=PoseCost, size=lambda model: POSE_FEATURES,
             total=lambda tot, s: _pose_features(tot.model, _final_q(tot), s[0]),
             coefficients=_pose_coefficients("final_pose"), structure=_pose_structure("final_pose")),
    CostTerm("pose", "running cost: integral of w_p |p - p_t|^2 + w_R |R - R_t|_F^2 of a frame (planner.task_space)",
             models=MECHANICAL, spec=PoseCost, size=lambda model: POSE_FEATURES,
             integrand=lambda pt, model, s: _pose_features(model, pt.q, s[0]),
             coefficients=_pose_coefficients("pose"), structure=_pose_structure("pose")),
):
    register_term(_term)


__all__ = ["PoseTarget", "PoseGoal", "PoseCost", "Sphere", "Box", "Obstacles", "robot_of", "pose_errors",
           "obstacle_clearance", "rpy_matrix", "quaternion_matrix", "CHECK_ATOL"]
