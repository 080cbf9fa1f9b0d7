"""Collision geometry of a URDF robot: link capsules and their signed distance to spheres and boxes.

Each link of the chain is approximated by capsules (a segment swept by a ball): from the URDF's
``<collision>`` geometry where it is a primitive (``cylinder``, ``sphere``, ``box``, or the
non-standard ``capsule``), else from the link's length (its joint origin to the next joint's
origin, or to the tip for the last link) with a default radius.  The signed distance between a
capsule and a sphere is ``|c - closest point of the segment| - r_capsule - r_sphere`` (negative
when they overlap), written in CasADi SX so it can constrain an NLP at collocation points.  A box
(centre, rotation, half sizes) has the signed distance of a point ``|max(d, 0)| + min(max_i d_i, 0)``
with ``d = |R^T (p - c)| - half``; a capsule's distance to it is the least over its segment, which
:func:`segment_box_distance` finds exactly (the point's distance to a convex set is convex along the
segment, so a golden-section search converges to it).  The NumPy functions here are the checks'
(verification on the dense grid); the SX ones are the NLP's.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.dynamics.kinematics import FramePlacement
from planner.errors import ModelError

DEFAULT_RADIUS = 0.05  # m: capsule radius of a link whose collision geometry is a mesh


@dataclass(frozen=True, eq=False)
class Capsule:
    """A capsule rigidly attached to one link of the chain (or to the base).

    Attributes:
        link: URDF link name it approximates.
        joint: chain joint (link) index that carries it, ``-1`` for the base.
        a, b: segment end points in that link's frame, m, shape (3,).
        radius: m.
        source: ``collision`` (a URDF primitive) or ``length`` (the link-length fallback).
    """

    link: str
    joint: int
    a: np.ndarray
    b: np.ndarray
    radius: float
    source: str


def _rpy(rpy) -> np.ndarray:
    r, p, y = rpy
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _floats(text: str | None, n: int, default: float = 0.0) -> np.ndarray:
    return np.array([float(v) for v in text.split()]) if text else np.full(n, default)


def _primitive(geometry: ET.Element) -> tuple[float, float, int] | None:
    """(half length along the axis, radius, axis index) of a primitive, None for a mesh."""
    for tag in ("cylinder", "capsule"):
        el = geometry.find(tag)
        if el is not None:
            return float(el.get("length")) / 2, float(el.get("radius")), 2
    el = geometry.find("sphere")
    if el is not None:
        return 0.0, float(el.get("radius")), 2
    el = geometry.find("box")
    if el is not None:
        size = _floats(el.get("size"), 3)
        axis = int(np.argmax(size))
        others = np.delete(size, axis) / 2
        return float(size[axis]) / 2, float(np.hypot(*others)), axis  # the capsule contains the box
    return None


def robot_capsules(robot, text: str, radius: float = DEFAULT_RADIUS, field: str = "model") -> tuple[Capsule, ...]:
    """Capsules covering every link that rides on the chain.

    Args:
        robot: the :class:`~planner.dynamics.urdf.Robot` parsed from ``text``.
        text: the URDF text (its ``<collision>`` elements).
        radius: radius of a link-length capsule, m.
        field: the problem field named in errors.

    Returns:
        The capsules, in URDF link order.
    """
    if not radius > 0:
        raise ModelError(field, f"capsule radius must be > 0, got {radius}")
    root = ET.fromstring(text)
    out: list[Capsule] = []
    for link in root.findall("link"):
        name = link.get("name")
        if name not in robot.frames:
            continue
        try:
            out.extend(_link_capsules(robot, link, name, radius))
        except (TypeError, ValueError) as exc:
            raise ModelError(field, f"link {name!r}: malformed <collision> geometry ({exc})") from None
    return tuple(out)


def _link_capsules(robot, link: ET.Element, name: str, radius: float) -> list[Capsule]:
    """The capsules of one URDF link (its primitives, else its length)."""
    out: list[Capsule] = []
    frame: FramePlacement = robot.frames[name]
    found = False
    for col in link.findall("collision"):
        geometry = col.find("geometry")
        prim = _primitive(geometry) if geometry is not None else None
        if prim is None:
            continue
        half, r, axis = prim
        origin = col.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None, 3)
        rot = _rpy(_floats(origin.get("rpy") if origin is not None else None, 3))
        direction = rot[:, axis] * half
        ends = [xyz - direction, xyz + direction]
        a, b = (frame.rotation @ e + frame.translation for e in ends)
        out.append(Capsule(name, frame.joint, a, b, r, "collision"))
        found = True
    if not found and frame.joint >= 0 and np.allclose(frame.rotation, np.eye(3)) \
            and np.allclose(frame.translation, 0.0):
        out.append(_length_capsule(robot, name, frame.joint, radius))
    return out


def _length_capsule(robot, name: str, k: int, radius: float) -> Capsule:
    """Joint k's origin to the next joint's origin (or to the tip), in link k's frame."""
    if k + 1 < robot.n:
        end = np.array(robot.chain.joints[k + 1].origin, dtype=float)
    else:
        tip = robot.frames[robot.tip]
        end = tip.translation if tip.joint == k else np.zeros(3)
    return Capsule(name, k, np.zeros(3), np.asarray(end, dtype=float), float(radius), "length")


def capsule_in_base(chain, q: ca.SX, capsule: Capsule, poses=None) -> tuple[ca.SX, ca.SX]:
    """The capsule's end points in the base frame, each (3, 1) SX (``poses``: ``chain.link_poses(q)``)."""
    a, b = ca.DM(capsule.a.reshape(3, 1)), ca.DM(capsule.b.reshape(3, 1))
    if capsule.joint < 0:
        return ca.SX(a), ca.SX(b)
    rot, pos = (poses or chain.link_poses(q))[capsule.joint]
    return pos + rot @ a, pos + rot @ b


def segment_point_distance(a, b, c) -> ca.SX:
    """Distance from point ``c`` to the segment ``[a, b]`` (all (3, 1)), m."""
    d = b - a
    dd = ca.dot(d, d)
    t = ca.if_else(dd > 1e-18, ca.fmin(1, ca.fmax(0, ca.dot(c - a, d) / ca.fmax(dd, 1e-18))), 0)
    diff = c - (a + t * d)
    return ca.sqrt(ca.dot(diff, diff) + 1e-18)


def sphere_distances(chain, q: ca.SX, capsules, spheres) -> ca.SX:
    """Signed distances of every capsule to every sphere, shape (len(capsules) * len(spheres), 1).

    Args:
        chain: the robot's chain.
        q: joint positions, shape (n, 1).
        capsules: :class:`Capsule` s.
        spheres: ``[(center (3,), radius)]`` in the base frame, m.

    Returns:
        ``distance(capsule_i, sphere_j) = |c_j - segment_i| - r_i - R_j`` ordered capsule-major; negative
        means overlap.
    """
    poses = chain.link_poses(q)
    out = []
    for cap in capsules:
        a, b = capsule_in_base(chain, q, cap, poses)
        for center, r_sphere in spheres:
            c = ca.DM(np.asarray(center, dtype=float).reshape(3, 1))
            out.append(segment_point_distance(a, b, c) - cap.radius - float(r_sphere))
    return ca.vertcat(*out) if out else ca.SX.zeros(0, 1)


def box_point_distance(p, center, rotation, half):
    """Signed distance from point ``p`` to a box (all SX or MX): negative inside, m.

    Args:
        p, center: (3, 1); rotation: (3, 3) base->box; half: half edge lengths (3, 1).
    """
    d = ca.fabs(rotation.T @ (p - center)) - half
    outside = ca.sqrt(ca.sumsqr(ca.fmax(d, 0)) + 1e-18)
    return outside + ca.fmin(ca.mmax(d), 0)


# --- NumPy: the checks' exact distances ------------------------------------------------------------

def segment_point_distance_np(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance from points ``c`` to segments ``[a, b]``, row by row: each (m, 3) (or broadcast), m."""
    d = b - a
    dd = np.sum(d * d, axis=-1)
    t = np.clip(np.sum((c - a) * d, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(c - (a + t[..., None] * d), axis=-1)


def box_point_distance_np(p: np.ndarray, center: np.ndarray, rotation: np.ndarray, half: np.ndarray) -> np.ndarray:
    """Signed distance from points ``p`` (..., 3) to one box (centre (3,), rotation (3, 3), half (3,)), m."""
    d = np.abs((p - center) @ rotation) - half
    return np.linalg.norm(np.maximum(d, 0.0), axis=-1) + np.minimum(np.max(d, axis=-1), 0.0)


_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def segment_box_distance(a: np.ndarray, b: np.ndarray, center: np.ndarray, rotation: np.ndarray,
                         half: np.ndarray, iterations: int = 80) -> np.ndarray:
    """Least signed distance to a box over each segment ``[a, b]`` (rows of (m, 3)), m.

    The signed distance to a convex set is a convex function of the point, hence of the segment
    parameter: golden-section search on [0, 1] brackets the minimum to ``0.618^iterations``.
    """
    lo, hi = np.zeros(len(a)), np.ones(len(a))

    def f(s):
        return box_point_distance_np(a + s[:, None] * (b - a), center, rotation, half)

    for _ in range(iterations):
        m1, m2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
        left = f(m1) <= f(m2)
        hi = np.where(left, m2, hi)
        lo = np.where(left, lo, m1)
    s = 0.5 * (lo + hi)
    return np.minimum(f(s), np.minimum(f(np.zeros(len(a))), f(np.ones(len(a)))))
