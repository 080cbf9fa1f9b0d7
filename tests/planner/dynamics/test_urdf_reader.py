"""The URDF reader's contract beyond the dynamics (issue 30, the ``urdf`` mutation target's survivors):
the catalog of shipped robots against the URDF files read with ElementTree, the errors of the tree
reader naming the field and the element at fault, exact zeros in the placements where the true
rotation has them, and one compiled structure per robot (text, base and tip)."""

from __future__ import annotations

import importlib.metadata
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from planner.dynamics.urdf import SHIPPED, load_robot, outline_urdf, robot_catalog, robot_model, robots_dir
from planner.dynamics.urdf_tree import read_tree
from planner.errors import CollocateError, ModelError
from planner.problem import bind
from tests.service.support import arm, joint, link


def _chain_from_xml(path, tip: str) -> list[ET.Element]:
    """The moving joints from the root to ``tip``, walked up the file's parent links."""
    by_child = {j.find("child").get("link"): j for j in ET.parse(path).getroot().findall("joint")}
    out, at = [], tip
    while at in by_child:
        j = by_child[at]
        if j.get("type") != "fixed":
            out.append(j)
        at = j.find("parent").get("link")
    return out[::-1]


def _limits_from_xml(j: ET.Element) -> tuple:
    """(tau_max, qd_max, q_min, q_max) as the catalog writes them: None where the URDF gives none."""
    lim = j.find("limit")
    if lim is None:
        return None, None, None, None
    effort, velocity = float(lim.get("effort")), float(lim.get("velocity"))
    lo, hi = float(lim.get("lower", "0")), float(lim.get("upper", "0"))
    bounded = j.get("type") != "continuous" and lo < hi
    return (effort if effort > 0 else None, velocity if velocity > 0 else None,
            lo if bounded else None, hi if bounded else None)


def test_the_robot_catalog_lists_every_shipped_robot_with_its_urdf_chain_and_limits():
    root = robots_dir()
    catalog = robot_catalog()
    assert sorted(catalog) == sorted(SHIPPED)
    for name, entry in catalog.items():
        chain = _chain_from_xml(root / SHIPPED[name].path, SHIPPED[name].tip)
        assert entry["kind"] == "robot" and entry["joint_names"] == [j.get("name") for j in chain], name
        assert [p["name"] for p in entry["params"]] == ["g", "damping_scale"]
        robot = entry["robot"]
        assert robot["installed"] is True and robot["tip"] == SHIPPED[name].tip and robot["urdf"] == SHIPPED[name].path
        got = list(zip(robot["tau_max"], robot["qd_max"], robot["q_min"], robot["q_max"]))
        assert got == [_limits_from_xml(j) for j in chain], name


@pytest.mark.parametrize("kind", ["revolute", "continuous", "prismatic"])
def test_the_tree_reader_refuses_a_zero_axis_on_every_moving_joint_type(kind):
    text = arm(j1=joint("j1", "base", "l1", axis="0 0 0", kind=kind, xyz="0 0 0"))
    with pytest.raises(ModelError) as info:
        read_tree(text, "model.robot")
    assert info.value.field == "model.robot" and "joint 'j1'" in str(info.value) and "no direction" in str(info.value)
    read_tree(arm(j1=joint("j1", "base", "l1", axis="0 0 0", kind="fixed", xyz="0 0 0")))  # a fixed joint has none


@pytest.mark.parametrize("j1, where, words", [
    (joint("j1", "base", "l1").replace("</joint>", '<dynamics damping="0.1 0.2"/></joint>'),
     "joint 'j1' <dynamics>", "is not 1 finite number"),
    (joint("j1", "base", "l1", xyz="0.5 0"), "joint 'j1'", "is not 3 finite numbers"),
])
def test_the_tree_reader_names_the_element_and_the_count_of_a_bad_number(j1, where, words):
    with pytest.raises(ModelError) as info:
        read_tree(arm(j1=j1), "model.robot")
    msg = str(info.value)
    assert info.value.field == "model.robot" and f"{where}:" in msg and msg.endswith(words), msg


def test_a_link_that_is_the_child_of_two_joints_is_refused_naming_the_field():
    text = arm().replace("</robot>", joint("j3", "base", "l2") + "</robot>")
    for field in ("model.urdf_text", "model.robot"):
        with pytest.raises(ModelError) as info:
            load_robot(text, field=field)
        assert info.value.field == field and "child of two joints" in str(info.value)


def test_an_unknown_tip_or_base_lists_the_links():
    for key, kwargs in (("model.tip", {"tip": "l9"}), ("model.base", {"base": "l9"})):
        with pytest.raises(ModelError) as info:
            load_robot(arm(), **kwargs)
        assert info.value.field == key and str(info.value).endswith("(links: base, l1, l2)")


def test_a_placements_entries_are_exact_zeros_where_the_true_rotation_has_them():
    """rpy = (pi/2, 0, pi/2) leaves 1e-16 entries in a computed matrix (scipy's too); the reader makes them exact
    zeros (a smaller symbolic graph) and keeps every other entry to the last bits of scipy's."""
    rpy = (math.pi / 2, 0.0, math.pi / 2)
    text = (f'<robot name="r"><link name="base"/>{link("l1")}<joint name="j1" type="continuous">'
            f'<parent link="base"/><child link="l1"/><origin xyz="0 1e-13 0.3" rpy="{" ".join(map(repr, rpy))}"/>'
            f'<axis xyz="0 0 1"/></joint></robot>')
    robot = load_robot(text)
    rot = np.array(robot.chain.joints[0].rotation)
    truth = Rotation.from_euler("xyz", rpy).as_matrix()
    zero = np.abs(truth) < 1e-12
    assert zero.sum() == 6 and np.any(truth[zero] != 0.0)  # a permutation; scipy's own leaves 2e-16 in it
    assert np.all(rot[zero] == 0.0)
    assert rot[~zero] == pytest.approx(truth[~zero], abs=1e-15)
    assert robot.chain.joints[0].origin == (0.0, 0.0, 0.3)  # 1e-13 m is below the snap


def test_each_robot_text_base_and_tip_is_its_own_compiled_structure():
    """The NLP cache keys a model by ``model.structure``: two robots that share it would share one
    compiled NLP, so any difference in the text, the base or the tip must change it."""
    heavier = arm(l1=link("l1", mass="2"))
    three = arm().replace("</robot>", link("l3") + joint("j3", "l2", "l3") + "</robot>")
    structures = [robot_model(text, "r", base=base, tip=tip)[0].structure
                  for text, base, tip in ((arm(), None, None), (heavier, None, None), (three, None, "l2"),
                                          (three, None, None), (three, "l1", None))]
    assert len(set(structures)) == len(structures)
    assert robot_model(arm(), "other")[0].structure == structures[0]  # the name is not the structure


def _refused(text: str, field: str = "model.robot") -> str:
    with pytest.raises(CollocateError) as info:
        outline_urdf(text, field)
    assert info.value.code == "BAD_REQUEST" and info.value.field == field
    return info.value.reason


def _visual(origin: str = "0 0 0", size: str = "0.1 0.1 0.1", part: str = "visual") -> str:
    return (link("l1").replace("</link>", f'<{part}><origin xyz="{origin}"/><geometry><box size="{size}"/>'
                                         f'</geometry></{part}></link>'))


@pytest.mark.parametrize("part", ["visual", "collision"])
def test_the_checks_before_a_build_read_visual_and_collision_geometry(part):
    """A shape's numbers are checked like the inertial ones (the capsules of obstacle avoidance
    are read from them), in either element."""
    outline_urdf(arm(l1=_visual(part=part)))
    reason = _refused(arm(l1=_visual("nan 0 0", part=part)))
    assert "link 'l1'" in reason and "not finite" in reason
    assert "must not be negative" in _refused(arm(l1=_visual(size="0.1 -0.1 0.1", part=part)))


@pytest.mark.parametrize("j1, words", [
    (joint("j1", "base", "l1").replace('effort="10"', 'effort="nan"'), "effort='nan' is not finite"),
    (joint("j1", "base", "l1").replace("</joint>", '<dynamics damping="-0.5"/></joint>'), "damping -0.5 is negative"),
    (joint("j1", "base", "l1").replace("</joint>", '<dynamics friction="-1"/></joint>'), "friction -1 is negative"),
    (joint("j1", "base", "l1", xyz="0.5 0"), "origin xyz has 2 numbers, expected 3"),
])
def test_the_checks_before_a_build_read_a_joints_limits_dynamics_and_origin(j1, words):
    reason = _refused(arm(j1=j1))
    assert reason.startswith("joint 'j1'") and words in reason, reason


def test_an_unreadable_urdf_file_is_an_error_of_model_urdf(tmp_path):
    """The problem field a file path comes from (the binder reads it without naming a field)."""
    data = {"model": {"urdf": str(tmp_path / "missing.urdf")}, "initial": {"q": [0, 0], "qd": [0, 0]},
            "final": {"q": [0.1, 0.1], "qd": [0, 0]}, "horizon": {"T": 1.0}}
    with pytest.raises(CollocateError) as info:
        bind(data)
    assert info.value.field == "model.urdf" and "cannot read" in info.value.reason


def test_without_example_robot_data_a_shipped_robot_says_how_to_add_it_and_that_a_file_needs_neither(monkeypatch):
    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    with pytest.raises(ModelError) as info:
        robots_dir()
    reason = info.value.reason
    assert info.value.field == "model.robot" and "example-robot-data" in reason and "make robots" in reason
    assert "pip install example-robot-data" in reason and "model.urdf" in reason  # the way that needs no package
    assert all(not entry["robot"]["installed"] and "joint_names" not in entry for entry in robot_catalog().values())
