"""Which capsules the obstacle block checks and how large they are (issue 30, the ``task_space``
mutation target's survivors): ``obstacles.links`` chooses the links, ``obstacles.link_radius``
replaces the radius of the capsules drawn along a link's length (not of those read from its
collision shapes), and a capsule on a link that never moves is checked against a box before any
solve.  Distances are checked against their definition (a radius subtracted, a point-box gap)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from planner.errors import CollocateError
from planner.problem import bind, load_problem
from planner.terms.task_space.obstacles import obstacle_clearance
from tests.planner.terms.test_task_space import UR5_PROBLEM
from tests.service.support import arm

RNG = np.random.default_rng(30)


@pytest.fixture(scope="module")
def ur5_data():
    return load_problem(UR5_PROBLEM).to_data()


def _bound(data, **obstacles):
    data = copy.deepcopy(data)
    data["obstacles"].update(obstacles)
    return bind(data)


def test_obstacles_links_chooses_the_links_checked(ur5_data):
    q = RNG.uniform(-2.0, 2.0, size=(5, 6))
    every, _, links = obstacle_clearance(_bound(ur5_data), q)
    assert links == ["shoulder_link", "upper_arm_link", "forearm_link", "wrist_1_link", "wrist_2_link",
                     "wrist_3_link", "ee_link"]
    some, _, chosen = obstacle_clearance(_bound(ur5_data, links=["wrist_1_link", "forearm_link"]), q)
    assert chosen == ["forearm_link", "wrist_1_link"] and some.shape == (5, 1, 2)  # in the robot's order
    assert np.array_equal(some, every[:, :, [2, 3]])


def test_link_radius_replaces_the_link_length_capsules_radius_only(ur5_data):
    """The UR5's six link-length capsules are 5 cm thick by default; ``ee_link``'s comes from its
    collision shape (7 mm) and keeps it."""
    q = RNG.uniform(-2.0, 2.0, size=(5, 6))
    thin, _, links = obstacle_clearance(_bound(ur5_data), q)
    thick, _, _ = obstacle_clearance(_bound(ur5_data, link_radius=0.08), q)
    assert thin - thick == pytest.approx(np.broadcast_to([0.03] * 6 + [0.0], thin.shape), abs=1e-12)


def _base_problem(center):
    """The two-link arm with a ball of 0.1 m as its base's collision shape (a capsule that never
    moves) and a box of side 0.1 m at ``center``."""
    text = arm().replace('<link name="base"/>', '<link name="base"><collision><geometry><sphere radius="0.1"/>'
                                                 '</geometry></collision></link>')
    return {"model": {"urdf_text": text}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
            "final": {"q": [0.1, 0.1], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0},
            "obstacles": {"margin": 0.02, "boxes": [{"name": "crate", "center": center, "size": [0.1, 0.1, 0.1]}]}}


def test_a_box_within_the_margin_of_a_link_that_never_moves_is_refused_before_a_solve():
    """The box's top face 0.11 m below the base's centre: 0.01 m from its 0.1 m ball, inside the
    0.02 m margin (and 0.06 m from the first link's capsule along x)."""
    with pytest.raises(CollocateError) as info:
        bind(_base_problem([0.0, 0.0, -0.16]))
    assert info.value.field == "obstacles.boxes[0]" and "does not move" in info.value.reason
    assert "0.01 m from link base" in info.value.reason
    bind(_base_problem([0.0, 0.0, -0.2]))  # 0.05 m clear: accepted
