"""URDF robots: read into the project's own symbolic :class:`Chain`, with no robotics library.

:mod:`planner.dynamics.urdf_tree` reads the URDF's kinematic tree with the standard library
(fixed joints merged into their parent bodies, mesh and ``package://`` references ignored: nothing
is read from the file system), so a user's own URDF works in the core install.  From it we take,
for the serial chain from ``base`` to ``tip``, each joint's placement, axis and type, each body's
inertia, the joint damping and the ``<limit>`` values; the joints off that chain are locked at zero
(their bodies' inertia joins the link they hang from, e.g. the Panda's fingers join its hand).  The
tests compare the result with pin (Pinocchio) reading the same files.  The dynamics are then our
own Newton–Euler recursion, compiled once per (URDF text, base, tip): the compiled functions are
cached by the SHA-256 of the text, so repeated service queries for the same robot compile once.
The shipped robots (``model.robot``) are example-robot-data's URDFs, the ``robots`` extra
(``make robots`` in a checkout).

Conventions (REP 103): SI units, gravity along ``-Z`` of the base link, joints in chain order
with their URDF names.  A ``continuous`` joint is a revolute joint without position limits.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import math
import threading
import xml.etree.ElementTree as ET
from collections import OrderedDict
from dataclasses import dataclass, replace
from pathlib import Path

import casadi as ca
import numpy as np

from planner.dynamics.chain import Chain, Joint, Link
from planner.dynamics.compiled import compile_chain
from planner.dynamics.geometry import robot_capsules
from planner.dynamics.kinematics import FramePlacement
from planner.dynamics.models import Family, Model, Param, add_catalog_source, chain_model
from planner.dynamics.urdf_tree import read_tree, serial_chain
from planner.errors import ModelError, ProblemError, UnknownModelError, listing

URDF_TEXT_LIMIT = 1_000_000  # bytes of URDF text accepted (inline or from a file)
ROBOTS_EXTRA = "robots"  # the optional dependency group that installs example-robot-data
ROBOTS_PACKAGE = "example-robot-data"
_ROBOTS_DIR = "cmeel.prefix/share/example-robot-data/robots"
CACHE_SIZE = 32  # compiled URDF structures kept


@dataclass(frozen=True)
class ShippedRobot:
    """A robot of example-robot-data: its URDF (relative to the package's robots folder) and tip link."""

    path: str
    tip: str
    description: str


SHIPPED: dict[str, ShippedRobot] = {
    "panda": ShippedRobot("panda_description/urdf/panda.urdf", "panda_hand_tcp",
                          "Franka Emika Panda, 7 revolute joints (fingers locked, carried by the hand)"),
    "ur3": ShippedRobot("ur_description/urdf/ur3_robot.urdf", "tool0", "Universal Robots UR3, 6 revolute joints"),
    "ur5": ShippedRobot("ur_description/urdf/ur5_robot.urdf", "tool0", "Universal Robots UR5, 6 revolute joints"),
    "ur10": ShippedRobot("ur_description/urdf/ur10_robot.urdf", "tool0", "Universal Robots UR10, 6 revolute joints"),
    "kinova": ShippedRobot("kinova_description/robots/kinova.urdf", "j2s6s200_end_effector",
                           "Kinova Jaco2 j2s6s200, 6 joints (3 continuous)"),
    "xarm7": ShippedRobot("xarm_description/urdf/xarm7.urdf", "link_eef", "UFactory xArm7, 7 revolute joints"),
    "z1": ShippedRobot("z1_description/urdf/z1.urdf", "gripperMover", "Unitree Z1 arm, 6 joints and the gripper"),
    "so101": ShippedRobot("so_arm_description/urdf/so101.urdf", "gripper_frame_link",
                          "SO-101 low-cost arm, 5 joints and the gripper"),
    "finger_edu": ShippedRobot("finger_edu_description/robots/finger_edu.urdf", "finger_tip_link",
                               "TriFinger educational finger, 3 revolute joints"),
    "double_pendulum": ShippedRobot("double_pendulum_description/urdf/double_pendulum.urdf", "link2",
                                    "double pendulum about X (no URDF limits)"),
    "double_pendulum_continuous": ShippedRobot("double_pendulum_description/urdf/double_pendulum_continuous.urdf",
                                               "link2", "double pendulum with continuous joints"),
}

PARAMS = (Param("g", 9.81, "gravity along -Z of the base link (REP 103), m/s^2"),
          Param("damping_scale", 1.0, "factor on the URDF joint damping (0 drops it), -", "nonnegative"))


@dataclass(frozen=True, eq=False)
class Robot:
    """The serial chain picked out of a URDF, with its limits and named frames.

    Attributes:
        digest: SHA-256 of the URDF text (hex).
        base, tip: link names the chain runs between.
        joint_names: URDF names of the chain's joints, base first, length n.
        chain: the chain with numeric data and gravity ``(0, 0, -9.81)``.
        continuous: per joint, True for a ``continuous`` joint.
        q_min, q_max, qd_max, tau_max: URDF limits, shape (n,); +-inf where the URDF has none.
        frames: every link of the tree that rides on the chain, by URDF link name.
        capsules: the links approximated by capsules (:func:`planner.dynamics.geometry.robot_capsules`,
            default radius for the link-length ones).
    """

    digest: str
    base: str
    tip: str
    joint_names: tuple[str, ...]
    chain: Chain
    continuous: tuple[bool, ...]
    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    tau_max: np.ndarray
    frames: dict[str, FramePlacement]
    capsules: tuple = ()

    @property
    def n(self) -> int:
        """Degrees of freedom."""
        return len(self.joint_names)

    def frame(self, name: str, field: str = "frame") -> FramePlacement:
        """The placement of a named link frame; a ModelError naming ``field`` if it is not on the chain."""
        if name not in self.frames:
            raise ModelError(field, f"no link {name!r} rides on the chain from {self.base!r} to {self.tip!r} "
                                    f"(links: {listing(self.frames)})")
        return self.frames[name]

    def limits(self) -> dict[str, np.ndarray]:
        """The URDF default limits by problem field (``tau_max``, ``qd_max``, ``q_min``, ``q_max``)."""
        return {"tau_max": self.tau_max, "qd_max": self.qd_max, "q_min": self.q_min, "q_max": self.q_max}


# --- reading -----------------------------------------------------------------------------------

ROBOTS_COMMAND = "make robots"  # in a checkout: the robots extra into its .venv


def robots_missing() -> str:
    """What to do when example-robot-data is missing: the command that adds it, from a checkout or any environment."""
    return (f"shipped robots come from the {ROBOTS_PACKAGE} package, which is not installed here: run "
            f"'{ROBOTS_COMMAND}' in the collocate checkout (the {ROBOTS_EXTRA} extra, into its .venv), or "
            f"'python -m pip install {ROBOTS_PACKAGE}' into the environment that runs collocate; a URDF file of "
            "your own (model.urdf) needs neither")


def robots_dir() -> Path:
    """The folder of example-robot-data's robots.

    Raises:
        ModelError: (field ``model.robot``) the package is not installed.
    """
    try:
        dist = importlib.metadata.distribution(ROBOTS_PACKAGE)
    except importlib.metadata.PackageNotFoundError:
        raise ModelError("model.robot", robots_missing()) from None
    return Path(str(dist.locate_file(_ROBOTS_DIR)))


def shipped_robot_text(name: str) -> str:
    """The URDF text of a shipped robot.

    Raises:
        UnknownModelError: (field ``model.robot``) not a shipped robot.
        ModelError: (field ``model.robot``) example-robot-data is missing.
    """
    if not isinstance(name, str) or name not in SHIPPED:
        raise UnknownModelError("model.robot", f"unknown robot {name!r} (shipped: {listing(SHIPPED)})")
    path = robots_dir() / SHIPPED[name].path
    return read_urdf_file(path, "model.robot")


def read_urdf_file(path: str | Path, field: str = "model.urdf") -> str:
    """Read a URDF file of at most :data:`URDF_TEXT_LIMIT` bytes.

    Raises:
        ModelError: naming ``field``: unreadable, too large or not UTF-8.
    """
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > URDF_TEXT_LIMIT:
            raise ModelError(field, f"{path.name} has {size} bytes, above the limit of {URDF_TEXT_LIMIT}")
        return path.read_bytes().decode("utf-8")
    except OSError as exc:
        raise ModelError(field, f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise ModelError(field, f"{path.name} is not UTF-8 text: {exc}") from None


def _check_xml(text: str, field: str) -> None:
    """The XML checks and the physics checks of a URDF text (:func:`outline_urdf`), before the kinematic tree is read."""
    outline_urdf(text, field)


# --- validation: one cheap pass over the text, before any model is built --------------------------

INERTIA_RTOL = 1e-6  # of the inertia's trace: printed digits may break the triangle inequality by that much
AXIS_MIN_NORM = 1e-9  # an axis shorter than this has no direction (the others are normalized)
_GEOMETRY = {"box": ("size", 3), "cylinder": (("radius", 1), ("length", 1)), "sphere": ("radius", 1),
             "capsule": (("radius", 1), ("length", 1))}


@dataclass(frozen=True)
class UrdfOutline:
    """What one pass over a URDF's XML tells before its tree is read: its links and joints.

    Attributes:
        links: link names, in document order.
        joints: child link -> ``(joint name, joint type, parent link)``.
    """

    links: tuple[str, ...]
    joints: dict[str, tuple[str, str, str]]

    def moving_joints(self, base: str | None = None, tip: str | None = None) -> int:
        """Moving (not ``fixed``) joints on the chain from ``base`` to ``tip``; without a tip, the
        longest such chain below ``base`` (the estimate of a tree before its tip is named)."""
        def count(link: str) -> int:
            n, seen = 0, set()
            while link in self.joints and link != base and link not in seen:
                seen.add(link)
                _, kind, link = self.joints[link]
                n += kind != "fixed"
            return n
        if tip is not None:
            return count(tip)
        parents = {parent for _, _, parent in self.joints.values()}
        leaves = [link for link in self.links if link not in parents]
        return max((count(leaf) for leaf in leaves), default=0)


def _numbers(element, attribute: str, count: int, where: str, field: str, default: str | None = None) -> list[float]:
    """``count`` finite numbers from an attribute (space-separated).

    Raises:
        ProblemError: naming ``field`` and ``where`` (the link or joint): missing, not numbers, or not finite.
    """
    text = element.get(attribute, default) if element is not None else default
    if text is None:
        raise ProblemError(field, f"{where}: <{element.tag}> needs {attribute}")
    parts = text.split()
    try:
        values = [float(v) for v in parts]
    except ValueError:
        raise ProblemError(field, f"{where}: {element.tag} {attribute}={text[:40]!r} is not {count} number"
                                  f"{'s' if count > 1 else ''}") from None
    if len(values) != count:
        raise ProblemError(field, f"{where}: {element.tag} {attribute} has {len(values)} numbers, expected {count}")
    if not all(math.isfinite(v) for v in values):
        raise ProblemError(field, f"{where}: {element.tag} {attribute}={text[:40]!r} is not finite")
    return values


def _check_origin(parent, where: str, field: str) -> None:
    origin = parent.find("origin")
    if origin is not None:
        _numbers(origin, "xyz", 3, where, field, "0 0 0")
        _numbers(origin, "rpy", 3, where, field, "0 0 0")


def _check_geometry(link, where: str, field: str) -> None:
    for part in ("visual", "collision"):
        for element in link.findall(part):
            _check_origin(element, where, field)
            geometry = element.find("geometry")
            for shape in (geometry if geometry is not None else []):
                spec = _GEOMETRY.get(shape.tag)
                if spec is None:  # a mesh: its file is never read; only its scale is a number
                    if shape.get("scale") is not None:
                        _numbers(shape, "scale", 3, where, field)
                    continue
                for attribute, count in (spec if isinstance(spec[0], tuple) else (spec,)):
                    if any(v < 0 for v in _numbers(shape, attribute, count, f"{where} {part}", field)):
                        raise ProblemError(field, f"{where}: {part} {shape.tag} {attribute} must not be negative")


def _check_inertial(link, where: str, moving: bool, field: str) -> None:
    """Mass and inertia of one link: finite, mass > 0 on a moving link, positive semi-definite inertia
    satisfying the triangle inequality (a thin rod's zero moment about its own axis is allowed)."""
    inertial = link.find("inertial")
    if inertial is None:
        if moving:  # the tree would give it no mass at all: a massless moving body
            raise ProblemError(field, f"{where} is moved by a joint but has no <inertial>: a moving link needs a mass "
                                      "> 0 (a massless frame hangs from its parent by a fixed joint)")
        return
    _check_origin(inertial, where, field)
    mass_element = inertial.find("mass")
    if mass_element is None:
        raise ProblemError(field, f"{where}: <inertial> needs a <mass value=...>")
    (mass,) = _numbers(mass_element, "value", 1, where, field)
    if mass < 0:
        raise ProblemError(field, f"{where}: mass {mass:g} kg is negative")
    inertia = inertial.find("inertia")
    if inertia is None:
        raise ProblemError(field, f"{where}: <inertial> needs an <inertia ixx= ... izz=>")
    v = {k: _numbers(inertia, k, 1, where, field, "0")[0] for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    matrix = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    if mass == 0 and moving:
        raise ProblemError(field, f"{where} is moved by a joint but its mass is 0: a moving link needs a mass > 0 (a "
                                  "massless frame hangs from its parent by a fixed joint)")
    moments = np.linalg.eigvalsh(matrix)  # principal moments, ascending
    tol = INERTIA_RTOL * max(float(np.sum(np.abs(moments))), 1e-300)
    if moments[0] < -tol:
        raise ProblemError(field, f"{where}: the inertia is not positive semi-definite (principal moments "
                                  f"{', '.join(f'{m:.4g}' for m in moments)} kg m^2)")
    if moments[0] + moments[1] < moments[2] - tol:
        raise ProblemError(field, f"{where}: the inertia breaks the triangle inequality (principal moments "
                                  f"{', '.join(f'{m:.4g}' for m in moments)} kg m^2: the two smaller must add up to "
                                  "at least the largest), no rigid body has it")


def _check_joint(joint, where: str, kind: str, field: str) -> None:
    _check_origin(joint, where, field)
    if kind in ("revolute", "continuous", "prismatic", "planar"):
        axis = _numbers(joint.find("axis"), "xyz", 3, where, field, "1 0 0") if joint.find("axis") is not None else [1.0]
        if joint.find("axis") is not None and math.sqrt(sum(a * a for a in axis)) < AXIS_MIN_NORM:
            raise ProblemError(field, f"{where}: the axis {' '.join(f'{a:g}' for a in axis)} has no direction (a "
                                      "unit vector is expected; a longer one is normalized)")
    limit = joint.find("limit")
    if limit is not None:
        for attribute in ("lower", "upper", "effort", "velocity"):
            if limit.get(attribute) is not None:
                _numbers(limit, attribute, 1, where, field)
    dynamics = joint.find("dynamics")
    if dynamics is not None:
        for attribute in ("damping", "friction"):
            if dynamics.get(attribute) is not None:
                (value,) = _numbers(dynamics, attribute, 1, where, field)
                if value < 0:
                    raise ProblemError(field, f"{where}: {attribute} {value:g} is negative")


def outline_urdf(text: str, field: str = "model.urdf_text") -> UrdfOutline:
    """Check a URDF text as XML and as physics, in one pass, and outline its links and joints.

    The checks every URDF passes before a model is built from it (the CLI's files, the service's
    ``urdf_text`` and the shipped robots alike):

    * XML without a DOCTYPE or an entity (refused before anything is expanded: two parsers must
      not read two different robots), whose root is ``<robot>``;
    * every number finite (origins, masses, inertias, axes, limits, damping, geometry);
    * a link moved by a joint has a mass > 0; a massless link is a frame that hangs from its parent
      by a fixed joint (URDF's convention: no ``<inertial>``, or mass and inertia 0);
    * inertias positive semi-definite and satisfying the triangle inequality of their principal
      moments (to :data:`INERTIA_RTOL` of the trace);
    * joint axes with a direction (a non-unit one is normalized); damping and friction >= 0.

    Raises:
        ProblemError: naming ``field`` (``model.urdf_text``, ``model.urdf`` or ``model.robot``),
            the link or joint, and the reason.
    """
    import defusedxml.ElementTree as SafeET
    from defusedxml import DefusedXmlException

    try:
        root = SafeET.fromstring(text, forbid_dtd=True, forbid_entities=True, forbid_external=True)
    except DefusedXmlException:
        raise ProblemError(field, "a URDF may not declare a DOCTYPE or entities: they are refused before anything "
                                  "is expanded, so that every reader of the text sees the same robot") from None
    except ET.ParseError as exc:
        raise ProblemError(field, f"malformed URDF (XML): {exc}") from None
    if root.tag != "robot":
        raise ProblemError(field, f"not a URDF: the root element is <{root.tag}>, expected <robot>")
    joints: dict[str, tuple[str, str, str]] = {}
    for joint in root.iter("joint"):
        if joint.find("parent") is None or joint.find("child") is None:
            continue  # a transmission's <joint name=...> reference, or malformed: the tree reader reports it
        name, kind = joint.get("name", "?"), joint.get("type", "?")
        where = f"joint {name!r}"
        _check_joint(joint, where, kind, field)
        joints[joint.find("child").get("link", "")] = (name, kind, joint.find("parent").get("link", ""))
    links = []
    for link in root.iter("link"):
        name = link.get("name", "?")
        links.append(name)
        where = f"link {name!r}"
        moving = name in joints and joints[name][1] != "fixed"
        _check_inertial(link, where, moving, field)
        _check_geometry(link, where, field)
    return UrdfOutline(tuple(links), joints)


# --- picking the chain -------------------------------------------------------------------------

_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}
SNAP = 1e-12  # placement entries below it are exact zeros (rpy of pi/2 leaves 2e-16): a smaller SX graph


def _snap(a: np.ndarray) -> np.ndarray:
    return np.where(np.abs(a) < SNAP, 0.0, a)


def _parse(text: str, digest: str, base: str | None, tip: str | None, field: str) -> Robot:
    _check_xml(text, field)
    serial = serial_chain(read_tree(text, field), base, tip, field)
    n = len(serial.joints)
    joints, link_data, names, continuous = [], [], [], []
    q_min, q_max, qd_max, tau_max = (np.full(n, v) for v in (-np.inf, np.inf, np.inf, np.inf))
    for k, (joint, (rot, pos), body) in enumerate(zip(serial.joints, serial.placements, serial.bodies)):
        cont = joint.type == "continuous"
        axis = next((v for v in _AXES.values() if np.array_equal(joint.axis, v)), tuple(map(float, joint.axis)))
        joints.append(Joint("prismatic" if joint.type == "prismatic" else "revolute", origin=tuple(_snap(pos)),
                            axis=axis, rotation=tuple(map(tuple, _snap(rot))), damping=joint.damping))
        link_data.append(Link(body.mass, tuple(body.com), tuple(map(tuple, body.inertia))))
        names.append(joint.name)
        continuous.append(cont)
        if joint.limit is not None:
            lo, hi, effort, velocity = joint.limit
            tau_max[k] = effort if effort > 0 else np.inf
            qd_max[k] = velocity if velocity > 0 else np.inf
            if not cont and lo < hi:
                q_min[k], q_max[k] = lo, hi
    frames = {name: FramePlacement(k, _snap(rot), _snap(pos)) for name, (k, rot, pos) in serial.frames.items()}
    chain = Chain(tuple(joints), tuple(link_data), (0.0, 0.0, -9.81))
    robot = Robot(digest=digest, base=serial.base, tip=serial.tip, joint_names=tuple(names), chain=chain,
                  continuous=tuple(continuous), q_min=q_min, q_max=q_max, qd_max=qd_max, tau_max=tau_max,
                  frames=frames)
    return replace(robot, capsules=robot_capsules(robot, text, field=field))


# --- compiling, cached by content ----------------------------------------------------------------

_CACHE: OrderedDict[tuple, list] = OrderedDict()
_CACHE_LOCK = threading.Lock()


def _symbolic_chain(robot: Robot, p: ca.SX) -> Chain:
    """The robot's chain with gravity ``p[0]`` along -Z and damping scaled by ``p[1]``."""
    joints = tuple(Joint(j.type, j.origin, j.axis, j.rotation, p[1] * j.damping) for j in robot.chain.joints)
    return Chain(joints, robot.chain.links, (0.0, 0.0, -p[0]))


def load_robot(text: str, base: str | None = None, tip: str | None = None,
               field: str = "model.urdf_text") -> Robot:
    """Parse a URDF text into the :class:`Robot` from ``base`` to ``tip`` (cached by content).

    Args:
        text: URDF XML, at most :data:`URDF_TEXT_LIMIT` bytes.
        base, tip: link names bounding the serial chain (default: the root link; the last link
            of a serial URDF).
        field: the problem field the text came from, named in errors.

    Raises:
        ModelError: naming ``field`` (malformed, too large, unsupported joint type) or
            ``model.base``/``model.tip`` (unknown link, no chain between them).
    """
    return _entry(text, base, tip, field)[0]


def _entry(text: str, base: str | None, tip: str | None, field: str) -> list:
    """The cache entry ``[robot, compiled or None]`` of (text digest, base, tip)."""
    if not isinstance(text, str):
        raise ModelError(field, f"expected URDF text, got {type(text).__name__}")
    raw = text.encode("utf-8")
    if len(raw) > URDF_TEXT_LIMIT:
        raise ModelError(field, f"the URDF has {len(raw)} bytes, above the limit of {URDF_TEXT_LIMIT}")
    key = (hashlib.sha256(raw).hexdigest(), base, tip)
    with _CACHE_LOCK:
        hit = _CACHE.get(key)
        if hit is not None:
            _CACHE.move_to_end(key)
            return hit
    entry = [_parse(text, key[0], base, tip, field), None]
    with _CACHE_LOCK:
        entry = _CACHE.setdefault(key, entry)
        while len(_CACHE) > CACHE_SIZE:
            _CACHE.popitem(last=False)
    return entry


def compiled_robot(text: str, base: str | None = None, tip: str | None = None,
                   field: str = "model.urdf_text") -> tuple[Robot, tuple]:
    """:func:`load_robot` and its compiled functions ``(functions, chain, B)``, compiled once per entry."""
    entry = _entry(text, base, tip, field)
    if entry[1] is None:
        robot = entry[0]
        p = ca.SX.sym("p", len(PARAMS))
        sym = _symbolic_chain(robot, p)
        fn, B = compile_chain(sym, tuple(range(robot.n)), p)
        entry[1] = (fn, sym, B)
    return entry[0], entry[1]


def robot_model(text: str, name: str, params=None, base: str | None = None, tip: str | None = None,
                field: str = "model.urdf_text") -> tuple[Model, Robot]:
    """The :class:`Model` of a URDF (parameters ``g`` and ``damping_scale``) and its :class:`Robot`.

    The URDF joint names are the model's ``joint_names`` (and ``actuator_names``: every joint is actuated).
    """
    robot, compiled = compiled_robot(text, base, tip, field)
    family = Family(name, "URDF robot", PARAMS, "mechanical", _not_buildable)
    model = chain_model(family, params, compiled, ("urdf", robot.digest, robot.base, robot.tip), robot.joint_names,
                        robot)
    return model, robot


def shipped_model(name: str, params=None, base: str | None = None, tip: str | None = None) -> tuple[Model, Robot]:
    """:func:`robot_model` of a shipped robot (default tip from :data:`SHIPPED`)."""
    text = shipped_robot_text(name)
    return robot_model(text, name, params, base, tip if tip is not None else SHIPPED[name].tip, "model.robot")


def _not_buildable(*_args):
    raise ModelError("model.name", "a URDF robot is built from its URDF, not from the registry")


def robot_catalog() -> dict[str, dict]:
    """The shipped robots as catalog entries (joint names and the URDF limits ``tau_max``, ``qd_max``,
    ``q_min``, ``q_max``, None where the URDF has none, when example-robot-data is installed)."""
    params = [{"name": p.name, "default": p.default, "doc": p.doc, "bound": p.bound} for p in PARAMS]
    try:
        root = robots_dir()
    except ModelError:
        root = None
    out = {}
    for name, ship in sorted(SHIPPED.items()):
        entry: dict = {"description": ship.description, "kind": "robot", "params": params,
                       "robot": {"source": ROBOTS_PACKAGE, "urdf": ship.path, "tip": ship.tip,
                                 "installed": root is not None}}
        if root is not None:
            robot = load_robot(read_urdf_file(root / ship.path, "model.robot"), None, ship.tip, "model.robot")
            entry["joint_names"] = list(robot.joint_names)
            entry["robot"].update(base=robot.base, tau_max=[_json(v) for v in robot.tau_max],
                                  qd_max=[_json(v) for v in robot.qd_max], q_min=[_json(v) for v in robot.q_min],
                                  q_max=[_json(v) for v in robot.q_max])
        out[name] = entry
    return out


def _json(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


add_catalog_source(robot_catalog)
