"""``solver.starts`` fanned out over a real pool of two spawned workers (no Zenoh): the answer
equals the sequential one, a killed worker loses only its start, another client is served
meanwhile; and the gather of finished and missing starts, run by the worker's own job."""

from __future__ import annotations

import json
import math
import os
import signal
import threading
import time

import pytest

from planner.collocation.starts import missing_start
from planner.problem import parse_problem
from planner.results.solution import Status
from planner.solve import solve
from service.config import ServiceConfig
from service.pool import WorkerPool
from service.protocol import decode_solution
from service.scheduler import Scheduler
from service.jobs import GatherJob, StartJob
from service.worker import solve_job
from tests.planner.collocation.references import double_integrator
from tests.service.support import POINT_MASS

pytestmark = pytest.mark.timeout(300)

# the pendulum swing-up of tests/planner/collocation/test_refine.py (free final time: a nonconvex problem whose
# starts end in different local optima), on a coarser grid
SWING = {"name": "swing", "model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
         "initial": {"q": [-math.pi / 2], "qd": [0.0]}, "final": {"q": [math.pi / 2], "qd": [0.0]},
         "horizon": {"T_min": 1.0, "T_max": 10.0, "T_guess": 5.0}, "limits": {"tau_max": [3.0]},
         "cost": {"effort": 1.0, "time": 1.0}, "transcription": {"N": 30}, "solver": {"starts": 3},
         "output": {"dt": 0.05}}


class Recorder:
    """Stands in for a query's Zenoh answer: records its one reply and when it came (in order)."""

    key = "collocate/v1/test/plan"
    order: list[str] = []

    def __init__(self, name: str) -> None:
        self.name, self.replies, self.event = name, [], threading.Event()

    @property
    def done(self) -> bool:
        return self.event.is_set()

    def ok(self, payload, encoding, attachment=None):
        self._record(("ok", payload, attachment))

    def err(self, error):
        self._record(("err", error))

    def _record(self, reply) -> None:
        self.replies.append(reply)
        Recorder.order.append(self.name)
        self.event.set()

    def solution(self, timeout: float = 240.0):
        assert self.event.wait(timeout), f"{self.name}: no answer"
        ((kind, *rest),) = self.replies
        assert kind == "ok", rest
        return decode_solution(rest[0])


@pytest.fixture(scope="module")
def sequential():
    """The answer of the same query solved in this process, its starts one after the other."""
    return solve(SWING)


@pytest.fixture(scope="module")
def service():
    pool = WorkerPool(2, plugins=("tests.service.slow_iterations",))  # held-* and slow-* problems
    pool.start(timeout=120)
    scheduler = Scheduler(ServiceConfig(instance="starts", workers=2, max_queue=8), "starts", pool)
    scheduler.start()
    yield scheduler, pool
    scheduler.shutdown(0)
    pool.close(timeout=5)


def _ask(scheduler: Scheduler, name: str, problem: dict) -> Recorder:
    answer = Recorder(name)
    assert scheduler.admit(answer, json.dumps({"problem": problem, "request_id": name}).encode()) is None
    return answer


def _best(starts):
    """The start the ranking picks: verified first, then converged, then the lowest objective."""
    return min((s for s in starts if s.objective is not None),
               key=lambda s: (not s.passed, s.status not in ("optimal", "acceptable"), s.objective))


def _same_start(a, b) -> bool:
    return (a.label, a.status, a.passed, a.chosen) == (b.label, b.status, b.passed, b.chosen) and (
        a.objective == pytest.approx(b.objective, rel=1e-9))


def test_starts_fanned_out_over_two_workers_give_the_sequential_answer(service, sequential):
    scheduler, pool = service
    done_before = {w.pid: w.jobs_done for w in pool.workers()}
    sol = _ask(scheduler, "fanned", SWING).solution()
    assert sequential.ok and len(sequential.stats.starts) == 3
    assert sol.objective == pytest.approx(sequential.objective, rel=1e-9)
    assert all(_same_start(a, b) for a, b in zip(sol.stats.starts, sequential.stats.starts, strict=True))
    assert sol.stats.iterations == sequential.stats.iterations  # the sum over the same three solves
    assert sol.final_time == pytest.approx(sequential.final_time, rel=1e-9)
    # three start parts and one gather, on both workers
    parts = {w.pid: w.jobs_done - done_before.get(w.pid, 0) for w in pool.workers()}
    assert sum(parts.values()) == 4 and min(parts.values()) >= 1


def test_a_worker_killed_during_a_fan_out_loses_only_its_start(service, sequential, tmp_path):
    """Every start waits for the test's release (a ``held-*`` problem,
    :mod:`tests.service.slow_iterations`), so start 1 is still running when it is killed on any
    machine; the others are released after the kill."""
    scheduler, pool = service
    release = tmp_path / "release"
    answer = _ask(scheduler, "killed", dict(SWING, name="held-killed", description=str(release)))
    deadline = time.monotonic() + 60
    victim = None
    while victim is None:
        assert time.monotonic() < deadline, "start 1 never went out"
        victim = next((w.pid for w in pool.workers() if isinstance(w.job_id, tuple) and w.job_id[1] == 1
                       and w.request_id == "killed"), None)
        time.sleep(0.005)
    os.kill(victim, signal.SIGKILL)
    release.touch()
    sol = answer.solution()
    lost, *others = [sol.stats.starts[1], sol.stats.starts[0], sol.stats.starts[2]]
    assert lost.status == "error" and lost.objective is None and f"worker process {victim}" in lost.label
    seq = sequential.stats.starts
    assert [s.objective for s in others] == pytest.approx([seq[0].objective, seq[2].objective], rel=1e-9)
    best = _best(others)
    assert best.chosen and sol.objective == pytest.approx(best.objective, rel=1e-12)


def test_another_client_is_answered_while_a_starts_query_runs(service, tmp_path):
    """Every one of the 8 starts waits for the test's release (a ``held-*`` problem,
    :mod:`tests.service.slow_iterations`).  Once both workers hold a start, the tiny query arrives
    and one running start is released alone: the worker it frees must answer the tiny query before
    it takes another start, and the other starts are still held then, so the fan-out cannot finish
    first on any machine."""
    scheduler, pool = service
    Recorder.order.clear()
    release = tmp_path / "release"
    many = _ask(scheduler, "many", dict(SWING, name="held-many", description=str(release), solver={"starts": 8}))
    deadline = time.monotonic() + 120
    while not all(w.request_id == "many" and isinstance(w.job_id, tuple) for w in pool.workers()):
        assert time.monotonic() < deadline, "the fan-out never took both workers"
        time.sleep(0.005)
    tiny = _ask(scheduler, "tiny", POINT_MASS)
    (tmp_path / f"release.{pool.workers()[0].job_id[1]}").touch()
    assert tiny.solution(timeout=60).ok  # (a scheduler that gave the worker another start: no answer)
    assert not many.done  # six starts (at least) are still held
    release.touch()
    assert many.solution().ok and len(many.solution().stats.starts) == 8
    assert Recorder.order == ["tiny", "many"]


def test_the_gather_of_finished_and_missing_starts_ranks_like_the_sequential_path(sequential):
    """The worker's own job, in this process: starts 0 and 2 solved as parts, start 1 missing
    (not finished by the deadline): the answer is the better of 0 and 2, start 1 listed as timeout."""
    problem = parse_problem(SWING)
    runs = []
    for i in (0, 2):
        result = solve_job(StartJob(problem, request_id="parts", start=i))
        assert result.ok
        runs.append(result.body)
    runs.insert(1, missing_start(1, Status.TIMEOUT, "not finished by the deadline"))
    sol = decode_solution(solve_job(GatherJob(problem, request_id="parts", runs=runs, elapsed=0.0)).body)
    seq = sequential.stats.starts
    assert [s.status for s in sol.stats.starts] == [seq[0].status, "timeout", seq[2].status]
    assert "not finished by the deadline" in sol.stats.starts[1].label
    finished = [seq[0], seq[2]]
    best = _best(finished)
    assert sol.objective == pytest.approx(best.objective, rel=1e-9)
    assert [s.chosen for s in sol.stats.starts] == [best is seq[0], False, best is seq[2]]


def test_the_gather_refines_the_mesh_as_the_sequential_path_does():
    """With transcription.tol the gather part refines the chosen start's mesh: the double
    integrator's minimum time is 2 s to 1e-6 (bang-bang, switch between knots of N = 21), with the
    sequential answer's rounds and starts.  Rules out a fan-out that skips the refinement."""
    data = double_integrator("hermite_simpson", 21, 1e-4)
    data["solver"]["starts"] = 2
    sequential = solve(data)
    problem = parse_problem(data)
    runs = [solve_job(StartJob(problem, request_id="refined", start=i)).body for i in range(2)]
    sol = decode_solution(solve_job(GatherJob(problem, request_id="refined", runs=runs, elapsed=0.0)).body)
    assert sol.ok and abs(sol.final_time - 2.0) < 1e-6
    assert sol.final_time == pytest.approx(sequential.final_time, rel=1e-12)
    assert [r.intervals for r in sol.stats.rounds] == [r.intervals for r in sequential.stats.rounds]
    assert len(sol.stats.rounds) > 1
    assert all(_same_start(a, b) for a, b in zip(sol.stats.starts, sequential.stats.starts, strict=True))
