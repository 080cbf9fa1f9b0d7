"""Link capsules and sphere signed distances against pin's kinematics and brute-force sampling."""

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from planner.dynamics import robot_model, shipped_model
from planner.dynamics.geometry import capsule_in_base, robot_capsules, segment_point_distance, sphere_distances
from planner.dynamics.urdf import SHIPPED, robots_dir

RNG = np.random.default_rng(11)


def _brute_distance(a, b, c, samples=20001):
    pts = a[None, :] + np.linspace(0, 1, samples)[:, None] * (b - a)[None, :]
    return float(np.min(np.linalg.norm(pts - c[None, :], axis=1)))


def test_segment_point_distance_equals_brute_force_sampling():
    """Rules out a wrong clamp (beyond either end) or projection."""
    a_, b_, c_ = ca.SX.sym("a", 3), ca.SX.sym("b", 3), ca.SX.sym("c", 3)
    f = ca.Function("d", [a_, b_, c_], [segment_point_distance(a_, b_, c_)])
    for _ in range(30):
        a, b, c = RNG.normal(size=(3, 3))
        assert abs(float(f(a, b, c)) - _brute_distance(a, b, c)) < 1e-4 * np.linalg.norm(b - a) + 1e-9
    assert abs(float(f(np.zeros(3), np.zeros(3), np.array([3.0, 4.0, 0.0]))) - 5.0) < 1e-9  # a ball


def test_length_capsules_end_at_the_next_joint_as_pin_places_it():
    path = str(robots_dir() / SHIPPED["ur5"].path)
    _, robot = shipped_model("ur5")
    every = robot_capsules(robot, open(path).read())
    assert [(c.link, c.source) for c in every if c.source == "collision"] == [("ee_link", "collision")]  # a box
    caps = [c for c in every if c.source == "length"]  # the rest are meshes
    assert [c.link for c in caps] == ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link",
                                      "wrist_2_link", "wrist_3_link"]
    pm = pin.buildModelFromUrdf(path)
    data = pm.createData()
    q = RNG.uniform(-2, 2, size=6)
    pin.framesForwardKinematics(pm, data, q)
    qs = ca.SX.sym("q", 6)
    for k, cap in enumerate(caps):
        f = ca.Function("e", [qs], list(capsule_in_base(robot.chain, qs, cap)))
        a, b = (np.array(v, dtype=float).ravel() for v in f(q))
        assert np.allclose(a, data.oMi[k + 1].translation, atol=1e-12)
        end = data.oMi[k + 2].translation if k + 1 < 6 else data.oMf[pm.getFrameId("tool0")].translation
        assert np.allclose(b, end, atol=1e-12)


_PRIMS = """<robot name='p'>
<link name='a'/>
<link name='b'>
 <inertial><mass value='1'/><inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial>
 <collision><origin xyz='0.1 0 0.2' rpy='1.5707963267948966 0 0'/><geometry><cylinder radius='0.03' length='0.4'/></geometry></collision>
 <collision><origin xyz='0 0.5 0'/><geometry><box size='0.1 0.2 0.6'/></geometry></collision>
</link>
<joint name='j' type='continuous'><parent link='a'/><child link='b'/><axis xyz='0 0 1'/></joint>
</robot>"""


def test_collision_primitives_become_capsules_that_contain_them():
    _, robot = robot_model(_PRIMS, "prims")
    cyl, box = robot_capsules(robot, _PRIMS)
    assert cyl.source == box.source == "collision"
    # the cylinder's axis is local Z turned by roll pi/2: along -Y of the link, centred at (0.1, 0, 0.2)
    assert np.allclose(sorted([cyl.a[1], cyl.b[1]]), [-0.2, 0.2]) and np.allclose(cyl.a[[0, 2]], [0.1, 0.2])
    assert cyl.radius == 0.03
    corners = np.array([[x, 0.5 + y, z] for x in (-0.05, 0.05) for y in (-0.1, 0.1) for z in (-0.3, 0.3)])
    for c in corners:
        assert _brute_distance(box.a, box.b, c) <= box.radius + 1e-12


def test_sphere_signed_distance_is_negative_inside_and_exact_outside():
    _, robot = shipped_model("ur5")
    caps = [c for c in robot_capsules(robot, open(robots_dir() / SHIPPED["ur5"].path).read(), radius=0.06)
            if c.source == "length"]
    q = RNG.uniform(-2, 2, size=6)
    qs = ca.SX.sym("q", 6)
    pm = pin.buildModelFromUrdf(str(robots_dir() / SHIPPED["ur5"].path))
    data = pm.createData()
    pin.forwardKinematics(pm, data, q)
    elbow = data.oMi[3].translation
    far = elbow + np.array([0.0, 0.0, 5.0])
    f = ca.Function("sd", [qs], [sphere_distances(robot.chain, qs, caps, [(elbow, 0.1), (far, 0.2)])])
    d = np.array(f(q), dtype=float).reshape(len(caps), 2)
    assert d[:, 0].min() == pytest.approx(-0.16, abs=1e-8)  # the elbow lies on two capsules' axes
    ends = [(data.oMi[k + 1].translation, data.oMi[k + 2].translation if k < 5 else
             (pin.framesForwardKinematics(pm, data, q) or data.oMf[pm.getFrameId("tool0")].translation))
            for k in range(6)]
    brute = np.array([_brute_distance(a, b, far) for a, b in ends]) - 0.06 - 0.2
    assert np.allclose(d[:, 1], brute, atol=1e-4)
