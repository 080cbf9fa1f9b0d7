"""The worker side of the service: one long-lived solver process (spawn context).

A worker imports the plugins (custom models), compiles the NLPs of the prewarm problems into its
cache, then solves the tasks the server sends over its pipe, one at a time, until told to stop.
Every task gets one ``("done", task_id, kind, body, info)`` message back: ``kind`` is ``ok``
(``body`` is the encoded solution) or ``error`` (``body`` is a JSON error body).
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
from typing import Callable, Sequence

from planner.collocation.starts import combine_starts, solve_start
from planner.errors import CollocateError
from planner.problem import bind, load_problem
from planner.problem.methods import get_method
from planner.solve import solve
from service.protocol import ErrorCode, ServiceError, encode_solution
from service.warm import pack, unpack

DEFAULT_JOB = "service.worker:solve_job"
JobResult = tuple[str, bytes, dict]


def solve_job(task: dict) -> JobResult:
    """The default worker job: solve one problem (or one part of a fanned-out one) and encode it.

    Args:
        task: ``{"problem": Problem, "encoding": "json" | "binary", "request_id": str}`` and
            optionally ``deadline_at`` (a ``time.monotonic()`` instant the solve stops at, the NLP
            build included), ``max_horizon`` (s: a longer retimed motion is refused) and
            ``samples_capped`` (``output.max_samples`` was lowered to the service's limit).
            A part of a ``solver.starts`` fan-out (:mod:`service.fanout`) also has ``start``
            (solve that start alone) or ``runs`` (the K starts' results: combine them into the
            answer, ``elapsed`` s after the first start was dispatched).  A re-plan has
            ``warm_start`` (a packed earlier answer, :mod:`service.warm`); ``keep_warm`` asks for
            this answer's warm point back, packed, as ``info["warm"]``.

    Returns:
        ``("ok", payload, info)`` with the encoded solution (a start: its pickled
        :class:`~planner.collocation.starts.StartRun`), or ``("error", body, info)`` with a
        JSON error body when the problem does not fit its model (``planner.problem.bind``) or
        its answer exceeds the service's limits (``TOO_LARGE``).
    """
    rid = task.get("request_id")
    warm = unpack(task["warm_start"]) if task.get("warm_start") is not None else None
    try:
        if "start" in task:
            run = solve_start(bind(task["problem"]), task["start"], warm, deadline_at=task.get("deadline_at"))
            return "ok", pickle.dumps(run), {"status": run.solution.status.value if run.solution else run.status}
        if "runs" in task:
            started = time.perf_counter() - task["elapsed"]
            runs = [pickle.loads(r) if isinstance(r, bytes) else r for r in task["runs"]]
            solution = combine_starts(runs)  # each start part refined its own mesh
            solution.stats.total_time = time.perf_counter() - started
        else:
            solution = solve(task["problem"], warm_start=warm, deadline_at=task.get("deadline_at"))
    except CollocateError as exc:
        err = ServiceError.from_collocate(exc, request_id=rid)
        if task.get("samples_capped") and exc.field == "output.dt":
            err = ServiceError(ErrorCode.TOO_LARGE, exc.field, f"{exc.reason}: the service's limit of returned "
                               "samples", retryable=False, request_id=rid)
        return "error", err.to_bytes(), {}
    max_horizon = task.get("max_horizon")
    if max_horizon is not None and solution.final_time is not None and solution.final_time > max_horizon:
        return "error", ServiceError(ErrorCode.TOO_LARGE, "limits", f"the retimed motion lasts "
                                     f"{solution.final_time:.4g} s, above this service's limit of {max_horizon:g} s",
                                     retryable=False, request_id=rid).to_bytes(), {}
    info = {"status": solution.status.value}
    if task.get("keep_warm"):
        blob = pack(solution)
        if blob is not None:
            info["warm"] = blob
    return "ok", encode_solution(solution, task.get("encoding", "json")), info


def out_of_memory(exc: BaseException) -> bool:
    """True for an allocation failure: Python's ``MemoryError`` or a C++ ``std::bad_alloc``
    surfacing through CasADi as a ``RuntimeError``."""
    return isinstance(exc, MemoryError) or "bad_alloc" in str(exc)


def _limit_memory(max_memory: int | None) -> None:
    """Bound this process's address space; beyond it allocations fail (``MemoryError``)."""
    if max_memory:
        resource.setrlimit(resource.RLIMIT_AS, (int(max_memory), int(max_memory)))


def _resolve(path: str) -> Callable[[dict], JobResult]:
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
    problems' NLPs, then solve tasks until told to stop (a ``None`` message or a closed pipe).

    A task that runs out of memory is answered ``TOO_LARGE`` (not retryable: the same request
    would exhaust any worker) naming the task's ``size_field``, and the worker then exits so that
    a fresh one replaces it."""
    # Ctrl-C (and `timeout`, `kill -- -pgid`) signal the whole process group: the server decides
    # when its workers stop, and kills them with SIGKILL; PR_SET_PDEATHSIG covers a killed server.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    _die_with_parent()
    try:
        _limit_memory(max_memory)
        for name in plugins:
            importlib.import_module(name)
        job = _resolve(job_path)
        if job_path == DEFAULT_JOB:
            _prewarm(prewarm)
    except BaseException as exc:  # noqa: BLE001 - reported to the server, which fails its start-up
        conn.send(("fatal", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ready", os.getpid()))
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        task_id, task = msg
        started = time.perf_counter()
        exhausted = False
        try:
            kind, body, info = job(task)
        except Exception as exc:  # noqa: BLE001 - every task gets an answer
            kind = "error"
            exhausted = out_of_memory(exc)
            if exhausted:
                limit = f" of {max_memory / 1024 ** 3:.2g} GiB" if max_memory else ""
                body = ServiceError(ErrorCode.TOO_LARGE, task.get("size_field"), f"the solve ran out of the worker's "
                                    f"memory{limit} ({type(exc).__name__}); make the problem smaller",
                                    retryable=False, request_id=task.get("request_id")).to_bytes()
                info = {"exiting": True}
            else:
                body = ServiceError(ErrorCode.INTERNAL, None, f"internal error: {type(exc).__name__}: {exc}",
                                    retryable=False, request_id=task.get("request_id")).to_bytes()
                info = {"traceback": traceback.format_exc(limit=8)}
        info["elapsed"] = time.perf_counter() - started
        try:
            conn.send(("done", task_id, kind, body, info))
        except (BrokenPipeError, OSError):
            return
        if exhausted:  # the heap may be fragmented or half-freed: start afresh
            return


__all__ = ["DEFAULT_JOB", "JobResult", "solve_job", "worker_main", "out_of_memory"]
