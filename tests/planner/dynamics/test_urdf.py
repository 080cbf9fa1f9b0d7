"""URDF robots: our chain built from a URDF against pin's own dynamics of the same file, limits
against the URDF text, and every bad input named by its field."""

import xml.etree.ElementTree as ET
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

from planner.dynamics import model_catalog, robot_model, shipped_model
from planner.dynamics.kinematics import frame_pose_function, rotation_angle
from planner.dynamics.urdf import SHIPPED, URDF_TEXT_LIMIT, load_robot, robots_dir
from planner.errors import CollocateError, ModelError, UnknownModelError
from planner.problem import bind, load_problem, model_from_spec, parse_problem, with_overrides
from planner.solve import solve

RNG = np.random.default_rng(20261215)


def _urdf_path(name: str) -> str:
    return str(robots_dir() / SHIPPED[name].path)


def _pin_chain(path: str, joint_names, gravity=(0.0, 0.0, -9.81)) -> pin.Model:
    """pin's model of the URDF file with every joint off the chain locked at zero."""
    full = pin.buildModelFromUrdf(path)
    locked = [j for j in range(1, full.njoints) if full.names[j] not in joint_names]
    pm = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    pm.gravity.linear = np.asarray(gravity, dtype=float)
    assert tuple(pm.names[1:]) == tuple(joint_names)
    return pm


def _pin_q(pm: pin.Model, q) -> np.ndarray:
    """Joint angles as pin's configuration: a continuous joint is (cos, sin)."""
    out = []
    for jm, qk in zip(pm.joints[1:], q):
        out.extend([np.cos(qk), np.sin(qk)] if jm.nq == 2 else [qk])
    return np.array(out)


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(1.0, float(np.max(np.abs(b)))))


def _urdf_joints(path: str) -> dict[str, ET.Element]:
    return {j.get("name"): j for j in ET.parse(path).getroot().findall("joint")}  # not <transmission>s


@pytest.mark.parametrize("name", ["panda", "ur5", "kinova"])
def test_urdf_dynamics_equal_pin_rnea_to_1e_10(name):
    """Rules out a wrong placement, axis, inertia or joint-type mapping from the URDF."""
    model, robot = shipped_model(name, {"damping_scale": 0.0})  # pin's RNEA has no joint damping
    pm = _pin_chain(_urdf_path(name), robot.joint_names)
    data = pm.createData()
    for _ in range(3):
        q, qd, qdd = RNG.uniform(-2.5, 2.5, size=(3, model.nq))
        qp = _pin_q(pm, q)
        assert _rel(model.inverse_dynamics(q, qd, qdd), pin.rnea(pm, data, qp, qd, qdd)) < 1e-10
        mass = pin.crba(pm, data, qp)
        assert _rel(model.mass_matrix(q), np.triu(mass) + np.triu(mass, 1).T) < 1e-10
        assert _rel(model.bias(q, qd), pin.nonLinearEffects(pm, data, qp, qd)) < 1e-10


def test_urdf_joint_damping_enters_the_inverse_dynamics():
    """The Panda's <dynamics damping> values, read from the URDF text, add b qd."""
    model, robot = shipped_model("panda")
    joints = _urdf_joints(_urdf_path("panda"))
    b = np.array([float(joints[n].find("dynamics").get("damping")) for n in robot.joint_names])
    assert np.all(b > 0)
    pm = _pin_chain(_urdf_path("panda"), robot.joint_names)
    q, qd, qdd = RNG.uniform(-2, 2, size=(3, 7))
    assert _rel(model.inverse_dynamics(q, qd, qdd) - pin.rnea(pm, pm.createData(), q, qd, qdd), b * qd) < 1e-10


def test_a_sub_chain_between_base_and_tip_has_gravity_along_minus_z_of_its_base():
    """Panda links 2..5: three joints, the rest locked, gravity -Z of panda_link2 (REP 103)."""
    model, robot = shipped_model("panda", {"damping_scale": 0.0}, base="panda_link2", tip="panda_link5")
    assert robot.joint_names == ("panda_joint3", "panda_joint4", "panda_joint5")
    full = pin.buildModelFromUrdf(_urdf_path("panda"))
    fdata = full.createData()
    pin.framesForwardKinematics(full, fdata, pin.neutral(full))
    base_rot = fdata.oMf[full.getFrameId("panda_link2")].rotation
    pm = _pin_chain(_urdf_path("panda"), robot.joint_names, gravity=base_rot @ np.array([0.0, 0.0, -9.81]))
    data = pm.createData()
    for _ in range(2):
        q, qd, qdd = RNG.uniform(-2, 2, size=(3, 3))
        assert _rel(model.inverse_dynamics(q, qd, qdd), pin.rnea(pm, data, q, qd, qdd)) < 1e-10


def test_urdf_limits_are_the_default_limits_of_a_problem():
    """effort -> tau_max, velocity -> qd_max, lower/upper -> q_min/q_max, read back from the URDF text."""
    bound = bind({"model": {"robot": "ur5"}, "horizon": {"T": 1.0}, "limits": {"qd_max": [1.0] * 6}})
    joints = _urdf_joints(_urdf_path("ur5"))
    names = bound.model.joint_names
    assert bound.model.actuator_names == names
    assert names == ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint", "wrist_1_joint", "wrist_2_joint",
                     "wrist_3_joint")
    limit = {n: joints[n].find("limit") for n in names}
    assert list(bound.tau_max) == [float(limit[n].get("effort")) for n in names]
    assert list(bound.tau_min) == [-float(limit[n].get("effort")) for n in names]
    assert list(bound.q_min) == [float(limit[n].get("lower")) for n in names]
    assert list(bound.q_max) == [float(limit[n].get("upper")) for n in names]
    assert list(bound.qd_max) == [1.0] * 6  # the problem's own limit wins over the URDF's


def test_continuous_joints_have_no_position_limits():
    robot = shipped_model("kinova")[1]
    joints = _urdf_joints(_urdf_path("kinova"))
    for k, name in enumerate(robot.joint_names):
        continuous = joints[name].get("type") == "continuous"
        assert robot.continuous[k] == continuous
        assert np.isinf(robot.q_min[k]) == continuous and np.isinf(robot.q_max[k]) == continuous


def test_the_same_urdf_text_compiles_once():
    text = open(_urdf_path("ur5")).read()
    first, _ = robot_model(text, "a")
    second, _ = robot_model(text, "b", {"g": 3.0})
    assert second.functions is first.functions and second.name == "b"
    assert _rel(second.gravity(np.ones(6)), 3.0 / 9.81 * first.gravity(np.ones(6))) < 1e-12


def test_a_relative_urdf_path_is_relative_to_the_problem_file(tmp_path):
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "arm.urdf").write_text(open(_urdf_path("double_pendulum")).read())
    (tmp_path / "p.toml").write_text('[model]\nurdf = "robots/arm.urdf"\n[horizon]\nT = 1.0\n')
    bound = bind(load_problem(tmp_path / "p.toml"))
    assert bound.model.name == "arm" and bound.model.joint_names == ("joint1", "joint2")
    with pytest.raises(CollocateError) as err:
        bind(load_problem(tmp_path / "p.toml"), allow_files=False)
    assert err.value.field == "model.urdf"


_LINKS = "<link name='a'/><link name='b'><inertial><mass value='1'/><inertia ixx='1' iyy='1' izz='1' ixy='0' " \
         "ixz='0' iyz='0'/></inertial></link>"


def _one_joint(joint_type: str, extra: str = "") -> str:
    return (f"<robot name='x'>{_LINKS}<joint name='j' type='{joint_type}'><parent link='a'/><child link='b'/>"
            f"<axis xyz='0 0 1'/>{extra}</joint></robot>")


def _error(model: dict) -> CollocateError:
    with pytest.raises(CollocateError) as err:
        bind({"model": model, "horizon": {"T": 1.0}})
    return err.value


@pytest.mark.parametrize("text, words", [
    ("<robot name='x'><link name='a'></robot>", "malformed"),
    ("<robot name='x'>" + _LINKS + "<joint name='j' type='revolute'><parent link='a'/><child link='b'/></joint>"
     "</robot>", "does not specify limits"),
    ("<sdf version='1.6'/>", "root element is <sdf>"),
])
def test_a_malformed_urdf_names_the_field(text, words):
    err = _error({"urdf_text": text})
    assert err.field == "model.urdf_text" and words in err.reason


@pytest.mark.parametrize("joint_type", ["floating", "planar"])
def test_an_unsupported_joint_type_names_the_field_and_the_type(joint_type):
    err = _error({"urdf_text": _one_joint(joint_type)})
    assert err.field == "model.urdf_text" and f"of type {joint_type}" in err.reason


def test_an_unknown_robot_names_the_field_and_the_shipped_ones():
    err = _error({"robot": "pandaa"})
    assert isinstance(err, UnknownModelError) and err.field == "model.robot" and "panda" in err.reason


def test_a_urdf_over_the_size_limit_names_the_field():
    big = _one_joint("continuous") + " " * URDF_TEXT_LIMIT
    assert _error({"urdf_text": big}).field == "model.urdf_text"
    with pytest.raises(ModelError) as err:  # the bytes count too (the schema counts characters)
        load_robot("<!--" + "\u00e9" * (URDF_TEXT_LIMIT // 2 + 1) + "-->" + _one_joint("continuous"))
    assert err.value.field == "model.urdf_text" and "limit" in err.value.reason


def test_a_tree_without_a_tip_and_an_unknown_link_name_the_field():
    text = open(_urdf_path("panda")).read()
    assert _error({"urdf_text": text}).field == "model.tip"  # the fingers branch off the hand
    assert _error({"robot": "panda", "base": "nowhere"}).field == "model.base"
    assert _error({"robot": "panda", "base": "panda_link5", "tip": "panda_link3"}).field == "model.base"


def test_an_inline_continuous_joint_about_z_is_unlimited_and_feels_no_gravity():
    """One continuous joint about Z with gravity along -Z: no gravity torque, inertia izz + 0."""
    model, robot = robot_model(_one_joint("continuous"), "spinner")
    assert robot.continuous == (True,) and np.isinf(robot.q_min[0]) and np.isinf(robot.tau_max[0])
    assert _rel(model.inverse_dynamics([0.3], [1.0], [2.0]), [2.0]) < 1e-12


def test_models_catalog_lists_the_shipped_robots_with_their_joints():
    catalog = model_catalog()
    assert {"panda", "ur5", "kinova", "arm2"} <= set(catalog)
    assert catalog["panda"]["kind"] == "robot"
    assert catalog["panda"]["joint_names"] == [f"panda_joint{k}" for k in range(1, 8)]
    assert catalog["ur5"]["robot"]["tau_max"] == [150.0, 150.0, 150.0, 28.0, 28.0, 28.0]


# --- forward kinematics of named frames ----------------------------------------------------------

@pytest.mark.parametrize("name, frames", [("panda", ["panda_hand_tcp", "panda_link4", "panda_leftfinger"]),
                                          ("ur5", ["tool0", "upper_arm_link"]),
                                          ("kinova", ["j2s6s200_end_effector"])])
def test_frame_poses_equal_pin_forward_kinematics(name, frames):
    """Position and rotation of named links (fixed offsets, locked fingers) against pin's oMf."""
    _, robot = shipped_model(name)
    pm = _pin_chain(_urdf_path(name), robot.joint_names)
    data = pm.createData()
    poses = [frame_pose_function(robot, f) for f in frames]
    for _ in range(3):
        q = RNG.uniform(-2.5, 2.5, size=robot.n)
        pin.framesForwardKinematics(pm, data, _pin_q(pm, q))
        for frame, pose in zip(frames, poses):
            rot, pos = (np.array(v, dtype=float) for v in pose(q))
            placement = data.oMf[pm.getFrameId(frame)]
            assert _rel(pos.ravel(), placement.translation) < 1e-10
            assert _rel(rot, placement.rotation) < 1e-10


def test_frame_poses_of_a_sub_chain_are_in_its_base_frame():
    _, robot = shipped_model("panda", base="panda_link2", tip="panda_link5")
    full = pin.buildModelFromUrdf(_urdf_path("panda"))
    data = full.createData()
    pose = frame_pose_function(robot, "panda_link5")
    q_full = pin.neutral(full)
    q = RNG.uniform(-2, 2, size=3)
    q_full[2:5] = q
    pin.framesForwardKinematics(full, data, q_full)
    expected = data.oMf[full.getFrameId("panda_link2")].inverse() * data.oMf[full.getFrameId("panda_link5")]
    rot, pos = (np.array(v, dtype=float) for v in pose(q))
    assert _rel(pos.ravel(), expected.translation) < 1e-10 and _rel(rot, expected.rotation) < 1e-10
    assert _rel(np.array(frame_pose_function(robot, "panda_link2")(q)[0]), np.eye(3)) < 1e-12


def test_an_unknown_frame_names_the_field():
    _, robot = shipped_model("ur5")
    with pytest.raises(ModelError) as err:
        frame_pose_function(robot, "gripper", field="cost.frame")
    assert err.value.field == "cost.frame" and "tool0" in err.value.reason


# --- a URDF robot through collocation ------------------------------------------------------------

# The built-in pendulum (m = 1, l = 1, b = 0.1, about Z with gravity -Y) written as a URDF: a joint
# about -Y with gravity -Z, the point mass 1 m along the link's X axis, damping 0.1.
_PENDULUM_URDF = """<robot name='pendulum'>
<link name='base'/>
<link name='rod'><inertial><origin xyz='1 0 0'/><mass value='1'/>
 <inertia ixx='0' iyy='0' izz='0' ixy='0' ixz='0' iyz='0'/></inertial></link>
<joint name='swing' type='revolute'><parent link='base'/><child link='rod'/><axis xyz='0 -1 0'/>
 <limit effort='3' velocity='100' lower='-10' upper='10'/><dynamics damping='0.1'/></joint>
</robot>"""


def test_a_urdf_pendulum_solves_to_the_built_in_pendulums_optimum():
    """Same physics in another frame convention: the same optimal cost and final time, end to end."""
    base = load_problem(Path(__file__).resolve().parents[3] / "problems" / "pendulum_mintime.toml")
    base = with_overrides(base, {"transcription.N": 30})
    data = base.to_data()
    data["model"] = {"urdf_text": _PENDULUM_URDF, "name": "urdf_pendulum"}
    data["limits"]["tau_max"] = None  # from the URDF's effort
    builtin, urdf = solve(base), solve(parse_problem(data))
    assert builtin.status.value == urdf.status.value == "optimal"
    assert urdf.model == "urdf_pendulum"
    defects = urdf.verification.max_relative_defect, builtin.verification.max_relative_defect
    assert abs(defects[0] - defects[1]) < 1e-5 * defects[1]  # the same dynamics between the knots too
    assert abs(urdf.final_time - builtin.final_time) < 1e-6 * builtin.final_time
    assert abs(urdf.objective - builtin.objective) < 1e-6 * abs(builtin.objective)
    again = model_from_spec(urdf.spec["model"])  # a saved solution rebuilds its URDF model
    assert again.name == "urdf_pendulum" and again.joint_names == again.actuator_names == ("swing",)


def test_rotation_angle_is_one_minus_cos_of_pins_rotation_angle():
    for _ in range(5):
        a, b = (pin.exp3(RNG.normal(size=3)) for _ in range(2))
        angle = np.linalg.norm(pin.log3(b.T @ a))
        assert abs(float(rotation_angle(ca.DM(a), b)) - (1 - np.cos(angle))) < 1e-12
