"""``collocate serve --ros2`` end to end on a loopback router, with a caller and a listener written
from rmw_zenoh's design document (tests/service/ros2/support.py); the request conversion and the
options in process."""

from __future__ import annotations

import json
import math

import pytest

from service.cli import main as service_main
from service.client import PlannerClient
from service.protocol import ServiceError
from service.ros2 import wire
from service.ros2.adapter import Ros2Adapter, Ros2Options, RosAnswer
from service.ros2.typesupport import REQUEST_TYPE
from tests.service.ros2.support import (GID, TYPES, Listener, call, client_session, ros2_service, router,
                                        service_key)
from tests.service.support import POINT_MASS, with_changes
from tests.support import REPO


def encode(problem, **kw) -> bytes:
    text = problem if isinstance(problem, str) else json.dumps(problem)
    return TYPES.encode(TYPES.request(text, **kw), REQUEST_TYPE)


@pytest.fixture(scope="module")
def ros():
    """A router, a ``collocate serve --ros2`` client of it, and a client session with a listener."""
    session, endpoint = router()
    svc = ros2_service(endpoint, "ros2-e2e").wait_ready(120)
    client = client_session(endpoint)
    listener = Listener(client)
    try:
        yield svc, client, listener
    finally:
        listener.close()
        client.close()
        svc.stop()
        session.close()


def one(replies: list):
    assert len(replies) == 1, replies
    return replies[0]


def test_the_node_publisher_and_service_are_in_the_ros_graph(ros):
    svc, client, _ = ros
    keys = sorted(str(r.ok.key_expr) for r in client.liveliness().get("@ros2_lv/0/**", timeout=10) if r.ok is not None)
    kinds = {k.split("/")[5]: k for k in keys}
    assert set(kinds) == {"NN", "MP", "SS"}, keys
    assert kinds["NN"].endswith("/0/0/NN/%/%/collocate")
    assert kinds["SS"].endswith("/SS/%/%/collocate/%collocate%plan/collocate_interfaces::srv::dds_::"
                                "PlanJointTrajectory_/" + TYPES.type_hash("collocate_interfaces/srv/PlanJointTrajectory")
                                + "/::,10:,:,:,,")
    assert "/MP/%/%/collocate/%collocate%trajectory/trajectory_msgs::msg::dds_::JointTrajectory_/RIHS01_179b" in kinds["MP"]
    assert "ros2 node=/collocate service=/collocate/plan topic=/collocate/trajectory" in svc.lines[0]


def test_a_call_is_answered_with_the_trajectory_and_it_is_published(ros):
    _, client, listener = ros
    listener.drain()
    kind, response, meta = one(call(client, encode(POINT_MASS), sequence=41))
    assert kind == "ok" and meta.sequence == 41 and meta.gid == GID  # the caller's sequence number and GID echoed
    assert response.status == "optimal" and response.success and response.verified, response.message
    points = response.trajectory.points
    assert list(response.trajectory.joint_names) and len(points) > 2
    assert points[0].positions.tolist() == [0.0] and abs(points[-1].positions[0] - 1.0) < 1e-6
    assert (points[-1].time_from_start.sec, points[-1].time_from_start.nanosec) == (1, 0)
    assert response.max_relative_defect <= response.defect_tol and response.final_time == 1.0
    assert response.request_id.startswith("ros-")
    heard, att = listener.next(30)
    assert len(att.gid) == 16 and att.sequence >= 1
    assert [p.positions.tolist() for p in heard.points] == [p.positions.tolist() for p in points]
    assert [p.effort.tolist() for p in heard.points] == [p.effort.tolist() for p in points]


def test_toml_text_with_a_start_state_and_a_deadline(ros):
    _, client, _ = ros
    text = (REPO / "problems" / "point_mass_lqr.toml").read_text(encoding="utf-8")
    kind, response, _ = one(call(client, encode(text, positions=[0.25], velocities=[0.0], deadline=60.0)))
    assert kind == "ok" and response.success, response.message
    assert response.trajectory.points[0].positions.tolist() == pytest.approx([0.25])


@pytest.mark.parametrize("payload, field, words", [
    (b"\x00\x01\x00\x00\x05", "", "malformed request"),
    (TYPES.encode(TYPES.new("trajectory_msgs/msg/JointTrajectory"), "trajectory_msgs/msg/JointTrajectory"), "",
     "malformed request"),
    (encode("[model\nname = 1"), "problem", "malformed TOML"),
    (encode("{\"model\": "), "problem", "malformed JSON"),
    (encode(POINT_MASS, fmt="yaml"), "format", "expected toml, json"),
    (encode(with_changes(transcription__N=0)), "transcription.N", ""),
    (encode(POINT_MASS, positions=[1.0], velocities=[0.0, 1.0]), "start_state.velocity", "2 values for 1 positions"),
    (encode(POINT_MASS, deadline=-1.0), "deadline", "seconds >= 0"),
])
def test_a_bad_request_gets_bad_request_naming_the_field(ros, payload, field, words):
    _, client, _ = ros
    kind, response, meta = one(call(client, payload, sequence=5))
    assert kind == "ok" and meta.sequence == 5
    assert response.status == "BAD_REQUEST" and not response.success and not response.retryable
    assert response.field == field and words in response.message and response.message
    assert list(response.trajectory.points) == []


def test_unknown_models_and_failing_problems_are_answered_with_their_status(ros):
    _, client, listener = ros
    listener.drain()
    kind, response, _ = one(call(client, encode(with_changes(model__name="no_such_model"))))
    assert (kind, response.status, response.field) == ("ok", "UNKNOWN_MODEL", "model.name")
    # |u| <= 0.1 cannot move the unit mass 1 m in 1 s: the planner says why, nothing is published
    failing = with_changes(limits__tau_max=[0.1], solver__max_wall_time=20.0)
    kind, response, _ = one(call(client, encode(failing)))
    assert kind == "ok" and not response.success and response.status in ("infeasible", "max_iterations", "timeout",
                                                                          "error")
    assert response.message
    kind, response, _ = one(call(client, encode(POINT_MASS)))
    assert response.success
    heard, _ = listener.next(30)  # the converged answer is the first sample: the failed one was not published
    assert [p.positions.tolist() for p in heard.points] == [p.positions.tolist() for p in response.trajectory.points]


def test_an_attachment_of_another_form_gets_a_response_saying_so(ros):
    _, client, _ = ros
    for attachment in (b"\x01" * 20, b""):
        kind, response, meta = one(call(client, encode(POINT_MASS), attachment=attachment))
        assert kind == "ok" and response.status == "BAD_REQUEST" and "33-byte attachment" in response.message
        assert meta.sequence == 0


def test_a_call_with_another_type_or_from_humble_gets_an_error_naming_the_type_served(ros):
    _, client, _ = ros
    head = "0/collocate/plan"
    kind, text, _ = one(call(client, b"\x00\x01\x00\x00\x01", key=f"{head}/std_srvs::srv::dds_::SetBool_/RIHS01_00"))
    assert kind == "err" and "collocate_interfaces::srv::dds_::PlanJointTrajectory_" in text and "SetBool_" in text
    kind, text, _ = one(call(client, b"\x00\x01\x00\x00", key=f"{head}/collocate_interfaces::srv::dds_::"
                                                             f"PlanJointTrajectory_/{wire.HUMBLE_HASH}"))
    assert kind == "err" and "Humble" in text


def test_the_json_service_keeps_working_beside_it_and_its_answers_are_published(ros):
    svc, _, listener = ros
    listener.drain()
    client = PlannerClient([svc.endpoint])
    try:
        result = client.plan_detailed(POINT_MASS, 60.0)
    finally:
        client.close()
    assert result.solution.ok
    heard, _ = listener.next(30)
    assert [p.positions.tolist() for p in heard.points] == result.solution.trajectory.q.tolist()


# --- in process: the request as an envelope, one answer, the options -------------------------------

@pytest.fixture(scope="module")
def adapter():
    return Ros2Adapter(Ros2Options(), catalog={"arm2": {"joint_names": ["shoulder", "elbow"]}})


def envelope(adapter, problem, **kw) -> dict:
    text = problem if isinstance(problem, str) else json.dumps(problem)
    return json.loads(adapter._envelope(TYPES.request(text, **kw), "r1"))


def test_a_start_state_by_name_is_put_in_the_models_joint_order(adapter):
    problem = {"model": {"name": "arm2"}, "initial": {"q": [0, 0], "qd": [0, 0]}}
    out = envelope(adapter, problem, names=["elbow", "shoulder"], positions=[2.0, 1.0], velocities=[0.2, 0.1],
                   deadline=5)
    assert out == {"problem": {"model": {"name": "arm2"}, "initial": {"q": [1.0, 2.0], "qd": [0.1, 0.2]}},
                   "request_id": "r1", "encoding": "binary", "deadline": 5.0}
    positional = envelope(adapter, problem, positions=[3.0, 4.0])["problem"]["initial"]
    assert positional == {"q": [3.0, 4.0], "qd": [0, 0]}
    assert "initial" not in envelope(adapter, {"model": {"name": "arm2"}})["problem"]


@pytest.mark.parametrize("problem, kw, field, words", [
    ({"model": {"name": "arm2"}}, {"names": ["elbow", "wrist"], "positions": [1, 2]}, "start_state.name",
     "unknown: wrist, missing: shoulder"),
    ({"model": {"name": "arm2"}}, {"names": ["elbow"], "positions": [1, 2]}, "start_state.name", "1 names for 2"),
    ({"model": {"name": "custom"}}, {"names": ["a"], "positions": [1]}, "start_state.name", "leave name empty"),
    ({"model": {"name": "arm2"}}, {"velocities": [1.0]}, "start_state.velocity", "without position"),
    ({"model": {"name": "arm2"}, "initial": 3}, {"positions": [1.0]}, "problem", "initial"),
    ("", {}, "problem", "empty"),
    ("[1, 2]", {"fmt": "json"}, "problem", "a JSON object"),
    ({"model": {"name": "arm2"}}, {"deadline": math.nan}, "deadline", "seconds >= 0"),
])
def test_a_bad_start_state_or_text_names_its_field(adapter, problem, kw, field, words):
    with pytest.raises(ServiceError) as info:
        envelope(adapter, problem, **kw)
    assert info.value.field == field and words in str(info.value) and info.value.request_id == "r1"


def test_a_ros_answer_is_given_once(adapter):
    answer = RosAnswer(adapter, None, wire.Attachment(1, 0, GID), "r1", "k")
    adapter._jobs = type(adapter._jobs)()
    assert answer.ok(b"x", "application/json") and answer.done
    assert not answer.err(ServiceError("BUSY", None, "late")) and adapter._jobs.qsize() == 1


@pytest.mark.parametrize("argv, words", [
    (["--ros2-distro", "humble"], "TypeHashNotSupported"),
    (["--ros2-distro", "foxy"], "expected one of jazzy, kilted"),
    (["--ros2-service", "a//b"], "--ros2-service"),
    (["--ros2-node", "my-node"], "--ros2-node"),
    (["--ros2-domain", "300"], "--ros2-domain"),
    (["--ros2-connect", "nowhere"], "--ros2-connect"),
    (["--ros2-config", "/no/such/file.json5"], "--ros2-config"),
])
def test_bad_ros2_options_stop_serve_before_it_starts(capsys, monkeypatch, argv, words):
    for name in ("ROS_DISTRO", "ROS_DOMAIN_ID", "ZENOH_SESSION_CONFIG_URI"):
        monkeypatch.delenv(name, raising=False)
    assert service_main(["serve", "--ros2", *argv]) == 2
    assert words in capsys.readouterr().err


def test_the_service_key_is_rmw_zenohs():
    assert service_key() == ("0/collocate/plan/collocate_interfaces::srv::dds_::PlanJointTrajectory_/"
                             "RIHS01_c470b3bc25f8a02493e9a65c49c1fdbfcb6b806b030852882cabd268b3e676d5")
