"""One admitted plan query and its single answer (shared by the Zenoh callbacks and the scheduler)."""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from typing import Callable

import zenoh

from service.protocol import Request, ServiceError

log = logging.getLogger("service.server")


class Answer:
    """One Zenoh query, answered at most once and always dropped after its answer.

    ``on_ok(payload, encoding, attachment)``, when given, is called after a successful reply was
    sent (the ROS 2 adapter publishes it; it must not block).
    """

    __slots__ = ("_query", "_key", "_lock", "_done", "_on_ok")

    def __init__(self, query: zenoh.Query, key: str,
                 on_ok: Callable[[bytes, str, bytes | None], None] | None = None) -> None:
        self._query = query
        self._key = key
        self._lock = threading.Lock()
        self._done = False
        self._on_ok = on_ok

    @property
    def key(self) -> str:
        """The key the query was sent to (and the reply goes to)."""
        return self._key

    @property
    def done(self) -> bool:
        """True once answered."""
        return self._done

    def _finish(self, send: Callable[[zenoh.Query], None]) -> bool:
        with self._lock:
            if self._done:
                log.warning("a second answer to one query was suppressed")
                return False
            self._done = True
        try:
            send(self._query)
        except Exception:  # the querier may be gone; the query is still dropped
            log.exception("could not send a reply")
        finally:
            try:
                self._query.drop()
            except Exception:
                log.exception("could not drop a query")
            self._query = None
        return True

    def ok(self, payload: bytes, encoding: str, attachment: bytes | None = None) -> bool:
        """Reply with a sample (and drop)."""
        sent = self._finish(lambda q: q.reply(self._key, payload, encoding=zenoh.Encoding(encoding),
                                              attachment=attachment))
        if sent and self._on_ok is not None:
            self._on_ok(payload, encoding, attachment)
        return sent

    def err(self, error: ServiceError) -> bool:
        """Reply with an error body (and drop)."""
        body = error.to_bytes()
        return self._finish(lambda q: q.reply_err(body, encoding=zenoh.Encoding.APPLICATION_JSON))


@dataclass(eq=False)
class AdmittedQuery:
    """An admitted plan query, from intake to its answer (what the scheduler holds; a worker runs
    the :mod:`service.jobs` it becomes).

    Attributes:
        query_id: the instance's sequence number of the query (``task=`` in the log line).
        answer: where the single answer goes.
        payload: the raw query payload (emptied once parsed).
        received: ``time.monotonic()`` at admission.
        request: the parsed request (after the scheduler parsed it).
        request_id: the caller's id, or one made up.
        deadline_at: the caller's deadline as a monotonic instant, if any.
        dispatched: when it was handed to a worker.
        worker_pid: the worker solving it.
        budget: seconds the solve may take, from dispatch (NLP build included).
        budget_field: what set the budget (``deadline`` or ``solver.max_wall_time``).
        answer_by: when the scheduler answers ``TIMEOUT`` if the worker has not answered.
        warm: for a request naming a ``warm_start``: ``used`` or ``unknown`` (:mod:`service.warm`).
    """

    query_id: int
    answer: Answer
    payload: bytes
    received: float
    request: Request | None = None
    request_id: str = ""
    deadline_at: float | None = None
    dispatched: float | None = None
    worker_pid: int | None = None
    budget: float = 0.0
    budget_field: str = "solver.max_wall_time"
    answer_by: float | None = None
    warm: str = ""


__all__ = ["Answer", "AdmittedQuery"]
