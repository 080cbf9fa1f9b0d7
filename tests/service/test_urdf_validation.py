"""One URDF reader, checked as physics (issue 27, item 5): what a URDF text must be before a model is built.

Every test names the defect the hardening round found and the answer it must now get: a
``BAD_REQUEST``-coded error naming the field the text came from (``model.urdf_text``, or
``model.urdf`` for a CLI file) and the link or joint at fault.  The same reader serves the CLI's
files and the service's inline texts, so both are exercised.
"""

from __future__ import annotations

import pytest

import planner
from planner.dynamics.urdf import SHIPPED, outline_urdf, read_urdf_file, robots_dir
from planner.errors import CollocateError, listing
from tests.service.support import arm, joint, link


def problem(text: str) -> dict:
    return {"model": {"urdf_text": text}, "initial": {"q": [0, 0], "qd": [0, 0]}, "final": {"q": [0.1, 0.1], "qd": [0, 0]},
            "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "transcription": {"method": "trapezoidal", "N": 10}}


def refusal(text: str, field: str = "model.urdf_text") -> CollocateError:
    with pytest.raises(CollocateError) as info:
        outline_urdf(text, field)
    err = info.value
    assert err.code == "BAD_REQUEST" and err.field == field
    return err


def test_the_reference_arm_passes_and_is_outlined():
    outline = outline_urdf(arm())
    assert outline.links == ("base", "l1", "l2") and outline.moving_joints() == 2
    assert outline.moving_joints(tip="l1") == 1 and outline.moving_joints(base="l1", tip="l2") == 1


def test_every_shipped_robot_passes_the_checks():
    """The URDF convention of massless frames (mass 0, inertia 0, fixed to the parent), a thin rod's
    zero moment about its axis (finger_edu) and 1e-9 kg frames (so101) are all accepted."""
    try:
        root = robots_dir()
    except CollocateError:
        pytest.skip("example-robot-data is not installed")
    for name, ship in SHIPPED.items():
        outline_urdf(read_urdf_file(root / ship.path, "model.robot"), "model.robot")


def test_a_doctype_with_an_entity_is_refused_before_it_is_expanded():
    """Finding: ``<mass value='&m;'/>`` was expanded by the ElementTree check (5 kg) but not by the
    model builder (0): two parsers read two robots."""
    text = arm(l1=link("l1", mass="&m;"), prolog='<?xml version="1.0"?><!DOCTYPE robot [<!ENTITY m "5">]>')
    assert "DOCTYPE or entities" in refusal(text).reason
    assert "DOCTYPE" in refusal(arm(prolog="<!DOCTYPE robot>")).reason


@pytest.mark.parametrize("where, text", [
    ("mass", arm(l1=link("l1", mass="nan"))),
    ("mass", arm(l1=link("l1", mass="inf"))),
    ("ixx", arm(l1=link("l1", inertia=("inf", "0", "0", "0.01", "0", "0.01")))),
    ("xyz", arm(l1=link("l1", com="nan 0 0"))),
    ("xyz", arm(j1=joint("j1", "base", "l1", axis="0 nan 1"))),
])
def test_a_non_finite_number_names_the_link_or_joint(where, text):
    """Finding: NaN or inf in a mass, an inertia entry or the inertial origin became a massless
    link, solved "optimal" with objective 0."""
    err = refusal(text)
    assert "not finite" in err.reason and where in err.reason
    assert ("link 'l1'" in err.reason) or ("joint 'j1'" in err.reason)


@pytest.mark.parametrize("text, words", [
    (arm(l1=link("l1", mass="-1")), "negative"),
    (arm(l1=link("l1", mass="0", inertia=("0",) * 6)), "mass is 0"),
    (arm(l1='<link name="l1"/>'), "no <inertial>"),
    (arm(l1=link("l1", inertia=("-0.01", "0", "0", "0.01", "0", "0.01"))), "not positive semi-definite"),
    (arm(l1=link("l1", inertia=("0.01", "0.05", "0", "0.01", "0", "0.01"))), "not positive semi-definite"),
    (arm(l1=link("l1", inertia=("0.01", "0", "0", "0.01", "0", "0.05"))), "triangle inequality"),
])
def test_a_body_no_rigid_body_can_be_is_refused_naming_its_link(text, words):
    """Finding: negative mass, an indefinite or triangle-breaking inertia and zero mass with zero
    inertia on a moving link were all solved."""
    err = refusal(text)
    assert words in err.reason and "link 'l1'" in err.reason


def test_a_massless_frame_on_a_fixed_joint_is_the_urdf_convention_and_passes():
    tool = (link("tool", mass="0", inertia=("0",) * 6)
            + joint("to_tool", "l2", "tool", kind="fixed", axis="0 0 1"))
    outline = outline_urdf(arm().replace("</robot>", tool + "</robot>"))
    assert outline.moving_joints() == 2


def test_a_zero_axis_is_refused_and_a_longer_one_is_normalized():
    """Finding: a zero joint axis was solved.  pin normalizes a non-unit axis, and so does the
    chain built from it: the arm about ``0 0 2`` has the dynamics of the arm about ``0 0 1``."""
    err = refusal(arm(j1=joint("j1", "base", "l1", axis="0 0 0")))
    assert "no direction" in err.reason and "joint 'j1'" in err.reason
    pytest.importorskip("pinocchio")
    unit = planner.solve(problem(arm()))
    longer = planner.solve(problem(arm(j1=joint("j1", "base", "l1", axis="0 0 2", xyz="0 0 0"))))
    assert unit.ok and longer.ok
    assert longer.objective == pytest.approx(unit.objective, rel=1e-9)


def test_the_cli_reads_a_file_through_the_same_checks_naming_model_urdf(tmp_path):
    pytest.importorskip("pinocchio")
    path = tmp_path / "bad.urdf"
    path.write_text(arm(l1=link("l1", mass="nan")))
    data = problem("")
    data["model"] = {"urdf": str(path)}
    with pytest.raises(CollocateError) as info:
        planner.solve(data)
    assert info.value.field == "model.urdf" and "link 'l1'" in info.value.reason


def test_a_tip_error_on_a_huge_urdf_lists_the_first_links_and_a_count():
    """Finding: a ``model.tip`` error listed every link (151,747 characters)."""
    pytest.importorskip("pinocchio")
    links = "".join(link(f"l{k}") + joint(f"j{k}", "base" if k == 0 else f"l{k - 1}", f"l{k}", kind="fixed")
                    for k in range(2000))
    data = problem(f'<robot name="many"><link name="base"/>{links}</robot>')
    data["model"]["tip"] = "nowhere"
    with pytest.raises(CollocateError) as info:
        planner.solve(data)
    assert info.value.field == "model.tip" and len(str(info.value)) < 400
    assert "and 1991 more (2001 in all)" in str(info.value)


def test_listing_counts_what_it_leaves_out():
    assert listing(["b", "a"]) == "a, b"
    assert listing(range(12), first=2) == "0, 1, ... and 10 more (12 in all)"
