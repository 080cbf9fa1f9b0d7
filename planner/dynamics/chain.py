"""Serial kinematic chains and the recursive Newton–Euler algorithm (symbolic, CasADi SX).

This is the seed's derivation generalized: the seed computes, link by link from the base,
angular velocity, angular acceleration and linear acceleration (the forward recursion), then
from the tip back the force and moment each joint transmits (the backward recursion), and
projects the moment on the joint axis.  Here the same two passes run over any serial chain of
revolute and prismatic joints in 3-D, with every vector expressed in the frame of its own link.

Frame conventions (the seed's): frame ``i`` is attached to link ``i`` after joint ``i`` moves.
A joint is placed in its parent's frame by a fixed translation ``origin`` and a fixed rotation
``rotation``; it then rotates about (revolute) or slides along (prismatic) its ``axis``,
expressed in the joint's frame.  For the seed's planar arm every axis is ``Z`` and link ``i``'s
``X`` axis points along the link, so joint angles are measured from the previous link's ``X``
axis.  Gravity is a vector in the base frame (default ``(0, -g, 0)``: along ``-Y0``).

Link data may be floats or CasADi SX expressions, so model parameters can enter an NLP as
symbolic parameters.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Sequence

import casadi as ca

Vec = ca.SX
JointType = Literal["revolute", "prismatic"]


def _vec(v: Sequence) -> ca.SX:
    out = ca.SX.zeros(3, 1)
    for k in range(3):
        out[k] = v[k]
    return out


def _mat(m: Sequence[Sequence] | None) -> ca.SX:
    out = ca.SX.eye(3) if m is None else ca.SX.zeros(3, 3)
    if m is not None:
        for r in range(3):
            for c in range(3):
                out[r, c] = m[r][c]
    return out


def axis_rotation(axis: ca.SX, angle: ca.SX) -> ca.SX:
    """Rotation matrix about a unit ``axis`` by ``angle`` (Rodrigues' formula).

    Args:
        axis: unit vector, shape (3, 1).
        angle: scalar, rad.

    Returns:
        3x3 SX rotation matrix.
    """
    k = ca.skew(axis)
    return ca.SX.eye(3) + ca.sin(angle) * k + (1 - ca.cos(angle)) * (k @ k)


@dataclass(frozen=True)
class Link:
    """Inertial data of one rigid link.

    Attributes:
        mass: kg.
        com: centre of mass in the link frame, m, length 3.
        inertia: 3x3 inertia tensor about the centre of mass, in the link frame, kg m^2.
    """

    mass: object
    com: Sequence = (0.0, 0.0, 0.0)
    inertia: Sequence[Sequence] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


@dataclass(frozen=True)
class Joint:
    """One joint, placed in its parent link's frame.

    Attributes:
        type: ``"revolute"`` (q in rad, generalized force in N m) or ``"prismatic"`` (m, N).
        origin: joint position in the parent frame at q = 0, m.
        axis: unit joint axis in the joint frame (default ``Z``).
        rotation: fixed 3x3 rotation from the parent frame to the joint frame, or ``None``.
        damping: viscous damping coefficient b, generalized force ``-b qd``.
    """

    type: JointType = "revolute"
    origin: Sequence = (0.0, 0.0, 0.0)
    axis: Sequence = (0.0, 0.0, 1.0)
    rotation: Sequence[Sequence] | None = None
    damping: object = 0.0


@dataclass(frozen=True)
class Chain:
    """A serial chain: ``joints[i]`` moves ``links[i]`` relative to ``links[i-1]`` (or the base).

    Attributes:
        joints: the joints, base first.
        links: the links, same length as ``joints``.
        gravity: gravity vector in the base frame, m/s^2.
    """

    joints: tuple[Joint, ...]
    links: tuple[Link, ...]
    gravity: Sequence = (0.0, -9.81, 0.0)

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.links):
            raise ValueError("a chain needs one link per joint")
        for j in self.joints:
            if j.type not in ("revolute", "prismatic"):
                raise ValueError(f"unknown joint type {j.type!r}")

    @property
    def n(self) -> int:
        """Number of joints (degrees of freedom)."""
        return len(self.joints)

    def _joint_transform(self, i: int, qi: ca.SX) -> tuple[ca.SX, ca.SX, ca.SX]:
        """Rotation parent->i, position of frame i's origin in the parent frame, axis in frame i."""
        j = self.joints[i]
        r_fixed = _mat(j.rotation)
        z = _vec(j.axis)
        p = _vec(j.origin)
        if j.type == "revolute":
            rot = r_fixed @ axis_rotation(z, qi)
        else:
            rot = r_fixed
            p = p + r_fixed @ z * qi
        return rot, p, z

    def rnea(self, q: ca.SX, qd: ca.SX, qdd: ca.SX, gravity: bool = True) -> ca.SX:
        """Inverse dynamics by recursive Newton–Euler: the joint forces that produce ``qdd``.

        Rigid-body terms only (joint damping is added by :class:`planner.dynamics.Model`).

        Args:
            q, qd, qdd: joint positions, velocities, accelerations, each shape (n, 1).
            gravity: include gravity (``False`` gives the Coriolis/centrifugal bias alone).

        Returns:
            Generalized forces, shape (n, 1): N m for revolute joints, N for prismatic ones.
        """
        n = self.n
        omega = ca.SX.zeros(3, 1)
        domega = ca.SX.zeros(3, 1)
        # The base accelerates upward at g: gravity enters every link through a_0.
        acc = -_vec(self.gravity) if gravity else ca.SX.zeros(3, 1)
        rots, poss, axes, forces, moments = [], [], [], [], []
        # Forward recursion: velocities and accelerations, in each link's own frame.
        for i in range(n):
            rot, p, z = self._joint_transform(i, q[i])
            rt = rot.T
            acc_origin = rt @ (acc + ca.cross(domega, p) + ca.cross(omega, ca.cross(omega, p)))
            omega_parent = rt @ omega
            if self.joints[i].type == "revolute":
                omega_i = omega_parent + z * qd[i]
                domega_i = rt @ domega + z * qdd[i] + ca.cross(omega_parent, z * qd[i])
                acc_i = acc_origin
            else:
                omega_i = omega_parent
                domega_i = rt @ domega
                acc_i = acc_origin + 2 * ca.cross(omega_i, z * qd[i]) + z * qdd[i]
            link = self.links[i]
            c = _vec(link.com)
            inertia = _mat(link.inertia)
            acc_com = acc_i + ca.cross(domega_i, c) + ca.cross(omega_i, ca.cross(omega_i, c))
            forces.append(link.mass * acc_com)
            moments.append(inertia @ domega_i + ca.cross(omega_i, inertia @ omega_i))
            rots.append(rot)
            poss.append(p)
            axes.append(z)
            omega, domega, acc = omega_i, domega_i, acc_i
        # Backward recursion: force f_i and moment n_i that joint i applies to link i.
        tau = ca.SX.zeros(n, 1)
        f_child = ca.SX.zeros(3, 1)
        n_child = ca.SX.zeros(3, 1)
        for i in reversed(range(n)):
            c = _vec(self.links[i].com)
            if i + 1 < n:
                f_next = rots[i + 1] @ f_child
                n_next = rots[i + 1] @ n_child + ca.cross(poss[i + 1], f_next)
            else:
                f_next = ca.SX.zeros(3, 1)
                n_next = ca.SX.zeros(3, 1)
            f_i = forces[i] + f_next
            n_i = moments[i] + n_next + ca.cross(c, forces[i])
            if self.joints[i].type == "revolute":
                tau[i] = ca.dot(axes[i], n_i)
            else:
                tau[i] = ca.dot(axes[i], f_i)
            f_child, n_child = f_i, n_i
        return tau

    def damping(self) -> ca.SX:
        """Viscous damping coefficients, shape (n, 1)."""
        b = ca.SX.zeros(self.n, 1)
        for i, j in enumerate(self.joints):
            b[i] = j.damping
        return b

    def kinematics(self, q: ca.SX) -> tuple[ca.SX, ca.SX]:
        """Positions in the base frame of each joint origin and each link's centre of mass.

        Args:
            q: joint positions, shape (n, 1).

        Returns:
            ``(origins, coms)``, each shape (3, n): column i belongs to joint/link i.
        """
        origins, coms = [], []
        for i, (rot_world, pos_world) in enumerate(self.link_poses(q)):
            origins.append(pos_world)
            coms.append(pos_world + rot_world @ _vec(self.links[i].com))
        return ca.horzcat(*origins), ca.horzcat(*coms)

    def link_poses(self, q: ca.SX) -> list[tuple[ca.SX, ca.SX]]:
        """Pose of every link frame in the base frame.

        Args:
            q: joint positions, shape (n, 1).

        Returns:
            ``[(R_i, p_i)]`` for i = 0..n-1: rotation base->link i (3x3) and the origin of frame
            i in the base frame (3x1, m).
        """
        rot_world = ca.SX.eye(3)
        pos_world = ca.SX.zeros(3, 1)
        poses = []
        for i in range(self.n):
            rot, p, _ = self._joint_transform(i, q[i])
            pos_world = pos_world + rot_world @ p
            rot_world = rot_world @ rot
            poses.append((rot_world, pos_world))
        return poses

    def potential_energy(self, q: ca.SX) -> ca.SX:
        """Gravitational potential energy ``-sum m_i g . c_i``, J."""
        _, coms = self.kinematics(q)
        g = _vec(self.gravity)
        return -sum(self.links[i].mass * ca.dot(g, coms[:, i]) for i in range(self.n))
