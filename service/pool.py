"""The worker pool, server side: long-lived solver processes (spawn context), one pipe each.

Workers are our own ``spawn`` processes rather than a ``concurrent.futures.ProcessPoolExecutor``:
when a worker dies, the executor turns into ``BrokenProcessPool`` and fails *every* pending
future and every warm worker with it, while here only the job that worker was running is
reported (a ``died`` event) and only that worker is replaced.  The pipes carry the typed
messages of :mod:`service.jobs`.  The same mechanism kills a worker
whose solve overruns its time budget.  Replacement workers are spawned, never forked, so no
child inherits Zenoh's runtime threads.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_for
from typing import Any, Sequence

from service.jobs import JobDone, JobId, JobOrder, WorkerFatal, WorkerReady, WorkerResult
from service.worker import DEFAULT_JOB, worker_main

PAGE_SIZE = os.sysconf("SC_PAGE_SIZE") if hasattr(os, "sysconf") else 4096


@dataclass(eq=False)
class _Worker:
    index: int
    process: Any
    conn: Connection
    state: str = "starting"  # starting | idle | busy | retiring | killed | dead
    pid: int | None = None
    job_id: JobId | None = None
    request_id: str | None = None
    since: float = field(default_factory=time.monotonic)
    hard_deadline: float | None = None
    jobs_done: int = 0
    ready: bool = False
    memory: int = 0  # address space at the last sample while busy, bytes


@dataclass
class WorkerEvent:
    """Something that happened in the pool, reported by :meth:`WorkerPool.collect`.

    Attributes:
        kind: ``ready``, ``done`` (a job finished), ``died`` (the process ended) or ``fatal``
            (a worker could not start).
        worker: index of the worker slot.
        pid: the worker's process id.
        job_id: the job concerned (``done``; ``died`` while busy), else ``None``.
        result: the job's result (``done``).
        message: a readable description (``died``, ``fatal``).
        memory: the worker's address space at its last sample while busy (``died``), bytes.
    """

    kind: str
    worker: int
    pid: int | None = None
    job_id: JobId | None = None
    result: WorkerResult | None = None
    message: str = ""
    memory: int = 0


def _exit_text(exitcode: int | None) -> str:
    if exitcode is None:
        return "exited"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with code {exitcode}"


class WorkerPool:
    """Long-lived solver processes (spawn context), one pipe each, replaced when they die.

    Not thread-safe: one thread (the scheduler) drives it.

    Args:
        size: number of workers.
        plugins: modules every worker imports at start-up (custom models).
        job: ``"module:function"`` run for each job (it returns a :class:`~service.jobs.WorkerResult`);
            the default solves problems (:func:`service.worker.solve_job`).
        prewarm: problem files whose NLPs every worker compiles at start-up.
        max_memory: address-space limit of each worker (``RLIMIT_AS``), bytes, or ``None``.
    """

    def __init__(self, size: int, *, plugins: Sequence[str] = (), job: str = DEFAULT_JOB,
                 prewarm: Sequence[str] = (), max_memory: int | None = None) -> None:
        self.size = size
        self.max_memory = max_memory
        self.plugins = tuple(plugins)
        self.prewarm = tuple(str(p) for p in prewarm)
        self.job = job
        self._ctx = mp.get_context("spawn")
        self._workers: list[_Worker | None] = [None] * size
        self._respawn_at: dict[int, float] = {}
        self._closing = False

    # -- lifecycle
    def _spawn(self, index: int) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        process = self._ctx.Process(target=worker_main, args=(child, self.plugins, self.job, self.prewarm, self.max_memory),
                                    name=f"collocate-worker-{index}", daemon=True)
        process.start()
        child.close()
        worker = _Worker(index=index, process=process, conn=parent, pid=process.pid)
        self._workers[index] = worker
        return worker

    def launch(self) -> None:
        """Start every worker without waiting: each is given jobs once its ``ready`` event came
        (:meth:`collect`), and one that cannot start is retried after a pause."""
        for index in range(self.size):
            self._spawn(index)

    def start(self, timeout: float) -> None:
        """Start every worker and wait until all are ready.

        Raises:
            RuntimeError: a worker failed to start (its message says why) or the timeout passed.
        """
        for index in range(self.size):
            self._spawn(index)
        deadline = time.monotonic() + timeout
        while any(w is not None and w.state == "starting" for w in self._workers):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                self.close(0)
                raise RuntimeError(f"workers did not start within {timeout:g} s")
            for event in self.collect(wait_for(self.waitables(), min(remaining, 0.5)), respawn=False):
                if event.kind in ("fatal", "died"):
                    self.close(0)
                    raise RuntimeError(f"worker {event.worker} failed to start: {event.message}")

    def close(self, timeout: float = 5.0) -> None:
        """Stop every worker: idle ones are asked to exit, the rest are terminated."""
        self._closing = True
        workers = [w for w in self._workers if w is not None]
        for w in workers:
            try:
                if w.state == "idle":
                    w.conn.send(None)
                else:
                    w.process.kill()
            except (OSError, ValueError):
                pass
        deadline = time.monotonic() + timeout
        for w in workers:
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                w.process.kill()
                w.process.join(1.0)
            w.conn.close()
        self._workers = [None] * self.size

    # -- state
    def workers(self) -> list[_Worker]:
        """The current workers (a snapshot)."""
        return [w for w in list(self._workers) if w is not None]

    def idle(self) -> list[_Worker]:
        """Workers ready for a job, the one idle the longest first (work spreads evenly)."""
        return sorted((w for w in self.workers() if w.state == "idle"), key=lambda w: w.since)

    def sample_memory(self) -> None:
        """Record the address space of every busy worker (read from ``/proc``; Linux only)."""
        for w in self.workers():
            if w.state == "busy" and w.pid is not None:
                try:
                    with open(f"/proc/{w.pid}/statm", "rb") as f:
                        w.memory = max(w.memory, int(f.read().split()[0]) * PAGE_SIZE)
                except (OSError, ValueError, IndexError):
                    pass

    def waitables(self) -> list:
        """Pipes and process sentinels to wait on."""
        out: list = []
        for w in self.workers():
            out.append(w.conn)
            out.append(w.process.sentinel)
        return out

    def next_respawn(self) -> float | None:
        """When the next delayed respawn is due (monotonic), if any."""
        return min(self._respawn_at.values()) if self._respawn_at else None

    # -- jobs
    def assign(self, worker: _Worker, job_id: JobId, job: Any, *, request_id: str, hard_deadline: float | None) -> None:
        """Send a job to an idle worker (a :class:`~service.jobs.WorkerJob` for the default job).

        Raises:
            OSError: the pipe is broken (the worker just died; its death is reported next).
        """
        worker.state = "busy"
        worker.job_id = job_id
        worker.request_id = request_id
        worker.since = time.monotonic()
        worker.hard_deadline = hard_deadline
        worker.conn.send(JobOrder(job_id, job))

    def kill(self, worker: _Worker) -> None:
        """Kill a worker (e.g. an overrunning solve); its job is *not* reported when it dies."""
        worker.state = "killed"
        worker.job_id = None
        try:
            worker.process.kill()
        except (OSError, ValueError):
            pass

    def collect(self, ready: Sequence, *, respawn: bool = True) -> list[WorkerEvent]:
        """Turn readable pipes and ended processes into events; replace dead workers.

        Args:
            ready: what :func:`multiprocessing.connection.wait` returned.
            respawn: start a replacement for each dead worker.
        """
        events: list[WorkerEvent] = []
        for w in self.workers():
            ended = w.process.sentinel in ready  # an int (fd); pipes compare by identity
            if w.conn in ready or ended:
                events.extend(self._drain(w))
            if ended or w.state == "dead":
                events.append(self._bury(w, respawn))
        now = time.monotonic()
        for index, due in list(self._respawn_at.items()):
            if due <= now and respawn and not self._closing:
                del self._respawn_at[index]
                self._spawn(index)
        return events

    def _drain(self, w: _Worker) -> list[WorkerEvent]:
        events = []
        try:
            while w.conn.poll():
                msg = w.conn.recv()
                if isinstance(msg, WorkerReady):
                    w.state, w.pid, w.ready, w.since = "idle", msg.pid, True, time.monotonic()
                    events.append(WorkerEvent("ready", w.index, pid=w.pid))
                elif isinstance(msg, WorkerFatal):
                    w.state = "dead"
                    events.append(WorkerEvent("fatal", w.index, pid=w.pid, message=msg.message))
                elif isinstance(msg, JobDone):
                    if w.state == "busy" and w.job_id == msg.job_id:
                        w.job_id, w.request_id, w.hard_deadline = None, None, None
                        w.state = "retiring" if msg.result.exiting else "idle"  # retiring: it exits next
                        w.jobs_done += 1
                        w.since, w.memory = time.monotonic(), 0
                        events.append(WorkerEvent("done", w.index, pid=w.pid, job_id=msg.job_id, result=msg.result))
        except (EOFError, OSError):
            w.state = "dead" if w.state != "killed" else w.state
            w.process.join(1.0)
            if not w.process.is_alive():
                w.state = "dead"
        return events

    def _bury(self, w: _Worker, respawn: bool) -> WorkerEvent:
        w.process.join(1.0)
        if w.process.is_alive():  # its pipe broke but it lingers: make sure it is gone
            w.process.kill()
            w.process.join(1.0)
        was_starting = not w.ready
        event = WorkerEvent("died", w.index, pid=w.pid, job_id=w.job_id, memory=w.memory,
                            message=f"worker process {w.pid} {_exit_text(w.process.exitcode)}")
        w.conn.close()
        self._workers[w.index] = None
        if respawn and not self._closing:
            # a worker that dies while starting is retried after a pause, not in a tight loop
            self._respawn_at[w.index] = time.monotonic() + (1.0 if was_starting else 0.0)
        return event


__all__ = ["WorkerPool", "WorkerEvent"]
