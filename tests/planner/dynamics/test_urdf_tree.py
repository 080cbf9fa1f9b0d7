"""The URDF reader of the core install (planner.dynamics.urdf_tree, no robotics library) against
pin reading the same text: random trees with fixed, locked and unaligned joints, sub-chains,
default tips, limits and every link frame; and the malformed trees it must name."""

import numpy as np
import pinocchio as pin
import pytest

from planner.dynamics import robot_model
from planner.dynamics.kinematics import frame_pose_function
from planner.dynamics.urdf_tree import read_tree, rpy_matrix, serial_chain
from planner.errors import ModelError
from tests.planner.dynamics.test_urdf import _pin_q, _rel

RNG = np.random.default_rng(20261224)


def _inertia(rng) -> str:
    """A rigid body's inertia: principal moments from second moments of mass (so the triangle
    inequality holds), turned by a random rotation."""
    sx, sy, sz = rng.uniform(0.002, 0.05, 3)
    rotation = rpy_matrix(*rng.uniform(-np.pi, np.pi, 3))
    inertia = rotation @ np.diag([sy + sz, sx + sz, sx + sy]) @ rotation.T
    return (f"<inertia ixx='{inertia[0, 0]:.17g}' ixy='{inertia[0, 1]:.17g}' ixz='{inertia[0, 2]:.17g}' "
            f"iyy='{inertia[1, 1]:.17g}' iyz='{inertia[1, 2]:.17g}' izz='{inertia[2, 2]:.17g}'/>")


def _origin(rng) -> str:
    xyz, rpy = rng.uniform(-0.5, 0.5, 3), rng.uniform(-np.pi, np.pi, 3)
    return f"<origin xyz='{' '.join(f'{v:.17g}' for v in xyz)}' rpy='{' '.join(f'{v:.17g}' for v in rpy)}'/>"


def random_tree(rng, links: int = 9) -> tuple[str, list[str], dict[str, str]]:
    """A URDF tree (text, link names in document order, parent of each child link) whose joint
    names sort differently from the document order; a third of the joints are fixed, some axes
    are unaligned, negative or not unit length, some welded links have no inertial."""
    names = [f"L{k}" for k in range(links)]
    parents = {names[k]: names[int(rng.integers(0, k))] for k in range(1, links)}
    kinds = {child: str(rng.choice(["revolute", "continuous", "prismatic", "fixed", "fixed"])) for child in names[1:]}
    parts = ["<robot name='random'>"]
    for name in names:  # a massless link only where a fixed joint (or nothing) holds it: the URDF convention
        massless = kinds.get(name, "fixed") == "fixed" and rng.random() < 0.3
        inertial = "" if massless else (f"<inertial>{_origin(rng)}<mass value='{rng.uniform(0.2, 3):.17g}'/>"
                                        f"{_inertia(rng)}</inertial>")
        parts.append(f"<link name='{name}'>{inertial}</link>")
    for k, child in enumerate(names[1:]):
        kind = kinds[child]
        axis = rng.choice(["1 0 0", "0 1 0", "0 0 1", "0 0 -1", "0.3 -2 0.5"])
        limit = (f"<limit lower='-1.5' upper='{rng.uniform(0, 2):.6g}' effort='{rng.uniform(1, 50):.6g}' "
                 f"velocity='{rng.uniform(1, 5):.6g}'/>") if kind != "continuous" or rng.random() < 0.5 else ""
        damping = f"<dynamics damping='{rng.uniform(0, 1):.6g}'/>" if rng.random() < 0.5 else ""
        joint = f"j{(7 * k + 3) % 10}_{k}"  # names that do not sort in document order
        parts.append(f"<joint name='{joint}' type='{kind}'><parent link='{parents[child]}'/><child link='{child}'/>"
                     f"{_origin(rng)}<axis xyz='{axis}'/>{limit}{damping}</joint>")
    parts.append("</robot>")
    return "".join(parts), names, parents


def _pin_reduced(text: str, joint_names) -> pin.Model:
    full = pin.buildModelFromXML(text)
    locked = [j for j in range(1, full.njoints) if full.names[j] not in joint_names]
    pm = pin.buildReducedModel(full, locked, pin.neutral(full)) if locked else full
    pm.gravity.linear = np.array([0.0, 0.0, -9.81])
    return pm




def agrees_with_pin(text: str, name: str, rng, samples: int, span: float, damping: float = 0.0,
                    base: str | None = None, tip: str | None = None, mass: bool = False):
    """``robot_model(text)`` against pin reading the same text, at ``samples`` random states
    (q, qd, qdd uniform in [-span, span]): where pin's base is the root link (``base`` None), the
    inverse dynamics against pin's RNEA plus ``damping`` times pin's joint damping times qd (and,
    with ``mass``, the mass matrix against pin's CRBA); every frame's placement relative to the
    base against pin's frame placements.  Returns ``(model, robot, pin's reduced model)``."""
    model, robot = robot_model(text, name, {"damping_scale": damping}, base, tip)
    pm = _pin_reduced(text, robot.joint_names)
    assert tuple(pm.names[1:]) == robot.joint_names
    data = pm.createData()
    pin_damping = np.array([pm.damping[jm.idx_v] for jm in pm.joints[1:]])
    for _ in range(samples):
        q, qd, qdd = rng.uniform(-span, span, size=(3, robot.n))
        qp = _pin_q(pm, q)
        if base is None:  # pin's base is the root link: the same gravity frame
            tau = pin.rnea(pm, data, qp, qd, qdd) + damping * pin_damping * qd
            assert _rel(model.inverse_dynamics(q, qd, qdd), tau) < 1e-10
            if mass:
                M = pin.crba(pm, data, qp)
                assert _rel(model.mass_matrix(q), np.triu(M) + np.triu(M, 1).T) < 1e-10
        pin.framesForwardKinematics(pm, data, qp)
        root = data.oMf[pm.getFrameId(robot.base)]
        for frame in robot.frames:
            rot, pos = (np.array(v, dtype=float) for v in frame_pose_function(robot, frame)(q))
            expected = root.inverse() * data.oMf[pm.getFrameId(frame)]
            assert _rel(pos.ravel(), expected.translation) < 1e-10, frame
            assert _rel(rot, expected.rotation) < 1e-10, frame
    return model, robot, pm


def _cases(count: int):
    rng = np.random.default_rng(7)
    out = []
    while len(out) < count:
        text, names, parents = random_tree(rng)
        tree = read_tree(text)
        leaves = [n for n in names if n not in parents.values()]
        tip = leaves[int(rng.integers(0, len(leaves)))]
        above = []
        link = tip
        while link in parents:
            link = parents[link]
            above.append(link)
        base = above[int(rng.integers(0, len(above)))] if rng.random() < 0.5 else None
        moving = [j for j in tree.moving_path(tip)]
        start = tree.moving_joint_of(base) if base else None
        if not [j for j in moving[(moving.index(start) + 1) if start in moving else 0:]] or \
                (start is not None and start not in moving):
            continue
        out.append((text, base, tip))
    return out


@pytest.mark.parametrize("text, base, tip", _cases(12))
def test_a_random_tree_gives_pins_dynamics_limits_and_frames(text, base, tip):
    """Rules out a wrong composition of fixed or locked placements, a wrong inertia sum (parallel
    axes), an axis not normalized, a limit read from the wrong attribute and a frame carried by
    the wrong link."""
    model, robot, pm = agrees_with_pin(text, "random", RNG, samples=3, span=2.0, damping=1.0, base=base, tip=tip)
    full = pin.buildModelFromXML(text)
    for k, jm in enumerate(pm.joints[1:]):
        effort, velocity = pm.effortLimit[jm.idx_v], pm.velocityLimit[jm.idx_v]
        assert robot.tau_max[k] == (effort if np.isfinite(effort) and effort > 0 else np.inf)
        assert robot.qd_max[k] == (velocity if np.isfinite(velocity) and velocity > 0 else np.inf)
        lo, hi = pm.lowerPositionLimit[jm.idx_q], pm.upperPositionLimit[jm.idx_q]
        assert robot.continuous[k] == (jm.nq == 2)
        if jm.nq == 1 and lo < hi:
            assert (robot.q_min[k], robot.q_max[k]) == (lo, hi)
        else:
            assert np.isinf(robot.q_min[k]) and np.isinf(robot.q_max[k])
    assert set(robot.frames) == {f.name for f in full.frames if f.type == pin.FrameType.BODY}


def _pin_default_tip(text: str) -> str:
    """The last body (in pin's frame order) that the last joint of a serial URDF carries."""
    full = pin.buildModelFromXML(text)
    last = full.njoints - 1
    return [f.name for f in full.frames if f.type == pin.FrameType.BODY and f.parentJoint == last][-1]


def test_the_default_tip_is_pins_among_several_welded_children():
    """A serial arm whose last moving link carries three welded frames, joints named against the
    document order: the default tip is the one pin would pick (joint-name order, depth first)."""
    body = "<inertial><mass value='1'/><inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial>"
    links = "".join(f"<link name='{n}'>{body}</link>" for n in ("base", "l1", "l2", "tool", "cam", "flange", "tcp"))
    joints = ("<joint name='a1' type='revolute'><parent link='base'/><child link='l1'/><limit effort='1' velocity='1'/>"
              "</joint><joint name='a2' type='revolute'><parent link='l1'/><child link='l2'/><limit effort='1' "
              "velocity='1'/></joint>"
              "<joint name='z_tool' type='fixed'><parent link='l2'/><child link='tool'/></joint>"
              "<joint name='b_cam' type='fixed'><parent link='l2'/><child link='cam'/></joint>"
              "<joint name='m_flange' type='fixed'><parent link='l2'/><child link='flange'/></joint>"
              "<joint name='c_tcp' type='fixed'><parent link='flange'/><child link='tcp'/></joint>")
    text = f"<robot name='arm'>{links}{joints}</robot>"
    tree = read_tree(text)
    assert serial_chain(tree, None, None, "model.urdf_text").tip == _pin_default_tip(text) == "tool"


def test_rpy_is_fixed_axis_roll_pitch_yaw():
    for _ in range(5):
        r, p, y = RNG.uniform(-3, 3, 3)
        expected = pin.rpy.rpyToMatrix(r, p, y)
        assert np.max(np.abs(rpy_matrix(r, p, y) - expected)) < 1e-14


_BODY = "<inertial><mass value='1'/><inertia ixx='1' iyy='1' izz='1' ixy='0' ixz='0' iyz='0'/></inertial>"


@pytest.mark.parametrize("text, words", [
    ("<robot name='x'/>", "no <link>"),
    ("<robot name='x'><link name='a'/><link name='a'/></robot>", "two links are named 'a'"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link></robot>", "2 root links"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link><joint name='j' type='fixed'><parent link='a'/>"
     "<child link='c'/></joint></robot>", "child link 'c'"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link><joint name='j' type='hinge'><parent link='a'/>"
     "<child link='b'/></joint></robot>", "type 'hinge'"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link><joint name='j' type='continuous'><parent "
     "link='a'/><child link='b'/><axis xyz='0 0 0'/></joint></robot>", "no direction"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link><joint name='j' type='continuous'><parent "
     "link='a'/><child link='b'/><origin xyz='1 2'/></joint></robot>", "not 3 finite numbers"),
    (f"<robot name='x'><link name='a'/><link name='b'>{_BODY}</link><joint name='j' type='continuous'><parent "
     "link='a'/><child link='b'/><limit effort='1'/></joint></robot>", "has no velocity"),
    ("<robot name='x'><link name='a'/><link name='b'><inertial><mass value='x'/></inertial></link><joint name='j' "
     "type='continuous'><parent link='a'/><child link='b'/></joint></robot>", "value='x'"),
])
def test_a_malformed_tree_is_named(text, words):
    with pytest.raises(ModelError) as err:
        serial_chain(read_tree(text, "model.urdf"), None, None, "model.urdf")
    assert err.value.field == "model.urdf" and words in err.value.reason


# --- the core install ------------------------------------------------------------------------------

def test_a_urdf_of_ones_own_needs_neither_pin_nor_the_robots_extra(tmp_path):
    """The core install (``make demo``) reads and solves a URDF file: a subprocess in which pin,
    its libraries and example-robot-data cannot be imported binds a 3-link URDF with a prismatic
    joint and imports none of them."""
    import subprocess
    import sys

    from tests.support import REPO

    blocked = tmp_path / "blocked"
    for name in ("pinocchio", "eigenpy", "coal", "hppfcl", "example_robot_data"):
        (blocked / name).mkdir(parents=True)
        (blocked / name / "__init__.py").write_text(f"raise ImportError('{name} is not in the core install')\n")
    (tmp_path / "arm.urdf").write_text(THREE_LINKS)
    script = ("import sys\nfrom planner.problem import bind, load_problem\n"
              f"b = bind(load_problem({str(tmp_path / 'p.toml')!r}))\n"
              "print(b.model.joint_names)\n"
              "assert not {'pinocchio', 'eigenpy', 'coal', 'example_robot_data'} & set(sys.modules)\n")
    (tmp_path / "p.toml").write_text('[model]\nurdf = "arm.urdf"\n[horizon]\nT = 1.0\n')
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120,
                          env={"PYTHONPATH": f"{blocked}:{REPO}", "PATH": "/usr/bin:/bin"})
    assert proc.returncode == 0, proc.stderr
    assert "('shoulder', 'elbow', 'slide')" in proc.stdout


def test_without_the_robots_extra_a_shipped_robot_names_the_command_that_adds_it(monkeypatch):
    from planner.dynamics import urdf

    monkeypatch.setattr(urdf, "ROBOTS_PACKAGE", "example-robot-data-not-installed")
    with pytest.raises(ModelError) as err:
        urdf.shipped_model("panda")
    assert err.value.field == "model.robot"
    assert "'make robots'" in err.value.reason and "pip install example-robot-data-not-installed" in err.value.reason
    assert "collocate[" not in err.value.reason  # no package-index name that does not exist


THREE_LINKS = """<robot name="arm">
  <link name="base"/>
  <link name="upper"><inertial><origin xyz="0.25 0 0"/><mass value="2"/>
    <inertia ixx="0.001" iyy="0.04" izz="0.04" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><inertial><origin xyz="0.2 0 0"/><mass value="1"/>
    <inertia ixx="0.001" iyy="0.015" izz="0.015" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="rod"><inertial><mass value="0.5"/>
    <inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="40" velocity="6"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0.5 0 0"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="20" velocity="6"/></joint>
  <joint name="slide" type="prismatic"><parent link="fore"/><child link="rod"/><origin xyz="0.4 0 0"/>
    <axis xyz="1 0 0"/><limit lower="0" upper="0.2" effort="30" velocity="1"/></joint>
</robot>
"""
