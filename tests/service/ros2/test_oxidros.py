"""The wire protocol against an implementation collocate did not write (``make interop``): the
oxidros-zenoh peer (tests/service/ros2/peer, a Rust ROS 2 library on Zenoh, compatible with
rmw_zenoh_cpp), over a loopback router, hears the trajectory collocate publishes and calls the
PlanJointTrajectory service; its own type-hash code (ros2-types' derive, from the Rust structs that
mirror the .srv) agrees with collocate's and the official generator's.

The peer deviates slightly from rmw_zenoh_cpp (query target All, Zenoh's default 10 s query timeout,
sequence numbers from 0): it is a peer, not the reference."""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import threading
import time

import pytest

from planner.results.output import to_ros
from service.client import PlannerClient
from service.ros2.typesupport import REQUEST_TYPE, RESPONSE_TYPE, SERVICE_TYPE, TRAJECTORY_TYPE, TypeSupport
from tests.service.ros2.interop import peer_binary
from tests.service.ros2.support import client_session, ros2_service, router
from tests.service.support import POINT_MASS
from tests.support import REPO

TYPES = TypeSupport()


class Peer:
    """One run of the peer binary; its JSON lines as they come."""

    def __init__(self, config: str, *args: str) -> None:
        env = {**os.environ, "ZENOH_SESSION_CONFIG_URI": config, "ROS_DOMAIN_ID": "0", "RUST_LOG": "warn"}
        self.proc = subprocess.Popen([str(peer_binary()), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     env=env, text=True)
        self.lines: list[dict] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("{"):
                self.lines.append(json.loads(line))

    def wait_line(self, timeout: float) -> dict:
        deadline = time.monotonic() + timeout
        count = len(self.lines)
        while len(self.lines) == count:
            assert self.proc.poll() is None or len(self.lines) > count, self.proc.stderr.read()
            assert time.monotonic() < deadline, "the peer printed nothing in time"
            time.sleep(0.02)
        return self.lines[count]

    def finish(self, timeout: float = 120.0) -> list[dict]:
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(10)
        self._reader.join(5)
        assert self.proc.returncode == 0, self.proc.stderr.read()
        return self.lines


@pytest.fixture(scope="module")
def network():
    """A router, ``collocate serve --ros2`` on it, and the peer's Zenoh configuration file."""
    binary = peer_binary()
    assert binary.exists()
    session, endpoint = router()
    svc = ros2_service(endpoint, "ros2-oxidros").wait_ready(120)
    config = tempfile.NamedTemporaryFile("w", suffix=".json5", delete=False)
    config.write(json.dumps({"mode": "client", "connect": {"endpoints": [endpoint]},
                             "scouting": {"multicast": {"enabled": False}}}))
    config.close()
    try:
        yield svc, endpoint, config.name
    finally:
        svc.stop()
        session.close()
        os.unlink(config.name)


def test_the_peers_type_hashes_are_collocates():
    done = subprocess.run([str(peer_binary()), "hashes"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    hashes = json.loads(done.stdout)
    assert hashes == {name: TYPES.type_hash(name) for name in (SERVICE_TYPE, REQUEST_TYPE, RESPONSE_TYPE, TRAJECTORY_TYPE)}


def test_the_peer_hears_every_answer_as_a_joint_trajectory(network):
    svc, endpoint, config = network
    peer = Peer(config, "subscribe", "/collocate/trajectory", "1", "60")
    peer.wait_line(60)  # {"ready": true}
    watcher = client_session(endpoint)  # the peer's subscription is in the graph: collocate's answer reaches it
    try:
        deadline = time.monotonic() + 30
        while not [r for r in watcher.liveliness().get("@ros2_lv/0/*/*/*/MS/**", timeout=5) if r.ok is not None]:
            assert time.monotonic() < deadline, "the peer's subscription never appeared"
            time.sleep(0.1)
    finally:
        watcher.close()
    time.sleep(0.5)
    client = PlannerClient([svc.endpoint])
    try:
        solution = client.plan_detailed(POINT_MASS, 60.0).solution
    finally:
        client.close()
    assert solution.ok
    heard = peer.finish()[1]
    ros = to_ros(solution)
    trajectory = heard["trajectory"]
    assert trajectory["joint_names"] == ros["joint_names"] and len(trajectory["points"]) == len(ros["points"])
    for got, sent in zip(trajectory["points"], ros["points"]):
        assert got["positions"] == sent["positions"] and got["velocities"] == sent["velocities"]
        assert got["accelerations"] == sent["accelerations"] and got["effort"] == sent["effort"]
        assert got["time_from_start"] == sent["time_from_start"]
    assert heard["sequence"] >= 1 and len(heard["gid"]) == 16


def test_the_peers_call_is_answered(network, tmp_path):
    _, _, config = network
    problem = tmp_path / "point_mass.json"
    problem.write_text(json.dumps(POINT_MASS))
    response = Peer(config, "call", "/collocate/plan", str(problem), "json", "60").finish()[-1]["response"]
    assert response["status"] == "optimal" and response["success"] and response["verified"], response["message"]
    points = response["trajectory"]["points"]
    assert points[0]["positions"] == [0.0] and abs(points[-1]["positions"][0] - 1.0) < 1e-6
    assert points[-1]["time_from_start"] == {"sec": 1, "nanosec": 0}
    assert response["request_id"].startswith("ros-")


def test_the_peers_bad_call_is_answered_with_its_status(network, tmp_path):
    _, _, config = network
    problem = tmp_path / "bad.toml"
    problem.write_text((REPO / "problems" / "point_mass_lqr.toml").read_text(encoding="utf-8") + "\n[[[broken\n")
    response = Peer(config, "call", "/collocate/plan", str(problem), "toml", "60").finish()[-1]["response"]
    assert response["status"] == "BAD_REQUEST" and not response["success"]
    assert response["field"] == "problem" and "malformed TOML" in response["message"]
