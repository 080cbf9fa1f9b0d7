"""The Zenoh planning service: one instance's session, queryables and lifecycle.

Threads and processes of one instance::

    Zenoh callbacks ──(admit: size check, capacity counter, append)──> scheduler intake
      (answer models/problems/schema/health from precomputed bytes)
    scheduler thread (service.scheduler): parse, queue, dispatch, collect results, reply, drop
    worker processes (service.pool, service.worker; spawn context, long-lived, warm NLP caches)

* A Zenoh callback never blocks and never parses: it checks the payload size and the capacity
  (``workers + max_queue`` requests in flight, ``BUSY`` beyond) and hands the query to the
  scheduler, which answers it exactly once.
* The pool is started before the Zenoh session is opened, and replacement workers are spawned
  (never forked), so no child inherits Zenoh's runtime threads.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
import tomllib
from pathlib import Path
from typing import Callable

import zenoh

import planner
from planner.dynamics import model_catalog
from planner.errors import CollocateError
from planner.problem import load_problem, parse_problem, problem_json_schema
from planner.registry import import_plugin
from service.answer import Answer
from service.config import (ServiceConfig, default_problems_dir, endpoints_of, taken_endpoints, zenoh_config,
                            zenoh_message)
from service.intake import PARSE_JOB
from service.pool import WorkerEvent, WorkerPool
from service.protocol import PROTOCOL_VERSION, ErrorCode, Keys, ServiceError
from service.scheduler import Scheduler
from service.worker import DEFAULT_JOB, solve_job

log = logging.getLogger(__name__)


def _problems_payload(directory: Path) -> dict:
    out = {}
    for path in sorted(directory.glob("*.toml")) if directory.is_dir() else []:
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
            parse_problem(data)
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError, CollocateError) as exc:
            log.warning("problems: skipping %s: %s", path.name, exc)
            continue
        out[path.stem] = data
    return out


class PlannerServer:
    """One instance of the planning service.

    Usage::

        server = PlannerServer(ServiceConfig(workers=2), zenoh_config())
        server.start()           # workers first, then the Zenoh session
        server.serve_forever(stop_event)
        server.close()           # drain, answer or error every query, close the session

    Args:
        config: service settings (validated here).
        zconf: the Zenoh configuration (default: :func:`service.config.zenoh_config`).
        job: worker job ``"module:function"`` (tests substitute a stand-in).
        on_answer: called with ``(payload, encoding, attachment)`` of every successful plan reply
            (the ROS 2 adapter's publisher, :mod:`service.ros2.adapter`); it must not block.
    """

    def __init__(self, config: ServiceConfig, zconf: zenoh.Config | None = None, *, job: str = DEFAULT_JOB,
                 on_answer: Callable[[bytes, str, bytes | None], None] | None = None) -> None:
        self.config = config.validate()
        self.keys = Keys(config.prefix, config.instance)
        self._zconf = zconf
        self._job = job
        self._pool: WorkerPool | None = None
        self._parsers: WorkerPool | None = None
        self._scheduler: Scheduler | None = None
        self._session: zenoh.Session | None = None
        self._declared: list = []
        self._token = None
        self._started = time.time()
        self._started_mono = time.monotonic()
        self._info: dict[str, bytes] = {}
        self._closed = False
        self._own_plan = zenoh.KeyExpr(self.keys.plan_on(config.instance))
        self._on_answer = on_answer
        self.listen: list[str] = []

    # -- lifecycle --------------------------------------------------------------------------------
    def start(self) -> None:
        """Import plugins, start the workers, open the session, declare the keys, go live.

        Raises:
            RuntimeError: a plugin or a worker failed, or the session could not open.
        """
        for name in self.config.plugins:
            try:
                import_plugin(name)
            except Exception as exc:  # noqa: BLE001 - whatever a plugin's import raises fails the start-up, naming it
                raise RuntimeError(f"--plugin {name}: cannot import: {type(exc).__name__}: {exc}") from None
        problems_dir = Path(self.config.problems_dir) if self.config.problems_dir else default_problems_dir()
        self._info = {
            "models": json.dumps(model_catalog()).encode(),
            "problems": json.dumps(_problems_payload(problems_dir), default=str).encode(),
            "schema": json.dumps(problem_json_schema()).encode(),
        }
        for path in self.config.prewarm:  # a bad file fails the start-up here, naming it
            try:
                load_problem(path)
            except CollocateError as exc:
                raise RuntimeError(f"--prewarm {path}: {exc}") from None
        zconf = self._zconf if self._zconf is not None else zenoh_config()
        self.listen = endpoints_of(zconf, "listen")
        taken = taken_endpoints(self.listen)  # refused before any worker starts
        if taken:
            raise RuntimeError(f"--listen {taken[0]}: the address is in use (another collocate serve, or a Zenoh "
                               f"router such as rmw_zenohd): listen elsewhere (--listen tcp/127.0.0.1:PORT), or join "
                               f"that router as a client (--mode client --connect {taken[0]}; docs/service.md)")
        self._pool = WorkerPool(self.config.workers, plugins=self.config.plugins, job=self._job,
                                prewarm=self.config.prewarm, max_memory=self.config.limits.max_worker_memory)
        self._pool.start(self.config.startup_timeout)  # before Zenoh starts its threads
        if self.config.parse_workers:  # large payloads are read there, off the scheduler thread
            self._parsers = WorkerPool(self.config.parse_workers, plugins=self.config.plugins, job=PARSE_JOB,
                                       max_memory=self.config.limits.max_worker_memory)
            self._parsers.launch()
        try:
            self._session = zenoh.open(zconf)
        except Exception as exc:  # noqa: BLE001 - zenoh's own errors: the session could not open
            self._pool.close(0)
            if self._parsers is not None:
                self._parsers.close(0)
            raise RuntimeError(f"cannot open the Zenoh session: {zenoh_message(exc)}") from None
        self._scheduler = Scheduler(self.config, self.keys.instance, self._pool, self._parsers)
        self._scheduler.start()
        k = self.keys
        declare = self._session.declare_queryable
        self._declared = [
            declare(k.plan, self._on_any_plan, complete=True),
            declare(k.plan_on(k.instance), self._on_plan, complete=True),
            declare(k.models, self._info_handler("models", k.models)),
            declare(k.problems, self._info_handler("problems", k.problems)),
            declare(k.schema, self._info_handler("schema", k.schema)),
            declare(k.health, self._health_handler(k.health)),
            declare(k.health_of(k.instance), self._health_handler(k.health_of(k.instance))),
        ]
        self._token = self._session.liveliness().declare_token(k.alive(k.instance))
        log.info("instance %s serving under %s with %d workers", k.instance, k.prefix, self.config.workers)

    def serve_forever(self, stop: threading.Event, poll: float = 0.5) -> None:
        """Block until ``stop`` is set (signal handlers set it)."""
        while not stop.wait(poll):
            if self._scheduler is not None and not self._scheduler.alive():
                log.error("the scheduler thread ended unexpectedly; shutting down")
                return

    def close(self, drain: bool = True) -> None:
        """Shut down: stop admitting, withdraw the liveliness token, let running solves finish
        (up to ``drain_timeout``), answer everything else, stop the workers, close the session.

        Idempotent.  Queued requests are answered ``BUSY`` (retryable: another instance can take
        them); solves still running after the drain time get a retryable ``INTERNAL`` error; a
        query arriving at any time before the session closes is answered ``BUSY``.
        """
        if self._closed:
            return
        self._closed = True
        if self._scheduler is not None:
            self._scheduler.stop_admitting()
        if self._token is not None:
            self._token.undeclare()
            self._token = None
        if self._scheduler is not None:
            self._scheduler.shutdown(self.config.drain_timeout if drain else 0.0)
        if self._pool is not None:
            self._pool.close()
        if self._parsers is not None:
            self._parsers.close()
        # the queryables stay declared until the session closes: a query that reaches this instance
        # meanwhile is answered BUSY ("shutting down") by the callback, never left without a reply
        # (undeclaring them first left up to 0.7 s in which queries got no reply at all)
        self._declared = []
        if self._session is not None:
            log.info("instance %s: closing its Zenoh session", self.keys.instance)
            self._session.close()
            self._session = None
        if self._scheduler is not None:  # an instance that never started says nothing more than its error
            log.info("instance %s closed (%s)", self.keys.instance, self._scheduler.snapshot()["counts"])

    def submit(self, answer, data: bytes) -> str | None:
        """Hand a plan request from another front end (the ROS 2 adapter) to the scheduler, as if it
        came on the plan key: ``data`` is the JSON payload, ``answer`` gets the one answer (``key``,
        ``done``, ``ok``, ``err``, as :class:`~service.answer.Answer`).  Returns ``None``, or the reason
        it was refused (the caller answers ``BUSY``)."""
        if self._scheduler is None or self._closed:
            return "this instance is not serving"
        return self._scheduler.admit(answer, data)

    def hurry(self) -> None:
        """During :meth:`close`: stop waiting for running solves (a second SIGINT/SIGTERM)."""
        if self._scheduler is not None:
            self._scheduler.hurry()

    def __enter__(self) -> "PlannerServer":
        self.start()
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # -- Zenoh callbacks (must not block) ---------------------------------------------------------
    def _on_any_plan(self, query: zenoh.Query) -> None:
        """``<prefix>/plan``.  A wildcard query that also reaches this instance's own plan key is
        left to that queryable, so each instance refuses it once (not once per queryable)."""
        key = str(query.key_expr)
        if key != self.keys.plan and zenoh.KeyExpr(key).intersects(self._own_plan):
            query.drop()
            return
        self._on_plan(query)

    def _on_plan(self, query: zenoh.Query) -> None:
        key = str(query.key_expr)
        answer = Answer(query, key, self._on_answer)
        scheduler = self._scheduler
        try:
            if key not in (self.keys.plan, self.keys.plan_on(self.keys.instance)):
                scheduler.count("BAD_REQUEST")
                answer.err(ServiceError(ErrorCode.BAD_REQUEST, None, f"a plan query must name one key "
                                        f"({self.keys.plan} or {self.keys.prefix}/<instance>/plan), got {key}: "
                                        "a wildcard would run the solve on every instance",
                                        instance=self.keys.instance))
                return
            payload = query.payload
            size = len(payload) if payload is not None else 0
            limit = self.config.limits.max_payload_bytes
            if size > limit:
                scheduler.count("TOO_LARGE")
                answer.err(ServiceError(ErrorCode.TOO_LARGE, None, f"payload of {size} bytes exceeds this "
                                        f"service's limit of {limit} bytes", instance=self.keys.instance))
                return
            data = payload.to_bytes() if payload is not None else b""
            reason = scheduler.admit(answer, data)
            if reason is not None:
                scheduler.count("BUSY")
                answer.err(ServiceError(ErrorCode.BUSY, None, reason, instance=self.keys.instance))
        except Exception as exc:  # the query still gets its one answer
            log.exception("plan callback failed")
            if not answer.done:
                answer.err(ServiceError(ErrorCode.INTERNAL, None, f"internal error: {exc}", retryable=True,
                                        instance=self.keys.instance))

    # Information queryables reply on their own key, which intersects any query that reached them
    # (a wildcard query such as <prefix>/** gets one reply per key, not one key twice).
    def _info_handler(self, name: str, key: str) -> Callable[[zenoh.Query], None]:
        def handler(query: zenoh.Query) -> None:
            Answer(query, key).ok(self._info[name], "application/json")
        return handler

    def _health_handler(self, key: str) -> Callable[[zenoh.Query], None]:
        def handler(query: zenoh.Query) -> None:
            try:
                body = json.dumps(self.health()).encode()
            except Exception as exc:  # noqa: BLE001 - still one answer
                Answer(query, key).err(ServiceError(ErrorCode.INTERNAL, None, f"health failed: {exc}"))
                return
            Answer(query, key).ok(body, "application/json")
        return handler

    def health(self) -> dict:
        """The instance's health (what the ``health`` key answers)."""
        snap = self._scheduler.snapshot() if self._scheduler is not None else {}
        return {
            "instance": self.keys.instance,
            "version": getattr(planner, "__version__", "unknown"),
            "protocol": PROTOCOL_VERSION,
            "prefix": self.keys.prefix,
            "state": snap.get("state", "starting"),
            "pid": os.getpid(),
            "started_at": self._started,
            "uptime_s": round(time.monotonic() - self._started_mono, 3),
            "workers": self.config.workers,
            "workers_ready": snap.get("workers_ready", 0),
            "busy_workers": snap.get("busy_workers", 0),
            "queue_depth": snap.get("queue_depth", 0),
            "running": snap.get("running", 0),
            "in_flight": snap.get("in_flight", 0),
            "capacity": self.config.capacity,
            "max_queue": self.config.max_queue,
            "counts": snap.get("counts", {}),
            "warm_starts": snap.get("warm_starts", {}),
            "limits": self.config.limits.to_dict(),
            "listen": self.listen,
            "worker_processes": snap.get("worker_processes", []),
        }


__all__ = ["PlannerServer", "WorkerPool", "WorkerEvent", "solve_job", "DEFAULT_JOB"]
