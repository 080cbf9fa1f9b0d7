"""A ``solver.starts = K`` query fanned out over the worker pool: K start parts, then one gather.

::

    query (starts = K) ──> start 0 ─┐
                           start 1 ─┤ one worker each, at most max_held(workers) at once
                           ...      │
                           start K-1┘──> gather: combine + encode on one worker ──> answer

Each start part solves one start alone, its mesh refinement included
(:func:`planner.collocation.starts.solve_start`), and sends back its pickled
:class:`~planner.collocation.starts.StartRun`; the scheduler keeps those bytes unopened and
hands them all to one gather part, which makes the answer with
:func:`planner.collocation.starts.combine_starts`: the same ranking, ``stats.starts`` list and
sums as the sequential path in one process.

Time: the starts' planner stops ``2 R`` before the query's budget ends (``R``: the scheduler's
packaging reserve), a start not reported ``R`` before the end is given up (``timeout``, as is a
start not begun by then), and the gather part runs to ``R`` before the end.  A start whose worker
dies is listed ``error`` and the others go on; a query none of whose starts has a result is
answered with the error of the first death, else ``TIMEOUT``.

This module holds one fan-out's state; :class:`service.scheduler.Scheduler` drives it (one thread).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from planner.collocation.starts import StartRun, missing_start
from planner.problem import Problem
from planner.problem.methods import get_method
from planner.results.solution import Status
from service.answer import AdmittedQuery
from service.jobs import GatherJob, JobId, StartJob, WorkerJob, WorkerResult
from service.protocol import ErrorCode, ServiceError

GATHER = -1  # the part number of the gather part (start parts are 0 to K - 1)


def fans_out(problem: Problem, workers: int) -> bool:
    """True when a query's starts go to several workers: ``solver.starts`` > 1 for a method whose
    starts fan out (:attr:`planner.problem.methods.Method.fans_out`) and a pool of more than one worker."""
    return workers > 1 and get_method(problem.method).fans_out and problem.solver.starts > 1


def max_held(workers: int) -> int:
    """How many workers one query may hold at once: half the pool, at least 2.

    Together with the dispatch order (an idle worker goes to the waiting query that holds the
    fewest workers) this keeps a many-start query from starving other clients.
    """
    return max(2, workers // 2)


def weight(problem: Problem, workers: int) -> int:
    """The admission slots a query counts for: the workers it may hold (1 unless it fans out)."""
    return min(problem.solver.starts, max_held(workers)) if fans_out(problem, workers) else 1


@dataclass(eq=False)
class FanOut:
    """The parts of one fanned-out query.

    Attributes:
        query: the query.
        job: what every part's job shares (problem, encoding, request id, limits, warm start).
        count: K.
        started: when its first part was dispatched (monotonic).
        starts_until: the start parts' planner deadline (monotonic).
        gather_by: starts not reported by then are given up; the gather part's planner deadline.
        hard: a part's worker still busy then is killed.
        todo: start numbers not dispatched yet.
        running: part id ``(query_id, start)`` -> start number, of the start parts out.
        runs: start number -> the pickled result (bytes) or a missing start.
        state: ``starts`` (parts out or to send), ``gather`` (ready for its gather part),
            ``gathering`` (the gather part is out).
        error: the first death's error (the answer if no start has a result).
    """

    query: AdmittedQuery
    job: WorkerJob
    count: int
    started: float
    starts_until: float
    gather_by: float
    hard: float
    todo: deque = field(default_factory=deque)
    running: dict = field(default_factory=dict)
    runs: dict = field(default_factory=dict)
    state: str = "starts"
    error: ServiceError | None = None

    def __post_init__(self) -> None:
        self.todo.extend(range(self.count))

    @property
    def held(self) -> int:
        """Workers this query holds now."""
        return len(self.running) + (self.state == "gathering")

    def wants_worker(self, cap: int) -> bool:
        """True when it has a start to send and holds fewer than ``cap`` workers."""
        return self.state == "starts" and bool(self.todo) and self.held < cap

    def owns(self, part: tuple) -> bool:
        """True when ``part`` is one of its parts still awaited (else a late result)."""
        return part in self.running or (part == (self.query.query_id, GATHER) and self.state == "gathering")

    def next_start(self) -> tuple[JobId, StartJob]:
        """``(part id, job)`` of the next start part."""
        index = self.todo.popleft()
        part = (self.query.query_id, index)
        self.running[part] = index
        shared = vars(self.job) | {"deadline_at": self.starts_until}
        if index != 0:  # only the usual start begins from a re-plan's warm start
            shared["warm_start"] = None
        return part, StartJob(**shared, start=index)

    def gather_job(self, now: float) -> tuple[JobId, GatherJob]:
        """``(part id, job)`` of the gather part (state ``gather`` -> ``gathering``)."""
        self.state = "gathering"
        shared = vars(self.job) | {"deadline_at": self.gather_by, "warm_start": None}  # the starts used it
        return (self.query.query_id, GATHER), GatherJob(**shared, runs=[self.runs[i] for i in range(self.count)],
                                                        elapsed=now - self.started)

    def send(self, pool, worker, part: JobId, job: WorkerJob) -> None:
        """Send a part to an idle worker of ``pool``; one it cannot take goes out again later."""
        try:
            pool.assign(worker, part, job, request_id=self.query.request_id, hard_deadline=self.hard)
        except (OSError, ValueError):  # the worker just died: its death comes next and concerns no part
            worker.job_id = None
            if part[1] == GATHER:
                self.state = "gather"
            else:
                self.todo.appendleft(self.running.pop(part))

    def record(self, part: tuple, result: WorkerResult) -> ServiceError | None:
        """A start part's result; returns the error to answer the query with now, if any.

        A failure of the request itself (a bad field: every start would say the same) is the
        answer; an internal failure loses only this start.
        """
        if result.ok:
            self.runs[self.running.pop(part)] = result.body
            self._check()
            return self.failure()
        error = ServiceError.from_bytes(result.body)
        if error.code != ErrorCode.INTERNAL:
            return error
        return self.lost(part, Status.ERROR, f"failed: {error.reason}", error)

    def lost(self, part: tuple, status: Status, reason: str, error: ServiceError | None = None) -> ServiceError | None:
        """A start part that will not report (its worker died or was killed, or it failed); returns
        the error to answer the query with now, if any (see :meth:`failure`)."""
        index = self.running.pop(part)
        self.runs[index] = missing_start(index, status, reason)
        self.error = self.error or error
        self._check()
        return self.failure()

    def failure(self) -> ServiceError | None:
        """Once every start is in without any result: the query's error (the first death's, else
        ``TIMEOUT``), else ``None``."""
        if self.state != "gather" or any(not isinstance(r, StartRun) for r in self.runs.values()):
            return None
        return self.error or ServiceError(ErrorCode.TIMEOUT, self.query.budget_field, f"no start of solver.starts "
                                          f"= {self.count} finished within the {self.query.budget:.3g} s budget",
                                          retryable=False)

    def stop_starting(self, reason: str) -> ServiceError | None:
        """Send no more starts: those not dispatched are missing (``timeout``, ``reason``); returns
        the error to answer the query with now, if any (see :meth:`failure`)."""
        while self.todo:
            index = self.todo.popleft()
            self.runs[index] = missing_start(index, Status.TIMEOUT, reason)
        self._check()
        return self.failure()

    def give_up(self) -> ServiceError | None:
        """``gather_by`` passed: the starts not reported are missing; gather what there is (or
        return the error to answer the query with, see :meth:`failure`)."""
        self.stop_starting("not begun before the deadline")
        for part in list(self.running):
            self.lost(part, Status.TIMEOUT, "not finished by the deadline")
        return self.failure()

    def _check(self) -> None:
        if self.state == "starts" and not self.todo and not self.running:
            self.state = "gather"


__all__ = ["GATHER", "FanOut", "fans_out", "max_held", "weight"]
