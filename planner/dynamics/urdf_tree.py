"""The kinematic tree of a URDF, read with the standard library alone, and the serial chain in it.

What the dynamics need from a URDF is small: each link's inertia, each joint's type, placement,
axis, ``<limit>`` and ``<dynamics damping>``, and which joint hangs from which link.  This module
reads exactly that (meshes and ``package://`` references are never opened) and reduces the tree
to the serial chain from a ``base`` link to a ``tip`` link, the way a rigid-body library does
(pin's ``buildModelFromXML`` followed by ``buildReducedModel`` at the neutral configuration, which
the tests compare it with):

* a ``fixed`` joint welds its child to its parent: the child's inertia joins the body of the
  nearest moving joint above it;
* every moving joint off that chain is locked at zero (its subtree is carried by the chain link
  it hangs from, e.g. the Panda's fingers by its hand);
* links above ``base`` are fixed to the base: their placements are re-expressed in its frame.

Conventions: the URDF's own (REP 103): SI units, ``rpy`` as fixed-axis roll, pitch, yaw
(``R = Rz(yaw) Ry(pitch) Rx(roll)``), a joint frame coincides with its child link's frame, and an
``<inertial>`` gives the centre of mass and the inertia about it in a frame rotated by its ``rpy``.
A link's children are visited in the order of their joints' names (urdfdom's order, so a URDF
whose last moving link has several welded children picks the same default tip as pin).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field as dataclass_field

import numpy as np

from planner.errors import ModelError, listing

MOVING = ("revolute", "continuous", "prismatic", "floating", "planar")  # URDF joint types with freedom
SUPPORTED = ("revolute", "continuous", "prismatic")  # those a chain joint may have
JOINT_TYPES = MOVING + ("fixed",)
_EPS = np.finfo(float).eps  # a body of zero total mass keeps its centre at the origin (pin's rule too)


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The rotation of a URDF ``rpy``: ``Rz(yaw) @ Ry(pitch) @ Rx(roll)``, shape (3, 3)."""
    cr, sr, cp, sp, cy, sy = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch), math.cos(yaw), \
        math.sin(yaw)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True, eq=False)
class Body:
    """Mass properties of a rigid body.

    Attributes:
        mass: kg.
        com: centre of mass, m, shape (3,).
        inertia: inertia about the centre of mass, kg m^2, shape (3, 3); both in the frame the body
            is expressed in.
    """

    mass: float
    com: np.ndarray
    inertia: np.ndarray

    @staticmethod
    def zero() -> "Body":
        """No mass at all."""
        return Body(0.0, np.zeros(3), np.zeros((3, 3)))

    def moved(self, rotation: np.ndarray, translation: np.ndarray) -> "Body":
        """The same body expressed in a parent frame in which its frame has this placement."""
        return Body(self.mass, rotation @ self.com + translation, rotation @ self.inertia @ rotation.T)

    def __add__(self, other: "Body") -> "Body":
        """Two bodies welded together (parallel-axis theorem about the common centre of mass)."""
        mass = self.mass + other.mass
        inv = 1.0 / max(mass, _EPS)
        d = self.com - other.com
        return Body(mass, (self.mass * self.com + other.mass * other.com) * inv,
                    self.inertia + other.inertia + self.mass * other.mass * inv * (d @ d * np.eye(3) - np.outer(d, d)))


@dataclass(frozen=True, eq=False)
class TreeJoint:
    """One ``<joint>`` of the URDF.

    Attributes:
        name, type: the URDF's (``type`` one of :data:`JOINT_TYPES`).
        parent, child: link names.
        rotation, origin: the child frame's placement in the parent link's frame at q = 0,
            shapes (3, 3) and (3,), m.
        axis: unit axis in the joint frame, shape (3,) (URDF default ``1 0 0``).
        limit: ``(lower, upper, effort, velocity)`` of its ``<limit>``, or None without one.
        damping: ``<dynamics damping>``, N m s/rad or N s/m.
    """

    name: str
    type: str
    parent: str
    child: str
    rotation: np.ndarray
    origin: np.ndarray
    axis: np.ndarray
    limit: tuple[float, float, float, float] | None
    damping: float

    @property
    def moving(self) -> bool:
        """True unless ``fixed``."""
        return self.type != "fixed"


@dataclass(frozen=True, eq=False)
class Tree:
    """The links and joints of a URDF.

    Attributes:
        links: every link's mass properties in its own frame, in document order.
        joints: the joint whose child each link is, by child link name.
        root: the one link that is no joint's child.
        children: a link's child joints, ordered by joint name.
    """

    links: dict[str, Body]
    joints: dict[str, TreeJoint]
    root: str
    children: dict[str, list[TreeJoint]] = dataclass_field(default_factory=dict)

    def preorder(self) -> list[str]:
        """Link names, depth first from the root, children in joint-name order."""
        out, stack = [], [self.root]
        while stack:
            link = stack.pop()
            out.append(link)
            stack.extend(j.child for j in reversed(self.children.get(link, [])))
        return out

    def moving_joint_of(self, link: str) -> TreeJoint | None:
        """The nearest moving joint at or above ``link`` (None: the link is welded to the root)."""
        joint = self.joints.get(link)
        while joint is not None and not joint.moving:
            joint = self.joints.get(joint.parent)
        return joint

    def moving_path(self, link: str) -> list[TreeJoint]:
        """The moving joints from the root down to ``link``, root first."""
        out, joint = [], self.joints.get(link)
        while joint is not None:
            if joint.moving:
                out.append(joint)
            joint = self.joints.get(joint.parent)
        return out[::-1]


# --- reading ---------------------------------------------------------------------------------------

def _floats(element: ET.Element | None, attribute: str, count: int, default: str | None, where: str,
            field: str) -> np.ndarray:
    """``count`` finite numbers of a space-separated attribute.

    Raises:
        ModelError: naming ``field`` and ``where``: missing (without a default), not numbers, not finite.
    """
    text = element.get(attribute) if element is not None else None
    if text is None:
        if default is None:
            raise ModelError(field, f"not a valid URDF: {where}: <{element.tag}> has no {attribute}")
        text = default
    try:
        values = [float(v) for v in text.split()]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ModelError(field, f"not a valid URDF: {where}: {attribute}={text[:40]!r} is not {count} finite "
                                f"number{'s' if count > 1 else ''}")
    return np.array(values)


def _placement(parent: ET.Element, where: str, field: str) -> tuple[np.ndarray, np.ndarray]:
    """The ``<origin xyz rpy>`` of an element (identity without one)."""
    origin = parent.find("origin")
    xyz = _floats(origin, "xyz", 3, "0 0 0", where, field)
    rpy = _floats(origin, "rpy", 3, "0 0 0", where, field)
    return rpy_matrix(*rpy), xyz


def _body(link: ET.Element, where: str, field: str) -> Body:
    inertial = link.find("inertial")
    if inertial is None:
        return Body.zero()
    rotation, com = _placement(inertial, where + " <inertial>", field)
    mass_element = inertial.find("mass")
    if mass_element is None:
        raise ModelError(field, f"not a valid URDF: {where}: <inertial> has no <mass value=...>")
    (mass,) = _floats(mass_element, "value", 1, None, where, field)
    inertia = inertial.find("inertia")
    if inertia is None:
        raise ModelError(field, f"not a valid URDF: {where}: <inertial> has no <inertia ixx= ... izz=>")
    v = {k: _floats(inertia, k, 1, None, where, field)[0] for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    matrix = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    return Body(float(mass), com, rotation @ matrix @ rotation.T)


def _joint(element: ET.Element, links: dict[str, Body], field: str) -> TreeJoint:
    name = element.get("name")
    if not name:
        raise ModelError(field, "not a valid URDF: a <joint> has no name")
    where = f"joint {name!r}"
    kind = element.get("type")
    if kind not in JOINT_TYPES:
        raise ModelError(field, f"not a valid URDF: {where} has type {kind!r} (URDF joint types: "
                                f"{', '.join(JOINT_TYPES)})")
    ends = []
    for tag in ("parent", "child"):
        end = element.find(tag)
        link = end.get("link") if end is not None else None
        if not link:
            raise ModelError(field, f"not a valid URDF: {where} has no <{tag} link=...>")
        if link not in links:
            raise ModelError(field, f"not a valid URDF: {where} names the {tag} link {link!r}, which is not a "
                                    "<link> of the URDF")
        ends.append(link)
    rotation, origin = _placement(element, where, field)
    axis = _floats(element.find("axis"), "xyz", 3, "1 0 0", where + " <axis>", field)
    norm = float(np.linalg.norm(axis))
    if kind in ("revolute", "continuous", "prismatic") and not norm > 1e-12:
        raise ModelError(field, f"not a valid URDF: {where}: the axis {' '.join(f'{a:g}' for a in axis)} has no "
                                "direction")
    axis = axis / norm if norm > 0 else axis
    limit_element = element.find("limit")
    limit = None
    if limit_element is not None:
        limit = tuple(float(_floats(limit_element, key, 1, default, where + " <limit>", field)[0])
                      for key, default in (("lower", "0"), ("upper", "0"), ("effort", None), ("velocity", None)))
    elif kind in ("revolute", "prismatic"):
        raise ModelError(field, f"not a valid URDF: {where} is {kind} but does not specify limits (a <limit "
                                "lower=... upper=... effort=... velocity=.../> element)")
    dynamics = element.find("dynamics")
    damping = float(_floats(dynamics, "damping", 1, "0", where + " <dynamics>", field)[0]) if dynamics is not None \
        else 0.0
    return TreeJoint(name, kind, ends[0], ends[1], rotation, origin, axis, limit, damping)


def read_tree(text: str, field: str = "model.urdf_text") -> Tree:
    """Read the links and joints of a URDF text.

    Args:
        text: URDF XML (already checked as XML with a ``<robot>`` root).
        field: the problem field named in errors.

    Raises:
        ModelError: naming ``field``: a missing or unknown link, a duplicate name, a link with two
            parents, no root or several, a revolute or prismatic joint without ``<limit>``, a
            number that is not one.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ModelError(field, f"malformed URDF (XML): {exc}") from None
    links: dict[str, Body] = {}
    for element in root.findall("link"):
        name = element.get("name")
        if not name:
            raise ModelError(field, "not a valid URDF: a <link> has no name")
        if name in links:
            raise ModelError(field, f"not a valid URDF: two links are named {name!r}")
        links[name] = _body(element, f"link {name!r}", field)
    if not links:
        raise ModelError(field, "not a valid URDF: it has no <link>")
    joints: dict[str, TreeJoint] = {}
    names: set[str] = set()
    for element in root.findall("joint"):  # direct children only: a <transmission>'s <joint> is a reference
        joint = _joint(element, links, field)
        if joint.name in names:
            raise ModelError(field, f"not a valid URDF: two joints are named {joint.name!r}")
        if joint.child in joints:
            raise ModelError(field, f"not a valid URDF: link {joint.child!r} is the child of two joints "
                                    f"({joints[joint.child].name!r} and {joint.name!r})")
        names.add(joint.name)
        joints[joint.child] = joint
    roots = [name for name in links if name not in joints]
    if len(roots) != 1:
        reason = "no link is without a parent (the joints form a loop)" if not roots else \
            f"it has {len(roots)} root links ({listing(roots)}): " \
            "every link but one must be a joint's child"
        raise ModelError(field, f"not a valid URDF: {reason}")
    children: dict[str, list[TreeJoint]] = {}
    for joint in sorted(joints.values(), key=lambda j: j.name):
        children.setdefault(joint.parent, []).append(joint)
    tree = Tree(links, joints, roots[0], children)
    reached = tree.preorder()
    if len(reached) != len(links):
        loose = [name for name in links if name not in set(reached)]
        raise ModelError(field, f"not a valid URDF: links {listing(loose)} are not connected to the root "
                                f"{roots[0]!r} (the joints form a loop)")
    return tree


# --- the serial chain --------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SerialChain:
    """The chain from ``base`` to ``tip`` with every other joint welded or locked at zero.

    Attributes:
        base, tip: link names.
        joints: the chain's joints, base first, length n.
        placements: each joint's frame in the previous joint's frame (the first: in the base
            link's frame) at q = 0: ``(rotation (3, 3), translation (3,))``.
        bodies: what each joint moves: its link and everything welded or locked to it, in its frame.
        frames: every link's placement ``(k, rotation, translation)`` in chain joint k's frame
            (k = -1: the base link's frame).
    """

    base: str
    tip: str
    joints: tuple[TreeJoint, ...]
    placements: tuple[tuple[np.ndarray, np.ndarray], ...]
    bodies: tuple[Body, ...]
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]]


def default_tip(tree: Tree, field: str) -> str:
    """The tip of a URDF whose moving joints form one chain: the last link its last moving joint carries.

    Raises:
        ModelError: ``model.tip`` when the moving joints branch (name the tip); ``field`` without a moving joint.
    """
    order = tree.preorder()
    moving = [tree.joints[link] for link in order if link in tree.joints and tree.joints[link].moving]
    counts: dict[str | None, int] = {}
    for joint in moving:
        above = tree.moving_joint_of(joint.parent)
        counts[above.name if above else None] = counts.get(above.name if above else None, 0) + 1
    branching = [name or "the root" for name, count in counts.items() if count > 1]
    if branching:
        raise ModelError("model.tip", f"the URDF is a tree (it branches at {', '.join(branching)}): name the tip "
                                      "link of the serial chain to plan for")
    if not moving:
        raise ModelError(field, "the URDF has no moving joint")
    last = moving[-1]
    return [link for link in order if tree.moving_joint_of(link) is last][-1]


def serial_chain(tree: Tree, base: str | None, tip: str | None, field: str) -> SerialChain:
    """Reduce a tree to the serial chain from ``base`` (default: the root) to ``tip`` (default:
    :func:`default_tip`).

    Raises:
        ModelError: ``model.base``/``model.tip`` (no such link, base not above the tip, no moving
            joint between them) or ``field`` (a chain joint of a type other than :data:`SUPPORTED`).
    """
    links = listing(tree.links)
    for key, name in (("model.base", base), ("model.tip", tip)):
        if name is not None and name not in tree.links:
            raise ModelError(key, f"no link named {name!r} in the URDF (links: {links})")
    base = tree.root if base is None else base
    tip = default_tip(tree, field) if tip is None else tip
    path = tree.moving_path(tip)
    base_joint = tree.moving_joint_of(base)
    if base_joint is not None and base_joint not in path:
        raise ModelError("model.base", f"link {base!r} is not between the root and the tip {tip!r}")
    chain = path[path.index(base_joint) + 1:] if base_joint is not None else path
    if not chain:
        raise ModelError("model.tip", f"no moving joint between the base {base!r} and the tip {tip!r}")
    for joint in chain:
        if joint.type not in SUPPORTED:
            raise ModelError(field, f"joint {joint.name!r} is of type {joint.type}; collocate supports revolute, "
                                    "continuous and prismatic joints on the chain from base to tip")
    index = {joint.name: k for k, joint in enumerate(chain)}
    placements: list = [None] * len(chain)
    bodies = [Body.zero() for _ in chain]
    frames: dict[str, tuple[int, np.ndarray, np.ndarray]] = {}
    stack = [(tree.root, -1, np.eye(3), np.zeros(3))]  # link, chain joint carrying it, its placement there
    while stack:
        link, k, rot, pos = stack.pop()
        frames[link] = (k, rot, pos)
        if k >= 0:
            bodies[k] = bodies[k] + tree.links[link].moved(rot, pos)
        for joint in reversed(tree.children.get(link, [])):
            j_rot, j_pos = rot @ joint.rotation, pos + rot @ joint.origin  # locked joints at q = 0
            if joint.name in index:
                placements[index[joint.name]] = (j_rot, j_pos)
                stack.append((joint.child, index[joint.name], np.eye(3), np.zeros(3)))
            else:
                stack.append((joint.child, k, j_rot, j_pos))
    b_rot, b_pos = frames[base][1:]  # the base is welded to the root: re-express what rides on it in its frame
    for link, (k, rot, pos) in frames.items():
        if k < 0:
            frames[link] = (k, b_rot.T @ rot, b_rot.T @ (pos - b_pos))
    rot, pos = placements[0]
    placements[0] = (b_rot.T @ rot, b_rot.T @ (pos - b_pos))
    return SerialChain(base, tip, tuple(chain), tuple(placements), tuple(bodies), frames)


__all__ = ["Body", "TreeJoint", "Tree", "SerialChain", "read_tree", "default_tip", "serial_chain", "rpy_matrix",
           "MOVING", "SUPPORTED", "JOINT_TYPES"]
