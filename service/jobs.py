"""What crosses the pipe between the scheduler and a worker process: typed messages, pickled.

One word per concept: the scheduler holds *queries* (:class:`service.answer.AdmittedQuery`, one
per admitted plan request); a worker runs *jobs*.  A query becomes one :class:`WorkerJob`, or, when
its ``solver.starts`` fan out (:mod:`service.fanout`), K :class:`StartJob` and one
:class:`GatherJob`.  Every job is answered by exactly one :class:`WorkerResult`.

The pipe carries only these dataclasses (and ``None``, which asks a worker to exit)::

    scheduler -> worker   JobOrder(job_id, job)       a job to run (job_id: the pool's handle of it)
    worker -> scheduler   WorkerReady(pid)            started, ready for jobs
                          WorkerFatal(message)        could not start
                          JobDone(job_id, result)     the job's one result

``job_id`` is an ``int`` (a whole query's job: the query's id) or a ``(query id, part)`` tuple (a
fan-out part, :data:`service.fanout.GATHER` for the gather part).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Hashable

from planner.problem import Problem

JobId = Hashable  # int (a query's one job) or (query id, part) (a fan-out part)


@dataclass
class WorkerJob:
    """Solve one problem and encode the answer (what a query without a fan-out becomes).

    Attributes:
        problem: the validated problem, with the service's budget and sample cap applied.
        request_id: the caller's request id (put into error bodies).
        encoding: ``json``, ``binary`` or ``ros`` (:func:`service.encoding.encode_solution`).
        deadline_at: a ``time.monotonic()`` instant the solve stops at, the NLP build included.
        max_horizon: s; a longer retimed motion is refused ``TOO_LARGE`` (``None``: no limit).
        samples_capped: ``output.max_samples`` was lowered to the service's limit (an ``output.dt``
            error then names that limit, ``TOO_LARGE``).
        size_field: the field named when the job runs out of memory (``TOO_LARGE``).
        keep_warm: send this answer's packed warm point back (:attr:`WorkerResult.warm`).
        warm_start: a re-plan: the packed warm point to start from (:mod:`service.warm`).
    """

    problem: Problem
    request_id: str = ""
    encoding: str = "json"
    deadline_at: float | None = None
    max_horizon: float | None = None
    samples_capped: bool = False
    size_field: str | None = None
    keep_warm: bool = False
    warm_start: bytes | None = None


@dataclass
class StartJob(WorkerJob):
    """One start of a fanned-out ``solver.starts = K`` query, solved alone (mesh refinement included).

    Attributes:
        start: the start's number, 0 (the usual start, the only one given ``warm_start``) to K - 1.
    """

    start: int = 0


@dataclass
class GatherJob(WorkerJob):
    """The last part of a fan-out: combine the K starts' results into the answer and encode it.

    Attributes:
        runs: per start, in order: its pickled :class:`~planner.collocation.starts.StartRun`
            (bytes, as the start's :class:`WorkerResult` brought it) or a missing start
            (:func:`~planner.collocation.starts.missing_start`).
        elapsed: s since the first start was dispatched (counted into ``stats.total_time``).
    """

    runs: list[Any] = field(default_factory=list)
    elapsed: float = 0.0


@dataclass
class WorkerResult:
    """The one result of a job.

    Attributes:
        ok: True: ``body`` is the encoded answer (a :class:`StartJob`: its pickled ``StartRun``);
            False: ``body`` is a JSON error body (:meth:`service.errors.ServiceError.to_bytes`).
        body: see ``ok``.
        status: the solution's status (``optimal``, ``timeout``...), when there is one.
        warm: the answer's packed warm point, when the job asked for it (``keep_warm``).
        elapsed: s the worker spent on the job (set by the worker loop).
        exiting: the worker exits after this result (it ran out of memory).
        traceback: an unexpected exception's traceback (logged by the scheduler).
    """

    ok: bool
    body: bytes
    status: str | None = None
    warm: bytes | None = None
    elapsed: float = 0.0
    exiting: bool = False
    traceback: str | None = None


@dataclass(frozen=True)
class JobOrder:
    """Scheduler -> worker: run ``job``, answer with ``JobDone(job_id, ...)``."""

    job_id: JobId
    job: Any  # a WorkerJob for the default job; a stand-in job (tests) may take its own type


@dataclass(frozen=True)
class WorkerReady:
    """Worker -> scheduler: the worker started (plugins imported, prewarm compiled)."""

    pid: int


@dataclass(frozen=True)
class WorkerFatal:
    """Worker -> scheduler: the worker could not start; ``message`` says why."""

    message: str


@dataclass(frozen=True)
class JobDone:
    """Worker -> scheduler: the result of the job ``job_id``."""

    job_id: JobId
    result: WorkerResult


__all__ = ["JobId", "WorkerJob", "StartJob", "GatherJob", "WorkerResult", "JobOrder", "WorkerReady", "WorkerFatal",
           "JobDone"]
