"""Service hardening, round 2 (issue 27): one regression test per finding, named after the behaviour.

In-process: the scheduler is driven step by step with the stand-in pool of
tests/service/support.py, the limits and the parser are called directly.  Nothing here
depends on the machine's speed: where an order matters (a small request answered before heavy
ones), the test checks the order of events, not a wall time.  The live figures (a small plan
beside 8 heavy requests, SIGTERM under load, the refusals' wall time, the server's RSS) are
bench/bench_hardening.py's.
"""

from __future__ import annotations

import json

import pytest

from service.config import ServiceConfig
from service.intake import INLINE_PARSE_BYTES, ParseJob, parse_job
from service.jobs import WorkerResult
from service.limits import RequestLimits, estimate_server_memory, model_size
from service.pool import WorkerEvent
from service.protocol import ServiceError, make_request, parse_request
from service.scheduler import Scheduler
from tests.service.support import POINT_MASS, FakePool, Reply, arm, joint, link


def _refusal(data, limits: RequestLimits = RequestLimits(), workers: int = 1) -> ServiceError:
    payload = data if isinstance(data, (bytes, str)) else json.dumps(data)
    with pytest.raises(ServiceError) as info:
        parse_request(payload, limits, workers)
    return info.value


def _chain(n: int) -> str:
    """A serial URDF chain of ``n`` revolute joints."""
    body = "".join(link(f"l{k}") + joint(f"j{k}", "base" if k == 0 else f"l{k - 1}", f"l{k}") for k in range(n))
    return f'<robot name="chain"><link name="base"/>{body}</robot>'


def _urdf_problem(text: str, n: int, **extra) -> dict:
    return {"model": {"urdf_text": text}, "initial": {"q": [0.0] * n}, "final": {"q": [0.1] * n},
            "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "transcription": {"method": "trapezoidal", "N": 30},
            **extra}


# --- the estimate reads the real problem ---------------------------------------------------------

def test_a_500_link_urdf_without_state_vectors_is_too_large_naming_model_urdf_text():
    """Finding: estimated as 1 joint (no vectors), dispatched, and held a worker until its deadline."""
    data = _urdf_problem(_chain(500), 1)
    del data["initial"], data["final"]
    err = _refusal(data)
    assert (err.code, err.field) == ("TOO_LARGE", "model.urdf_text")
    assert "500 joints" in err.reason or "<link>" in err.reason


def test_a_urdf_chain_over_the_joint_limit_is_too_large_naming_its_field():
    err = _refusal(_urdf_problem(_chain(31), 31))
    assert (err.code, err.field) == ("TOO_LARGE", "model.urdf_text") and "31 joints" in err.reason
    parse_request(json.dumps(_urdf_problem(_chain(3), 3)))  # a small chain passes


def test_a_20_joint_chain_at_N_400_is_too_large_naming_the_joints_not_N():
    """Finding: a 20-joint chain at N = 400 died at 1.5 GiB, answered TOO_LARGE naming transcription.N.
    Now refused before dispatch, naming the joints: with an arm's 7 joints the same grid would fit."""
    data = _urdf_problem(_chain(20), 20)
    data["transcription"] = {"method": "hermite_simpson", "N": 400}
    err = _refusal(data)
    assert (err.code, err.field) == ("TOO_LARGE", "model.urdf_text") and "20 joints" in err.reason
    data["transcription"]["N"] = 4000 // 2  # with N at the service's limit even 7 joints would not fit: N
    assert _refusal(data, RequestLimits(max_knots=10 ** 6)).field == "transcription.N"


def test_20000_spheres_are_too_large_naming_obstacles_before_the_schema_reads_them():
    """Finding: a UR5 with 20,000 spheres held a worker 81 s, then TOO_LARGE naming transcription.N."""
    data = dict(POINT_MASS, obstacles={"spheres": [{"center": [1, 1, 1], "radius": 0.1}] * 20_000})
    err = _refusal(data)
    assert (err.code, err.field) == ("TOO_LARGE", "obstacles.spheres") and "20000 spheres" in err.reason


def test_a_wrong_length_vector_is_bad_request_before_any_size_estimate():
    """Finding: 1,000 values of final.qd on a 1-joint model was TOO_LARGE naming transcription.N."""
    data = json.loads(json.dumps(POINT_MASS))
    data["final"]["qd"] = [0.0] * 1000
    err = _refusal(data)
    assert (err.code, err.field) == ("BAD_REQUEST", "final.qd")
    assert err.reason == "expected 1 value for model point_mass (1 joints), got 1000"


def test_a_bad_urdf_is_refused_by_the_parser_naming_model_urdf_text_and_the_link():
    err = _refusal(_urdf_problem(arm(l1=link("l1", mass="nan")), 2))
    assert (err.code, err.field) == ("BAD_REQUEST", "model.urdf_text") and "link 'l1'" in err.reason


def test_the_complexity_budget_names_the_longest_list():
    data = dict(POINT_MASS, initial_guess={"t": [0.0] * 60, "q": [[0.0]] * 50})
    err = _refusal(data, RequestLimits(max_numbers=80))
    assert (err.code, err.field) == ("TOO_LARGE", "initial_guess.t") and "budget of 80" in err.reason and "60 in this list" in err.reason


def test_a_sweep_is_refused_before_the_schema_parses_it():
    """Finding: 400,000 waypoints plus a sweep cost seconds of pydantic work before the sweep was refused."""
    data = dict(POINT_MASS, sweep={"horizon.T": [1, 2]}, path={"waypoints": "not even valid"})
    assert (_refusal(data).code, _refusal(data).field) == ("BAD_REQUEST", "sweep")


def test_too_many_waypoints_are_too_large_naming_path_waypoints():
    data = dict(POINT_MASS, method="toppra", path={"waypoints": [[0.1]] * 20_001})
    assert (_refusal(data).code, _refusal(data).field) == ("TOO_LARGE", "path.waypoints")


# --- non-finite numbers: one contract --------------------------------------------------------------

@pytest.mark.parametrize("literal", [b"1e999", b"-1e999", b"NaN", b"Infinity", b"-Infinity"])
def test_a_non_finite_json_number_is_bad_request_naming_its_field(literal):
    """Finding: JSON 1e999 in limits.tau_max was solved as unbounded (docs said non-finite is refused)."""
    payload = json.dumps(dict(POINT_MASS, limits={"tau_max": [12345.5]})).encode().replace(b"12345.5", literal)
    err = _refusal(payload)
    assert (err.code, err.field) == ("BAD_REQUEST", "limits.tau_max[0]") and "not a finite number" in err.reason
    parse_request(json.dumps(dict(POINT_MASS, limits={"tau_max": [None]})))  # null is the unbounded spelling


# --- the server's memory -------------------------------------------------------------------------

PENDULUM_64 = {"model": {"name": "pendulum"}, "initial": {"q": [-1.5707963267948966], "qd": [0.0]},
               "final": {"q": [1.5707963267948966], "qd": [0.0]}, "horizon": {"T": 600.0},
               "limits": {"tau_max": [3.0]}, "cost": {"effort": 1.0}, "solver": {"starts": 64},
               "transcription": {"method": "hermite_simpson", "N": 200}, "output": {"dt": 0.0031}}


def test_64_starts_of_a_long_answer_on_two_workers_are_too_large_naming_solver_starts():
    """Finding: solver.starts = 64 (pendulum N = 200, T = 600, dt = 0.0031) took the server from 202
    to 1,217 MiB; the estimate counted one start."""
    err = _refusal(PENDULUM_64, workers=2)
    assert (err.code, err.field) == ("TOO_LARGE", "solver.starts") and "server memory" in err.reason
    one = json.loads(json.dumps(PENDULUM_64))
    one["solver"]["starts"] = 1
    parse_request(json.dumps(one), RequestLimits(), 2)  # one start's answer fits


def test_the_server_memory_estimate_multiplies_by_the_starts_only_when_they_fan_out():
    problem = parse_request(json.dumps(dict(POINT_MASS, solver={"starts": 8}))).problem
    size = model_size(problem)
    single, field1 = estimate_server_memory(problem, size, 1)
    fanned, field8 = estimate_server_memory(problem, size, 2)
    assert (field1, field8) == ("output.dt", "solver.starts") and fanned == single * 10 // 2


def test_requests_that_would_cross_the_server_memory_budget_are_busy_and_the_budget_is_freed_with_answers():
    pool = FakePool(1)
    config = ServiceConfig(instance="unit", workers=1, max_queue=4, limits=RequestLimits(max_server_memory=10_000))
    s = Scheduler(config, "unit", pool)
    first, second = Reply(), Reply()
    data = dict(POINT_MASS, output={"dt": 0.01})  # 102 samples x 5 values x 32 bytes x 2 = 32,640 bytes
    s.config.limits = RequestLimits(max_server_memory=40_000)
    assert s.admit(first, make_request(data, request_id="a")) is None
    assert s.admit(second, make_request(data, request_id="b")) is None
    s._take_intake()
    assert second.error.code == "BUSY" and "server memory" in second.error.reason and not first.done
    s._dispatch(0.0)
    s._on_event(WorkerEvent("done", 0, pid=1000, job_id=1, result=WorkerResult(True, b"x", status="optimal")))
    assert first.replies[0][0] == "ok" and s._held == 0


# --- warm starts belong to their caller --------------------------------------------------------------

def _answered(s: Scheduler, pool: FakePool, payload: bytes, warm: bytes | None = None) -> Reply:
    reply = Reply()
    assert s.admit(reply, payload) is None
    s._take_intake()
    s._dispatch(0.0)
    _, job_id, _, _ = pool.assigned[-1]
    worker = next(w for w in pool.workers() if w.job_id == job_id)
    worker.state, worker.job_id = "idle", None
    s._on_event(WorkerEvent("done", 0, pid=worker.pid, job_id=job_id,
                            result=WorkerResult(True, b"sol", status="optimal", warm=warm)))
    return reply


def _extra(reply: Reply) -> dict:
    return json.loads(reply.replies[0][3])["extra"]


def _scheduler() -> tuple[Scheduler, FakePool]:
    pool = FakePool(1)
    return Scheduler(ServiceConfig(instance="unit", workers=1, max_queue=4), "unit", pool), pool


def test_another_callers_request_id_as_warm_start_gets_a_cold_solve_and_a_neutral_unknown():
    """Finding: knowing the model, N and another caller's request id, a caller got that caller's
    motion back.  Without the owner's token the job carries no warm point and the reply says
    ``unknown``, exactly as for an id that was never answered."""
    s, pool = _scheduler()
    victim = _answered(s, pool, make_request(POINT_MASS, request_id="victim"), warm=b"secret-motion")
    token = _extra(victim)["warm_token"]
    attacks = [make_request(POINT_MASS, request_id="x1", warm_start="victim"),
               make_request(POINT_MASS, request_id="x2", warm_start="victim", warm_token="guess" + token[5:]),
               make_request(POINT_MASS, request_id="x3", warm_start="never-answered", warm_token=token)]
    for payload in attacks:
        reply = _answered(s, pool, payload)
        assert pool.assigned[-1][2].warm_start is None and _extra(reply)["warm_start"] == "unknown"
    owner = _answered(s, pool, make_request(POINT_MASS, request_id="again", warm_start="victim", warm_token=token))
    assert pool.assigned[-1][2].warm_start == b"secret-motion" and _extra(owner)["warm_start"] == "used"


def test_an_answer_under_someone_elses_request_id_does_not_overwrite_their_warm_start():
    """Finding: a caller could overwrite another caller's entry (their re-plan then ended at the
    attacker's goal)."""
    s, pool = _scheduler()
    victim = _answered(s, pool, make_request(POINT_MASS, request_id="shared"), warm=b"victim-point")
    attacker = _answered(s, pool, make_request(POINT_MASS, request_id="shared"), warm=b"attacker-point")
    assert _extra(attacker)["warm_token"] != _extra(victim)["warm_token"]
    _answered(s, pool, make_request(POINT_MASS, request_id="re", warm_start="shared",
                                    warm_token=_extra(victim)["warm_token"]))
    assert pool.assigned[-1][2].warm_start == b"victim-point"


def test_warm_tokens_are_unguessable_and_only_in_the_answers_own_reply():
    s, pool = _scheduler()
    tokens = {_extra(_answered(s, pool, make_request(POINT_MASS, request_id=f"r{k}"), warm=b"p"))["warm_token"]
              for k in range(20)}
    assert len(tokens) == 20 and all(len(t) >= 20 for t in tokens)
    assert "warm_token" not in _extra(_answered(s, pool, make_request(POINT_MASS, request_id="nowarm")))


# --- parsing off the scheduler thread ----------------------------------------------------------------

class _Parsers(FakePool):
    """A stand-in parse pool: records what it is asked to read."""


def test_a_large_payload_goes_to_the_parse_pool_and_a_small_one_is_read_at_once():
    """With a heavy request being read by the parse pool, a small request that arrives after it is
    read, dispatched and answered first: the order that keeps one caller from delaying another
    (the wall-time figures are bench/bench_hardening.py's)."""
    pool, parsers = FakePool(1), _Parsers(1)
    s = Scheduler(ServiceConfig(instance="unit", workers=1, max_queue=4), "unit", pool, parsers)
    heavy_data = dict(POINT_MASS, description="x" * (INLINE_PARSE_BYTES + 1))
    heavy, small = Reply(), Reply()
    assert s.admit(heavy, make_request(heavy_data, request_id="heavy")) is None
    assert s.admit(small, make_request(POINT_MASS, request_id="small")) is None
    s._take_intake()
    s._send_parses()
    ((_, parse_id, job, _),) = parsers.assigned
    assert isinstance(job, ParseJob) and len(job.payload) > INLINE_PARSE_BYTES
    s._dispatch(0.0)
    assert [j.request_id for _, _, j, _ in pool.assigned] == ["small"]  # dispatched while the heavy one is read
    result = parse_job(job)  # what the parse process does with it
    assert result.ok
    parsers._workers[0].state = "idle"
    s._on_parse_event(WorkerEvent("done", 0, pid=1000, job_id=parse_id, result=result))
    assert [q.request_id for q in s._pending] == ["heavy"]


def test_a_payload_the_parse_pool_refuses_is_answered_with_its_error():
    pool, parsers = FakePool(1), _Parsers(1)
    s = Scheduler(ServiceConfig(instance="unit", workers=1, max_queue=4), "unit", pool, parsers)
    bad = dict(POINT_MASS, description="x" * (INLINE_PARSE_BYTES + 1), transcription={"N": 10 ** 9})
    reply = Reply()
    assert s.admit(reply, make_request(bad, request_id="big")) is None
    s._take_intake()
    s._send_parses()
    ((_, parse_id, job, _),) = parsers.assigned
    s._on_parse_event(WorkerEvent("done", 0, pid=1000, job_id=parse_id, result=parse_job(job)))
    assert (reply.error.code, reply.error.field, reply.error.request_id) == ("TOO_LARGE", "transcription.N", "big")


def test_queries_being_read_when_the_instance_stops_are_answered_busy():
    pool, parsers = FakePool(1), _Parsers(1)
    s = Scheduler(ServiceConfig(instance="unit", workers=1, max_queue=4), "unit", pool, parsers)
    replies = [Reply(), Reply()]
    for k, reply in enumerate(replies):
        data = dict(POINT_MASS, description="x" * (INLINE_PARSE_BYTES + 1))
        assert s.admit(reply, make_request(data, request_id=f"h{k}")) is None
    s._take_intake()
    s._send_parses()  # one being read, one waiting
    s._shutdown_at = 0.0
    s._shutdown_step(0.0)
    assert [r.error.code for r in replies] == ["BUSY", "BUSY"]
