"""The worker side of the service: one long-lived solver process (spawn context).

A worker imports the plugins (custom models), compiles the NLPs of the prewarm problems into its
cache, then runs the jobs the server sends over its pipe, one at a time, until told to stop.
Every :class:`~service.jobs.JobOrder` gets one :class:`~service.jobs.JobDone` back, whose
:class:`~service.jobs.WorkerResult` holds the encoded solution or a JSON error body
(:mod:`service.jobs` lists every message of the pipe).
"""

from __future__ import annotations

import ctypes
import importlib
import os
import pickle
import resource
import signal
import sys
import time
import traceback
from multiprocessing.connection import Connection
from typing import Any, Callable, Sequence

from planner.collocation.starts import combine_starts, solve_start
from planner.errors import CollocateError
from planner.problem import bind, load_problem
from planner.problem.methods import get_method
from planner.registry import import_plugin
from planner.solve import solve
from planner.verify.closed_loop import with_feedback
from service.jobs import GatherJob, JobDone, JobOrder, StartJob, WorkerFatal, WorkerJob, WorkerReady, WorkerResult
from service.protocol import ErrorCode, ServiceError, encode_solution
from service.warm import pack, unpack

DEFAULT_JOB = "service.worker:solve_job"


def solve_job(job: WorkerJob) -> WorkerResult:
    """The default worker job: solve one problem (or one part of a fanned-out one) and encode it.

    Args:
        job: a :class:`~service.jobs.WorkerJob`; a :class:`~service.jobs.StartJob` solves that
            start alone, a :class:`~service.jobs.GatherJob` combines the K starts' results into
            the answer (``elapsed`` s after the first start was dispatched).

    Returns:
        A :class:`~service.jobs.WorkerResult`: ``ok`` with the encoded solution (a start: its
        pickled :class:`~planner.collocation.starts.StartRun`) and, when ``keep_warm`` asked for
        it, the packed warm point; or not ``ok`` with a JSON error body when the problem does not
        fit its model (``planner.problem.bind``) or its answer exceeds the service's limits
        (``TOO_LARGE``).
    """
    rid = job.request_id
    warm = unpack(job.warm_start) if job.warm_start is not None else None
    try:
        if isinstance(job, StartJob):
            run = solve_start(bind(job.problem), job.start, warm, deadline_at=job.deadline_at)
            return WorkerResult(True, pickle.dumps(run), status=run.solution.status.value if run.solution else run.status)
        if isinstance(job, GatherJob):
            started = time.perf_counter() - job.elapsed
            runs = [pickle.loads(r) if isinstance(r, bytes) else r for r in job.runs]
            solution = with_feedback(bind(job.problem), combine_starts(runs))  # each start part refined its own mesh
            solution.stats.total_time = time.perf_counter() - started
        else:
            solution = solve(job.problem, warm_start=warm, deadline_at=job.deadline_at)
    except CollocateError as exc:
        err = ServiceError.from_collocate(exc, request_id=rid)
        if job.samples_capped and exc.field == "output.dt":
            err = ServiceError(ErrorCode.TOO_LARGE, exc.field, f"{exc.reason}: the service's limit of returned "
                               "samples", retryable=False, request_id=rid)
        return WorkerResult(False, err.to_bytes())
    if job.max_horizon is not None and solution.final_time is not None and solution.final_time > job.max_horizon:
        return WorkerResult(False, ServiceError(
            ErrorCode.TOO_LARGE, "limits", f"the retimed motion lasts {solution.final_time:.4g} s, above this "
            f"service's limit of {job.max_horizon:g} s", retryable=False, request_id=rid).to_bytes())
    blob = pack(solution) if job.keep_warm else None
    return WorkerResult(True, encode_solution(solution, job.encoding), status=solution.status.value, warm=blob)


def out_of_memory(exc: BaseException) -> bool:
    """True for an allocation failure: Python's ``MemoryError`` or a C++ ``std::bad_alloc``
    surfacing through CasADi as a ``RuntimeError``."""
    return isinstance(exc, MemoryError) or "bad_alloc" in str(exc)


def _limit_memory(max_memory: int | None) -> None:
    """Bound this process's address space; beyond it allocations fail (``MemoryError``)."""
    if max_memory:
        resource.setrlimit(resource.RLIMIT_AS, (int(max_memory), int(max_memory)))


def _resolve(path: str) -> Callable[[Any], WorkerResult]:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


def _die_with_parent() -> None:
    """Ask Linux to SIGKILL this worker when the server process dies (no orphaned solves)."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _prewarm(paths: Sequence[str]) -> None:
    """Compile the NLPs of these problem files into this worker's cache."""
    for path in paths:
        bound = bind(load_problem(path))
        prebuild = get_method(bound.problem.method).prebuild
        if prebuild is not None:
            prebuild(bound)


def worker_main(conn: Connection, plugins: Sequence[str], job_path: str, prewarm: Sequence[str] = (),
                max_memory: int | None = None) -> None:
    """Entry point of a worker process: bound its memory, import plugins, compile the prewarm
    problems' NLPs, then run jobs until told to stop (a ``None`` message or a closed pipe).

    A job that runs out of memory is answered ``TOO_LARGE`` (not retryable: the same request
    would exhaust any worker) naming the job's ``size_field``, and the worker then exits so that
    a fresh one replaces it."""
    # Ctrl-C (and `timeout`, `kill -- -pgid`) signal the whole process group: the server decides
    # when its workers stop, and kills them with SIGKILL; PR_SET_PDEATHSIG covers a killed server.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    try:
        _limit_memory(max_memory)
        for name in plugins:
            import_plugin(name)
        run = _resolve(job_path)
        if job_path == DEFAULT_JOB:
            _prewarm(prewarm)
    except BaseException as exc:  # noqa: BLE001 - reported to the server, which fails its start-up
        conn.send(WorkerFatal(f"{type(exc).__name__}: {exc}"))
        return
    conn.send(WorkerReady(os.getpid()))
    while True:
        try:
            order = conn.recv()
        except (EOFError, OSError):
            return
        if not isinstance(order, JobOrder):
            return
        started = time.perf_counter()
        result = _run_one(run, order.job, max_memory)
        result.elapsed = time.perf_counter() - started
        try:
            conn.send(JobDone(order.job_id, result))
        except (BrokenPipeError, OSError):
            return
        if result.exiting:  # the heap may be fragmented or half-freed: start afresh
            return


def _run_one(run: Callable[[Any], WorkerResult], job: Any, max_memory: int | None) -> WorkerResult:
    """One job's result, whatever happens in it (an exception becomes an error body)."""
    request_id = getattr(job, "request_id", None) or None
    try:
        result = run(job)
        if not isinstance(result, WorkerResult):
            raise TypeError(f"a worker job must return a WorkerResult, got {type(result).__name__}")
        return result
    except Exception as exc:  # noqa: BLE001 - every job gets an answer
        if out_of_memory(exc):
            limit = f" of {max_memory / 1024 ** 3:.2g} GiB" if max_memory else ""
            body = ServiceError(ErrorCode.TOO_LARGE, getattr(job, "size_field", None), f"the solve ran out of the "
                                f"worker's memory{limit} ({type(exc).__name__}); make the problem smaller",
                                retryable=False, request_id=request_id).to_bytes()
            return WorkerResult(False, body, exiting=True)
        body = ServiceError(ErrorCode.INTERNAL, None, f"internal error: {type(exc).__name__}: {exc}",
                            retryable=False, request_id=request_id).to_bytes()
        return WorkerResult(False, body, traceback=traceback.format_exc(limit=8))


__all__ = ["DEFAULT_JOB", "solve_job", "worker_main", "out_of_memory"]
