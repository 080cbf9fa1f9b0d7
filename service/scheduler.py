"""The scheduler of one instance: admission, parsing, queueing, dispatch to workers, answers.

::

    Zenoh callbacks ──(admit: capacity counter, append)──> intake ──┐ wake-up socket
                                                                    ▼
    scheduler thread: parse + validate, queue, dispatch, collect results, reply, drop
                                                                    │ one pipe per worker
    worker processes (:mod:`service.pool`, :mod:`service.worker`)

The scheduler owns every admitted query and answers it exactly once (:class:`~service.answer.Answer`
guards this and drops the Zenoh query after its single reply, so no querier waits for its
timeout).  One thread drives it; :meth:`Scheduler.admit`, :meth:`Scheduler.snapshot` and
:meth:`Scheduler.load` are the only methods called from other threads.

Time: a solve's budget is the smallest of the request's own ``solver.max_wall_time`` (if it set
one), the server's ``max_solve_time`` and what is left of its deadline.  The worker is told the
instant the budget ends (the planner counts the NLP build towards it); if the worker has not
answered ``ANSWER_SLACK`` + ``ANSWER_SLACK_FRACTION`` x budget later (an uninterruptible cold
build), the scheduler answers ``TIMEOUT`` itself, and ``hard_timeout_grace`` after the budget
the worker is killed: no request holds a worker longer than ``max_solve_time + grace``.

Re-plans (:mod:`service.warm`): every converged answer's warm point is kept by request id in a
bounded store; a request naming one as ``warm_start`` is dispatched with it, and one naming an
answer the store does not hold is solved cold (the reply says which).

A ``solver.starts = K`` query on a pool of several workers is fanned out (:mod:`service.fanout`):
one part per start, then a gather part that makes the answer, within the same budget.  It counts
for the workers it may hold at admission, and an idle worker goes to the gather parts first,
then to the waiting query (new, or a fan-out's next start) that holds the fewest workers.
"""

from __future__ import annotations

import logging
import pickle
import secrets
import socket
import threading
import time
import uuid
from collections import Counter, deque
from multiprocessing.connection import wait as wait_for

from planner.results.solution import Status
from service.answer import AdmittedQuery, Answer
from service.config import ServiceConfig
from service.fanout import GATHER, FanOut, fans_out, max_held, weight
from service.intake import INLINE_PARSE_BYTES, ParseJob, read_request
from service.jobs import WorkerJob
from service.limits import estimate_memory, estimate_server_memory
from service.pool import WorkerEvent, WorkerPool
from service.protocol import ErrorCode, ReplyMeta, Request, ServiceError, media_type
from service.warm import UNKNOWN, USED, WarmStore

log = logging.getLogger(__name__)

# A running solve is answered TIMEOUT by the scheduler this long after its budget ends, if its worker
# has not answered by then (a cold NLP build cannot be interrupted): 30 ms + 5 % of the budget.
ANSWER_SLACK = 0.03
ANSWER_SLACK_FRACTION = 0.05
PACKAGING_RESERVE_FRACTION = 0.1  # of the budget, at most PACKAGING_RESERVE_MAX s, left for packaging
PACKAGING_RESERVE_MAX = 1.0
OOM_FRACTION = 0.9  # a worker that dies above this fraction of its memory limit ran out of memory
MEMORY_SAMPLE_PERIOD = 0.1  # s, while a worker is busy
WARM_TOKEN_BYTES = 16  # random bytes of a warm-start token (128 bits: not guessable)


class Scheduler:
    """Admission control, the request queue and the dispatch loop of one instance.

    Args:
        config: the instance's settings.
        instance: the instance id (put into every error body).
        pool: the started worker pool (driven only by the scheduler thread).
        parsers: the started parse pool (:mod:`service.intake`), or ``None``: every payload is then
            read on the scheduler thread.
    """

    def __init__(self, config: ServiceConfig, instance: str, pool: WorkerPool,
                 parsers: WorkerPool | None = None) -> None:
        self.config = config
        self.instance = instance
        self.pool = pool
        self.parsers = parsers
        self._to_parse: deque[AdmittedQuery] = deque()  # large payloads waiting for a parse process
        self._parsing: dict[int, AdmittedQuery] = {}  # query_id -> a query being read by a parse process
        self._held = 0  # bytes of server memory the answers of the accepted queries may take
        self._holding: dict[int, int] = {}  # query_id -> its share of _held
        self._lock = threading.Lock()
        self._intake: deque[AdmittedQuery] = deque()
        self._inflight = 0
        self._closing = False
        self._pending: deque[AdmittedQuery] = deque()
        self._running: dict[int, AdmittedQuery] = {}
        self._fanouts: dict[int, FanOut] = {}  # query_id -> the parts of a fanned-out solver.starts query
        self._weights: dict[int, int] = {}  # query_id -> admission slots, when more than 1 (a fan-out)
        self._next_id = 0
        self._counts: Counter[str] = Counter()
        self._warm = WarmStore(config.warm_starts, config.warm_start_memory)  # answers kept for re-plans
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._shutdown_at: float | None = None  # monotonic drain deadline once stopping
        self._thread: threading.Thread | None = None

    # -- lifecycle (called by the server) ---------------------------------------------------------
    def start(self) -> None:
        """Start the scheduler thread."""
        self._thread = threading.Thread(target=self._run, name="collocate-scheduler", daemon=True)
        self._thread.start()

    def alive(self) -> bool:
        """True while the scheduler thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def stop_admitting(self) -> None:
        """Refuse new queries (``BUSY``, shutting down)."""
        with self._lock:
            self._closing = True

    def shutdown(self, drain: float) -> None:
        """Drain: let running solves finish for up to ``drain`` seconds, answer the rest, stop.

        Blocks until the scheduler thread ended (or ``drain + 10`` s passed), then answers
        anything admitted meanwhile and closes the wake-up socket.
        """
        self.stop_admitting()
        self._shutdown_at = time.monotonic() + drain
        self.wake()
        if self._thread is not None:
            self._thread.join(drain + 10.0)
            if self._thread.is_alive():
                log.error("the scheduler did not stop in time")
        self._reject_leftovers("this instance is shutting down")
        self._wake_r.close()
        self._wake_w.close()

    def hurry(self) -> None:
        """During :meth:`shutdown`: stop waiting for running solves."""
        if self._shutdown_at is not None:
            self._shutdown_at = time.monotonic()
            self.wake()

    # -- called from Zenoh callbacks (must not block) ---------------------------------------------
    def wake(self) -> None:
        """Wake the scheduler thread up."""
        try:
            self._wake_w.send(b"\0")
        except (BlockingIOError, OSError):
            pass  # the scheduler is already due to wake up (or gone)

    def admit(self, answer: Answer, data: bytes) -> str | None:
        """Take a plan query in, or say why not (the caller answers ``BUSY`` with that reason)."""
        with self._lock:
            if self._closing:
                return "this instance is shutting down"
            if self._inflight >= self.config.capacity:
                return (f"{self._inflight} requests in flight (workers {self.config.workers} + queue "
                        f"{self.config.max_queue}); retry later or elsewhere")
            self._inflight += 1
            self._next_id += 1
            self._intake.append(AdmittedQuery(self._next_id, answer, data, time.monotonic()))
        self.wake()
        return None

    def load(self) -> dict:
        """``{in_flight, capacity, workers}``: what a client weighs when it picks an instance."""
        with self._lock:
            in_flight = self._inflight
        return {"in_flight": in_flight, "capacity": self.config.capacity, "workers": self.config.workers}

    def count(self, what: str) -> None:
        """Count an answer given outside the scheduler (refused in a callback)."""
        with self._lock:
            self._counts[what] += 1

    def snapshot(self) -> dict:
        """Queue and worker figures for the health reply."""
        workers = self.pool.workers()
        with self._lock:
            counts = dict(self._counts)
            in_flight = self._inflight
            closing = self._closing
        return {
            "state": "stopping" if closing else "serving",
            "workers_ready": sum(w.state in ("idle", "busy") for w in workers),
            "busy_workers": sum(w.state == "busy" for w in workers),
            "queue_depth": len(self._pending) + len(self._intake) + len(self._to_parse) + len(self._parsing),
            "running": len(self._running),
            "in_flight": in_flight,
            "counts": counts,
            "warm_starts": self._warm.snapshot(),
            "worker_processes": [{"pid": w.pid, "state": w.state, "request_id": w.request_id,
                                  "tasks_done": w.jobs_done} for w in workers],
        }

    # -- the scheduler thread ---------------------------------------------------------------------
    def _run(self) -> None:
        try:
            self._loop()
        except Exception:  # last resort: answer everything, never leave a querier hanging
            log.exception("scheduler failed")
            self._abort_all(ServiceError(ErrorCode.INTERNAL, None, "internal error: the scheduler failed",
                                         retryable=True, instance=self.instance))

    def _loop(self) -> None:
        while True:
            now = time.monotonic()
            timeout = self._timer(now)
            parse_waitables = self.parsers.waitables() if self.parsers is not None else []
            ready = wait_for([self._wake_r, *self.pool.waitables(), *parse_waitables], timeout)
            if self._wake_r in ready:
                try:
                    while self._wake_r.recv(4096):
                        pass
                except (BlockingIOError, OSError):
                    pass
            self.pool.sample_memory()
            for event in self.pool.collect(ready, respawn=self._shutdown_at is None):
                self._on_event(event)
            if self.parsers is not None:
                for event in self.parsers.collect(ready, respawn=self._shutdown_at is None):
                    self._on_parse_event(event)
            self._take_intake()
            self._send_parses()
            now = time.monotonic()
            self._expire(now)
            if self._shutdown_at is not None:
                if self._shutdown_step(now):
                    return
                continue
            self._dispatch(now)

    def _timer(self, now: float) -> float:
        busy = any(w.state == "busy" for w in self.pool.workers())
        due = [now + (MEMORY_SAMPLE_PERIOD if busy else 0.5)]
        due.extend(t.deadline_at for t in self._pending if t.deadline_at is not None)
        due.extend(t.answer_by for t in self._running.values() if t.answer_by is not None)
        due.extend(f.gather_by for f in self._fanouts.values() if f.state == "starts")
        due.extend(w.hard_deadline for w in self.pool.workers() if w.hard_deadline is not None)
        for pool in (self.pool, self.parsers):
            respawn = pool.next_respawn() if pool is not None else None
            if respawn is not None:
                due.append(respawn)
        if self._shutdown_at is not None:
            due.append(self._shutdown_at)
        return max(0.0, min(due) - now)

    def _finish(self, query: AdmittedQuery, *, payload: bytes | None = None, encoding: str = "json",
                meta: ReplyMeta | None = None, error: ServiceError | None = None, status: str = "") -> None:
        """Answer an admitted query exactly once and free its slot (first, so that a caller who
        has its answer sees the slot free), then log one line about it."""
        self._fanouts.pop(query.query_id, None)  # its parts still out are dropped when they report
        self._held -= self._holding.pop(query.query_id, 0)
        with self._lock:
            self._inflight -= self._weights.pop(query.query_id, 1)
            self._counts[error.code if error is not None else "solved"] += 1
        if error is not None:
            error.request_id = error.request_id or query.request_id or None
            error.instance = self.instance
            query.answer.err(error)
        else:
            query.answer.ok(payload or b"", media_type(encoding), meta.to_bytes() if meta else None)
        self._log_answer(query, error.code if error is not None else f"ok:{status or '?'}")

    def _log_answer(self, query: AdmittedQuery, outcome: str) -> None:
        """The request's INFO line: id, the instance's query number (``task=``), key, model/method, outcome (``ok:<status>`` or the error
        code), queue wait and solve time in seconds (``-`` for a phase it never reached)."""
        now = time.monotonic()
        problem = query.request.problem if query.request is not None else None
        what = f"{problem.model.name}/{problem.method}" if problem is not None else "-"
        queued = (query.dispatched if query.dispatched is not None else now) - query.received
        solve = f"{now - query.dispatched:.3f}" if query.dispatched is not None else "-"
        log.info("request %s task=%d key=%s method=%s outcome=%s queued_s=%.3f solve_s=%s", query.request_id or "-",
                 query.query_id, query.answer.key, what, outcome, queued, solve)

    def _take_intake(self) -> None:
        """Read the queries admitted since the last step: a small payload here, a large one in the
        parse pool (:mod:`service.intake`), so that no caller's request delays another's answer."""
        while True:
            with self._lock:
                if not self._intake:
                    return
                query = self._intake.popleft()
            if self.parsers is not None and len(query.payload) > INLINE_PARSE_BYTES:
                self._to_parse.append(query)
                continue
            try:
                request = read_request(query.payload, self.config.limits, self.config.workers)
            except ServiceError as exc:
                query.request_id = exc.request_id or ""
                self._finish(query, error=exc)
                continue
            except Exception as exc:
                log.exception("request parsing failed")
                self._finish(query, error=ServiceError(ErrorCode.INTERNAL, None, f"internal error: {exc}"))
                continue
            self._accept(query, request)

    def _send_parses(self) -> None:
        """Give the parse pool's idle processes the large payloads waiting, in arrival order."""
        if self.parsers is None:
            return
        for worker in self.parsers.idle():
            if not self._to_parse:
                return
            query = self._to_parse.popleft()
            try:
                self.parsers.assign(worker, query.query_id, ParseJob(query.payload, self.config.limits,
                                                                     self.config.workers),
                                    request_id="", hard_deadline=None)
            except (OSError, ValueError):  # it just died: its death comes next
                worker.job_id = None
                self._to_parse.appendleft(query)
                return
            self._parsing[query.query_id] = query

    def _on_parse_event(self, event: WorkerEvent) -> None:
        """A parse process's result (the request, or its refusal) or death."""
        if event.kind == "fatal":
            log.error("parse process %d could not start: %s", event.worker, event.message)
        query = self._parsing.pop(event.job_id, None) if event.job_id is not None else None
        if query is None:
            return
        if event.kind == "died":
            self._finish(query, error=ServiceError(ErrorCode.INTERNAL, None, f"{event.message} while reading this "
                                                   "request; it is being replaced", retryable=True))
        elif not event.result.ok:
            error = ServiceError.from_bytes(event.result.body)
            query.request_id = error.request_id or ""
            if event.result.traceback is not None:
                log.error("reading request failed in parse process %s:\n%s", event.pid, event.result.traceback)
            self._finish(query, error=error)
        else:
            self._accept(query, pickle.loads(event.result.body))  # our own process's bytes

    def _accept(self, query: AdmittedQuery, request: Request) -> None:
        """A validated request joins the queue (or is answered BUSY when the server memory its answer
        needs is held by the requests in flight)."""
        query.payload = b""
        query.request = request
        query.request_id = request.request_id or uuid.uuid4().hex[:12]
        held = estimate_server_memory(request.problem, request.size, self.config.workers)[0]
        budget = self.config.limits.max_server_memory
        if self._held + held > budget:
            self._finish(query, error=ServiceError(
                ErrorCode.BUSY, None, f"the answers of the requests in flight hold {self._held / 2 ** 20:.0f} MiB of "
                f"this instance's {budget / 2 ** 20:.0f} MiB server memory and this one needs about "
                f"{held / 2 ** 20:.0f} MiB; retry later or elsewhere", retryable=True))
            return
        self._held += held
        self._holding[query.query_id] = held
        if request.deadline is not None:
            query.deadline_at = query.received + request.deadline
        slots = weight(request.problem, self.config.workers)
        if slots > 1:  # a fan-out counts for the workers it may hold
            self._weights[query.query_id] = slots
            with self._lock:
                self._inflight += slots - 1
        self._pending.append(query)

    def _expire(self, now: float) -> None:
        for query in [q for q in self._pending if q.deadline_at is not None and q.deadline_at <= now]:
            self._pending.remove(query)
            self._finish(query, error=ServiceError(
                ErrorCode.TIMEOUT, "deadline", f"the deadline of {query.request.deadline:g} s passed while the "
                f"request waited for a worker", retryable=True))
        for fan in [f for f in self._fanouts.values() if f.state == "starts" and f.gather_by <= now]:
            self._settle(fan, fan.give_up())  # the starts not reported count as not converged
        for query in [q for q in self._running.values() if q.answer_by is not None and q.answer_by <= now]:
            # the worker goes on (a cold NLP build cannot be interrupted; the planner stops at the
            # budget's end) until its hard deadline; its late result is dropped
            del self._running[query.query_id]
            self._finish(query, error=ServiceError(
                ErrorCode.TIMEOUT, query.budget_field, f"the solve did not finish within its {query.budget:.3g} s "
                "budget (the NLP build counts too)", retryable=False))
        for worker in self.pool.workers():
            if worker.state == "busy" and worker.hard_deadline is not None and worker.hard_deadline <= now:
                part, query = worker.job_id, self._query_of(worker.job_id)
                self.pool.kill(worker)
                log.warning("worker %s killed: still busy %g s after its budget", worker.pid,
                            self.config.hard_timeout_grace)
                if query is not None:
                    self._lose(part, Status.TIMEOUT, "killed, still running after the budget", ServiceError(
                        ErrorCode.TIMEOUT, query.budget_field, f"the solve was still running "
                        f"{self.config.hard_timeout_grace:g} s after its time budget ran out; its worker was "
                        "killed and is being replaced", retryable=False))

    def _dispatch(self, now: float, gathers_only: bool = False) -> None:
        """Give idle workers work: gather parts first (they finish a query), then the waiting query
        (a new one, or a fan-out's next start) that holds the fewest workers, the oldest first."""
        cap = max_held(self.config.workers)
        for worker in self.pool.idle():
            fan = next((f for f in self._fanouts.values() if f.state == "gather"), None)
            if fan is not None:
                fan.send(self.pool, worker, *fan.gather_job(now))
                continue
            if gathers_only:
                return
            fan = min((f for f in self._fanouts.values() if f.wants_worker(cap)),
                      key=lambda f: (f.held, f.query.received), default=None)
            if self._pending and (fan is None or (0, self._pending[0].received) <= (fan.held, fan.query.received)):
                self._start(worker, self._pending.popleft(), now)
            elif fan is not None:
                fan.send(self.pool, worker, *fan.next_start())
            else:
                return

    def _start(self, worker, query: AdmittedQuery, now: float) -> None:
        """Dispatch a waiting query: its budget, then its one job (or its first start part)."""
        limits = self.config.limits
        request = query.request
        problem = request.problem
        solver, output = problem.solver, problem.output
        # one budget: the request's own wall time (if it set one), the server's cap, the deadline
        candidates = [(limits.max_solve_time, "solver.max_wall_time")]
        if "max_wall_time" in solver.model_fields_set and solver.max_wall_time is not None:
            candidates.append((solver.max_wall_time, "solver.max_wall_time"))
        if query.deadline_at is not None:
            candidates.append((query.deadline_at - now, "deadline"))
        wall, query.budget_field = min(candidates, key=lambda c: c[0])
        wall = max(wall, 1e-3)
        capped = output.max_samples > limits.max_samples
        problem = problem.model_copy(update={
            "solver": solver.model_copy(update={"max_wall_time": wall, "print_level": 0}),
            "output": output.model_copy(update={"max_samples": min(output.max_samples, limits.max_samples)})})
        query.budget = wall
        query.answer_by = now + wall * (1 + ANSWER_SLACK_FRACTION) + ANSWER_SLACK
        hard = now + wall + self.config.hard_timeout_grace  # from the server's own limit, at most
        query.dispatched = now
        query.worker_pid = worker.pid
        self._running[query.query_id] = query
        # the planner stops a little before the budget ends, so that its own answer (a solution
        # with status timeout: sampled, verified, encoded) still arrives in time
        reserve = min(PACKAGING_RESERVE_MAX, PACKAGING_RESERVE_FRACTION * wall)
        job = WorkerJob(problem=problem, request_id=query.request_id, encoding=request.encoding,
                        deadline_at=now + wall - reserve, max_horizon=limits.max_horizon, samples_capped=capped,
                        size_field=self._size_field(request), keep_warm=self._warm.enabled)
        if request.warm_start is not None:  # a re-plan: start from that answer if this caller's is held
            job.warm_start = (self._warm.get((request.warm_start, request.warm_token))
                              if request.warm_token is not None else None)
            query.warm = USED if job.warm_start is not None else UNKNOWN
        if job.warm_start is None and fans_out(problem, self.config.workers):  # a re-plan never re-runs the starts
            fan = FanOut(query, job, problem.solver.starts, now, starts_until=now + wall - 2 * reserve,
                         gather_by=now + wall - reserve, hard=hard)
            self._fanouts[query.query_id] = fan
            fan.send(self.pool, worker, *fan.next_start())
            return
        try:
            self.pool.assign(worker, query.query_id, job, request_id=query.request_id, hard_deadline=hard)
        except (OSError, ValueError):
            # the worker died between its last message and now: requeue, its death comes next
            self._running.pop(query.query_id, None)
            worker.job_id = None
            query.answer_by = None
            self._pending.appendleft(query)

    def _size_field(self, request: Request) -> str:
        """The field named when a solve of ``request`` runs out of memory (the estimate's)."""
        return estimate_memory(request.problem, request.size, self.config.limits.max_worker_memory)[1]

    def _death_error(self, query: AdmittedQuery, event: WorkerEvent) -> ServiceError:
        """The error of a query whose worker died while solving it."""
        limit = self.config.limits.max_worker_memory
        if event.memory >= OOM_FRACTION * limit:
            # out of memory: the same request would exhaust any worker, so it is not retryable
            return ServiceError(
                ErrorCode.TOO_LARGE, self._size_field(query.request),
                f"{event.message} at {event.memory / 1024 ** 3:.2f} GiB of its {limit / 1024 ** 3:.2f} GiB "
                "memory limit while solving this request; make the problem smaller", retryable=False)
        return ServiceError(ErrorCode.INTERNAL, None, f"{event.message} while solving this request; the worker is "
                            "being replaced", retryable=True)

    def _answer_done(self, query: AdmittedQuery, event: WorkerEvent, solve_s: float) -> None:
        """Answer a query with a worker's ``done`` event (its solution or its error)."""
        result = event.result
        if result.ok:
            token = None
            if result.warm is not None:  # kept for its caller: the token is the caller's key to it
                token = secrets.token_urlsafe(WARM_TOKEN_BYTES)
                if not self._warm.put((query.request_id, token), result.warm):
                    token = None
            load = self.load()
            load["in_flight"] -= self._weights.get(query.query_id, 1)  # freed with its answer, before the reply
            meta = ReplyMeta(request_id=query.request_id, instance=self.instance,
                             encoding=query.request.encoding,
                             queued_s=round((query.dispatched or query.received) - query.received, 6),
                             solve_s=round(solve_s, 6), worker=event.pid,
                             extra={"load": load, "status": result.status})
            if query.warm:
                meta.extra["warm_start"] = query.warm
            if token is not None:
                meta.extra["warm_token"] = token
            self._finish(query, payload=result.body, encoding=query.request.encoding, meta=meta,
                         status=result.status or "")
        else:
            self._finish(query, error=ServiceError.from_bytes(result.body))

    def _on_event(self, event: WorkerEvent) -> None:
        query = self._query_of(event.job_id)
        if event.kind == "done" and query is not None and event.result.traceback is not None:
            log.error("request %s failed in worker %s:\n%s", query.request_id, event.pid, event.result.traceback)
        if event.kind == "done" and isinstance(event.job_id, tuple):
            self._on_part(event)
        elif event.kind == "done":
            query = self._running.pop(event.job_id, None)
            if query is None:  # already answered (timed out): say how the worker's solve ended
                log.info("task %d: late result from worker %s dropped (result=%s status=%s solve_s=%.3f)",
                         event.job_id, event.pid, _outcome(event), event.result.status or "-", event.result.elapsed)
                return
            self._answer_done(query, event, event.result.elapsed)
        elif event.kind == "died":
            log.warning("%s", event.message)
            if query is not None:
                self._lose(event.job_id, Status.ERROR, f"lost: {event.message}", self._death_error(query, event))
        elif event.kind == "fatal":
            log.error("worker %d could not start: %s", event.worker, event.message)

    def _on_part(self, event: WorkerEvent) -> None:
        """A fan-out part's result: a start's is recorded, the gather part's is the answer."""
        part = event.job_id
        fan = self._fanouts.get(part[0])
        if fan is None or not fan.owns(part):
            log.info("part %s: late result from worker %s dropped (result=%s status=%s)", part, event.pid,
                     _outcome(event), event.result.status or "-")
        elif part[1] == GATHER:
            self._answer_done(self._running.pop(part[0]), event, time.monotonic() - fan.started)
        else:
            self._settle(fan, fan.record(part, event.result))

    def _query_of(self, job_id) -> AdmittedQuery | None:
        """The running query a job id (a query's id, or a fan-out's part id still awaited) belongs to."""
        if isinstance(job_id, tuple):
            fan = self._fanouts.get(job_id[0])
            return fan.query if fan is not None and fan.owns(job_id) else None
        return self._running.get(job_id) if job_id is not None else None

    def _lose(self, job_id, status: Status, reason: str, error: ServiceError) -> None:
        """A job that will not report: a query's job (or a gather part) is answered ``error``, a
        lost start is listed as ``status`` with ``reason`` and the others go on."""
        fan = self._fanouts.get(job_id[0]) if isinstance(job_id, tuple) else None
        if fan is not None and job_id[1] != GATHER:
            self._settle(fan, fan.lost(job_id, status, reason, error))
        else:
            self._finish(self._running.pop(job_id[0] if fan is not None else job_id), error=error)

    def _settle(self, fan: FanOut, error: ServiceError | None) -> None:
        """Answer a fan-out's query with ``error`` now (if any)."""
        if error is not None:
            self._finish(self._running.pop(fan.query.query_id), error=error)

    def _shutdown_step(self, now: float) -> bool:
        """One step of the drain; True when the scheduler may exit."""
        self._take_intake()
        reading = list(self._to_parse) + list(self._parsing.values())  # not read yet: another instance reads it
        self._to_parse.clear()
        self._parsing.clear()
        for query in reading + list(self._pending):
            self._finish(query, error=ServiceError(ErrorCode.BUSY, None, "this instance is shutting down",
                                                   retryable=True))
        self._pending.clear()
        for fan in list(self._fanouts.values()):  # a running fan-out gathers the starts it has out
            self._settle(fan, fan.stop_starting("not begun: the instance is shutting down"))
        self._dispatch(now, gathers_only=True)
        if self._running and now < self._shutdown_at:
            return False
        for query in list(self._running.values()):
            self._finish(query, error=ServiceError(
                ErrorCode.INTERNAL, None, "this instance shut down before the solve finished", retryable=True))
        self._running.clear()
        return True

    def _reject_leftovers(self, reason: str) -> None:
        """After the scheduler stopped: anything admitted late gets BUSY."""
        self._abort_all(ServiceError(ErrorCode.BUSY, None, reason, retryable=True))

    def _abort_all(self, error: ServiceError) -> None:
        """Stop admitting; answer the intake ``BUSY`` and every queued or running query ``error``."""
        with self._lock:
            self._closing = True
            intake, self._intake = list(self._intake), deque()
        for query in intake:
            self._finish(query, error=ServiceError(ErrorCode.BUSY, None, error.reason, retryable=True))
        for query in list(self._to_parse) + list(self._parsing.values()) + list(self._pending) + list(self._running.values()):
            if not query.answer.done:
                self._finish(query, error=ServiceError(error.code, error.field, error.reason, retryable=True))
        self._pending.clear()
        self._running.clear()
        self._to_parse.clear()
        self._parsing.clear()


def _outcome(event: WorkerEvent) -> str:
    """``ok`` or ``error``: how a job ended, for a log line."""
    return "ok" if event.result is not None and event.result.ok else "error"


__all__ = ["Scheduler"]
