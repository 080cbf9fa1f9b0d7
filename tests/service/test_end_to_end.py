"""The planning service end to end: each instance is a ``python -m service serve`` subprocess on
loopback (free ports, never the default 17447 nor Zenoh's 7447), queried from this process and from client subprocesses."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import pytest
import zenoh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.problem import load_problem, problem_json_schema
from planner.results.solution import Solution, Status
from service.client import PlannerClient
from service.config import pick_free_port, zenoh_config
from service.protocol import ServiceError, make_request
from tests.service.fuzz_requests import EXPECTED_CODES, bad_requests
from tests.service.instances import PREFIX, ROOT, ServiceProcess, acrobot, from_file, get_all, raw_plan, wait_for
from tests.service.support import BOMB, FUZZ_JSON, FUZZ_KEYS, PENDULUM, POINT_MASS, moved, with_changes

pytestmark = pytest.mark.timeout(180)

PLUGIN = '''
"""A custom model registered at server start-up (requests never carry code)."""
from planner.dynamics import register_ode_model

register_ode_model("test_integrator", lambda x, u, p: p["gain"] * u, nx=1, nu=1, params={"gain": 2.0},
                   description="xdot = gain * u (a test plugin)")
'''


@pytest.fixture(scope="module")
def plugin_dir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("plugin")
    (d / "collocate_test_plugin.py").write_text(PLUGIN)
    return d


@pytest.fixture(scope="module")
def service(plugin_dir):
    """The shared instance: 2 workers, a 256 KiB payload limit, one plugin model, and slow iterations for
    problems named ``slow-*`` (:mod:`tests.service.slow_iterations`)."""
    svc = ServiceProcess("svc-a", workers=2, extra=("--max-payload", str(256 * 1024), "--plugin",
                                                   "collocate_test_plugin", "--plugin", "tests.service.slow_iterations"),
                         env={"PYTHONPATH": os.pathsep.join([str(plugin_dir), str(ROOT)])})
    svc.wait_ready()
    yield svc
    rc = svc.stop(signal.SIGINT)
    assert rc == 0, svc.log()
    assert any(line.startswith("collocate serve: stopped") for line in svc.lines)


@pytest.fixture(scope="module")
def session(service):
    """A raw Zenoh session (loopback peer) for hand-made queries."""
    s = zenoh.open(zenoh_config(role="client", connect=[service.endpoint]))
    deadline = time.monotonic() + 10
    while not get_all(s, f"{PREFIX}/health", timeout=1.0):
        assert time.monotonic() < deadline, "the service never answered health"
    yield s
    s.close()


@pytest.fixture(scope="module")
def client(service):
    c = PlannerClient(service.endpoint)
    assert c.wait_for_instances(1, 10) == ["svc-a"]
    yield c
    c.close()


def _health(session: zenoh.Session, instance: str) -> dict:
    replies = get_all(session, f"{PREFIX}/{instance}/health", timeout=5.0)
    assert len(replies) == 1
    return json.loads(replies[0].ok.payload.to_bytes())


def _held(release: Path, name: str) -> dict:
    """The pendulum swing-up whose job waits until the file ``release`` exists (a ``held-*``
    problem, :mod:`tests.service.slow_iterations`): still running whenever the test looks, until
    the test creates that file."""
    data = from_file("pendulum_swingup", f"held-{name}")
    data["description"] = str(release)
    return data


def _too_slow(name: str = "too-slow") -> dict:
    """A solve of seconds on any machine that converges: the fixed-time pendulum swing-up, N = 400, no
    coarse start (about 275 IPOPT iterations), named ``slow-*`` so that the instance's
    :mod:`tests.service.slow_iterations` plugin adds 20 ms to each iteration (at least 5.5 s in all)."""
    return from_file("pendulum_swingup", f"slow-{name}", N=400, coarse_start="off")


def _without(key: str) -> dict:
    return {k: v for k, v in POINT_MASS.items() if k != key}


# --- answers ------------------------------------------------------------------------------------

def test_information_keys_answer(session, client, service):
    models = client.models()
    assert {"acrobot", "point_mass", "cartpole", "test_integrator"} <= set(models)
    assert models["acrobot"]["params"][0].keys() >= {"name", "default", "doc", "bound"}
    assert models["test_integrator"]["kind"] == "ode"
    problems = client.problems()
    assert "acrobot_swingup" in problems and problems["acrobot_swingup"]["model"]["name"] == "acrobot"
    assert {p.stem for p in (ROOT / "problems").glob("*.toml")} >= set(problems)
    assert client.schema() == json.loads(json.dumps(problem_json_schema()))
    (health,) = client.health()
    assert health["instance"] == "svc-a" and health["workers"] == 2 and health["state"] == "serving"
    assert {"version", "queue_depth", "uptime_s", "workers_ready", "limits"} <= set(health)
    assert client.health("svc-a")[0]["instance"] == "svc-a"
    replies = get_all(session, f"{PREFIX}/health", timeout=5)
    assert json.loads(replies[0].ok.payload.to_bytes())["instance"] == "svc-a"


def test_swing_up_from_a_client_process_is_optimal_and_verified(service, tmp_path):
    out = tmp_path / "acrobot.json"
    run = subprocess.run([sys.executable, "-m", "service", "query", "problems/acrobot_swingup.toml",
                          "--connect", service.endpoint, "--out", str(out), "--timeout", "120"],
                         cwd=ROOT, capture_output=True, text=True, timeout=150)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "optimal" in run.stdout and "svc-a" in run.stdout
    sol = Solution.from_json(out.read_text())
    # limits hold; `passed` also needs the defect tolerance, which this N = 300 mesh misses
    # (tests/planner/collocation/test_planner.py::TOO_COARSE) until mesh refinement chooses its mesh
    assert sol.status is Status.OPTIMAL and sol.verification.max_limit_violation == 0.0
    q_end = sol.trajectory.q[-1]
    assert abs(q_end[0] - math.pi / 2) < 1e-6 and abs(q_end[1]) < 1e-6
    assert 2.0 <= sol.final_time <= 8.0


def test_both_plan_keys_and_both_encodings(session, client):
    kind, sol_json, meta = raw_plan(session, make_request(POINT_MASS, request_id="enc-json"))
    assert kind == "ok" and sol_json.status is Status.OPTIMAL
    assert (meta.request_id, meta.instance, meta.encoding) == ("enc-json", "svc-a", "json")
    kind, sol_bin, meta = raw_plan(session, make_request(POINT_MASS, encoding="binary"), key=f"{PREFIX}/svc-a/plan")
    assert kind == "ok" and meta.encoding == "binary"
    assert sol_bin.trajectory.q.tolist() == sol_json.trajectory.q.tolist()
    flat = json.dumps({**POINT_MASS, "request_id": "flat"}).encode()  # the problem itself, reserved keys beside
    kind, sol, meta = raw_plan(session, flat)
    assert kind == "ok" and meta.request_id == "flat" and sol.status is Status.OPTIMAL
    result = client.plan_detailed(POINT_MASS, 30, encoding="binary")
    assert result.solution.ok and result.instance == "svc-a" and result.attempts == 1
    # long-lived workers keep their compiled NLPs: the same structure again is a cache hit
    assert any(client.plan(POINT_MASS, 30).stats.cache_hit for _ in range(3))


def test_a_second_server_on_a_taken_port_exits_with_one_line_and_a_suggestion(service):
    """One line naming the endpoint and what to do (listen elsewhere, or join as a client), no
    Rust source paths, and no worker started (the server logs nothing: its pool never ran)."""
    run = subprocess.run([sys.executable, "-m", "service", "serve", "--listen", service.endpoint, "--workers", "1",
                          "--instance", "dup"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2
    assert run.stderr.splitlines() == [f"collocate serve: error: --listen {service.endpoint}: the address is in use "
                                       "(another collocate serve, or a Zenoh router such as rmw_zenohd): listen "
                                       "elsewhere (--listen tcp/127.0.0.1:PORT), or join that router as a client "
                                       f"(--mode client --connect {service.endpoint}; docs/service.md)"]


def test_a_taken_port_is_refused_before_the_worker_pool_starts(monkeypatch):
    import socket

    import service.server as server_module
    from service.config import ServiceConfig, taken_endpoints, zenoh_message
    from service.server import PlannerServer

    def no_pool(*_args, **_kwargs):
        raise AssertionError("the pool started")

    monkeypatch.setattr(server_module, "WorkerPool", no_pool)
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = f"tcp/127.0.0.1:{taken.getsockname()[1]}"
        assert taken_endpoints([endpoint, "tcp/127.0.0.1:0", "unixsock-stream//tmp/x.sock"]) == [endpoint]
        server = PlannerServer(ServiceConfig(workers=1), zenoh_config(listen=[endpoint]))
        with pytest.raises(RuntimeError, match="the address is in use"):
            server.start()
        server.close(drain=False)
    assert zenoh_message(RuntimeError("bind failed: in use (os error 98) at /x/src/tcp.rs:61.] at /y/unicast.rs:338.")) \
        == "bind failed: in use (os error 98)]"


def test_a_missing_plugin_stops_the_start_up(tmp_path):
    run = subprocess.run([sys.executable, "-m", "service", "serve", "--listen", f"tcp/127.0.0.1:{pick_free_port()}",
                          "--plugin", "no_such_collocate_plugin"], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 2 and "--plugin no_such_collocate_plugin" in run.stderr


def test_prewarmed_workers_answer_the_first_query_from_their_cache():
    svc = ServiceProcess("svc-warm", extra=("--prewarm", "problems/cartpole_swingup.toml")).wait_ready()
    client = PlannerClient(connect=[svc.endpoint], prefix=PREFIX)
    try:
        client.wait_for_instances(1, timeout=30)
        sol = client.plan(load_problem(ROOT / "problems" / "cartpole_swingup.toml"), 60)
        assert sol.ok and sol.stats.cache_hit and sol.stats.build_time == 0.0
    finally:
        client.close()
        svc.stop()


@pytest.mark.parametrize("path, words", [("no/such/file.toml", "no such file"), ("README.md", "invalid TOML")])
def test_a_bad_prewarm_path_stops_the_start_up(path, words):
    run = subprocess.run([sys.executable, "-m", "service", "serve", "--listen", f"tcp/127.0.0.1:{pick_free_port()}",
                          "--workers", "1", "--prewarm", path], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and f"--prewarm {path}" in run.stderr and words in run.stderr, run.stderr
    assert "Traceback" not in run.stderr


def test_a_plugin_model_is_solved_by_the_workers(client):
    sol = client.plan({"model": {"name": "test_integrator"}, "initial": {"q": [0]}, "final": {"q": [1]},
                       "horizon": {"T": 1}, "cost": {"effort": 1}, "transcription": {"method": "trapezoidal", "N": 10}},
                      30)
    assert sol.status is Status.OPTIMAL
    assert abs(sol.trajectory.q[-1][0] - 1.0) < 1e-6


def test_a_fatrop_query_is_solved_by_fatrop_and_agrees_with_ipopt(client):
    ipopt = client.plan(with_changes(), 60)
    fatrop = client.plan(with_changes(solver__name="fatrop"), 60)
    assert ipopt.status is Status.OPTIMAL and fatrop.status is Status.OPTIMAL
    assert ipopt.stats.solver == "ipopt" and fatrop.stats.solver == "fatrop"
    assert abs(fatrop.objective - ipopt.objective) <= 1e-6 * max(1.0, abs(ipopt.objective))
    assert fatrop.verification.passed == ipopt.verification.passed


def test_an_infeasible_problem_is_an_answer(client):
    data = with_changes(limits__tau_max=[1e-3], horizon__T=0.1)  # 1 m in 0.1 s with 1 mN: impossible
    sol = client.plan(data, 60)
    # the constraints are linear and contradictory: IPOPT detects it (an ERROR would be a crash)
    assert sol.status is Status.INFEASIBLE and "infeasible" in sol.message


def test_a_re_plan_that_names_an_earlier_answer_starts_from_it_on_the_instance_that_gave_it(client):
    """A controller re-plans from 0.05 rad further on, naming its last answer: the same
    instance solves it from that answer's primal-dual point (``used``), in fewer iterations than
    the same request cold, to a verified answer.  A request naming an answer the instance does
    not hold is solved cold (``unknown``); one naming an answer of another model is BAD_REQUEST
    naming ``warm_start``.  Rules out a warm start lost on the way, a missing one failing the
    request, and a mismatched one crashing the worker."""
    first = client.plan_detailed(PENDULUM, 120, request_id="replan-first")
    assert first.solution.ok and "warm_start" not in first.meta.extra
    near = client.plan_detailed(moved(PENDULUM), 120, warm_start=first)
    cold = client.plan_detailed(moved(PENDULUM), 120, warm_start="no-such-answer")
    assert near.meta.extra["warm_start"] == "used" and near.instance == first.instance
    assert cold.meta.extra["warm_start"] == "unknown"
    assert near.solution.verification.passed and cold.solution.verification.passed
    assert near.solution.stats.iterations < cold.solution.stats.iterations
    health = client.health("svc-a")[0]
    assert health["warm_starts"]["entries"] >= 3 and health["warm_starts"]["max_entries"] == 64
    with pytest.raises(ServiceError) as info:
        client.plan(POINT_MASS, 60, warm_start=first)
    assert (info.value.code, info.value.field) == ("BAD_REQUEST", "warm_start")


# --- bad requests ---------------------------------------------------------------------------------

BAD_QUERIES = [
    # (payload, code, field): field None means the payload as a whole
    (b"", "BAD_REQUEST", None),
    (b"{", "BAD_REQUEST", None),
    (b"not json at all", "BAD_REQUEST", None),
    (b"\xff\xfe\x00", "BAD_REQUEST", None),
    (b"[1, 2, 3]", "BAD_REQUEST", None),
    (b'"a string"', "BAD_REQUEST", None),
    (b"null", "BAD_REQUEST", None),
    (b"[" * 50_000, "BAD_REQUEST", None),
    (b" " * (256 * 1024 + 1), "TOO_LARGE", None),
    ({"problem": POINT_MASS, "colour": "red"}, "BAD_REQUEST", "colour"),
    ({"problem": [1]}, "BAD_REQUEST", "problem"),
    ({"problem": POINT_MASS, "schema_version": 2}, "BAD_REQUEST", "schema_version"),
    ({**POINT_MASS, "request_id": {"a": 1}}, "BAD_REQUEST", "request_id"),
    ({**POINT_MASS, "request_id": "r" * 500}, "BAD_REQUEST", "request_id"),
    ({**POINT_MASS, "deadline": -1}, "BAD_REQUEST", "deadline"),
    ({**POINT_MASS, "deadline": "soon"}, "BAD_REQUEST", "deadline"),
    (json.dumps({**POINT_MASS, "deadline": float("nan")}).encode(), "BAD_REQUEST", "deadline"),
    ({**POINT_MASS, "deadline": 1e9}, "TOO_LARGE", "deadline"),
    ({**POINT_MASS, "encoding": "xml"}, "BAD_REQUEST", "encoding"),
    (_without("model"), "BAD_REQUEST", "model"),
    (with_changes(model__name="warp_drive"), "UNKNOWN_MODEL", "model.name"),
    (with_changes(model={"urdf": "/etc/passwd"}), "BAD_REQUEST", "model.urdf"),  # the service reads no files
    (with_changes(model={"robot": "warp_drive"}), "UNKNOWN_MODEL", "model.robot"),
    (with_changes(model={"urdf_text": "<robot name='x'><link"}), "BAD_REQUEST", "model.urdf_text"),
    (with_changes(model__name=5), "BAD_REQUEST", "model.name"),
    (with_changes(model__params={"zeta": 1.0}), "BAD_REQUEST", "model.params.zeta"),
    (with_changes(model__params={"m": -1.0}), "BAD_REQUEST", "model.params.m"),
    (with_changes(model__params={"m": "heavy"}), "BAD_REQUEST", "model.params.m"),
    (with_changes(colour="red"), "BAD_REQUEST", "colour"),
    (with_changes(method="teleport"), "BAD_REQUEST", "method"),
    (with_changes(name=""), "BAD_REQUEST", "name"),
    (with_changes(initial__q=[0, 0]), "BAD_REQUEST", "initial.q"),
    (with_changes(final__qd=[0, 0, 0]), "BAD_REQUEST", "final.qd"),
    (with_changes(initial__q=["x"]), "BAD_REQUEST", "initial.q[0]"),
    (json.dumps(with_changes(initial__q=[float("nan")])).encode(), "BAD_REQUEST", "initial.q[0]"),
    (json.dumps(with_changes(final__q=[float("inf")])).encode(), "BAD_REQUEST", "final.q[0]"),
    (b'{"model": {"name": "point_mass"}, "horizon": {"T": 1e999}}', "BAD_REQUEST", "horizon.T"),
    (with_changes(initial__q=5), "BAD_REQUEST", "initial.q"),
    (_without("horizon"), "BAD_REQUEST", "horizon"),
    (with_changes(horizon__T=-1), "BAD_REQUEST", "horizon.T"),
    (with_changes(horizon__T=0), "BAD_REQUEST", "horizon.T"),
    (with_changes(horizon={"T": 1, "T_min": 1}), "BAD_REQUEST", "horizon"),
    (with_changes(horizon={"T_min": 3, "T_max": 1}), "BAD_REQUEST", "horizon"),
    (with_changes(horizon__T=1e6), "TOO_LARGE", "horizon.T"),
    (with_changes(horizon={"T_min": 1, "T_max": 1e5}), "TOO_LARGE", "horizon.T_max"),
    (with_changes(transcription__N=1), "BAD_REQUEST", "transcription.N"),
    (with_changes(transcription__N=3000), "TOO_LARGE", "transcription.N"),
    (with_changes(transcription__N=10 ** 9), "TOO_LARGE", "transcription.N"),  # one limit per field, one code
    (with_changes(transcription__N=2.5), "BAD_REQUEST", "transcription.N"),
    (with_changes(transcription__N="many"), "BAD_REQUEST", "transcription.N"),
    (with_changes(transcription__method="euler"), "BAD_REQUEST", "transcription.method"),
    (with_changes(transcription__degree=12), "BAD_REQUEST", "transcription.degree"),
    (with_changes(transcription={"method": "radau", "degree": 5, "N": 1900}), "TOO_LARGE", "transcription.N"),
    (with_changes(limits__tau_max=[1, 2]), "BAD_REQUEST", "limits.tau_max"),
    (json.dumps(with_changes(limits__tau_max=[float("nan")])).encode(), "BAD_REQUEST", "limits.tau_max[0]"),
    (with_changes(limits={"tau_max": [1], "tau_min": [2]}), "BAD_REQUEST", "limits.tau_min[0]"),
    (with_changes(limits={"q_min": [1], "q_max": [0]}), "BAD_REQUEST", "limits.q_min[0]"),
    (with_changes(limits={"q_min": [0.5]}), "BAD_REQUEST", "initial.q[0]"),
    (with_changes(limits={"qd_max": [0.5]}, final__qd=[1]), "BAD_REQUEST", "final.qd[0]"),
    (with_changes(cost__effort=-1), "BAD_REQUEST", "cost.effort"),
    (with_changes(cost__fuel=1), "BAD_REQUEST", "cost.fuel"),
    (with_changes(solver__tol=2), "BAD_REQUEST", "solver.tol"),
    (with_changes(solver__name="snopt"), "BAD_REQUEST", "solver.name"),
    (with_changes(solver__max_wall_time=1e5), "TOO_LARGE", "solver.max_wall_time"),
    (with_changes(output__dt=1e-7), "TOO_LARGE", "output.dt"),
    (with_changes(output__dt=-0.1), "BAD_REQUEST", "output.dt"),
    (with_changes(sweep={"horizon.T": [1, 2]}), "BAD_REQUEST", "sweep"),
    (with_changes(initial_guess={"t": [0, 0]}), "BAD_REQUEST", "initial_guess.t"),
    (with_changes(initial_guess={"t": [0, 1], "q": [[0]]}), "BAD_REQUEST", "initial_guess.q"),
    ({"model": {"name": "planar_chain", "params": {"masses": [1.0] * 40, "lengths": [1.0] * 40}},
      "horizon": {"T": 1}}, "TOO_LARGE", "model.params.masses"),
]


def test_bad_queries_get_clear_errors_and_the_service_keeps_serving(session):
    assert len(BAD_QUERIES) >= 60
    assert sum(f is not None for _, _, f in BAD_QUERIES) >= 50
    before = _health(session, "svc-a")
    for i, (payload, code, fieldname) in enumerate(BAD_QUERIES):
        data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
        kind, body, _ = raw_plan(session, data, timeout=30)
        assert kind == "err", f"query {i} was answered with a solution"
        assert (body["code"], body["field"]) == (code, fieldname), f"query {i}: {body}"
        assert body["retryable"] is False and body["instance"] == "svc-a"
        assert len(body["message"]) > 10
        if fieldname is not None:
            assert body["message"].startswith(f"{fieldname}: "), body
        if i % 10 == 9:  # still serving good queries in between
            kind, sol, _ = raw_plan(session, make_request(POINT_MASS))
            assert kind == "ok" and sol.ok
    after = _health(session, "svc-a")
    assert after["workers_ready"] == 2 and after["state"] == "serving" and after["in_flight"] == 0
    assert after["pid"] == before["pid"]


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(FUZZ_KEYS), FUZZ_JSON)
def test_fuzzed_queries_get_exactly_one_answer(session, key, value):
    payload = json.dumps({**POINT_MASS, key: value}).encode()
    kind, body, _ = raw_plan(session, payload, timeout=60)  # asserts exactly one reply
    if kind == "err":
        assert body["code"] in ("BAD_REQUEST", "UNKNOWN_MODEL", "TOO_LARGE", "TIMEOUT"), body
        assert body["message"] and (body["field"] is None or body["message"].startswith(body["field"]))
    else:
        assert isinstance(body, Solution)


IN_CI = os.environ.get("CI", "").lower() in ("1", "true", "yes")
FUZZ_COUNT = 2000 if IN_CI else 10_000  # CI replays one seed; elsewhere each run draws a new one


def test_thousands_of_generated_bad_requests_each_get_one_clear_error_and_the_service_keeps_serving(session):
    seed = 20261215 if IN_CI else int.from_bytes(os.urandom(4), "little")
    requests = bad_requests(seed, FUZZ_COUNT)
    before = _idle(session, "svc-a")

    def one(item):
        kind, payload = item
        replies = get_all(session, f"{PREFIX}/plan", payload, timeout=60)
        return kind, payload, replies

    problems = []
    codes: dict[str, int] = {}
    with ThreadPoolExecutor(8) as pool:
        for kind, payload, replies in pool.map(one, requests):
            if len(replies) != 1 or replies[0].err is None:
                problems.append((kind, payload[:120], len(replies), "answered with a solution"
                                 if replies and replies[0].ok is not None else "not one reply"))
                continue
            body = json.loads(replies[0].err.payload.to_bytes())
            fieldname, message = body.get("field"), body.get("message", "")
            clear = (body.get("code") in EXPECTED_CODES and body.get("retryable") is False and len(message) > 10
                     and (fieldname is None or message.startswith(f"{fieldname}: ")))
            if not clear:
                problems.append((kind, payload[:120], body))
            codes[body.get("code")] = codes.get(body.get("code"), 0) + 1
    assert not problems, f"seed {seed}: {len(problems)} of {len(requests)} unclear, e.g. {problems[:3]}"
    after = _idle(session, "svc-a")
    answered = sum(after["counts"].get(c, 0) - before["counts"].get(c, 0) for c in EXPECTED_CODES)
    assert answered == len(requests) == sum(codes.values())  # each answered once, none twice
    assert after["pid"] == before["pid"] and after["workers_ready"] == 2 and after["state"] == "serving"
    kind, sol, _ = raw_plan(session, make_request(POINT_MASS))
    assert kind == "ok" and sol.ok
    print(f"fuzz: seed {seed}, {len(requests)} bad requests, codes {codes}")


def test_the_memory_bomb_is_refused_too_large_at_once_and_the_next_request_is_fine(client):
    with pytest.raises(ServiceError) as info:
        client.plan_detailed(BOMB, 60)
    assert (info.value.code, info.value.field, info.value.retryable) == ("TOO_LARGE", "transcription.N", False)
    assert client.plan(POINT_MASS, 30).ok


def test_wildcard_plan_queries_are_refused_once_per_instance(session):
    kind, body, _ = raw_plan(session, make_request(POINT_MASS), key=f"{PREFIX}/*/plan")
    assert kind == "err" and body["code"] == "BAD_REQUEST" and "wildcard" in body["message"]
    replies = list(session.get(f"{PREFIX}/**", timeout=10, consolidation=zenoh.ConsolidationMode.NONE))
    keys = sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)
    assert keys == sorted(f"{PREFIX}/{k}" for k in ("models", "problems", "schema", "health", "svc-a/health"))
    assert sum(r.err is not None for r in replies) == 1  # one refusal per instance, not one per plan key


def test_a_short_timeout_ends_as_a_timeout(client):
    """The timeout becomes the request's deadline, which caps IPOPT's wall time: the answer is
    a solution with status timeout, or, when even that does not arrive in time, a TIMEOUT error."""
    try:
        sol = client.plan(_too_slow(), timeout=0.5)
    except ServiceError as exc:
        assert exc.code == "TIMEOUT" and exc.retryable
    else:
        assert sol.status is Status.TIMEOUT


def test_a_warm_solve_stops_at_its_deadline_far_short_of_convergence(client):
    """Same structure, solved to convergence (on both workers), then with a 1 s deadline (0.9 s sent): the
    planner stops the solve at the deadline (status timeout, far fewer iterations), or the
    scheduler answers TIMEOUT for it.  The full solve lasts at least 5.5 s on any machine (20 ms
    per iteration, :func:`_too_slow`), so 1 s cannot reach half of its iterations."""
    with ThreadPoolExecutor(2) as pool:  # one full solve on each of the two workers: both hold the NLP
        fulls = list(pool.map(lambda i: client.plan(_too_slow(f"deadline-full-{i}"), timeout=120), range(2)))
    assert all(full.status is Status.OPTIMAL for full in fulls)
    full = fulls[0]
    try:
        cut = client.plan(_too_slow("deadline-cut"), timeout=1.0)
    except ServiceError as exc:
        assert exc.code == "TIMEOUT" and exc.field == "deadline", exc
    else:
        assert cut.status is Status.TIMEOUT and cut.stats.cache_hit
        assert cut.stats.iterations < full.stats.iterations / 2


def test_a_cold_build_longer_than_the_deadline_is_answered_timeout_naming_the_deadline(session):
    """A worker busy outside IPOPT past its budget (the job stalls 60 s before it solves, on any
    machine, as a long NLP build would: a ``stalled-*`` problem, :mod:`tests.service.slow_iterations`):
    the scheduler answers when the budget ends (plus a small slack) while the worker is still busy."""
    kind, body, _ = raw_plan(session, make_request(acrobot(name="stalled-cold-deadline"), deadline=0.5))
    assert kind == "err" and (body["code"], body["field"], body["retryable"]) == ("TIMEOUT", "deadline", False), body
    assert "budget" in body["message"] and "build counts" in body["message"]


def test_client_raises_request_errors_without_retrying(client):
    with pytest.raises(ServiceError) as info:
        client.plan(with_changes(limits__tau_max=[1, 2]), 30)
    assert (info.value.code, info.value.field) == ("BAD_REQUEST", "limits.tau_max")
    with pytest.raises(ServiceError) as info:
        client.plan(with_changes(model__name="warp_drive"), 30)
    assert info.value.code == "UNKNOWN_MODEL" and "point_mass" in str(info.value)


# --- concurrency ----------------------------------------------------------------------------------

def _client_main() -> None:
    """Run in a client subprocess: ``endpoint tag count``; 10 concurrent queries, JSON lines out."""
    endpoint, tag, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
    with PlannerClient(endpoint) as client:
        client.wait_for_instances(1, 10)

        def one(i: int) -> dict:
            target = 0.5 + 0.01 * i
            data = with_changes(name=f"{tag}-{i}", final__q=[target])
            result = client.plan_detailed(data, 120, request_id=f"{tag}-{i}")
            return {"name": f"{tag}-{i}", "problem": result.solution.problem, "status": result.solution.status.value,
                    "request_id": result.meta.request_id, "q_end": float(result.solution.trajectory.q[-1][0]),
                    "target": target, "attempts": result.attempts}

        with ThreadPoolExecutor(count) as pool:
            for row in pool.map(one, range(count)):
                print(json.dumps(row), flush=True)


def _idle(session: zenoh.Session, instance: str) -> dict:
    """Health once nothing is in flight (a solve whose caller gave up earlier may still run)."""
    return wait_for(lambda: (lambda h: h if h["in_flight"] == 0 else None)(_health(session, instance)), 120,
                 f"{instance} to be idle", step=0.2)


def test_four_client_processes_times_ten_queries_all_answered_once(service, session):
    before = _idle(session, "svc-a")["counts"].get("solved", 0)
    code = "from tests.service.test_end_to_end import _client_main; _client_main()"
    procs = [subprocess.Popen([sys.executable, "-c", code, service.endpoint, f"c{p}", "10"], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for p in range(4)]
    rows = []
    try:
        for p in procs:
            out, err = p.communicate(timeout=150)
            assert p.returncode == 0, err
            rows.extend(json.loads(line) for line in out.splitlines() if line.strip())
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
    names = [r["name"] for r in rows]
    assert len(rows) == 40 and len(set(names)) == 40
    for r in rows:
        assert r["status"] == "optimal" and r["problem"] == r["name"] and r["request_id"] == r["name"]
        assert abs(r["q_end"] - r["target"]) < 1e-6
    after = _health(session, "svc-a")
    assert after["counts"].get("solved", 0) - before == 40  # solved exactly once each, BUSY retries included
    assert after["in_flight"] == 0


def test_a_worker_killed_mid_solve_errors_that_query_only(service, session, client, tmp_path):
    held = _held(tmp_path / "never", "kill")  # never released: busy until it is killed, on any machine
    slow = make_request(held, request_id="slow-kill", deadline=120)
    result: dict = {}
    thread = threading.Thread(target=lambda: result.update(r=raw_plan(session, slow, timeout=120)))
    thread.start()
    busy = wait_for(lambda: [w for w in _health(session, "svc-a")["worker_processes"]
                          if w["request_id"] == "slow-kill" and w["state"] == "busy"], 30, "the slow solve to start")
    os.kill(busy[0]["pid"], signal.SIGKILL)
    other = client.plan(POINT_MASS, 30)  # the other worker keeps answering meanwhile
    assert other.ok
    thread.join(60)
    assert not thread.is_alive()
    kind, body, _ = result["r"]
    assert kind == "err" and body["code"] == "INTERNAL" and body["retryable"] is True
    assert "SIGKILL" in body["message"] and body["request_id"] == "slow-kill"
    for _ in range(3):
        assert client.plan(POINT_MASS, 60).ok
    health = wait_for(lambda: (lambda h: h if h["workers_ready"] == 2 else None)(_health(session, "svc-a")), 60,
                   "the worker to be replaced")
    assert busy[0]["pid"] not in {w["pid"] for w in health["worker_processes"]}


# --- admission and shutdown -----------------------------------------------------------------------

def test_deadlines_busy_and_a_clean_shutdown_that_answers_everything(tmp_path):
    """The overrunning job stalls past its budget and the running one is held until the test has
    shut the instance down (:mod:`tests.service.slow_iterations`), so every step below sees the
    state it names on any machine: no solve can end early and change the queue under it."""
    svc = ServiceProcess("svc-busy", workers=1, max_queue=2,
                         extra=("--drain-timeout", "90", "--hard-timeout-grace", "0.5",
                                "--plugin", "tests.service.slow_iterations")).wait_ready()
    release = tmp_path / "release-running"
    s = zenoh.open(zenoh_config(role="client", connect=[svc.endpoint]))
    results: dict = {}
    threads = []

    def send(name: str, payload: bytes) -> threading.Thread:
        t = threading.Thread(target=lambda: results.update({name: raw_plan(s, payload, timeout=150)}))
        t.start()
        threads.append(t)
        return t

    try:
        wait_for(lambda: get_all(s, f"{PREFIX}/health", timeout=1.0), 10, "health")
        # a job that overruns its deadline outside IPOPT (it stalls 60 s, as a long build would) is
        # answered when its budget ends; its worker is killed 0.5 s later (the grace) and replaced
        kind, body, _ = raw_plan(s, make_request(acrobot(name="stalled-overrun"), request_id="overrun", deadline=1.0))
        assert kind == "err" and (body["code"], body["field"]) == ("TIMEOUT", "deadline"), body
        assert "budget" in body["message"] and body["request_id"] == "overrun"
        first = _health(s, "svc-busy")["worker_processes"][0]["pid"]
        wait_for(lambda: (lambda h: h["workers_ready"] == 1 and h["worker_processes"][0]["pid"] != first)(
            _health(s, "svc-busy")), 60, "the worker to be killed and replaced")
        # one running, one queued; a queued request whose deadline passes is answered TIMEOUT
        send("running", make_request(_held(release, "running"), request_id="running"))
        wait_for(lambda: _health(s, "svc-busy")["busy_workers"] == 1, 30, "the first solve to start")
        send("queued", make_request(acrobot(name="queued"), request_id="queued"))
        wait_for(lambda: _health(s, "svc-busy")["queue_depth"] == 1, 30, "the second request to queue")
        kind, body, _ = raw_plan(s, make_request(POINT_MASS, request_id="expiring", deadline=0.3))
        assert kind == "err" and (body["code"], body["field"], body["retryable"]) == ("TIMEOUT", "deadline", True)
        # full (1 running + 2 queued): BUSY
        send("queued2", make_request(acrobot(name="queued2"), request_id="queued2"))
        wait_for(lambda: _health(s, "svc-busy")["queue_depth"] == 2, 30, "the third request to queue")
        kind, body, _ = raw_plan(s, make_request(POINT_MASS, request_id="third"))
        assert kind == "err" and body["code"] == "BUSY" and body["retryable"] is True, body
        assert "in flight" in body["message"]
        assert results.get("running") is None  # still solving: the BUSY above was about capacity
        svc.proc.send_signal(signal.SIGTERM)  # the running solve may finish; the queued ones are sent away
        wait_for(lambda: all(name in results for name in ("queued", "queued2")), 60, "the queued ones to be sent away")
        release.touch()  # only now may the running solve go on (and finish within the drain)
        for t in threads:
            t.join(120)
        for name in ("queued", "queued2"):
            kind, body, _ = results[name]
            assert kind == "err" and body["code"] == "BUSY" and "shutting down" in body["message"]
        kind, sol, meta = results["running"]
        assert kind == "ok" and sol.status is Status.OPTIMAL and meta.request_id == "running"
        assert svc.proc.wait(60) == 0
        assert any(line.startswith("collocate serve: stopped") for line in svc.lines)
    finally:
        s.close()
        svc.stop(signal.SIGKILL)


@pytest.mark.timeout(300)  # 16 acrobot solves on two 1-worker instances: 80 s here at load 10, 250 s at load 14
def test_two_instances_share_the_load_and_survive_one_being_killed():
    a = ServiceProcess("inst-a", workers=1)
    b = ServiceProcess("inst-b", workers=1)
    a.wait_ready()
    b.wait_ready()
    try:
        with PlannerClient([a.endpoint, b.endpoint]) as client:
            assert client.wait_for_instances(2, 15) == ["inst-a", "inst-b"]
            b_workers = [w["pid"] for w in client.health("inst-b")[0]["worker_processes"]]
            # an instance that hangs without dying (stopped) costs one attempt timeout, then the other
            # answers (a second client: the first one's choices stay unbiased by this)
            with PlannerClient([a.endpoint, b.endpoint]) as other:
                assert other.wait_for_instances(2, 15) == ["inst-a", "inst-b"]
                b.proc.send_signal(signal.SIGSTOP)
                try:
                    # inst-a reported busier, so the first choice is the hung inst-b (ties are random,
                    # and an answered request no longer counts in its instance's reported load)
                    other.note_load("inst-a", {"in_flight": 3, "workers": 1})
                    hung = [other.plan_detailed(POINT_MASS, 30, attempt_timeout=1.5) for _ in range(2)]
                    with pytest.raises(ServiceError) as info:  # pinned to the hung one: Zenoh's timeout
                        other.plan(POINT_MASS, 1.0, instance="inst-b")
                    assert info.value.code == "TIMEOUT"
                finally:
                    b.proc.send_signal(signal.SIGCONT)
            assert all(r.solution.ok and r.instance == "inst-a" for r in hung)
            assert max(r.attempts for r in hung) == 2
            problems = [acrobot(name=f"two-{i}") for i in range(16)]
            results = []
            with ThreadPoolExecutor(4) as pool:
                futures = [pool.submit(client.plan_detailed, p, 120) for p in problems]
                for fut in as_completed(futures):
                    results.append(fut.result())
                    if len(results) == 4:
                        b.proc.send_signal(signal.SIGKILL)
            assert len(results) == 16
            assert sorted(r.solution.problem for r in results) == sorted(p["name"] for p in problems)
            assert all(r.solution.status is Status.OPTIMAL for r in results)
            served = {r.instance for r in results}
            assert served == {"inst-a", "inst-b"}
            wait_for(lambda: client.instances() == ["inst-a"], 15, "inst-b to disappear from liveliness")
            assert client.plan(POINT_MASS, 30).ok
        assert b.proc.wait(10) == -signal.SIGKILL

        def gone(pid: int) -> bool:
            try:
                os.kill(pid, 0)
            except ProcessLookupError:
                return True
            return False

        wait_for(lambda: all(gone(p) for p in b_workers), 15, "inst-b's workers to die with it")
    finally:
        b.stop(signal.SIGKILL)
        assert a.stop() == 0, a.log()


def test_the_demo_serves_queries_and_stops(tmp_path):
    run = subprocess.run([sys.executable, "examples/demo.py", "--out", str(tmp_path)], cwd=ROOT,
                         capture_output=True, text=True, timeout=170)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "collocate serve: ready" in run.stdout and "collocate serve: stopped" in run.stdout
    assert "acrobot_swingup: optimal" in run.stdout
    sol = Solution.from_json((tmp_path / "acrobot_swingup.json").read_text())
    # limits hold; the defect tolerance is missed at N = 300 (tests/planner/collocation/test_planner.py::TOO_COARSE)
    assert sol.status is Status.OPTIMAL and sol.verification.max_limit_violation == 0.0
