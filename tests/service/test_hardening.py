"""The server's own limits bound every request: time (``--max-solve-time``), duration and samples of
retimed answers (``--max-horizon``, ``--max-samples``), whatever the request asks for."""

from __future__ import annotations

import json

import pytest
import zenoh

from planner.problem import load_problem
from planner.results.solution import Status
from service.config import zenoh_config
from service.protocol import make_request
from tests.service.instances import PREFIX, ROOT, ServiceProcess, acrobot, get_all, raw_plan, wait_for
from tests.service.support import POINT_MASS

pytestmark = pytest.mark.timeout(180)


@pytest.fixture(scope="module")
def strict_service():
    svc = ServiceProcess("svc-h", workers=2, extra=("--max-solve-time", "2", "--hard-timeout-grace", "1",
                                                    "--max-horizon", "10", "--max-samples", "5000",
                                                    "--plugin", "tests.service.slow_iterations"))
    svc.wait_ready()
    yield svc
    assert svc.stop() == 0, svc.log()


@pytest.fixture(scope="module")
def session(strict_service):
    s = zenoh.open(zenoh_config(role="client", connect=[strict_service.endpoint]))
    wait_for(lambda: get_all(s, f"{PREFIX}/health", timeout=1.0), 10, "health")
    yield s
    s.close()


def _ruckig(**changes) -> dict:
    data = load_problem(ROOT / "problems" / "arm2_ruckig.toml").model_dump(mode="json", exclude_unset=True)
    for section, values in changes.items():
        data.setdefault(section, {}).update(values)
    return data


def test_a_request_that_leaves_the_wall_time_out_gets_the_servers_max_solve_time(session):
    kind, sol, _ = raw_plan(session, make_request(POINT_MASS, request_id="no-wall"))
    assert kind == "ok" and sol.ok
    assert sol.spec["solver"]["max_wall_time"] == 2.0  # the server's cap, not the schema's 60 s
    kind, body, _ = raw_plan(session, make_request({**POINT_MASS, "solver": {"max_wall_time": 60}}))
    assert kind == "err" and (body["code"], body["field"]) == ("TOO_LARGE", "solver.max_wall_time")


def test_the_servers_max_solve_time_bounds_a_solve_whose_deadline_is_longer(session):
    """A deadline of 8 s does not buy more than --max-solve-time (2 s): the answer names the
    server's budget, and the worker, still busy outside IPOPT, is killed 1 s (the grace) after it.
    The job stalls 60 s before it solves on any machine (a ``stalled-*`` problem,
    :mod:`tests.service.slow_iterations`), as a long NLP build would."""
    before = {w["pid"] for w in wait_for(lambda: (lambda h: h if h["workers_ready"] == 2 else None)(
        _health(session)), 60, "two workers")["worker_processes"]}
    data = acrobot(name="stalled-long-deadline")
    data["solver"].pop("max_wall_time")  # left out: the server's cap applies
    kind, body, _ = raw_plan(session, make_request(data, deadline=8))
    assert kind == "err" and (body["code"], body["field"]) == ("TIMEOUT", "solver.max_wall_time"), body
    assert "2 s budget" in body["message"]
    wait_for(lambda: (lambda h: h["workers_ready"] == 2 and {w["pid"] for w in h["worker_processes"]} != before)(
        _health(session)), 60, "the overrunning worker to be replaced")


def test_a_retimed_answer_with_more_samples_than_the_server_allows_is_too_large(session):
    data = _ruckig(output={"dt": 5e-5, "max_samples": 10 ** 9})
    kind, body, _ = raw_plan(session, make_request(data))
    assert kind == "err" and (body["code"], body["field"], body["retryable"]) == ("TOO_LARGE", "output.dt", False), body


def test_a_retimed_motion_longer_than_the_servers_horizon_is_too_large(session):
    data = _ruckig(limits={"qd_max": [0.05, 0.05]})  # about 31 s at 0.05 rad/s
    kind, body, _ = raw_plan(session, make_request(data))
    assert kind == "err" and (body["code"], body["field"], body["retryable"]) == ("TOO_LARGE", "limits", False), body
    assert "10 s" in body["message"]
    kind, sol, _ = raw_plan(session, make_request(_ruckig()))  # the shipped one (about 1 s) is answered
    assert kind == "ok" and sol.status is Status.OPTIMAL and sol.final_time < 10


def _health(session: zenoh.Session) -> dict:
    replies = get_all(session, f"{PREFIX}/svc-h/health", timeout=5.0)
    return json.loads(replies[0].ok.payload.to_bytes())
