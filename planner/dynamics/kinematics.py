"""Forward kinematics of named frames, symbolic (CasADi SX), from the same chain as the dynamics.

A frame rides rigidly on one link of a :class:`~planner.dynamics.chain.Chain` (or on the base);
its pose in the base frame is that link's pose composed with the frame's fixed placement.  The
URDF robots of :mod:`planner.dynamics.urdf` name every link of the tree that rides on the chain,
so ``frame_pose_function(robot, "panda_hand_tcp")`` is the Panda's tool centre point.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from planner.dynamics.chain import Chain


@dataclass(frozen=True, eq=False)
class FramePlacement:
    """A frame rigidly attached to one link of the chain (or to the base).

    Attributes:
        joint: index of the chain joint (link) that carries the frame, ``-1`` for the base.
        rotation: frame orientation in that link's frame, shape (3, 3).
        translation: frame origin in that link's frame, m, shape (3,).
    """

    joint: int
    rotation: np.ndarray
    translation: np.ndarray


def frame_pose(chain: Chain, q: ca.SX, frame: FramePlacement) -> tuple[ca.SX, ca.SX]:
    """Pose of ``frame`` in the base frame.

    Args:
        chain: the chain.
        q: joint positions, shape (n, 1).
        frame: where the frame sits.

    Returns:
        ``(R, p)``: rotation base->frame (3x3 SX) and the frame origin in the base frame
        (3x1 SX, m).
    """
    rot_f = ca.DM(np.asarray(frame.rotation, dtype=float))
    pos_f = ca.DM(np.asarray(frame.translation, dtype=float).reshape(3, 1))
    if frame.joint < 0:
        return ca.SX(rot_f), ca.SX(pos_f)
    poses = chain.link_poses(q)
    rot, pos = poses[frame.joint]
    return rot @ rot_f, pos + rot @ pos_f


@lru_cache(maxsize=256)
def _pose_function(key: tuple, chain: Chain, frame: FramePlacement) -> ca.Function:
    q = ca.SX.sym("q", chain.n)
    rot, pos = frame_pose(chain, q, frame)
    return ca.Function(f"pose_{key[-1]}", [q], [rot, pos], ["q"], ["R", "p"])


def frame_pose_function(robot, name: str, field: str = "frame") -> ca.Function:
    """``(R, p) = f(q)``: the pose of a robot's named link frame, compiled once per robot and frame.

    Args:
        robot: a :class:`~planner.dynamics.urdf.Robot`.
        name: URDF link name.
        field: the problem field the name came from, named in errors.

    Raises:
        ModelError: (``field``) the link does not ride on the chain.
    """
    frame = robot.frame(name, field)
    return _pose_function((robot.digest, robot.base, robot.tip, name), robot.chain, frame)


@lru_cache(maxsize=64)
def _stick_function(key: tuple, chain: Chain, tip: FramePlacement) -> ca.Function:
    q = ca.SX.sym("q", chain.n)
    points = [ca.SX.zeros(3, 1)] + [pos for _, pos in chain.link_poses(q)] + [frame_pose(chain, q, tip)[1]]
    return ca.Function("stick", [q], [ca.horzcat(*points)], ["q"], ["points"])


def stick_points_function(robot) -> ca.Function:
    """``points = f(q)``, shape (3, n + 2): the base origin, every joint origin, then the tip frame's
    origin, in the base frame (m): the stick figure of a robot's chain."""
    return _stick_function((robot.digest, robot.base, robot.tip), robot.chain, robot.frames[robot.tip])


def rotation_angle(r_actual: ca.SX, r_target) -> ca.SX:
    """A smooth measure of the rotation between two orientations: ``(3 - trace(R_t^T R)) / 2``.

    It is ``1 - cos(angle)``: 0 when aligned, smooth everywhere (unlike the angle itself at 0).
    """
    rt = ca.DM(np.asarray(r_target, dtype=float)) if not isinstance(r_target, (ca.SX, ca.MX)) else r_target
    return 0.5 * (3 - ca.trace(rt.T @ r_actual))
