"""The scheduler's admission, budget and deadline rules, driven step by step with a stand-in pool.

No Zenoh, no processes, no thread: the tests call the scheduler's steps (``admit``,
``_take_intake``, ``_dispatch``, ``_expire``, ``_on_event``, ``_shutdown_step``) with explicit
monotonic instants, so every rule of ``service/scheduler.py``'s docstring is checked at its exact
boundary (a deadline that is due now, a memory figure at exactly 90 % of the limit).  Each test
says which wrong answer it rules out.
"""

from __future__ import annotations

import json
import math
import time
from types import SimpleNamespace

import pytest

from planner.problem import parse_problem
from planner.results.solution import Status
from service.config import ServiceConfig
from service.limits import RequestLimits, estimate_memory
from service.pool import WorkerEvent, WorkerPool, _Worker
from service.protocol import ErrorCode, ServiceError, decode_reply
from service.jobs import JobDone, JobOrder, WorkerJob, WorkerResult
from service.worker import out_of_memory, solve_job
from service.scheduler import (ANSWER_SLACK, ANSWER_SLACK_FRACTION, MEMORY_SAMPLE_PERIOD, OOM_FRACTION,
                               PACKAGING_RESERVE_MAX, Scheduler)
from tests.service.support import POINT_MASS, FakePool, Reply

GiB = 1024 ** 3


def _scheduler(workers=1, max_queue=0, grace=10.0, **limits) -> tuple[Scheduler, FakePool]:
    pool = FakePool(workers)
    config = ServiceConfig(instance="unit", workers=workers, max_queue=max_queue, hard_timeout_grace=grace,
                           limits=RequestLimits(**limits))
    return Scheduler(config, "unit", pool), pool


def _payload(deadline=None, wall=None, request_id="r", **changes) -> bytes:
    problem = json.loads(json.dumps(POINT_MASS))
    if wall is not None:
        problem["solver"] = {"max_wall_time": wall}
    for key, value in changes.items():
        section, name = key.split("__")
        problem.setdefault(section, {})[name] = value
    data = {"problem": problem, "request_id": request_id}
    if deadline is not None:
        data["deadline"] = deadline
    return json.dumps(data).encode()


def _admitted(s: Scheduler, payload: bytes, received: float) -> Reply:
    """Admit one query as if it arrived at ``received`` (monotonic) and parse it."""
    reply = Reply()
    assert s.admit(reply, payload) is None
    s._intake[-1].received = received
    s._take_intake()
    return reply


# --- admission -------------------------------------------------------------------------------------

def test_admission_takes_workers_plus_queue_and_a_finished_request_frees_its_slot():
    """Capacity is ``workers + max_queue``: 2 + 1 admitted, the 4th refused naming the count, and
    one answer later a slot is free again.  Rules out an off-by-one capacity (``>`` for ``>=``), a
    slot never released, and counting a refused query as in flight."""
    s, _ = _scheduler(workers=2, max_queue=1)
    replies = [Reply() for _ in range(3)]
    assert [s.admit(r, b"{}") for r in replies] == [None, None, None]
    reason = s.admit(Reply(), b"{}")
    assert reason is not None and reason.startswith("3 requests in flight (workers 2 + queue 1)")
    assert s.load() == {"in_flight": 3, "capacity": 3, "workers": 2}
    s._take_intake()  # b"{}" is not a request: each is answered BAD_REQUEST, its slot freed
    assert all(r.error.code == "BAD_REQUEST" for r in replies)
    assert s.load()["in_flight"] == 0 and s.admit(Reply(), b"{}") is None
    assert s.snapshot()["counts"] == {"BAD_REQUEST": 3} and s.snapshot()["queue_depth"] == 1


def test_a_closing_instance_admits_nothing():
    """Rules out admitting during the drain (the query would never be solved)."""
    s, _ = _scheduler(workers=1, max_queue=5)
    s.stop_admitting()
    assert s.admit(Reply(), b"{}") == "this instance is shutting down"
    assert s.load()["in_flight"] == 0 and s.snapshot()["state"] == "stopping"


def test_a_urdf_path_and_an_unknown_model_are_refused_before_queueing():
    """The server reads no files named by a request, and an unknown model is UNKNOWN_MODEL naming
    ``model.name``, both answered with the request's own id.  Rules out queueing them for a worker."""
    s, pool = _scheduler()
    urdf = _admitted(s, _payload(request_id="u1", model__urdf="/etc/passwd"), 0.0)
    unknown = _admitted(s, _payload(request_id="u2", model__name="warp_drive"), 0.0)
    assert (urdf.error.code, urdf.error.field, urdf.error.request_id) == ("BAD_REQUEST", "model.urdf", "u1")
    assert urdf.error.retryable is False and urdf.error.reason.startswith("the service reads no files: send the URDF")
    assert (unknown.error.code, unknown.error.field, unknown.error.request_id) == ("UNKNOWN_MODEL", "model.name", "u2")
    assert "point_mass" in unknown.error.reason and unknown.error.instance == "unit"
    assert not s._pending and not pool.assigned


# --- the budget of a solve -------------------------------------------------------------------------

@pytest.mark.parametrize("deadline, wall, budget, field", [
    (None, None, 300.0, "solver.max_wall_time"),  # the server's cap alone
    (None, 7.0, 7.0, "solver.max_wall_time"),     # the request's own wall time
    (20.0, 7.0, 7.0, "solver.max_wall_time"),     # its wall time ends before its deadline
    (9.0, 7.5, 6.0, "deadline"),                  # 3 s spent queued: 6 s of the deadline are left
    (9.0, None, 6.0, "deadline"),
    (3.0005, None, 1e-3, "deadline"),             # almost nothing left: the 1 ms floor
])
def test_the_budget_is_the_smallest_of_the_cap_the_wall_time_and_what_is_left_of_the_deadline(
        deadline, wall, budget, field):
    """Received at t = 100, dispatched at t = 103.  The worker is told to stop ``reserve`` =
    min(1 s, 10 % of the budget) before it ends, the scheduler answers TIMEOUT itself at 1.05 x
    budget + 30 ms, and the worker is killed ``grace`` after the budget.  Rules out a budget that
    ignores the time spent queued, the request's wall time, or the server's cap, and a kill
    that comes before the worker's own answer is due."""
    s, pool = _scheduler(grace=4.0)
    _admitted(s, _payload(deadline=deadline, wall=wall), received=100.0)
    task = s._pending[0]
    s._dispatch(103.0)
    ((pid, task_id, job, hard),) = pool.assigned
    assert task.budget == pytest.approx(budget, rel=1e-12) and task.budget_field == field
    reserve = min(PACKAGING_RESERVE_MAX, 0.1 * budget)
    assert job.deadline_at == pytest.approx(103.0 + budget - reserve, rel=1e-12)
    assert job.problem.solver.max_wall_time == pytest.approx(budget, rel=1e-12)
    assert job.problem.solver.print_level == 0
    assert task.answer_by == pytest.approx(103.0 + budget * (1 + ANSWER_SLACK_FRACTION) + ANSWER_SLACK, rel=1e-12)
    assert hard == pytest.approx(103.0 + budget + 4.0, rel=1e-12)
    assert job.deadline_at < 103.0 + budget < min(task.answer_by, hard)
    assert (pid, task_id, task.dispatched, task.worker_pid) == (1000, task.query_id, 103.0, 1000)
    assert job.request_id == "r" and job.max_horizon == 600.0 and job.samples_capped is False
    assert job.size_field == estimate_memory(task.request.problem)[1] == "transcription.N"


def test_returned_samples_are_capped_at_the_service_limit_and_the_worker_is_told():
    """A request asking for more samples than the service returns gets the service's limit, and
    the job says it was capped (the worker then names the limit in its TOO_LARGE).  Rules out
    sending the request's own ``max_samples`` on, or not flagging the cap."""
    s, pool = _scheduler(max_queue=1, max_samples=500)
    _admitted(s, _payload(output__max_samples=600), 0.0)
    _admitted(s, _payload(output__max_samples=500), 0.0)
    s._dispatch(0.0)
    pool._workers[0].state = "idle"
    s._dispatch(0.0)
    (_, _, first, _), (_, _, second, _) = pool.assigned
    assert first.problem.output.max_samples == 500 and first.samples_capped is True
    assert second.problem.output.max_samples == 500 and second.samples_capped is False


def test_queued_requests_go_to_the_worker_idle_the_longest_in_arrival_order():
    """Two idle workers (idle since t = 0 and t = 1), three queued requests: the first two go out
    in order, the first to the worker idle the longest; the third waits.  Rules out serving the
    queue out of order, or dispatching more tasks than there are idle workers."""
    s, pool = _scheduler(workers=2, max_queue=5)
    for rid in ("a", "b", "c"):
        _admitted(s, _payload(request_id=rid), 0.0)
    s._dispatch(1.0)
    assert [(pid, job.request_id) for pid, _, job, _ in pool.assigned] == [(1000, "a"), (1001, "b")]
    assert [t.request_id for t in s._pending] == ["c"] and set(s._running) == {1, 2}


# --- deadlines ---------------------------------------------------------------------------------------

def test_a_request_whose_deadline_passes_in_the_queue_is_answered_timeout_retryable_at_the_deadline():
    """Deadline 2 s from receipt at t = 10: still queued at t = 11.999, answered at t = 12 exactly
    (TIMEOUT naming ``deadline``, retryable: another instance may have room).  Rules out expiring
    late (``<`` for ``<=``) or early, and a non-retryable queue timeout."""
    s, _ = _scheduler(workers=1)
    s.pool._workers[0].state = "busy"
    reply = _admitted(s, _payload(deadline=2.0), received=10.0)
    assert s._pending[0].deadline_at == 12.0
    s._expire(11.999)
    assert not reply.done
    assert s._timer(11.0) == pytest.approx(MEMORY_SAMPLE_PERIOD)  # a busy worker: sample its memory soon
    s.pool._workers[0].state = "idle"
    assert s._timer(11.8) == pytest.approx(0.2)  # the deadline is the next thing due
    s.pool.respawn_at = 11.85
    assert s._timer(11.8) == pytest.approx(0.05)  # a worker replacement due first
    s.pool.respawn_at = None
    s._expire(12.0)
    err = reply.error
    assert (err.code, err.field, err.retryable, err.request_id) == ("TIMEOUT", "deadline", True, "r")
    assert "2 s passed while the request waited" in err.reason
    assert not s._pending and s.load()["in_flight"] == 0


def test_a_solve_that_overruns_is_answered_timeout_then_its_worker_is_killed_at_the_grace(caplog):
    """Budget 5 s (the request's wall time) from t = 0: no answer before ``answer_by``; at
    ``answer_by`` TIMEOUT naming ``solver.max_wall_time``, not retryable (the same request would
    overrun anywhere); at the hard deadline (5 + 3 s) the worker is killed, once.  The worker's late
    result is then dropped, not sent as a second answer.  Rules out a scheduler that waits for
    the worker forever, kills it at the budget (before its own timeout answer can arrive), or
    answers twice."""
    s, pool = _scheduler(grace=3.0)
    reply = _admitted(s, _payload(wall=5.0), received=0.0)
    s._dispatch(0.0)
    task = s._running[1]
    s._expire(task.answer_by - 1e-6)
    assert not reply.done
    assert s._timer(task.answer_by - 0.01) == pytest.approx(0.01, abs=1e-9)
    s._expire(task.answer_by)
    err = reply.error
    assert (err.code, err.field, err.retryable) == ("TIMEOUT", "solver.max_wall_time", False)
    assert "5 s budget" in err.reason and not s._running
    s._expire(7.999)
    assert pool.killed == []
    assert s._timer(7.9) == pytest.approx(0.1)  # the hard deadline is the next thing due
    s._expire(8.0)
    assert pool.killed == [1000]
    s._expire(9.0)
    assert pool.killed == [1000]
    with caplog.at_level("INFO", logger="service.scheduler"):
        s._on_event(WorkerEvent("done", 0, pid=1000, job_id=1,
                                result=WorkerResult(True, b"late", status="timeout", elapsed=5.25)))
    assert len(reply.replies) == 1
    assert "task 1: late result from worker 1000 dropped (result=ok status=timeout solve_s=5.250)" in caplog.text


def test_a_killed_worker_whose_task_is_still_running_answers_that_task_timeout():
    """A long budget and a short grace: 5 % of 100 s is more than the 2 s grace, so the hard
    deadline (102 s) comes before ``answer_by`` (105.03 s).  At 102 s the worker is killed and its
    task answered TIMEOUT naming the grace.  Rules out killing a worker and leaving its querier
    without an answer."""
    s, pool = _scheduler(grace=2.0)
    reply = _admitted(s, _payload(wall=100.0), received=0.0)
    s._dispatch(0.0)
    assert s._running[1].answer_by > 102.0
    s._expire(101.999)
    assert not reply.done and pool.killed == []
    s._expire(102.0)
    err = reply.error
    assert (err.code, err.field, err.retryable) == ("TIMEOUT", "solver.max_wall_time", False)
    assert err.reason == ("the solve was still running 2 s after its time budget ran out; its worker was killed "
                          "and is being replaced") and pool.killed == [1000]


def test_a_result_in_time_is_the_answer_with_its_times():
    """The reply carries the queue wait, the solve time, the worker and the load *after* this
    answer (the client weighs instances by it).  Rules out losing a worker's answer or its
    metadata, and a reported load that still counts the request being answered."""
    s, _ = _scheduler(workers=1, max_queue=1)
    reply = _admitted(s, _payload(wall=5.0, request_id="in-time"), received=1.0)
    s._dispatch(1.25)
    s._on_event(WorkerEvent("done", 0, pid=1000, job_id=1,
                            result=WorkerResult(True, b"solution", elapsed=0.5, status="optimal")))
    ((kind, payload, encoding, attachment),) = reply.replies
    meta = json.loads(attachment)
    assert (kind, payload, encoding) == ("ok", b"solution", "application/json")
    assert meta["request_id"] == "in-time" and meta["queued_s"] == 0.25 and meta["solve_s"] == 0.5
    assert meta["instance"] == "unit"
    assert meta["worker"] == 1000 and meta["extra"]["status"] == "optimal"
    assert meta["extra"]["load"] == {"in_flight": 0, "capacity": 2, "workers": 1}
    assert s.snapshot()["counts"] == {"solved": 1}  # what health reports


@pytest.mark.parametrize("fraction, code, retryable", [(OOM_FRACTION, "TOO_LARGE", False),
                                                        (OOM_FRACTION - 0.01, "INTERNAL", True)])
def test_a_worker_death_is_out_of_memory_from_90_percent_of_its_limit(fraction, code, retryable):
    """At exactly 90 % of the limit the death is TOO_LARGE (the request would exhaust any worker),
    below it a retryable INTERNAL error.  Rules out a strict ``>`` and swapped retryability."""
    s, _ = _scheduler(max_worker_memory=2 * GiB)
    reply = _admitted(s, _payload(), received=0.0)
    s._dispatch(0.0)
    s._on_event(WorkerEvent("died", 0, pid=1000, job_id=1, memory=math.ceil(fraction * 2 * GiB),
                            message="worker process 1000 was killed by SIGKILL"))
    err = reply.error
    assert (err.code, err.retryable) == (code, retryable)
    assert err.field == ("transcription.N" if code == "TOO_LARGE" else None)
    if code == "TOO_LARGE":
        assert err.reason.startswith("worker process 1000 was killed by SIGKILL at 1.80 GiB of its 2.00 GiB memory limit")


def test_a_job_error_is_the_answer_and_its_traceback_is_logged(caplog):
    """An INTERNAL error from the job: the querier gets that error body; the traceback goes to the
    log, not to the querier.  A worker that could not start is logged with its reason.  Rules out
    losing the error, or crashing the scheduler on the traceback."""
    s, _ = _scheduler()
    reply = _admitted(s, _payload(request_id="bug"), received=0.0)
    s._dispatch(0.0)
    body = ServiceError(ErrorCode.INTERNAL, None, "internal error: ZeroDivisionError", retryable=False).to_bytes()
    with caplog.at_level("INFO", logger="service.scheduler"):
        s._on_event(WorkerEvent("done", 0, pid=1000, job_id=1,
                                result=WorkerResult(False, body, traceback="Traceback: the frames")))
        s._on_event(WorkerEvent("fatal", 0, pid=1000, message="ImportError: no plugin"))
    err = reply.error
    assert (err.code, err.reason, err.request_id, err.instance) == ("INTERNAL", "internal error: ZeroDivisionError",
                                                                    "bug", "unit")
    assert "request bug failed in worker 1000:\nTraceback: the frames" in caplog.text
    assert "worker 0 could not start: ImportError: no plugin" in caplog.text


def test_the_drain_answers_the_queue_busy_and_running_solves_internal_when_it_ends():
    """Shutting down with one solve running and one queued: the queued one is answered BUSY at
    once (retryable elsewhere), the running one may finish until the drain ends, then it is
    answered INTERNAL (retryable).  Rules out dropping queued requests and cutting running
    solves before the drain timeout."""
    s, _ = _scheduler(workers=1, max_queue=1)
    running = _admitted(s, _payload(request_id="run"), received=0.0)
    s._dispatch(0.0)
    queued = _admitted(s, _payload(request_id="wait"), received=0.0)
    s.stop_admitting()
    s._shutdown_at = 10.0
    assert s._shutdown_step(9.999) is False
    assert (queued.error.code, queued.error.retryable) == ("BUSY", True) and not running.done
    assert s._shutdown_step(10.0) is True
    assert (running.error.code, running.error.retryable) == ("INTERNAL", True)
    assert s.load()["in_flight"] == 0


# --- the worker's side of the deadline and the limits ------------------------------------------------

def test_the_deadline_reaches_the_solver_in_the_worker_job():
    """The same problem solved by the worker's job with no deadline is optimal; with a deadline
    that has already passed it is answered (``ok``) with status timeout: the solve itself stopped,
    the answer still came.  Rules out a job that ignores ``deadline_at`` (only the scheduler giving
    up), or one that turns the timeout into an error without a solution."""
    problem = parse_problem(POINT_MASS)
    result = solve_job(WorkerJob(problem, request_id="free"))
    assert (result.ok, result.status) == (True, "optimal")
    result = solve_job(WorkerJob(problem, request_id="late", deadline_at=time.monotonic()))
    assert (result.ok, result.status) == (True, "timeout")
    assert decode_reply(result.body, "json").status is Status.TIMEOUT


@pytest.mark.parametrize("max_horizon, refused", [(0.999, True), (1.0, False), (None, False)])
def test_a_motion_longer_than_the_service_horizon_is_too_large_naming_the_limits(max_horizon, refused):
    """The 1 s motion against a 0.999 s limit is TOO_LARGE (not retryable, naming ``limits``: the
    retimed duration comes from the limits); at exactly 1 s, or with no limit, it is the answer.
    Rules out ``>=`` for ``>`` and a check that is never made."""
    result = solve_job(WorkerJob(parse_problem(POINT_MASS), request_id="h", max_horizon=max_horizon))
    if refused:
        err = ServiceError.from_bytes(result.body)
        assert (result.ok, err.code, err.field, err.retryable, err.request_id) == (False, "TOO_LARGE", "limits", False, "h")
        assert "lasts 1 s, above this service's limit of 0.999 s" in err.reason
    else:
        assert (result.ok, result.status) == (True, "optimal")


@pytest.mark.parametrize("capped, code", [(True, "TOO_LARGE"), (False, "BAD_REQUEST")])
def test_too_many_samples_is_too_large_only_when_the_service_capped_them(capped, code):
    """1 s at dt = 1 ms with ``max_samples = 100``: the request's own cap is its BAD_REQUEST; a cap
    the service imposed is TOO_LARGE naming the service's limit.  Rules out blaming the caller for
    the service's cap and the reverse."""
    problem = parse_problem({**POINT_MASS, "output": {"dt": 0.001, "max_samples": 100}})
    result = solve_job(WorkerJob(problem, request_id="s", samples_capped=capped))
    err = ServiceError.from_bytes(result.body)
    assert (result.ok, err.code, err.field, err.retryable) == (False, code, "output.dt", False)
    assert ("the service's limit of returned samples" in err.reason) is capped


def test_out_of_memory_is_a_memory_error_or_a_cpp_bad_alloc_only():
    """Rules out taking every RuntimeError for an allocation failure (a non-retryable TOO_LARGE
    and a worker restart for an ordinary bug)."""
    assert out_of_memory(MemoryError()) and out_of_memory(RuntimeError("std::bad_alloc"))
    assert not out_of_memory(RuntimeError("Error in Function::call")) and not out_of_memory(ValueError("x"))


class _Conn:
    def __init__(self, messages) -> None:
        self.messages = list(messages)

    def poll(self):
        return bool(self.messages)

    def recv(self):
        return self.messages.pop(0)


def _pool_worker(messages):
    pool = WorkerPool(1)
    worker = _Worker(index=0, process=None, conn=_Conn(messages), state="idle", pid=42, ready=True)
    pool._workers[0] = worker
    return pool, worker


@pytest.mark.parametrize("exiting, state", [(False, "idle"), (True, "retiring")])
def test_a_result_clears_the_workers_hard_deadline_and_a_stale_one_is_ignored(exiting, state):
    """``assign`` arms the hard deadline; a ``done`` for another task (a late result of a task
    the scheduler gave up on) leaves it armed and reports nothing; the task's own ``done`` clears
    it and frees the worker (``retiring`` when the worker said it exits next).  Rules out a stale
    result freeing a busy worker, and a hard deadline left armed after the answer (a later kill
    of an idle worker)."""
    result = WorkerResult(True, b"mine", elapsed=0.1, exiting=exiting)
    pool, worker = _pool_worker([])
    sent = []
    worker.conn.send = sent.append
    job = WorkerJob(parse_problem(POINT_MASS), request_id="r7")
    pool.assign(worker, 7, job, request_id="r7", hard_deadline=123.0)
    assert (worker.state, worker.job_id, worker.request_id, worker.hard_deadline) == ("busy", 7, "r7", 123.0)
    assert sent == [JobOrder(7, job)]
    worker.conn.messages = [JobDone(6, WorkerResult(True, b"stale"))]
    assert pool._drain(worker) == [] and worker.state == "busy" and worker.hard_deadline == 123.0
    worker.conn.messages = [JobDone(7, result)]
    (event,) = pool._drain(worker)
    assert (event.kind, event.job_id, event.result, event.pid) == ("done", 7, result, 42)
    assert (worker.state, worker.job_id, worker.hard_deadline, worker.jobs_done) == (state, None, None, 1)


def test_kill_forgets_the_task_so_its_death_is_not_reported_twice():
    """The scheduler answers a killed worker's task itself; the pool's ``died`` event must then
    carry no task.  Rules out a second (INTERNAL) answer to a request already answered TIMEOUT."""
    killed = []
    pool, worker = _pool_worker([])
    worker.process = SimpleNamespace(kill=lambda: killed.append(True))
    worker.state, worker.job_id = "busy", 9
    pool.kill(worker)
    assert (worker.state, worker.job_id, killed) == ("killed", None, [True])


def test_a_broken_pipe_of_an_exited_worker_marks_it_dead():
    """Rules out a worker whose pipe broke (it exited) left in a state that is neither dead nor
    busy: it would never be buried and replaced."""
    class Broken(_Conn):
        def recv(self):
            raise EOFError

    pool, worker = _pool_worker([])
    worker.conn = Broken(["anything"])
    worker.state = "busy"
    worker.process = SimpleNamespace(join=lambda timeout: None, is_alive=lambda: False)
    assert pool._drain(worker) == [] and worker.state == "dead"


def test_the_worker_job_encodes_the_answer_as_the_request_asked():
    """A binary request gets the binary encoding (not JSON), decoding to the same answer.  Rules
    out a job that ignores the request's encoding."""
    problem = parse_problem(POINT_MASS)
    as_json = solve_job(WorkerJob(problem, request_id="j", encoding="json")).body
    as_binary = solve_job(WorkerJob(problem, request_id="b", encoding="binary")).body
    assert as_binary != as_json and not as_binary.startswith(b"{")
    assert decode_reply(as_binary, "binary").objective == pytest.approx(decode_reply(as_json, "json").objective,
                                                                         rel=1e-9)


# --- solver.starts fanned out over the pool (service/fanout.py) -------------------------------------

def _free(pool: FakePool, pid: int) -> None:
    """The stand-in worker ``pid`` reported its part: it is idle again (the real pool does this)."""
    worker = next(w for w in pool.workers() if w.pid == pid)
    worker.state, worker.job_id = "idle", None
    worker.since = time.monotonic() + pid  # idle the shortest: the others go first


def _part_done(s: Scheduler, pool: FakePool, part, body=b"run", result="ok", status="optimal") -> None:
    pid = next(w.pid for w in pool.workers() if w.job_id == part)
    _free(pool, pid)
    s._on_event(WorkerEvent("done", 0, pid=pid, job_id=part, result=WorkerResult(result == "ok", body, status=status)))


def _parts(pool: FakePool) -> list:
    return [a[1] for a in pool.assigned]


def test_a_starts_query_goes_out_as_one_part_per_start_then_one_gather_of_every_result():
    """starts = 3 on 2 workers: starts 0 and 1 go out at once, start 2 to the first worker free,
    then one gather part carries the three results in start order; its answer is the reply, and
    the query's two admission slots are freed.  Rules out solving the K starts on one worker, a
    gather before every start reported, and results out of order."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(wall=20.0, solver__starts=3), received=0.0)
    assert s.load()["in_flight"] == 2  # min(K, max_held(2) = 2)
    s._dispatch(0.0)
    assert _parts(pool) == [(1, 0), (1, 1)]
    jobs = [a[2] for a in pool.assigned]
    assert [j.start for j in jobs] == [0, 1]
    assert jobs[0].deadline_at == pytest.approx(20.0 - 2 * PACKAGING_RESERVE_MAX)  # the starts' planner stops
    _part_done(s, pool, (1, 1), body=b"one")
    s._dispatch(1.0)
    assert _parts(pool)[-1] == (1, 2)
    _part_done(s, pool, (1, 2), body=b"two")
    s._dispatch(2.0)
    assert len(pool.assigned) == 3 and not reply.done  # start 0 is still out
    _part_done(s, pool, (1, 0), body=b"zero")
    s._dispatch(3.0)
    part, job = pool.assigned[-1][1], pool.assigned[-1][2]
    assert part == (1, -1) and job.runs == [b"zero", b"one", b"two"]
    assert job.elapsed == 3.0 and job.deadline_at == pytest.approx(20.0 - PACKAGING_RESERVE_MAX)
    _part_done(s, pool, (1, -1), body=b"answer")
    ((kind, payload, _, attachment),) = reply.replies
    assert (kind, payload) == ("ok", b"answer")
    assert json.loads(attachment)["extra"]["load"]["in_flight"] == 0 and s.load()["in_flight"] == 0


def test_a_starts_query_counts_at_admission_for_the_workers_it_may_hold():
    """2 workers + queue 1 = 3 slots: a starts = 8 query takes 2 (the most it may hold), one more
    query fits, a third is BUSY.  Rules out a fan-out counted as one request (the instance would
    advertise free capacity while every worker is taken)."""
    s, _ = _scheduler(workers=2, max_queue=1)
    _admitted(s, _payload(solver__starts=8), received=0.0)
    _admitted(s, _payload(request_id="b"), received=0.0)
    assert s.load()["in_flight"] == 3
    assert "3 requests in flight" in s.admit(Reply(), _payload(request_id="c"))


def test_another_query_gets_the_next_free_worker_before_more_starts():
    """While a starts = 8 query holds both workers, a second client's query takes the first
    worker free (it holds none), and the fan-out's next start waits for the next one.  Rules out
    a many-start query starving other clients until all its starts ran."""
    s, pool = _scheduler(workers=2, max_queue=4)
    fan = _admitted(s, _payload(solver__starts=8, request_id="fan"), received=0.0)
    s._dispatch(0.0)
    other = _admitted(s, _payload(request_id="other"), received=0.5)
    s._dispatch(0.5)
    assert _parts(pool) == [(1, 0), (1, 1)]  # no worker free yet
    _part_done(s, pool, (1, 0))
    s._dispatch(1.0)
    assert _parts(pool)[-1] == 2  # the other query, not start 2
    _part_done(s, pool, (1, 1))
    s._dispatch(1.5)
    assert _parts(pool)[-1] == (1, 2)
    s._on_event(WorkerEvent("done", 0, pid=pool.assigned[2][0], job_id=2, result=WorkerResult(True, b"x")))
    assert other.done and not fan.done


def test_a_deadline_mid_fan_out_answers_the_best_of_the_finished_starts():
    """Deadline 10 s, starts = 3 on 2 workers: start 0 reports, starts 1 and 2 are still out when
    the starts' time ends (1 s reserve before the end): they are listed as timeout and the gather
    part gets the first worker free, with start 0's result.  A start reporting later is dropped.
    Rules out waiting for every start past the deadline and answering TIMEOUT with results in hand."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(deadline=10.0, solver__starts=3), received=0.0)
    s._dispatch(0.0)
    _part_done(s, pool, (1, 0), body=b"zero")
    s._dispatch(5.0)
    assert _parts(pool)[-1] == (1, 2)
    s._expire(8.999)
    assert s._fanouts[1].state == "starts"
    s._expire(9.0)
    assert s._fanouts[1].state == "gather" and not reply.done
    _part_done(s, pool, (1, 2))  # late: its worker is free, its result is not used
    s._dispatch(9.05)
    part, job = pool.assigned[-1][1], pool.assigned[-1][2]
    assert part == (1, -1) and job.runs[0] == b"zero"
    assert [(r.status, r.reason) for r in job.runs[1:]] == [("timeout", "not finished by the deadline")] * 2


def test_a_fan_out_without_any_result_by_the_deadline_is_answered_timeout():
    """No start reported when the starts' time ends: TIMEOUT naming the deadline, not a gather of
    nothing.  Rules out a gather part with no result (it could not make an answer)."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(deadline=10.0, solver__starts=3), received=0.0)
    s._dispatch(0.0)
    s._expire(9.0)
    assert (reply.error.code, reply.error.field) == ("TIMEOUT", "deadline") and s.load()["in_flight"] == 0
    assert "no start of solver.starts = 3 finished" in reply.error.reason


def test_a_dead_worker_loses_only_its_start_and_when_every_start_dies_the_answer_is_internal():
    """A worker killed during a fan-out: its start is listed as an error naming the death, the
    other starts go on and are gathered.  When every start's worker dies, the answer is the
    death's retryable INTERNAL error.  Rules out one death failing the whole query, and a hang."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(solver__starts=2), received=0.0)
    s._dispatch(0.0)
    _free(pool, 1001)
    s._on_event(WorkerEvent("died", 1, pid=1001, job_id=(1, 1), message="worker process 1001 was killed by SIGKILL"))
    assert not reply.done
    _part_done(s, pool, (1, 0), body=b"zero")
    s._dispatch(1.0)
    runs = pool.assigned[-1][2].runs
    assert runs[0] == b"zero" and (runs[1].status, runs[1].reason) == (
        "error", "lost: worker process 1001 was killed by SIGKILL")
    s2, pool2 = _scheduler(workers=2, max_queue=2)
    reply2 = _admitted(s2, _payload(solver__starts=2), received=0.0)
    s2._dispatch(0.0)
    for pid, part in ((1000, (1, 0)), (1001, (1, 1))):
        _free(pool2, pid)
        s2._on_event(WorkerEvent("died", 0, pid=pid, job_id=part, message=f"worker process {pid} died"))
    assert (reply2.error.code, reply2.error.retryable) == ("INTERNAL", True)
    assert reply2.error.reason.startswith("worker process 1000 died")


def test_a_bad_field_reported_by_one_start_is_the_answer_and_the_other_starts_are_dropped():
    """A start that says the request is wrong (a field error, not an internal failure) answers
    the query: every start would say the same.  Rules out solving on and a double answer."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(solver__starts=2), received=0.0)
    s._dispatch(0.0)
    bad = ServiceError(ErrorCode.BAD_REQUEST, "limits.tau_max", "wrong length", retryable=False)
    _part_done(s, pool, (1, 0), body=bad.to_bytes(), result="error")
    assert (reply.error.code, reply.error.field) == ("BAD_REQUEST", "limits.tau_max")
    _part_done(s, pool, (1, 1))  # late, dropped
    assert len(reply.replies) == 1 and s.load()["in_flight"] == 0


def test_the_drain_sends_no_more_starts_and_gathers_those_out():
    """Shutting down during a fan-out: starts not sent are listed as not begun, the starts out
    may finish, their gather part still runs and answers.  Rules out a fan-out left unanswered
    or cut before the drain ends."""
    s, pool = _scheduler(workers=2, max_queue=2)
    reply = _admitted(s, _payload(solver__starts=4), received=0.0)
    s._dispatch(0.0)
    s.stop_admitting()
    s._shutdown_at = 10.0
    _part_done(s, pool, (1, 0), body=b"zero")
    assert s._shutdown_step(1.0) is False
    assert len(pool.assigned) == 2  # no start 2
    _part_done(s, pool, (1, 1), body=b"one")
    assert s._shutdown_step(2.0) is False
    part, job = pool.assigned[-1][1], pool.assigned[-1][2]
    assert part == (1, -1) and job.runs[:2] == [b"zero", b"one"]
    assert {r.reason for r in job.runs[2:]} == {"not begun: the instance is shutting down"}
    _part_done(s, pool, (1, -1), body=b"answer")
    assert reply.replies[0][:2] == ("ok", b"answer") and s._shutdown_step(2.5) is True
