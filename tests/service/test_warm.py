"""Re-plans over the service (service/warm.py): what an instance keeps, what a request gets.

The store, the request key and the scheduler's use of both are driven here without Zenoh or
processes (the scheduler's stand-in pool of tests/service/test_scheduler.py); the worker job runs
in this process.  The live round trip is in tests/service/test_end_to_end.py.  Each test says which wrong
answer it rules out.
"""

from __future__ import annotations

import json
import pickle

import pytest

import planner
from planner.problem import parse_problem
from planner.results.solution import Solution, Status
from service.config import ConfigError, ServiceConfig
from service.limits import RequestLimits
from service.pool import WorkerEvent
from service.protocol import ErrorCode, ServiceError, make_request, parse_request
from service.scheduler import Scheduler
from service.warm import UNKNOWN, USED, WarmStore, pack, unpack
from service.jobs import WorkerJob, WorkerResult
from service.worker import solve_job
from tests.service.support import PENDULUM, POINT_MASS, FakePool, Reply, moved

# --- the store ----------------------------------------------------------------------------------


def test_the_store_forgets_the_least_recently_used_entry_beyond_its_count():
    """Three entries in a store of two: the one not used since it was kept goes, and a ``get``
    counts as a use.  Rules out an unbounded store, and forgetting the newest or in put order."""
    store = WarmStore(entries=2, max_bytes=1000)
    store.put("a", b"1")
    store.put("b", b"2")
    assert store.get("a") == b"1"  # a is now the most recently used
    store.put("c", b"3")
    assert store.get("b") is None and store.get("a") == b"1" and store.get("c") == b"3"
    assert store.snapshot() == {"entries": 2, "bytes": 2, "max_entries": 2, "max_bytes": 1000}


def test_the_store_keeps_its_bytes_within_the_budget_and_refuses_an_entry_larger_than_all_of_it():
    """Bytes are bounded separately from entries; replacing an id counts its new size only; an
    entry above the whole budget is not kept (and does not flush the others).  Rules out a byte
    count that leaks on replacement and a huge answer that empties the store."""
    store = WarmStore(entries=10, max_bytes=10)
    assert store.put("a", b"xxxx") and store.put("b", b"yyyy")
    assert store.put("a", b"zz")  # replaced: 2 + 4 bytes
    assert store.snapshot()["bytes"] == 6
    assert not store.put("huge", b"h" * 11)
    assert store.get("a") == b"zz" and store.get("b") == b"yyyy" and store.get("huge") is None
    store.put("c", b"cccccc")  # 12 bytes: the least recently used (a) goes
    assert store.get("a") is None and store.snapshot()["bytes"] == 10


def test_replacing_an_entry_subtracts_its_old_size_from_the_others_total():
    """a (4 bytes), b (3), then a replaced by 2 bytes: 5 bytes held, whatever the sizes.  Rules
    out a count reset to the old entry's size (4 + 2 = 6) instead of reduced by it."""
    store = WarmStore(entries=10, max_bytes=100)
    store.put("a", b"aaaa")
    store.put("b", b"bbb")
    store.put("a", b"zz")
    assert store.snapshot()["bytes"] == 5
    store.put("b", b"")  # an empty blob is an entry too
    assert store.snapshot() == {"entries": 2, "bytes": 2, "max_entries": 10, "max_bytes": 100}


def test_an_entry_of_exactly_the_whole_budget_is_kept_alone():
    """The byte bound is inclusive: a blob of max_bytes is kept (the others go), one byte more is not."""
    store = WarmStore(entries=10, max_bytes=8)
    store.put("small", b"s")
    assert store.put("exact", b"e" * 8)
    assert store.get("exact") == b"e" * 8 and store.get("small") is None
    assert store.snapshot()["bytes"] == 8
    assert not store.put("over", b"o" * 9) and store.get("exact") == b"e" * 8


def test_a_store_of_no_entries_keeps_nothing():
    """``--warm-starts 0`` turns re-plans off.  Rules out a disabled store that still fills."""
    store = WarmStore(entries=0, max_bytes=1000)
    assert not store.enabled and not store.put("a", b"1") and store.get("a") is None


@pytest.mark.parametrize("entries, memory, option", [(-1, 1, "--warm-starts"), (True, 1, "--warm-starts"),
                                                     (1, -1, "--warm-start-memory")])
def test_bad_store_bounds_are_refused_at_start_up_naming_the_option(entries, memory, option):
    with pytest.raises(ConfigError, match=option):
        ServiceConfig(instance="unit", warm_starts=entries, warm_start_memory=memory).validate()


# --- the warm point -----------------------------------------------------------------------------

@pytest.fixture(scope="module")
def pendulum_first() -> Solution:
    first = planner.solve(PENDULUM)
    assert first.ok
    return first


def test_a_warm_point_starts_a_neighbour_exactly_as_the_whole_solution_does(pendulum_first):
    """The packed point drops the trajectory, the verification and the problem data, yet a
    neighbour started from it takes the same iterations to the same optimum as one started from
    the whole answer, and fewer than cold.  Rules out dropping something a warm start reads (the
    multipliers, the knots, the mesh rounds)."""
    assert len(pendulum_first.stats.rounds) >= 2  # the mesh was refined: the rounds matter
    point = unpack(pack(pendulum_first))
    assert point.trajectory is None and point.spec is None and point.verification.passed is False
    assert point.multipliers is not None and point.knots is not None
    assert len(pack(pendulum_first)) < len(pickle.dumps(pendulum_first, protocol=pickle.HIGHEST_PROTOCOL))
    near = moved(PENDULUM)
    whole = planner.solve(near, warm_start=pendulum_first)
    packed = planner.solve(near, warm_start=point)
    cold = planner.solve(near)
    assert whole.ok and packed.ok and cold.ok
    assert packed.stats.iterations == whole.stats.iterations < cold.stats.iterations
    assert packed.objective == pytest.approx(whole.objective, rel=1e-12)
    assert packed.verification.passed  # (cold, from the straight line, this neighbour ends in another local optimum)


def test_an_answer_that_did_not_converge_has_no_warm_point():
    """Rules out keeping a failed answer, whose multipliers would start the next solve badly."""
    assert Solution.failure(Status.INFEASIBLE, "no").warm_point() is None
    assert pack(Solution(status=Status.OPTIMAL)) is None  # a retiming answer: no knots


# --- the request key ----------------------------------------------------------------------------

def test_warm_start_is_a_request_option_in_both_forms_and_make_request_sends_it():
    envelope = parse_request(make_request(POINT_MASS, request_id="b", warm_start="a"))
    flat = parse_request(json.dumps(dict(POINT_MASS, warm_start="a", request_id="b")))
    assert envelope.warm_start == flat.warm_start == "a"
    assert parse_request(make_request(POINT_MASS)).warm_start is None


@pytest.mark.parametrize("value", [3.5, True, "", "x" * 129, "line\nbreak", ["a"]])
def test_a_bad_warm_start_is_bad_request_naming_it_and_echoing_the_request_id(value):
    with pytest.raises(ServiceError) as info:
        parse_request(json.dumps({"problem": POINT_MASS, "request_id": "r9", "warm_start": value}))
    err = info.value
    assert (err.code, err.field, err.request_id) == (ErrorCode.BAD_REQUEST.value, "warm_start", "r9")


# --- the scheduler ------------------------------------------------------------------------------

def _scheduler(workers: int = 1, **config) -> tuple[Scheduler, FakePool]:
    pool = FakePool(workers)
    conf = ServiceConfig(instance="unit", workers=workers, max_queue=4, limits=RequestLimits(), **config)
    return Scheduler(conf, "unit", pool), pool


def _ask(s: Scheduler, pool: FakePool, now: float, problem=POINT_MASS, **options) -> tuple[Reply, int, dict]:
    reply = Reply()
    assert s.admit(reply, make_request(problem, **options)) is None
    s._take_intake()
    s._dispatch(now)
    pid, job_id, job, _ = pool.assigned[-1]
    return reply, job_id, job


def _done(s: Scheduler, pool: FakePool, job_id: int, warm: bytes | None = None) -> None:
    worker = next(w for w in pool.workers() if w.job_id == job_id)
    worker.state, worker.job_id = "idle", None
    s._on_event(WorkerEvent("done", 0, pid=worker.pid, job_id=job_id,
                            result=WorkerResult(True, b"sol", warm=warm, elapsed=0.1, status="optimal")))


def _extra(reply: Reply) -> dict:
    ((kind, _payload, _enc, attachment),) = reply.replies
    assert kind == "ok"
    return json.loads(attachment)["extra"]


def test_an_answer_is_kept_under_its_request_id_and_a_re_plan_that_names_it_gets_it():
    """The worker's packed point is kept under the answered request's id; a later request naming
    it is dispatched with exactly those bytes and its reply says ``used``; one naming an id this
    instance never answered goes out cold and says ``unknown``; a request naming none says
    nothing.  Rules out a warm start lost between answer and re-plan, sent to the wrong request,
    or a missing one failing the request."""
    s, pool = _scheduler()
    first, tid, job = _ask(s, pool, 0.0, request_id="a")
    assert job.keep_warm is True and job.warm_start is None
    _done(s, pool, tid, b"point-a")
    assert "warm_start" not in _extra(first)
    again, tid, job = _ask(s, pool, 1.0, request_id="b", warm_start="a", warm_token=_extra(first)["warm_token"])
    assert job.warm_start == b"point-a"
    _done(s, pool, tid, b"point-b")
    assert _extra(again)["warm_start"] == USED
    stray, tid, job = _ask(s, pool, 2.0, request_id="c", warm_start="nobody")
    assert job.warm_start is None
    _done(s, pool, tid)
    assert _extra(stray)["warm_start"] == UNKNOWN
    assert s.snapshot()["warm_starts"]["entries"] == 2  # a and b; c's worker sent no point


def test_a_store_of_no_entries_asks_workers_for_nothing():
    """Rules out workers packing every answer for a store that keeps none."""
    s, pool = _scheduler(warm_starts=0)
    reply, tid, job = _ask(s, pool, 0.0, request_id="a")
    assert job.keep_warm is False
    _done(s, pool, tid, b"point-a")
    _, _, job = _ask(s, pool, 1.0, request_id="b", warm_start="a")
    assert job.warm_start is None


def test_a_re_plan_of_a_many_start_problem_is_one_job_from_the_warm_start():
    """solver.starts = 3 on 2 workers: a first query fans its starts out; a re-plan that names a
    kept answer is one job starting from that answer's point (its starts chose it: they are not
    re-run), and its own point is kept.  Rules out re-running the starts of a re-plan."""
    s, pool = _scheduler(workers=2)
    first, tid, _ = _ask(s, pool, 0.0, request_id="a")
    _done(s, pool, tid, b"point-a")
    data = dict(POINT_MASS, solver={"starts": 3})
    reply = Reply()
    assert s.admit(reply, make_request(data, request_id="b", warm_start="a",
                                       warm_token=_extra(first)["warm_token"])) is None
    s._take_intake()
    s._dispatch(1.0)
    assert len(pool.assigned) == 2 and not s._fanouts  # the first query's job and this one, whole
    part, job = pool.assigned[-1][1], pool.assigned[-1][2]
    assert job.warm_start == b"point-a" and job.keep_warm is True
    worker = next(w for w in pool.workers() if w.job_id == part)
    worker.state, worker.job_id = "idle", None
    s._on_event(WorkerEvent("done", 0, pid=worker.pid, job_id=part,
                            result=WorkerResult(True, b"answer", status="optimal", warm=b"point-b", elapsed=0.1)))
    assert _extra(reply)["warm_start"] == USED
    assert s._warm.get(("b", _extra(reply)["warm_token"])) == b"point-b"


# --- the worker job -----------------------------------------------------------------------------

def test_the_worker_job_returns_its_point_and_starts_from_a_given_one(pendulum_first):
    """``keep_warm`` brings the answer's packed point back; a job given it as ``warm_start``
    solves the neighbour in the iterations of ``planner.solve(..., warm_start=)``, to the same
    optimum.  Rules out a worker that drops the point either way."""
    problem = parse_problem(PENDULUM)
    first = solve_job(WorkerJob(problem, request_id="a", keep_warm=True))
    assert first.ok and unpack(first.warm).multipliers is not None
    again = solve_job(WorkerJob(parse_problem(moved(PENDULUM)), request_id="b", warm_start=first.warm))
    body = again.body
    assert again.ok and again.warm is None  # not asked for
    direct = planner.solve(moved(PENDULUM), warm_start=pendulum_first)
    answer = Solution.from_json(body)
    assert answer.stats.iterations == direct.stats.iterations
    assert answer.objective == pytest.approx(direct.objective, rel=1e-9)


def test_a_warm_start_of_another_model_is_bad_request_naming_warm_start(pendulum_first):
    """Rules out a mismatched warm start crashing the worker or being silently ignored."""
    result = solve_job(WorkerJob(parse_problem(POINT_MASS), request_id="x", warm_start=pack(pendulum_first)))
    err = ServiceError.from_bytes(result.body)
    assert not result.ok and err.field == "warm_start" and err.code == ErrorCode.BAD_REQUEST.value
