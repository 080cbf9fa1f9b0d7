"""The client's contract against one real instance and against scripted stand-in instances.

The real instance (a ``python -m service serve`` subprocess, one worker, INFO log) answers tiny
problems (block_move, a point mass moved 1 m in 1 s).  The stand-ins are Zenoh queryables in this
process that hold a liveliness token like an instance and answer what the test scripts (an
error body, nothing at all), so that the client's retry, failover and fallback paths are driven
deterministically.  Each test says which wrong answer it rules out.
"""

from __future__ import annotations

import itertools
import json
import re
import subprocess
import sys
import threading

import numpy as np
import pytest
import zenoh

from planner.errors import ProblemError
from planner.problem import load_problem
from planner.results.solution import Solution, Status
from service.client import PlannerClient
from service.config import pick_free_port, zenoh_config
from service.protocol import ErrorCode, ServiceError, encode_solution, media_type
from tests.service.instances import PREFIX, ROOT, ServiceProcess, from_file, wait_for

pytestmark = pytest.mark.timeout(120)

BLOCK_MOVE = ROOT / "problems" / "block_move.toml"
GRACE = 6.0  # the instance's hard-timeout grace: a worker still solving this long after its budget is killed


@pytest.fixture(scope="module")
def instance():
    """One instance, one worker, logging at INFO (each answered request is one line), and slow
    iterations for problems named ``slow-*`` (:mod:`tests.service.slow_iterations`)."""
    svc = ServiceProcess("cli-a", workers=1, extra=("--log-level", "INFO", "--hard-timeout-grace", str(GRACE),
                                                    "--plugin", "tests.service.slow_iterations"),
                         env={"PYTHONPATH": str(ROOT)})
    svc.wait_ready()
    yield svc
    assert svc.stop() == 0, svc.log()


@pytest.fixture(scope="module")
def client(instance):
    c = PlannerClient(instance.endpoint)
    assert c.wait_for_instances(1, 10) == ["cli-a"]
    yield c
    c.close()


class StandIn:
    """A scripted instance: a liveliness token ``alive/<name>`` and a queryable on ``key`` that
    answers each query with the next item of ``script`` (a ServiceError, a Solution, or ``None``:
    no reply, as from an instance that died), repeating the last item.  ``seen`` numbers the
    queries across all stand-ins, in the order they arrived."""

    _order = itertools.count()

    def __init__(self, name: str | None, script: list, *, key: str | None = None) -> None:
        self.name = name
        self.port = pick_free_port()
        self.seen: list[int] = []
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.script = list(script)
        self.queries: list[tuple[str, dict]] = []
        self._lock = threading.Lock()
        self.session = zenoh.open(zenoh_config(role="server", listen=[self.endpoint]))
        self.token = self.session.liveliness().declare_token(f"{PREFIX}/alive/{name}") if name else None
        self.queryable = self.session.declare_queryable(key or f"{PREFIX}/{name}/plan", self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:  # replies at once: nothing blocks here
        with self._lock:
            item = self.script[min(len(self.queries), len(self.script) - 1)]
            self.queries.append((str(query.key_expr), json.loads(query.payload.to_bytes())))
            self.seen.append(next(StandIn._order))
        if isinstance(item, ServiceError):
            query.reply_err(item.to_bytes(), encoding=zenoh.Encoding.APPLICATION_JSON)
        elif isinstance(item, Solution):
            query.reply(query.key_expr, encode_solution(item), encoding=zenoh.Encoding(media_type("json")))
        query.drop()

    def close(self) -> None:
        self.queryable.undeclare()
        if self.token is not None:
            self.token.undeclare()
        self.session.close()


def _busy(n: int) -> ServiceError:
    return ServiceError(ErrorCode.BUSY, None, f"busy answer {n}", retryable=True)


def _log_lines(instance: ServiceProcess, pattern: str) -> list[str]:
    return [line for line in instance.log().splitlines() if re.search(pattern, line)]


# --- logging --------------------------------------------------------------------------------------

def test_each_answered_request_is_one_info_line_with_its_id_key_outcome_and_times(client, instance):
    """Rules out: no per-request line, one line per attempt or event instead of one per answer,
    a line that leaves out the id, the key or the outcome."""
    assert client.plan(BLOCK_MOVE, 60, request_id="log-ok").ok
    with pytest.raises(ServiceError):
        client.plan(from_file("block_move", N=-3), 60, request_id="log-bad")
    ok = wait_for(lambda: _log_lines(instance, r"request log-ok "), 5, "the log line of log-ok")
    bad = wait_for(lambda: _log_lines(instance, r"request log-bad "), 5, "the log line of log-bad")
    assert len(ok) == 1 and len(bad) == 1, ok + bad
    assert " INFO service.scheduler: " in ok[0]
    assert f"key={PREFIX}/cli-a/plan method=point_mass/collocation outcome=ok:optimal" in ok[0]
    queued, solve = re.search(r"queued_s=([0-9.]+) solve_s=([0-9.]+)$", ok[0]).groups()
    assert float(queued) >= 0 and float(solve) > 0
    assert "outcome=BAD_REQUEST" in bad[0] and bad[0].endswith("solve_s=-")  # never reached a worker


def test_the_service_package_configures_no_logging_output():
    """Rules out a library that prints through logging's last-resort handler (or its own) when
    the application configured nothing: the package logger carries only a NullHandler."""
    code = ("import logging, service.scheduler, service.client\n"
            "assert all(isinstance(h, logging.NullHandler) for h in logging.getLogger('service').handlers)\n"
            "assert logging.getLogger('service').handlers and not logging.getLogger().handlers\n"
            "logging.getLogger('service.scheduler').warning('this must not be printed')\n")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert run.returncode == 0 and run.stderr == "" and run.stdout == "", run.stderr


# --- what plan() accepts --------------------------------------------------------------------------

def test_plan_takes_a_problem_file_path_as_str_or_path_and_solves_that_file(client):
    """Rules out the former TypeError for a path, and a path read as something other than the
    file (the answer is the file's problem: its name, its 1 m move)."""
    as_path = client.plan(BLOCK_MOVE, 60)
    as_str = client.plan(str(BLOCK_MOVE), 60)
    as_problem = client.plan(load_problem(BLOCK_MOVE), 60)
    for sol in (as_path, as_str, as_problem):
        assert sol.status is Status.OPTIMAL and sol.problem == "block_move"
        assert np.asarray(sol.trajectory.q)[-1, 0] == pytest.approx(1.0, abs=1e-6)
    assert as_str.objective == pytest.approx(as_path.objective, rel=1e-12) == as_problem.objective


def test_plan_refuses_other_types_and_missing_files_before_sending_anything(client):
    with pytest.raises(TypeError, match=r"Problem, a mapping of its fields or the path .* got int"):
        client.plan(42, 10)
    with pytest.raises(TypeError, match="got bytes"):
        client.plan(b"block_move.toml", 10)
    with pytest.raises(ProblemError, match="cannot read .*no_such_problem.toml"):
        client.plan(ROOT / "problems" / "no_such_problem.toml", 10)
    with pytest.raises(ProblemError):
        client.plan_many([BLOCK_MOVE, "no_such_problem.toml"], timeout=10)


# --- the ROS-shaped reply -------------------------------------------------------------------------

def test_a_ros_encoded_reply_is_the_joint_trajectory_of_the_json_reply(client):
    """Rules out a reply that is not JointTrajectory-shaped, points that are not the solution's
    samples, and a status lost on the way (the ROS message has no status field)."""
    full = client.plan(BLOCK_MOVE, 60)
    ros = client.plan_detailed(BLOCK_MOVE, 60, encoding="ros")
    msg = ros.solution
    assert isinstance(msg, dict) and ros.meta.encoding == "ros" and ros.meta.extra["status"] == "optimal"
    assert msg["joint_names"] == full.trajectory.joint_names and len(msg["joint_names"]) == 1
    traj = full.trajectory
    assert len(msg["points"]) == len(traj.t)
    positions = np.array([p["positions"] for p in msg["points"]])
    velocities = np.array([p["velocities"] for p in msg["points"]])
    effort = np.array([p["effort"] for p in msg["points"]])
    stamps = np.array([p["time_from_start"]["sec"] + 1e-9 * p["time_from_start"]["nanosec"] for p in msg["points"]])
    np.testing.assert_allclose(positions, np.asarray(traj.q).reshape(len(traj.t), -1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(velocities, np.asarray(traj.qd).reshape(len(traj.t), -1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(effort, np.asarray(traj.tau).reshape(len(traj.t), -1), rtol=0, atol=1e-12)
    np.testing.assert_allclose(stamps, traj.t, rtol=0, atol=1e-9)
    assert positions[0, 0] == pytest.approx(0.0, abs=1e-9) and positions[-1, 0] == pytest.approx(1.0, abs=1e-6)


# --- deadlines reach the worker -------------------------------------------------------------------

def test_a_deadline_stops_the_solve_on_the_worker_not_only_the_waiting(client, instance):
    """The pendulum swing-up at N = 400 needs about 275 IPOPT iterations, each slowed by 20 ms on
    this instance (:mod:`tests.service.slow_iterations`): at least 5.5 s on any machine.  With a 2 s deadline the worker's own solve must end at the budget with status timeout: in the
    reply, or (when the scheduler answered TIMEOUT first) in the worker's late result, logged.
    The same worker then takes the next task: a worker that ignored the deadline would still be
    solving ``GRACE`` s after the budget, and be killed and replaced (a new pid).

    Rules out: a deadline that only makes the client or the scheduler give up while the worker
    goes on solving (the audit's wrong answer)."""
    slow = from_file("pendulum_swingup", "slow-deadline-worker", N=400, coarse_start="off")
    # warm the worker's NLP cache, so that the timed request below spends its budget in IPOPT
    try:
        client.plan(slow, 1.0)
    except ServiceError:
        pass
    wait_for(lambda: client.health("cli-a")[0]["busy_workers"] == 0, 60, "the warm-up to end")
    before = {w["pid"]: w["tasks_done"] for w in client.health("cli-a")[0]["worker_processes"]}
    try:
        result = client.plan_detailed(slow, 2.0, request_id="deadline-worker")
    except ServiceError as exc:
        assert exc.code == "TIMEOUT", exc
        line = wait_for(lambda: _log_lines(instance, r"request deadline-worker "), 5, "the request's log line")[0]
        task = re.search(r" task=(\d+) ", line).group(1)
        late = wait_for(lambda: _log_lines(instance, rf"task {task}: late result"), 30, "the worker's late result")
        assert "result=ok status=timeout" in late[0], late
    else:
        assert result.solution.status is Status.TIMEOUT and result.solution.stats.cache_hit
        assert result.solution.stats.iterations > 0
    wait_for(lambda: client.health("cli-a")[0]["busy_workers"] == 0, 30, "the worker to be free")
    after = {w["pid"]: w["tasks_done"] for w in client.health("cli-a")[0]["worker_processes"]}
    assert after.keys() == before.keys(), "the worker was killed: the deadline did not stop its solve"
    assert sum(after.values()) == sum(before.values()) + 1
    assert client.plan(BLOCK_MOVE, 60).ok


# --- retries, failover, fallback ------------------------------------------------------------------

def test_a_dead_instance_is_failed_over_to_the_live_one(instance):
    """A stand-in whose token is still alive but which answers nothing (a killed instance, seen
    before its token expired), reported idle so that the client picks it first.  Rules out a
    client that raises on the empty reply set instead of trying the other instance."""
    dead = StandIn("ghost", [None])
    try:
        with PlannerClient([instance.endpoint, dead.endpoint]) as c:
            assert c.wait_for_instances(2, 10) == ["cli-a", "ghost"]
            c.note_load("cli-a", {"in_flight": 5, "workers": 1})  # the ghost is the least loaded
            result = c.plan_detailed(BLOCK_MOVE, 60)
            assert len(dead.queries) == 1 and dead.queries[0][0] == f"{PREFIX}/ghost/plan"
            assert result.instance == "cli-a" and result.attempts == 2 and result.solution.ok
    finally:
        dead.close()


def test_busy_answers_are_retried_without_counting_as_failed_attempts():
    """Pinned to one stand-in that answers BUSY twice, then a non-retryable error: with
    ``max_attempts = 1`` the client still sends three queries and raises the third answer.
    Rules out raising BUSY at once, and BUSY exhausting ``max_attempts``."""
    final = ServiceError(ErrorCode.BAD_REQUEST, "transcription.N", "third answer", retryable=False)
    busy = StandIn("busy", [_busy(1), _busy(2), final])
    try:
        with PlannerClient(busy.endpoint, max_attempts=1) as c:
            assert c.wait_for_instances(1, 10) == ["busy"]
            with pytest.raises(ServiceError) as info:
                c.plan(BLOCK_MOVE, 30, instance="busy", request_id="busy-1")
        assert (info.value.code, info.value.field, info.value.reason) == ("BAD_REQUEST", "transcription.N",
                                                                          "third answer")
        assert len(busy.queries) == 3 and {q[1]["request_id"] for q in busy.queries} == {"busy-1"}
    finally:
        busy.close()


def test_a_busy_instance_sends_the_request_to_the_other_one(instance):
    """Rules out waiting on (or raising) a BUSY instance while another has room."""
    busy = StandIn("full", [_busy(1)])
    try:
        with PlannerClient([instance.endpoint, busy.endpoint]) as c:
            assert c.wait_for_instances(2, 10) == ["cli-a", "full"]
            c.note_load("cli-a", {"in_flight": 5, "workers": 1})
            result = c.plan_detailed(BLOCK_MOVE, 60)
        assert len(busy.queries) == 1 and result.instance == "cli-a" and result.attempts == 2
    finally:
        busy.close()


def test_retryable_errors_move_to_other_instances_until_max_attempts_and_the_last_is_raised():
    """Three stand-ins that each answer a retryable INTERNAL error naming themselves; with
    ``max_attempts = 2`` the client queries exactly two of them, each once, and raises the second
    one's error.  Rules out no retry, retrying until the timeout (or past ``max_attempts``), and
    raising the first error instead of the last.  (A request pinned to one instance is not
    retried: that is :meth:`PlannerClient.plan`'s ``instance`` contract.)"""
    flaky = [StandIn(name, [ServiceError(ErrorCode.INTERNAL, None, f"worker died on {name}", retryable=True)])
             for name in ("f1", "f2", "f3")]
    try:
        with PlannerClient([f.endpoint for f in flaky], max_attempts=2) as c:
            assert c.wait_for_instances(3, 10) == ["f1", "f2", "f3"]
            with pytest.raises(ServiceError) as info:
                c.plan(BLOCK_MOVE, 30)
        asked = sorted((f.seen[0], f.name) for f in flaky if f.seen)
        assert [len(f.seen) for f in flaky if f.seen] == [1, 1] and len(asked) == 2
        last = asked[-1][1]
        assert (info.value.code, info.value.reason, info.value.instance) == ("INTERNAL", f"worker died on {last}", last)
    finally:
        for f in flaky:
            f.close()


def test_without_liveliness_the_client_asks_the_any_instance_key():
    """A server that serves ``<prefix>/plan`` but holds no liveliness token (e.g. behind a router
    that does not forward liveliness): the client falls back to that key once.  Rules out giving
    up (UNAVAILABLE) when no token is seen, and querying it more than once."""
    answer = Solution.failure(Status.INFEASIBLE, "answered on the any-instance key")
    fallback = StandIn(None, [answer], key=f"{PREFIX}/plan")
    try:
        with PlannerClient(fallback.endpoint, discovery_timeout=0.5) as c:
            sol = c.plan(BLOCK_MOVE, 20, request_id="fallback-1")
        assert sol.status is Status.INFEASIBLE and sol.message == "answered on the any-instance key"
        assert [q[0] for q in fallback.queries] == [f"{PREFIX}/plan"]
        assert fallback.queries[0][1]["request_id"] == "fallback-1"
        assert fallback.queries[0][1]["problem"]["name"] == "block_move"
    finally:
        fallback.close()


def test_plan_many_answers_every_problem_in_order_and_turns_a_failure_into_an_error_solution(client):
    """Three problems (two moves to different targets and one the server refuses): one solution
    each, in input order.  Rules out lost or reordered answers and one bad problem failing all."""
    near = from_file("block_move", "many-near")
    near["final"]["q"] = [0.5]
    far = from_file("block_move", "many-far")
    far["final"]["q"] = [2.0]
    bad = from_file("block_move", "many-bad")
    bad["model"]["name"] = "warp_drive"
    sols = client.plan_many([near, bad, far, BLOCK_MOVE], timeout=60, concurrency=2)
    assert [s.problem for s in sols[::2]] == ["many-near", "many-far"]
    assert [s.status for s in sols] == [Status.OPTIMAL, Status.ERROR, Status.OPTIMAL, Status.OPTIMAL]
    assert sols[1].extra["error"]["code"] == "UNKNOWN_MODEL"
    assert sols[3].problem == "block_move"
    for sol, target in ((sols[0], 0.5), (sols[2], 2.0), (sols[3], 1.0)):
        assert np.asarray(sol.trajectory.q)[-1, 0] == pytest.approx(target, abs=1e-6)
    # the cost of a rest-to-rest move of d in 1 s grows as d^2 (the same problem, scaled)
    assert sols[2].objective / sols[0].objective == pytest.approx(16.0, rel=1e-6)
