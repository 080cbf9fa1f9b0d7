"""The ROS 2 types against the official implementations (``make interop``): every type hash against
rosidl_generator_type_description (run on the shipped package, and the type descriptions the
wheels ship), and the CDR of every message against rclpy's ``serialize_message`` and
``deserialize_message`` (Kilted wheels, Fast DDS type support), in both directions.

rclpy cannot load ``collocate_interfaces`` without a colcon build, so the service's own request
and response are checked by the oxidros-zenoh peer instead (test_oxidros.py); their parts here
(``JointState``, ``JointTrajectory`` and everything inside) are rclpy's."""

from __future__ import annotations

import json
import subprocess

import numpy as np
import pytest

import planner
from planner.results.output import to_ros
from service.ros2.typesupport import JOINT_STATE_TYPE, TRAJECTORY_TYPE, TypeSupport, trajectory_dict
from tests.service.ros2.interop import ros_python
from tests.service.support import POINT_MASS
from tests.support import REPO

HERE = REPO / "tests" / "service" / "ros2" / "rclpy_side.py"


def official(*args: str, stdin: bytes = b"") -> bytes:
    done = subprocess.run([str(ros_python()), str(HERE), *args], input=stdin, capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr.decode()
    return done.stdout


@pytest.fixture(scope="module")
def official_hashes() -> dict:
    return json.loads(official("hashes", str(REPO / "ros2" / "collocate_interfaces")))


@pytest.mark.parametrize("distro", ["jazzy", "kilted"])
def test_every_type_hash_is_the_official_generators(official_hashes, distro):
    types = TypeSupport(distro)
    assert len(official_hashes) >= 11  # the messages and the service's four types
    assert {name: types.type_hash(name) for name in official_hashes} == official_hashes


@pytest.fixture(scope="module")
def answer():
    return planner.solve(planner.parse_problem(POINT_MASS))


def test_rclpy_decodes_the_trajectory_collocate_publishes(answer):
    types = TypeSupport()
    ros = to_ros(answer)
    data = types.encode(types.trajectory(ros), TRAJECTORY_TYPE)
    decoded = json.loads(official("decode", TRAJECTORY_TYPE, stdin=data))
    assert decoded["joint_names"] == ros["joint_names"] and len(decoded["points"]) == len(ros["points"]) > 10
    for got, sent in zip(decoded["points"], ros["points"]):
        for key in ("positions", "velocities", "accelerations", "effort", "time_from_start"):
            assert got[key] == sent[key], key


def test_rclpy_decodes_a_start_state():
    types = TypeSupport()
    state = types.new(JOINT_STATE_TYPE, name=["shoulder", "elbow"], position=np.array([0.5, -1.25]),
                      velocity=np.array([0.0, 2.0]))
    decoded = json.loads(official("decode", JOINT_STATE_TYPE, stdin=types.encode(state, JOINT_STATE_TYPE)))
    assert decoded["name"] == ["shoulder", "elbow"] and decoded["position"] == [0.5, -1.25]
    assert decoded["velocity"] == [0.0, 2.0] and decoded["effort"] == []


def test_collocate_decodes_rclpys_bytes(answer):
    types = TypeSupport()
    ros = to_ros(answer)
    ros["header"]["frame_id"] = "base_link"
    data = bytes.fromhex(official("encode", TRAJECTORY_TYPE, stdin=json.dumps(ros).encode()).decode().strip())
    back = trajectory_dict(types.decode(data, TRAJECTORY_TYPE))
    assert back["frame_id"] == "base_link" and back["joint_names"] == ros["joint_names"]
    for got, sent in zip(back["points"], ros["points"], strict=True):
        for key in ("positions", "velocities", "accelerations", "effort"):
            assert got[key] == sent[key], key
        assert got["time_from_start"] == (sent["time_from_start"]["sec"], sent["time_from_start"]["nanosec"])
    state = {"header": {"stamp": {"sec": 3, "nanosec": 4}, "frame_id": ""}, "name": ["a"], "position": [1.5],
             "velocity": [], "effort": [0.25]}
    data = bytes.fromhex(official("encode", JOINT_STATE_TYPE, stdin=json.dumps(state).encode()).decode().strip())
    back = types.decode(data, JOINT_STATE_TYPE)
    assert (list(back.name), back.position.tolist(), back.effort.tolist(), back.header.stamp.sec) == (["a"], [1.5], [0.25], 3)
