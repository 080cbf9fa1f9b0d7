"""The ROS 2 types (service.ros2.typesupport): the shipped interface package, hashes, CDR."""

import math

import numpy as np
import pytest

from service.ros2.typesupport import (EVENT_TYPE, REQUEST_TYPE, RESPONSE_TYPE, SERVICE_TYPE, SRV_DEFINITION,
                                      TRAJECTORY_TYPE, CdrError, TypeSupport, check_distro, trajectory_dict)
from tests.support import REPO

PACKAGE = REPO / "ros2" / "collocate_interfaces"

# published: rmw_zenoh's design document and REP 2011's examples
PUBLISHED = {"trajectory_msgs/msg/JointTrajectory": "RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e",
             "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"}
# rosidl_generator_type_description 4.9.5 on ros2/collocate_interfaces (test_official.py recomputes them)
OFFICIAL = {SERVICE_TYPE: "RIHS01_c470b3bc25f8a02493e9a65c49c1fdbfcb6b806b030852882cabd268b3e676d5",
            REQUEST_TYPE: "RIHS01_ebaa3c3f153aee4b1d27a815c2a86ed0c595ce2675fee92c16f68a41b6488d22",
            RESPONSE_TYPE: "RIHS01_83f0baccd04a8a1b35c2d438db0eaf9b80f5355b30ae81ddc65ec31543b51a76",
            EVENT_TYPE: "RIHS01_ccb5c5aa408143cb4eda7007153a25c56c6333f1698c1e56606af43ef742acae"}


@pytest.fixture(scope="module", params=["jazzy", "kilted"])
def types(request):
    return TypeSupport(request.param)


def test_the_embedded_definition_is_the_shipped_srv():
    assert (PACKAGE / "srv" / "PlanJointTrajectory.srv").read_text(encoding="utf-8") == SRV_DEFINITION
    assert "<name>collocate_interfaces</name>" in (PACKAGE / "package.xml").read_text(encoding="utf-8")
    cmake = (PACKAGE / "CMakeLists.txt").read_text(encoding="utf-8")
    assert '"srv/PlanJointTrajectory.srv"' in cmake and "DEPENDENCIES sensor_msgs trajectory_msgs" in cmake


def test_hashes_are_the_published_and_the_official_ones(types):
    for name, value in {**PUBLISHED, **OFFICIAL}.items():
        assert types.type_hash(name) == value, name


def test_humble_is_refused_with_the_reason():
    with pytest.raises(ValueError, match="TypeHashNotSupported"):
        check_distro("humble")
    with pytest.raises(ValueError, match="jazzy, kilted"):
        check_distro("iron")
    assert check_distro(" Kilted ") == "kilted"


def test_cdr_round_trips(types):
    request = types.request("name = 'x'", fmt="toml", names=["a", "b"], positions=[1.0, 2.0], velocities=[0.5, 0.0],
                            deadline=3.5)
    data = types.encode(request, REQUEST_TYPE)
    assert data[:4] == b"\x00\x01\x00\x00"
    back = types.decode(data, REQUEST_TYPE)
    assert back.problem == "name = 'x'" and back.format == "toml" and back.deadline == 3.5
    assert list(back.start_state.name) == ["a", "b"] and back.start_state.position.tolist() == [1.0, 2.0]
    ros = {"joint_names": ["j1", "j2"], "points": [
        {"positions": [0.1, 0.2], "velocities": [1, 2], "accelerations": [3, 4], "effort": [5, 6],
         "time_from_start": {"sec": 1, "nanosec": 500}}]}
    response = types.response(status="optimal", success=True, message="ok", trajectory=types.trajectory(ros),
                              verified=True, max_relative_defect=1e-4, final_time=1.0, request_id="r1")
    decoded = types.decode(types.encode(response, RESPONSE_TYPE), RESPONSE_TYPE)
    assert decoded.status == "optimal" and decoded.success and decoded.request_id == "r1"
    assert math.isnan(decoded.objective) and decoded.max_relative_defect == 1e-4
    assert trajectory_dict(decoded.trajectory)["points"][0] == {
        "positions": [0.1, 0.2], "velocities": [1.0, 2.0], "accelerations": [3.0, 4.0], "effort": [5.0, 6.0],
        "time_from_start": (1, 500)}
    empty = types.decode(types.encode(types.new(TRAJECTORY_TYPE), TRAJECTORY_TYPE), TRAJECTORY_TYPE)
    assert list(empty.points) == [] and isinstance(empty.header.stamp.sec, int)


@pytest.mark.parametrize("data", [b"", b"\x00\x01", b"\x00\x01\x00\x00\xff\xff\xff\x7f", b"\x02\x01\x00\x00" + bytes(64)])
def test_bytes_that_are_not_a_request_are_refused(types, data):
    with pytest.raises(CdrError, match="PlanJointTrajectory_Request"):
        types.decode(data, REQUEST_TYPE)


def test_bytes_after_the_message_are_ignored_as_cdr_readers_do(types):
    data = types.encode(types.request("x"), REQUEST_TYPE)
    assert types.decode(data + bytes(11), REQUEST_TYPE).problem == "x"  # rclpy sends its size estimate


def test_a_trajectory_keeps_every_sample_exactly(types):
    rng = np.random.default_rng(0)
    q = rng.normal(size=(50, 3))
    ros = {"joint_names": ["a", "b", "c"], "points": [
        {"positions": q[k].tolist(), "velocities": (2 * q[k]).tolist(), "accelerations": (3 * q[k]).tolist(),
         "effort": (4 * q[k]).tolist(), "time_from_start": {"sec": k // 10, "nanosec": (k % 10) * 100_000_000}}
        for k in range(50)]}
    back = trajectory_dict(types.decode(types.encode(types.trajectory(ros), TRAJECTORY_TYPE), TRAJECTORY_TYPE))
    assert np.array_equal([p["positions"] for p in back["points"]], q)
    assert [p["time_from_start"] for p in back["points"]][-1] == (4, 900_000_000)
