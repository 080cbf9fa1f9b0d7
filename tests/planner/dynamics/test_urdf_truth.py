"""URDF-built chains with every joint type on the chain, by construction, against pin reading the
same text: revolute, continuous and prismatic joints (aligned, negative and unaligned axes) and
fixed joints, every origin rotated.  pin's RNEA, CRBA and frame placements are the independent
truth; the joint types, limits and damping are checked against the text itself.

The random trees of test_urdf_tree.py may miss a type on the chain they pick; these chains cannot,
so reading a prismatic joint as revolute (or a continuous one as prismatic, or a fixed one as
moving) changes a number compared here."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner.dynamics import robot_model
from planner.dynamics.urdf_tree import read_tree
from tests.planner.dynamics.test_urdf_tree import _inertia, agrees_with_pin

RNG = np.random.default_rng(20261230)

# (joint type, axis) of each joint from the base link L0 to the tip; every origin is rotated
CHAIN = [("revolute", "0 0 1"), ("prismatic", "0.3 -2 0.5"), ("fixed", "1 0 0"), ("continuous", "0 1 0"),
         ("prismatic", "0 0 -1"), ("revolute", "1 0 0"), ("fixed", "0 1 0"), ("continuous", "-0.6 0.8 0")]
LIMITS = {"revolute": (-1.2, 2.1, 30.0, 3.0), "prismatic": (-0.4, 0.7, 120.0, 0.8)}


def _origin(rng) -> str:
    """A placement whose rotation turns every axis (no angle near 0 or a multiple of pi / 2)."""
    xyz = rng.uniform(-0.4, 0.4, 3)
    rpy = rng.uniform(0.3, 1.2, 3) * rng.choice([-1.0, 1.0], 3)
    return f"<origin xyz='{' '.join(f'{v:.17g}' for v in xyz)}' rpy='{' '.join(f'{v:.17g}' for v in rpy)}'/>"


def chain_urdf(joints, rng, damping: bool = False) -> str:
    """A serial URDF L0 - L1 - ... with the given (type, axis) joints j1, j2, ..."""
    parts = ["<robot name='every_type'>"]
    for k in range(len(joints) + 1):
        parts.append(f"<link name='L{k}'><inertial>{_origin(rng)}<mass value='{rng.uniform(0.3, 2.5):.17g}'/>"
                     f"{_inertia(rng)}</inertial></link>")
    for k, (kind, axis) in enumerate(joints, start=1):
        limit = ""
        if kind in LIMITS:
            lo, hi, effort, velocity = LIMITS[kind]
            limit = f"<limit lower='{lo}' upper='{hi}' effort='{effort}' velocity='{velocity}'/>"
        elif kind == "continuous":
            limit = "<limit effort='7' velocity='5'/>"
        dyn = f"<dynamics damping='{0.1 * k:g}'/>" if damping and kind != "fixed" else ""
        parts.append(f"<joint name='j{k}' type='{kind}'><parent link='L{k - 1}'/><child link='L{k}'/>"
                     f"{_origin(rng)}<axis xyz='{axis}'/>{limit}{dyn}</joint>")
    parts.append("</robot>")
    return "".join(parts)


def _compare(text: str, base: str | None = None, tip: str | None = None, damping: float = 0.0):
    return agrees_with_pin(text, "every_type", RNG, samples=4, span=1.5, damping=damping, base=base, tip=tip,
                           mass=True)


def test_a_chain_of_every_joint_type_gives_pins_rnea_mass_matrix_and_every_frame():
    """Rules out a joint type read as another (prismatic as revolute: a force along the axis
    becomes a torque about it), a fixed joint left moving, a rotated origin applied after the
    joint's motion or not at all, and an unaligned axis used unnormalized."""
    text = chain_urdf(CHAIN, np.random.default_rng(1))
    model, robot, pm = _compare(text)
    moving = [kind for kind, _ in CHAIN if kind != "fixed"]
    assert robot.joint_names == tuple(f"j{k}" for k, (kind, _) in enumerate(CHAIN, start=1) if kind != "fixed")
    assert robot.continuous == tuple(kind == "continuous" for kind in moving)
    # pin's own joint kinds for the same text (JointModelPX, JointModelPrismaticUnaligned,
    # JointModelRZ, JointModelRevoluteUnboundedUnaligned, ...)
    for kind, jm in zip(moving, pm.joints[1:], strict=True):
        short = jm.shortname()
        prismatic = short.startswith("JointModelP")
        unbounded = short.startswith("JointModelRUB") or "Unbounded" in short
        assert (prismatic, unbounded) == (kind == "prismatic", kind == "continuous"), (kind, short)
    assert set(robot.frames) == {f"L{k}" for k in range(len(CHAIN) + 1)}


def test_the_joint_damping_of_every_moving_type_enters_as_b_qd():
    """The <dynamics damping> of revolute, prismatic and continuous joints, scaled by damping_scale."""
    _compare(chain_urdf(CHAIN, np.random.default_rng(2), damping=True), damping=0.5)


def test_a_sub_chain_of_every_type_has_pins_frames_in_its_own_base_frame():
    _compare(chain_urdf(CHAIN, np.random.default_rng(3)), base="L2", tip="L7")


@pytest.mark.parametrize("kind, axis", [("revolute", "0.3 -2 0.5"), ("continuous", "0 0 -1"),
                                        ("prismatic", "0.3 -2 0.5"), ("prismatic", "1 0 0")])
def test_one_joint_of_each_type_between_two_fixed_joints_gives_pins_dynamics(kind, axis):
    """One moving joint of each type, welded to rotated fixed joints on both sides: the only
    thing that tells the types apart is how the joint moves its child."""
    rng = np.random.default_rng(4)
    model, robot, _ = _compare(chain_urdf([("fixed", "1 0 0"), (kind, axis), ("fixed", "0 1 0")], rng))
    assert robot.joint_names == ("j2",) and robot.continuous == (kind == "continuous",)


@pytest.mark.parametrize("kind", ["revolute", "prismatic", "continuous"])
def test_the_limits_of_each_type_are_the_urdf_text(kind):
    """Position limits of revolute and prismatic joints are <limit lower upper>; a continuous joint
    has none (its <limit> carries effort and velocity only); effort and velocity bound tau and qd."""
    text = chain_urdf([(kind, "0 0 1")], np.random.default_rng(5))
    _, robot = robot_model(text, "every_type")
    if kind == "continuous":
        assert np.isinf(robot.q_min[0]) and np.isinf(robot.q_max[0]) and robot.q_min[0] < 0 < robot.q_max[0]
        assert (robot.tau_max[0], robot.qd_max[0]) == (7.0, 5.0)
    else:
        lo, hi, effort, velocity = LIMITS[kind]
        assert (robot.q_min[0], robot.q_max[0], robot.tau_max[0], robot.qd_max[0]) == (lo, hi, effort, velocity)


def test_the_tree_reads_each_joints_type_axis_and_placement_from_the_text():
    """The tree's joints against the text: type as written, unit axis along the written one, the
    origin's translation as written and its rotation scipy's fixed-axis (extrinsic) roll, pitch,
    yaw of the written rpy."""
    text = chain_urdf(CHAIN, np.random.default_rng(6))
    tree = read_tree(text)
    written = {j.get("name"): j for j in ET.fromstring(text).findall("joint")}
    for k, (kind, axis) in enumerate(CHAIN, start=1):
        joint = tree.joints[f"L{k}"]
        assert (joint.name, joint.type, joint.parent, joint.child) == (f"j{k}", kind, f"L{k - 1}", f"L{k}")
        assert joint.moving == (kind != "fixed")
        direction = np.array(axis.split(), dtype=float)
        assert np.allclose(joint.axis, direction / np.linalg.norm(direction), rtol=0, atol=1e-15)
        origin = written[f"j{k}"].find("origin")
        assert np.array_equal(joint.origin, np.array(origin.get("xyz").split(), dtype=float))
        rpy = np.array(origin.get("rpy").split(), dtype=float)
        assert np.allclose(joint.rotation, Rotation.from_euler("xyz", rpy).as_matrix(), rtol=0, atol=1e-14)
