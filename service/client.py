"""Client of the planning service: discovery through liveliness, load spreading, retries.

Usage::

    from service.client import PlannerClient

    with PlannerClient("tcp/127.0.0.1:17447") as client:
        solution = client.plan(problem, timeout=60)      # a planner.results.solution.Solution
        print(solution.status, solution.final_time)

The client watches the instances' liveliness tokens (``<prefix>/alive/<instance>``) and sends
each request to one named instance (``<prefix>/<instance>/plan``): the least loaded per worker,
judged by this client's own requests outstanding and by the load the instances report (in
every reply, and in their ``health``, polled in the background at most once a second while the
client is used), picked at random among equals so that independent clients do not all start
on the same instance.  It retries elsewhere when an
instance answers ``BUSY`` (with a short randomized back-off once every instance is busy), when
it answers a retryable error (a worker died, a deadline passed in its queue), and when it
answers nothing at all (it was killed: the reply set is empty).  Errors that retrying cannot
fix (``BAD_REQUEST``, ``UNKNOWN_MODEL``, ``TOO_LARGE``...) are raised at once as
:class:`~service.protocol.ServiceError`.
"""

from __future__ import annotations

import json
import logging
import os
import random
import threading
import time
import uuid
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import zenoh

from planner.problem import Problem, inline_files, load_problem
from planner.results.solution import Solution, Status
from service.config import zenoh_config, validate_prefix
from service.protocol import (DEFAULT_PREFIX, ErrorCode, Keys, ReplyMeta, ServiceError, decode_reply,
                              make_request)

log = logging.getLogger(__name__)

ZENOH_TIMEOUT = b"Timeout"  # the payload of the error reply Zenoh makes up when a query times out
SUSPECT_SECONDS = 5.0  # an instance that answered nothing is avoided this long (or until it reappears)
LOAD_REFRESH = 1.0  # s between background health polls while the client is used
LOAD_TTL = 3.0  # s a reported load is trusted


ProblemLike = Problem | Mapping | str | os.PathLike


def as_problem(problem: ProblemLike) -> Problem | Mapping:
    """What :meth:`PlannerClient.plan` accepts, as a request's problem: a path (``str`` or
    ``os.PathLike``) to a problem file is read with :func:`planner.problem.load_problem`; a
    :class:`~planner.problem.Problem` is kept, and so is a mapping (JSON data, validated by the
    server).  A problem whose ``model.urdf`` names a file (relative to its problem file) travels
    with that file's text as ``model.urdf_text`` (:func:`planner.problem.inline_files`): the
    service reads no files.

    Raises:
        TypeError: anything else.
        planner.errors.ProblemError: the file cannot be read or is not a valid problem.
        planner.errors.ModelError: (field ``model.urdf``) its URDF file cannot be read.
    """
    if isinstance(problem, Problem):
        return inline_files(problem)
    if isinstance(problem, Mapping):
        return problem
    if isinstance(problem, (str, os.PathLike)):
        return inline_files(load_problem(problem))
    raise TypeError(f"a problem must be a Problem, a mapping of its fields or the path of a .toml/.json problem "
                    f"file, got {type(problem).__name__}")


@dataclass
class PlanResult:
    """A solution with the facts of its delivery.

    Attributes:
        solution: the answer (the ``JointTrajectory``-shaped dict for ``encoding="ros"``).
        instance: the instance that solved it.
        request_id: the request's id.
        attempts: queries sent (1 when the first instance answered).
        round_trip_s: wall seconds from the call to the decoded answer.
        meta: the reply attachment (queue and solve times, worker pid).
    """

    solution: Solution | dict
    instance: str
    request_id: str
    attempts: int
    round_trip_s: float
    meta: ReplyMeta


class PlannerClient:
    """A connection to one or more planning-service instances.

    Thread-safe: several threads may call :meth:`plan` at once (see :meth:`plan_many`).

    Args:
        connect: endpoint(s) of the instance(s) or router(s), default ``tcp/127.0.0.1:17447``.
        mode: Zenoh mode (``peer`` by default, ``client`` to go through a router).
        listen: endpoints this client listens on (default: none).
        config_file: a Zenoh JSON5 configuration (TLS, access control); see ``docs/service.md``.
        prefix: the service's key prefix.
        discovery_timeout: seconds to wait for a first instance to appear.
        max_attempts: queries per request that may fail (no answer, retryable error) before the
            request fails; ``BUSY`` answers do not count (they are retried until the timeout).
    """

    def __init__(self, connect: str | Sequence[str] | None = None, *, mode: str | None = None,
                 listen: Sequence[str] | None = None, config_file: str | Path | None = None,
                 prefix: str = DEFAULT_PREFIX, discovery_timeout: float = 3.0, max_attempts: int = 3) -> None:
        self.keys = Keys(validate_prefix(prefix))
        endpoints = [connect] if isinstance(connect, str) else (list(connect) if connect is not None else None)
        conf = zenoh_config(role="client", mode=mode, listen=listen, connect=endpoints, config_file=config_file)
        self.discovery_timeout = discovery_timeout
        self.max_attempts = max(1, int(max_attempts))
        self._cond = threading.Condition()
        self._alive: set[str] = set()
        self._suspect: dict[str, float] = {}
        self._outstanding: Counter[str] = Counter()
        self._load: dict[str, tuple[float, int, float]] = {}  # instance -> (in flight, workers, when)
        self._polled = 0.0
        self._polling = False
        self._random = random.Random()
        self._waited = False  # after the first discovery wait, absence is known: later waits are short
        self._session: zenoh.Session | None = zenoh.open(conf)
        try:
            self._watch = self._session.liveliness().declare_subscriber(self.keys.alive_glob, self._on_alive,
                                                                        history=True)
        except Exception:
            self._session.close()
            raise

    # -- lifecycle
    def close(self) -> None:
        """Close the Zenoh session (idempotent)."""
        session, self._session = self._session, None
        if session is None:
            return
        try:
            self._watch.undeclare()
        except Exception:  # noqa: BLE001 - closing anyway: a failed undeclare must not keep the session open
            pass
        session.close()

    def __enter__(self) -> "PlannerClient":
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    def _require_session(self) -> zenoh.Session:
        if self._session is None:
            raise RuntimeError("the client is closed")
        return self._session

    # -- discovery (the callback only updates a set)
    def _on_alive(self, sample: zenoh.Sample) -> None:
        name = self.keys.instance_of_alive(str(sample.key_expr))
        if name is None:
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(name)
                self._suspect.pop(name, None)
            else:
                self._alive.discard(name)
            self._cond.notify_all()

    def instances(self) -> list[str]:
        """The instances currently alive, sorted."""
        with self._cond:
            return sorted(self._alive)

    def wait_for_instances(self, count: int = 1, timeout: float | None = None) -> list[str]:
        """Wait until at least ``count`` instances are alive (or the timeout passes).

        Returns:
            The instances alive at return, sorted (possibly fewer than ``count``).
        """
        timeout = self.discovery_timeout if timeout is None else timeout
        with self._cond:
            self._cond.wait_for(lambda: len(self._alive) >= count, timeout)
            self._waited = True
            return sorted(self._alive)

    # -- load (reported by the instances) and the choice of an instance
    def note_load(self, instance: str, load: Mapping | None) -> None:
        """Record an instance's reported load (``{in_flight, workers}``, from a reply or health)."""
        if not isinstance(load, Mapping):
            return
        try:
            in_flight, workers = float(load["in_flight"]), max(1, int(load["workers"]))
        except (KeyError, TypeError, ValueError):
            return
        with self._cond:
            self._load[instance] = (in_flight, workers, time.monotonic())

    def _refresh_loads(self) -> None:
        try:
            for h in self.health(timeout=0.5):
                self.note_load(str(h.get("instance", "")), h)
        except Exception:  # best effort; replies carry the load too
            log.debug("load poll failed", exc_info=True)
        finally:
            with self._cond:
                self._polling = False

    def _score(self, instance: str, now: float) -> float:
        """Requests in flight per worker: the larger of this client's own count and the reported one."""
        mine = self._outstanding[instance]
        in_flight, workers, when = self._load.get(instance, (0.0, 1, 0.0))
        reported = in_flight if now - when <= LOAD_TTL else 0.0
        return max(mine, reported) / workers

    def _choose(self, exclude: set[str], prefer: str | None = None) -> str | None:
        """The least loaded live instance not in ``exclude`` (``prefer`` when it is one of them)."""
        now = time.monotonic()
        with self._cond:
            candidates = [i for i in self._alive if i not in exclude]
            if not candidates:
                return None
            if prefer in candidates:  # a re-plan goes where its warm start is kept
                self._outstanding[prefer] += 1
                return prefer
            if not self._polling and now - self._polled >= LOAD_REFRESH and self._session is not None:
                self._polling, self._polled = True, now
                threading.Thread(target=self._refresh_loads, name="collocate-load-poll", daemon=True).start()
            fresh = [i for i in candidates if self._suspect.get(i, 0.0) <= now] or candidates
            scores = {i: self._score(i, now) for i in fresh}
            least = min(scores.values())
            choice = self._random.choice(sorted(i for i in fresh if scores[i] == least))
            self._outstanding[choice] += 1
            if choice in self._load:  # count this request in the reported figure until the next report
                in_flight, workers, when = self._load[choice]
                self._load[choice] = (in_flight + 1, workers, when)
            return choice

    def _release(self, instance: str | None) -> None:
        if instance is None:
            return
        with self._cond:
            self._outstanding[instance] -= 1
            if self._outstanding[instance] <= 0:
                del self._outstanding[instance]

    def _mark_suspect(self, instance: str) -> None:
        with self._cond:
            self._suspect[instance] = time.monotonic() + SUSPECT_SECONDS

    # -- one query
    def _query(self, key: str, payload: bytes | None, timeout: float):
        """Send one query; return ``(kind, value, elapsed)`` with kind ``ok`` (payload bytes,
        attachment bytes), ``err`` (a ServiceError), ``timeout`` or ``empty``.

        Zenoh itself answers a query that times out with an error reply whose payload is
        ``Timeout`` (not one of our JSON bodies); that is reported as ``timeout``."""
        session = self._require_session()
        started = time.monotonic()
        kwargs: dict[str, Any] = {"timeout": max(0.01, timeout)}
        if payload is not None:
            kwargs.update(payload=payload, encoding=zenoh.Encoding.APPLICATION_JSON)
        result = None
        extra = 0
        for reply in session.get(key, **kwargs):
            if result is not None:
                extra += 1
                continue
            if reply.ok is not None:
                sample = reply.ok
                attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
                result = ("ok", (sample.payload.to_bytes(), attachment))
            else:
                body = reply.err.payload.to_bytes()
                result = ("timeout", None) if body == ZENOH_TIMEOUT else ("err", ServiceError.from_bytes(body))
        if extra:
            log.warning("%s: %d extra replies ignored", key, extra)
        elapsed = time.monotonic() - started
        if result is None:
            return "empty", None, elapsed
        return result[0], result[1], elapsed

    # -- planning
    def plan(self, problem: ProblemLike, timeout: float = 60.0, *, encoding: str = "json",
             instance: str | None = None, request_id: str | None = None,
             attempt_timeout: float | None = None, warm_start: "PlanResult | str | None" = None,
             warm_token: str | None = None) -> Solution | dict:
        """Solve a problem on the service.

        Args:
            problem: a :class:`~planner.problem.Problem`, its JSON data (a dict as in a TOML file), or
                the path of a problem file (``str`` or ``Path``; see :func:`as_problem`).
            timeout: total seconds to wait, retries included; also sent as the request's deadline.
            encoding: reply encoding, ``json``, ``binary`` (faster for long trajectories) or ``ros``
                (the answer is then the ``JointTrajectory``-shaped dict of
                :func:`planner.results.output.to_ros`; its status is in ``PlanResult.meta.extra["status"]``).
            instance: send only to this instance (no spreading, no failover).
            request_id: id echoed in the reply (default: a random one).
            attempt_timeout: seconds one instance is given before the request moves to another
                (default: the whole ``timeout``).  Only useful against instances that hang without
                dying (a dead one answers nothing at once); it must exceed the solve time.
            warm_start: a re-plan: the :class:`PlanResult` of an earlier answer (sent to the
                instance that gave it while it is alive, with the secret token its reply carried),
                or that answer's request id (then give ``warm_token``).  The solve starts from that
                answer's primal-dual point when the instance still holds it for this caller, else
                cold; ``PlanResult.meta.extra["warm_start"]`` says which (``used``, ``unknown``).
            warm_token: with a request id as ``warm_start``: the token of that answer's reply
                (``PlanResult.meta.extra["warm_token"]``); without it an id alone is ``unknown``.

        Returns:
            The :class:`~planner.results.solution.Solution` (a dict for ``encoding="ros"``); an infeasible
            problem is a solution with that status, not an error.

        Raises:
            ServiceError: the request is invalid (``BAD_REQUEST``, ``UNKNOWN_MODEL``,
                ``TOO_LARGE``, naming the field), no instance answered in time (``TIMEOUT``,
                ``UNAVAILABLE``), or the service failed (``INTERNAL``).
        """
        return self.plan_detailed(problem, timeout, encoding=encoding, instance=instance, request_id=request_id,
                                  attempt_timeout=attempt_timeout, warm_start=warm_start,
                                  warm_token=warm_token).solution

    def plan_detailed(self, problem: ProblemLike, timeout: float = 60.0, *, encoding: str = "json",
                      instance: str | None = None, request_id: str | None = None,
                      attempt_timeout: float | None = None,
                      warm_start: "PlanResult | str | None" = None, warm_token: str | None = None) -> PlanResult:
        """Like :meth:`plan`, also saying which instance answered, after how many attempts."""
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0, got {timeout}")
        if isinstance(warm_start, PlanResult):
            warm_id, prefer = warm_start.request_id, warm_start.instance or None
            warm_token = warm_token or warm_start.meta.extra.get("warm_token")
        elif warm_start is None or isinstance(warm_start, str):
            warm_id, prefer = warm_start, None
        else:
            raise TypeError(f"warm_start: expected a PlanResult or a request id, got {type(warm_start).__name__}")
        problem = as_problem(problem)
        started = time.monotonic()
        deadline = started + timeout
        rid = request_id or uuid.uuid4().hex[:16]
        failed: set[str] = set()
        busy: set[str] = set()
        attempts = failures = busy_rounds = 0
        last: ServiceError | None = None
        tried_any_key = False
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ServiceError(ErrorCode.TIMEOUT, None, f"no answer within {timeout:g} s after {attempts} "
                                   f"attempt(s)" + (f"; last: {last}" if last else ""), request_id=rid)
            if instance is not None:
                target, key = instance, self.keys.plan_on(instance)
                with self._cond:
                    self._outstanding[instance] += 1
                if instance in busy:
                    busy.clear()
            else:
                target = self._choose(failed | busy, prefer)
                key = self.keys.plan_on(target) if target is not None else None
            if target is None:
                if busy:  # every live instance is busy: back off, then try them all again
                    busy_rounds += 1
                    pause = min(0.5, 0.02 * 2 ** min(busy_rounds, 5)) * (0.5 + random.random())
                    time.sleep(min(pause, max(0.0, remaining)))
                    busy.clear()
                    continue
                wait = 0.25 if self._waited else self.discovery_timeout
                alive = self.wait_for_instances(1, min(wait, remaining))
                if set(alive) - failed:
                    continue
                if tried_any_key or failures >= self.max_attempts:
                    raise ServiceError(ErrorCode.UNAVAILABLE, None, "no planning-service instance answered"
                                       + (f" (tried: {', '.join(sorted(failed))})" if failed else
                                          f" (none alive under {self.keys.prefix}/alive/*)")
                                       + (f"; last: {last}" if last else ""), request_id=rid)
                tried_any_key = True  # no liveliness seen: ask whichever instance serves <prefix>/plan
                key = self.keys.plan
            budget = remaining if attempt_timeout is None else min(remaining, attempt_timeout)
            margin = min(1.0, 0.1 * budget)
            payload = make_request(problem, request_id=rid, deadline=max(0.05, budget - margin), encoding=encoding,
                                   warm_start=warm_id, warm_token=warm_token if warm_id is not None else None)
            attempts += 1
            try:
                kind, value, elapsed = self._query(key, payload, budget)
            finally:
                self._release(target)
            if kind == "ok":
                body, attachment = value
                meta = ReplyMeta.from_bytes(attachment)
                self.note_load(meta.instance or target or "", meta.extra.get("load"))
                try:
                    solution = decode_reply(body, encoding)
                except Exception as exc:  # noqa: BLE001 - any reply that does not decode is a malformed reply
                    raise ServiceError(ErrorCode.INTERNAL, None, f"malformed reply from {meta.instance or target}: "
                                       f"{exc}", request_id=rid, instance=meta.instance or target) from None
                return PlanResult(solution=solution, instance=meta.instance or target or "", request_id=rid,
                                  attempts=attempts, round_trip_s=time.monotonic() - started, meta=meta)
            if kind == "err":
                err = value
                err.instance = err.instance or target
                last = err
                if err.code == ErrorCode.BUSY.value:
                    if target is not None:
                        busy.add(target)
                    if instance is not None:
                        busy_rounds += 1
                        time.sleep(min(0.5, 0.02 * 2 ** min(busy_rounds, 5)) * (0.5 + random.random()))
                    continue
                if not err.retryable:
                    raise err
                failures += 1
            else:  # empty reply set (the instance is gone) or Zenoh's own timeout
                timed_out = kind == "timeout" or elapsed >= budget * 0.98
                if timed_out and budget >= remaining * 0.98:
                    raise ServiceError(ErrorCode.TIMEOUT, None, f"no answer within {timeout:g} s"
                                       + (f" (last instance: {target})" if target else ""), request_id=rid,
                                       instance=target)
                what = f"no answer within {budget:.3g} s" if timed_out else "answered nothing"
                last = ServiceError(ErrorCode.UNAVAILABLE, None, f"instance {target or '(any)'} {what}",
                                    instance=target)
                if target is not None:
                    self._mark_suspect(target)
                failures += 1
            if target is not None:
                failed.add(target)
            if instance is not None or failures >= self.max_attempts:
                raise last

    def plan_many(self, problems: Iterable[ProblemLike], *, timeout: float = 60.0,
                  concurrency: int | None = None, encoding: str = "json") -> list[Solution]:
        """Solve several problems concurrently, spreading them over the instances.

        Never raises for a single problem: a request that fails becomes a
        ``Solution`` with status ``error`` (or ``timeout``) whose ``extra["error"]`` holds the
        error body, like :func:`planner.solve.solve_safely`.

        Args:
            problems: the problems.
            timeout: seconds per problem, retries included.
            concurrency: requests in flight at once (default: twice the instances alive, at least 2).
            encoding: reply encoding.

        Returns:
            One solution per problem, in order.

        Raises:
            TypeError, planner.errors.ProblemError: a problem that is neither a Problem, a mapping
                nor a readable problem file (checked before any request is sent).
        """
        items = [as_problem(p) for p in problems]
        if concurrency is None:
            concurrency = max(2, 2 * len(self.wait_for_instances(1)))

        def one(problem: ProblemLike) -> Solution:
            try:
                return self.plan(problem, timeout, encoding=encoding)
            except ServiceError as exc:
                status = Status.TIMEOUT if exc.code == ErrorCode.TIMEOUT.value else Status.ERROR
                return Solution.failure(status, str(exc), extra={"error": exc.to_dict()})

        with ThreadPoolExecutor(max_workers=max(1, concurrency), thread_name_prefix="collocate-client") as pool:
            return list(pool.map(one, items))

    # -- information keys
    def _info(self, key: str, timeout: float) -> Any:
        kind, value, _ = self._query(key, None, timeout)
        if kind == "ok":
            return json.loads(value[0])
        if kind == "err":
            raise value
        raise ServiceError(ErrorCode.UNAVAILABLE, None, f"no instance answered {key} within {timeout:g} s")

    def models(self, timeout: float = 5.0) -> dict:
        """Registered models: ``{name: {description, kind, params: [{name, default, doc, bound}]}}``."""
        return self._info(self.keys.models, timeout)

    def problems(self, timeout: float = 5.0) -> dict:
        """The shipped problem files as templates: ``{name: problem data}``."""
        return self._info(self.keys.problems, timeout)

    def schema(self, timeout: float = 5.0) -> dict:
        """The JSON Schema of a problem."""
        return self._info(self.keys.schema, timeout)

    def health(self, instance: str | None = None, timeout: float = 5.0) -> list[dict]:
        """Health of one instance, or of every instance that answers within the timeout."""
        if instance is not None:
            return [self._info(self.keys.health_of(instance), timeout)]
        session = self._require_session()
        out = []
        for reply in session.get(self.keys.health_of("*"), timeout=timeout, target=zenoh.QueryTarget.ALL,
                                 consolidation=zenoh.ConsolidationMode.NONE):
            if reply.ok is not None:
                out.append(json.loads(reply.ok.payload.to_bytes()))
        return sorted(out, key=lambda h: h.get("instance", ""))


__all__ = ["PlannerClient", "PlanResult", "ProblemLike", "ServiceError", "as_problem"]
