"""The service's worker pool with stand-in jobs (no Zenoh, no solver): results, deaths, respawns."""

from __future__ import annotations

import json
import os
import signal
import time
from multiprocessing.connection import wait

import pytest

from service.config import ServiceConfig
from service.jobs import WorkerJob, WorkerResult
from service.limits import RequestLimits
from service.protocol import ServiceError
from service.scheduler import Scheduler
from service.server import WorkerEvent, WorkerPool
from tests.service.support import POINT_MASS

pytestmark = pytest.mark.timeout(90)

JOB = "tests.service.test_pool:stand_in_job"


def stand_in_job(task):
    """A worker job for these tests: sleep, then echo, raise, exit or eat memory as the task says
    (a dict of test switches sent by the tests themselves, or a WorkerJob sent by the scheduler)."""
    if not isinstance(task, dict):  # a WorkerJob without a problem eats memory
        task = {"problem": task.problem, "hog": task.problem is None}
    time.sleep(task.get("sleep", 0.0))
    problem = task.get("problem")
    if problem is not None and problem.name == "reserve-then-die":  # sent through the scheduler
        limit = int(problem.description)
        hoard = []
        while _address_space() < 0.95 * limit:
            hoard.append(bytearray(32 * 1024 * 1024))  # untouched pages: address space, not RSS
        time.sleep(60.0)  # the test kills this worker once the scheduler has sampled it
        os.kill(os.getpid(), signal.SIGKILL)
    if task.get("hog"):
        hoard = []
        while True:  # until the address-space limit makes an allocation fail
            hoard.append(bytearray(64 * 1024 * 1024))
    if task.get("exit"):
        os._exit(3)
    if task.get("raise"):
        raise ValueError("stand-in failure")
    return WorkerResult(True, json.dumps({"pid": os.getpid(), "value": task.get("value")}).encode(), status="custom")


def _address_space() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")


def _drive(pool: WorkerPool, until, timeout: float = 30.0) -> list[WorkerEvent]:
    """Collect pool events until ``until(events)`` is true (bounded)."""
    events: list[WorkerEvent] = []
    deadline = time.monotonic() + timeout
    while not until(events):
        assert time.monotonic() < deadline, f"timed out; events so far: {events}"
        events.extend(pool.collect(wait(pool.waitables(), 0.2)))
    return events


@pytest.fixture
def pool():
    p = WorkerPool(2, job=JOB)
    p.start(timeout=60)
    yield p
    p.close(timeout=5)


def test_tasks_come_back_from_distinct_long_lived_workers(pool):
    a, b = pool.idle()
    pool.assign(a, 1, {"value": "x"}, request_id="r1", hard_deadline=None)
    pool.assign(b, 2, {"value": "y"}, request_id="r2", hard_deadline=None)
    assert not pool.idle()
    events = _drive(pool, lambda ev: sum(e.kind == "done" for e in ev) == 2)
    done = {e.job_id: e.result for e in events if e.kind == "done"}
    assert {json.loads(done[1].body)["value"], json.loads(done[2].body)["value"]} == {"x", "y"}
    assert json.loads(done[1].body)["pid"] != json.loads(done[2].body)["pid"]
    assert done[1].status == "custom" and done[1].elapsed >= 0
    assert len(pool.idle()) == 2
    pids = {w.pid for w in pool.workers()}
    pool.assign(pool.idle()[0], 3, {"value": "z"}, request_id="r3", hard_deadline=None)
    events = _drive(pool, lambda ev: any(e.kind == "done" for e in ev))
    assert {w.pid for w in pool.workers()} == pids  # same processes: caches stay warm


def test_a_killed_worker_loses_only_its_own_task_and_is_replaced(pool):
    a, b = pool.idle()
    pool.assign(a, 10, {"sleep": 30.0}, request_id="slow", hard_deadline=None)
    pool.assign(b, 11, {"sleep": 0.5, "value": "other"}, request_id="fast", hard_deadline=None)
    os.kill(a.pid, signal.SIGKILL)
    events = _drive(pool, lambda ev: any(e.kind == "died" for e in ev) and any(e.kind == "done" for e in ev)
                    and any(e.kind == "ready" for e in ev))
    died = [e for e in events if e.kind == "died"]
    assert len(died) == 1 and died[0].job_id == 10 and "SIGKILL" in died[0].message
    assert [e.job_id for e in events if e.kind == "done"] == [11]
    assert len(pool.workers()) == 2 and a.pid not in {w.pid for w in pool.workers()}
    worker = next(w for w in pool.idle() if w.pid != b.pid)
    pool.assign(worker, 12, {"value": "after"}, request_id="after", hard_deadline=None)
    events = _drive(pool, lambda ev: any(e.kind == "done" for e in ev))
    assert json.loads(events[-1].result.body)["value"] == "after"


def test_an_exception_in_a_job_is_an_internal_error_and_the_worker_survives(pool):
    worker = pool.idle()[0]
    pool.assign(worker, 20, {"raise": True, "request_id": "boom"}, request_id="boom", hard_deadline=None)
    events = _drive(pool, lambda ev: any(e.kind == "done" for e in ev))
    err = ServiceError.from_bytes(events[-1].result.body)
    assert err.code == "INTERNAL" and "stand-in failure" in str(err) and not err.retryable
    assert events[-1].result.traceback is not None
    assert worker.state == "idle" and worker.process.is_alive()


def test_a_worker_that_exits_mid_task_is_reported(pool):
    worker = pool.idle()[0]
    pool.assign(worker, 30, {"exit": True}, request_id="x", hard_deadline=None)
    events = _drive(pool, lambda ev: any(e.kind == "died" for e in ev))
    died = next(e for e in events if e.kind == "died")
    assert died.job_id == 30 and "code 3" in died.message


def test_kill_reports_the_death_without_the_task(pool):
    worker = pool.idle()[0]
    pool.assign(worker, 40, {"sleep": 30.0}, request_id="x", hard_deadline=time.monotonic())
    pool.kill(worker)
    events = _drive(pool, lambda ev: any(e.kind == "died" for e in ev))
    assert next(e for e in events if e.kind == "died").job_id is None
    assert not any(e.kind == "done" for e in events)


def test_a_plugin_that_cannot_be_imported_fails_the_start():
    p = WorkerPool(1, plugins=("no_such_plugin_module_xyz",), job=JOB)
    with pytest.raises(RuntimeError, match="no_such_plugin_module_xyz"):
        p.start(timeout=60)
    assert not p.workers()


def test_sequential_tasks_go_to_the_worker_idle_the_longest(pool):
    served = []
    for i in range(6):
        worker = pool.idle()[0]
        pool.assign(worker, 50 + i, {"value": i}, request_id=f"seq{i}", hard_deadline=None)
        events = _drive(pool, lambda ev: any(e.kind == "done" for e in ev))
        served.append(json.loads(next(e for e in events if e.kind == "done").result.body)["pid"])
    assert len(set(served)) == 2 and served[0::2] == [served[0]] * 3 and served[1::2] == [served[1]] * 3


def test_a_task_that_exhausts_the_memory_limit_is_too_large_and_the_worker_is_replaced():
    limit = 1536 * 1024 ** 2
    p = WorkerPool(1, job=JOB, max_memory=limit)
    p.start(timeout=60)
    try:
        (worker,) = p.idle()
        pid = worker.pid
        p.assign(worker, 60, WorkerJob(None, request_id="bomb", size_field="transcription.N"),
                 request_id="bomb", hard_deadline=None)
        events = _drive(p, lambda ev: any(e.kind == "done" for e in ev) and any(e.kind == "ready" for e in ev))
        done = next(e for e in events if e.kind == "done")
        err = ServiceError.from_bytes(done.result.body)
        assert (err.code, err.field, err.retryable) == ("TOO_LARGE", "transcription.N", False)
        assert "memory" in str(err) and "1.5 GiB" in str(err)
        died = [e for e in events if e.kind == "died"]
        assert len(died) == 1 and died[0].pid == pid and died[0].job_id is None  # its answer was already given
        (fresh,) = p.idle()
        assert fresh.pid != pid
        p.assign(fresh, 61, {"value": "after"}, request_id="after", hard_deadline=None)
        events = _drive(p, lambda ev: any(e.kind == "done" for e in ev))
        assert json.loads(events[-1].result.body)["value"] == "after"
    finally:
        p.close(timeout=5)


class _Recorder:
    """Stands in for a Zenoh query's answer."""

    key = "collocate/v1/pool-test/plan"

    def __init__(self) -> None:
        self.done = False
        self.replies: list = []

    def ok(self, payload, encoding, attachment=None):
        self.done = True
        self.replies.append(("ok", payload))

    def err(self, error):
        self.done = True
        self.replies.append(("err", error))


def test_a_worker_that_dies_near_its_memory_limit_is_answered_too_large_not_retryable():
    limit = 1536 * 1024 ** 2
    config = ServiceConfig(workers=1, max_queue=1, limits=RequestLimits(max_worker_memory=limit))
    pool = WorkerPool(1, job=JOB, max_memory=limit)
    pool.start(timeout=60)
    scheduler = Scheduler(config, "pool-test", pool)
    scheduler.start()
    try:
        answer = _Recorder()
        data = {**POINT_MASS, "name": "reserve-then-die", "description": str(limit)}
        assert scheduler.admit(answer, json.dumps(data).encode()) is None
        deadline = time.monotonic() + 60
        # the worker holds its memory until it is killed: killed here only once the scheduler's
        # sample has seen it near the limit, on any machine (no race with the sampling period)
        while not any(w.memory >= 0.95 * limit for w in pool.workers()):
            assert time.monotonic() < deadline, "the scheduler never sampled the worker near its limit"
            time.sleep(0.05)
        os.kill(pool.workers()[0].pid, signal.SIGKILL)
        while not answer.done:
            assert time.monotonic() < deadline, "no answer"
            time.sleep(0.05)
        ((kind, err),) = answer.replies
        assert kind == "err" and (err.code, err.field, err.retryable) == ("TOO_LARGE", "transcription.N", False)
        assert "SIGKILL" in str(err) and "memory limit" in str(err)
    finally:
        scheduler.shutdown(0)
        pool.close(timeout=5)
