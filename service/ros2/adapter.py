"""The ROS 2 node of a planning instance, on an rmw_zenoh router (``collocate serve --ros2``).

::

    rmw_zenohd (router) ── ROS 2 nodes (rmw_zenoh_cpp): ros2 service call, ros2 topic echo, ...
        │  client session
    Ros2Adapter: node "collocate" (liveliness NN), service ~/plan (SS), publisher ~/trajectory (MP)
        │  Zenoh callback: copy the bytes, queue them (never parses, never blocks)
    adapter thread: attachment + CDR -> the JSON envelope -> PlannerServer.submit -> the scheduler
        ▲  the scheduler's answer (RosAnswer.ok / err: queued, never converted on its thread)
    adapter thread: the Solution -> PlanJointTrajectory response (reply) + JointTrajectory (publish)

* The service's own request handling is reused: a ROS request becomes the JSON envelope of
  :mod:`service.protocol` (``{"problem": ..., "request_id", "deadline", "encoding": "binary"}``),
  admitted by the scheduler like any other query, parsed by :func:`service.protocol.parse_request`
  and solved by the worker pool.  Every request gets exactly one response: the solution's status,
  or the service error's code, message and field.
* Every answer is published as ``trajectory_msgs/msg/JointTrajectory``, the JSON service's too
  (:meth:`Ros2Adapter.on_answer`, the server's answer hook): by default those of converged solves
  only (``publish="ok"``), since a controller may execute what it hears; ``all`` or ``none``.
* Wire format: :mod:`service.ros2.wire`; types: :mod:`service.ros2.typesupport`.  A call on the
  service's name with another type (or a Humble client's ``TypeHashNotSupported``) is answered
  with an error naming the type collocate serves, never left to time out.
"""

from __future__ import annotations

import itertools
import json
import logging
import math
import queue
import threading
import tomllib
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import zenoh

from planner.results.output import to_ros
from planner.results.solution import Solution, Status
from service.config import ConfigError
from service.encoding import ROS_MEDIA_TYPE, decode_reply
from service.limits import RequestLimits
from service.protocol import ErrorCode, ReplyMeta, ServiceError
from service.ros2 import wire
from service.ros2.typesupport import (REQUEST_TYPE, RESPONSE_TYPE, SERVICE_TYPE, TRAJECTORY_TYPE, CdrError,
                                      TypeSupport, check_distro)

log = logging.getLogger(__name__)

DEFAULT_ROUTER = "tcp/localhost:7447"  # rmw_zenohd's default endpoint
PUBLISH = ("ok", "all", "none")
MAX_WAITING = 256  # requests and published answers the adapter thread may have waiting


@dataclass(frozen=True)
class Ros2Options:
    """Settings of the ROS 2 node.

    Attributes:
        connect: router endpoints of the client session (default: rmw_zenohd's ``tcp/localhost:7447``);
            with ``config_file``, only when given explicitly.
        config_file: a Zenoh JSON5 session configuration (as rmw_zenoh's ``ZENOH_SESSION_CONFIG_URI``).
        domain: ``ROS_DOMAIN_ID``.
        namespace: the node's namespace.
        node: the node's name.
        service: the service's name (``~/plan``: ``/<namespace>/<node>/plan``).
        topic: the trajectory topic's name.
        publish: which answers are published: ``ok`` (converged), ``all`` (every one with a
            trajectory) or ``none``.
        distro: ``jazzy`` or ``kilted`` (their message definitions; both speak one wire format).
    """

    connect: tuple[str, ...] | None = None
    config_file: str | None = None
    domain: int = 0
    namespace: str = "/"
    node: str = "collocate"
    service: str = "~/plan"
    topic: str = "~/trajectory"
    publish: str = "ok"
    distro: str = "jazzy"

    def validate(self) -> "Ros2Options":
        """Check every setting; return ``self``.

        Raises:
            ConfigError: naming the ``--ros2-*`` option.
        """
        try:
            check_distro(self.distro)
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if isinstance(self.domain, bool) or not isinstance(self.domain, int) or not 0 <= self.domain <= 232:
            raise ConfigError(f"--ros2-domain: expected a ROS_DOMAIN_ID of 0 to 232, got {self.domain!r}")
        if self.publish not in PUBLISH:
            raise ConfigError(f"--ros2-publish: expected one of {', '.join(PUBLISH)}, got {self.publish!r}")
        for option, fn in (("--ros2-namespace", lambda: wire.validate_namespace(self.namespace)),
                           ("--ros2-node", lambda: wire.validate_node_name(self.node)),
                           ("--ros2-service", lambda: self.service_name),
                           ("--ros2-topic", lambda: self.topic_name)):
            try:
                fn()
            except wire.WireError as exc:
                raise ConfigError(f"{option}: {exc}") from None
        for endpoint in self.connect or ():
            if not isinstance(endpoint, str) or "/" not in endpoint or endpoint.startswith("/"):
                raise ConfigError(f"--ros2-connect: expected an endpoint such as {DEFAULT_ROUTER}, got {endpoint!r}")
        if self.config_file is not None and not Path(self.config_file).is_file():
            raise ConfigError(f"--ros2-config: no such file: {self.config_file}")
        return self

    @property
    def service_name(self) -> str:
        """The service's fully qualified name."""
        return wire.resolve_name(self.service, self.namespace, self.node)

    @property
    def topic_name(self) -> str:
        """The topic's fully qualified name."""
        return wire.resolve_name(self.topic, self.namespace, self.node)

    def zenoh_config(self) -> zenoh.Config:
        """The client session's configuration: a client of the router, listening nowhere, no
        multicast scouting (a configuration file replaces all that; ``connect`` given overrides it).

        Raises:
            ConfigError: an unreadable file or a setting Zenoh refuses.
        """
        try:
            if self.config_file is not None:
                conf = zenoh.Config.from_file(str(self.config_file))
            else:
                conf = zenoh.Config()
                conf.insert_json5("mode", json.dumps("client"))
                conf.insert_json5("scouting/multicast/enabled", "false")
                conf.insert_json5("listen/endpoints", json.dumps([]))
                conf.insert_json5("connect/endpoints", json.dumps(list(self.connect or (DEFAULT_ROUTER,))))
            if self.config_file is not None and self.connect is not None:
                conf.insert_json5("connect/endpoints", json.dumps(list(self.connect)))
        except Exception as exc:  # noqa: BLE001 - zenoh's own ZError for a file or setting it refuses
            raise ConfigError(f"--ros2-config/--ros2-connect: {exc}") from None
        return conf


def _response_of_error(types: TypeSupport, error: ServiceError, request_id: str) -> Any:
    return types.response(status=error.code, message=str(error), field=error.field or "", retryable=error.retryable,
                          request_id=request_id or error.request_id or "")


def _float(value) -> float:
    return float(value) if value is not None else math.nan


class RosAnswer:
    """One ROS 2 service call, answered exactly once (it stands in for :class:`service.answer.Answer`
    in the scheduler: ``key``, ``done``, ``ok``, ``err``).  Answering only queues the answer: the
    adapter thread turns it into the response."""

    __slots__ = ("_adapter", "query", "meta", "request_id", "_key", "_lock", "_done")

    def __init__(self, adapter: "Ros2Adapter", query: zenoh.Query, meta: wire.Attachment, request_id: str,
                 key: str) -> None:
        self._adapter = adapter
        self.query = query
        self.meta = meta
        self.request_id = request_id
        self._key = key
        self._lock = threading.Lock()
        self._done = False

    @property
    def key(self) -> str:
        """The service's key (where the reply goes)."""
        return self._key

    @property
    def done(self) -> bool:
        """True once answered."""
        return self._done

    def _take(self) -> bool:
        with self._lock:
            if self._done:
                log.warning("a second answer to one ROS 2 call was suppressed")
                return False
            self._done = True
            return True

    def ok(self, payload: bytes, encoding: str, attachment: bytes | None = None) -> bool:
        """The solution (any of the service's encodings; the media type names it)."""
        if not self._take():
            return False
        self._adapter._queue(("answer", self, bytes(payload), encoding, attachment))
        return True

    def err(self, error: ServiceError) -> bool:
        """A service error."""
        if not self._take():
            return False
        self._adapter._queue(("error", self, error))
        return True


class Ros2Adapter:
    """The ROS 2 node of one planning instance.

    Usage::

        adapter = Ros2Adapter(Ros2Options(), config.limits)
        server = PlannerServer(config, zconf, on_answer=adapter.on_answer)
        server.start()
        adapter.start(server.submit)      # joins the router, declares the node, goes live
        ...
        adapter.stop_admitting()          # the service leaves the ROS graph
        server.close()                    # every admitted call is answered (through the adapter)
        adapter.close()                   # the last responses, then the session

    Args:
        options: the node's settings (validated here).
        limits: the service's request limits (the CDR payload is held to ``max_payload_bytes``).
        catalog: model name -> catalog entry (:func:`planner.dynamics.model_catalog`), for start
            states given by joint name; default: read on first use.
    """

    def __init__(self, options: Ros2Options, limits: RequestLimits = RequestLimits(), *,
                 catalog: dict | None = None) -> None:
        self.options = options.validate()
        self.limits = limits
        self.types = TypeSupport(options.distro)
        self.service_name = options.service_name
        self.topic_name = options.topic_name
        d = options.domain
        self.service_key = wire.data_key(d, self.service_name, SERVICE_TYPE, self.types.type_hash(SERVICE_TYPE))
        self.topic_key = wire.data_key(d, self.topic_name, TRAJECTORY_TYPE, self.types.type_hash(TRAJECTORY_TYPE))
        self._other_types = zenoh.KeyExpr(f"{d}/{self.service_name.strip('/')}/*/*")
        self._catalog = catalog
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self._waiting = 0
        self._count_lock = threading.Lock()
        self._submit: Callable[[Any, bytes], str | None] | None = None
        self._session: zenoh.Session | None = None
        self._publisher = None
        self._declared: list = []
        self._tokens: dict[str, Any] = {}
        self._thread: threading.Thread | None = None
        self._sequence = itertools.count(1)
        self._pub_gid = bytes(wire.GID_SIZE)
        self._closing = False
        self._closed = False
        self.tokens: dict[str, str] = {}  # kind -> liveliness key, once started

    # -- lifecycle -----------------------------------------------------------------------------
    def start(self, submit: Callable[[Any, bytes], str | None]) -> None:
        """Open the client session, declare the publisher and the service, then the liveliness
        tokens (node, publisher, service).

        Args:
            submit: hands a request to the scheduler (:meth:`service.server.PlannerServer.submit`):
                ``submit(answer, envelope_bytes)`` returns ``None`` or the reason it refused.

        Raises:
            RuntimeError: the session could not open.
        """
        self._submit = submit
        try:
            self._session = zenoh.open(self.options.zenoh_config())
        except Exception as exc:  # noqa: BLE001 - zenoh's own errors: the session could not open
            raise RuntimeError(f"ROS 2: cannot open the Zenoh session to the router: {exc}") from None
        o = self.options
        zid = str(self._session.info.zid())
        node = wire.node_token(o.domain, zid, 0, o.namespace, o.node)
        pub = wire.entity_token(o.domain, zid, 0, 1, wire.PUBLISHER, o.namespace, o.node, self.topic_name,
                                TRAJECTORY_TYPE, self.types.type_hash(TRAJECTORY_TYPE), wire.TOPIC_QOS)
        srv = wire.entity_token(o.domain, zid, 0, 2, wire.SERVICE, o.namespace, o.node, self.service_name,
                                SERVICE_TYPE, self.types.type_hash(SERVICE_TYPE), wire.SERVICE_QOS)
        self.tokens = {wire.NODE: node, wire.PUBLISHER: pub, wire.SERVICE: srv}
        self._pub_gid = wire.gid_of(pub)
        self._thread = threading.Thread(target=self._run, name="collocate-ros2", daemon=True)
        self._thread.start()
        self._publisher = self._session.declare_publisher(self.topic_key)
        self._declared = [self._session.declare_queryable(self.service_key, self._on_call, complete=True),
                          self._session.declare_queryable(self._other_types, self._on_other_type, complete=True)]
        liveliness = self._session.liveliness()
        self._tokens = {kind: liveliness.declare_token(key) for kind, key in self.tokens.items()}
        log.info("ROS 2 node %s: service %s (%s), topic %s, domain %d", wire.resolve_name("~", o.namespace, o.node),
                 self.service_name, SERVICE_TYPE, self.topic_name, o.domain)

    def stop_admitting(self) -> None:
        """Refuse new calls (``BUSY``) and withdraw the service's liveliness token."""
        self._closing = True
        token = self._tokens.pop(wire.SERVICE, None)
        if token is not None:
            token.undeclare()

    def close(self, timeout: float = 30.0) -> None:
        """Send the responses still queued, then undeclare everything and close the session.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self.stop_admitting()
        if self._thread is not None:
            self._jobs.put(None)
            self._thread.join(timeout)
            if self._thread.is_alive():
                log.error("the ROS 2 adapter thread did not stop in time")
        for entity in [*self._tokens.values(), *self._declared, self._publisher]:
            if entity is None:
                continue
            try:
                entity.undeclare()
            except Exception:
                log.exception("ROS 2: undeclare failed")
        self._tokens, self._declared, self._publisher = {}, [], None
        if self._session is not None:
            self._session.close()
            self._session = None

    # -- what other threads call (never blocks) -----------------------------------------------
    def on_answer(self, payload: bytes, encoding: str, attachment: bytes | None) -> None:
        """The server's answer hook: every answer of the JSON service, to publish (dropped, with a
        warning, while :data:`MAX_WAITING` items wait)."""
        if self.options.publish == "none" or self._closed:
            return
        if not self._queue(("publish", bytes(payload), encoding, attachment), limit=MAX_WAITING):
            log.warning("ROS 2: %d items wait for the adapter thread; an answer was not published", MAX_WAITING)

    def _queue(self, item: tuple, limit: int | None = None) -> bool:
        with self._count_lock:
            if limit is not None and self._waiting >= limit:
                return False
            self._waiting += 1
        self._jobs.put(item)
        return True

    def _on_call(self, query: zenoh.Query) -> None:
        """A request (Zenoh callback: copies the bytes and queues them)."""
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            attachment = query.attachment.to_bytes() if query.attachment is not None else None
            if self._closing:
                reason = "this instance is shutting down"
            elif not self._queue(("call", query, payload, attachment), limit=MAX_WAITING):
                reason = f"{MAX_WAITING} ROS 2 requests wait to be read; retry later"
            else:
                return
            self._reply(query, self._meta_or_blank(attachment), _response_of_error(
                self.types, ServiceError(ErrorCode.BUSY, None, reason, retryable=True), ""))
        except Exception:
            log.exception("ROS 2 request callback failed")
            query.drop()

    def _on_other_type(self, query: zenoh.Query) -> None:
        """A call on the service's name with another type: an error reply naming the type served."""
        key = str(query.key_expr)
        if key == self.service_key:
            query.drop()  # the service's own queryable answers it
            return
        parts = wire.split_data_key(key)
        called = f"{parts[2]} ({parts[3]})" if parts else key
        served = f"{wire.dds_type_name(SERVICE_TYPE)} ({self.types.type_hash(SERVICE_TYPE)})"
        if parts and parts[3] == wire.HUMBLE_HASH:
            why = ("a ROS 2 Humble client (TypeHashNotSupported) cannot call it: collocate speaks the rmw_zenoh_cpp "
                   "of Jazzy (>= 0.2.4) and Kilted")
        else:
            why = ("build the collocate_interfaces package shipped with collocate (ros2/collocate_interfaces) and "
                   "call it as collocate_interfaces/srv/PlanJointTrajectory")
        try:
            query.reply_err(f"{self.service_name} serves {served}, not {called}: {why}".encode())
        finally:
            query.drop()

    # -- the adapter thread --------------------------------------------------------------------
    def _run(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            with self._count_lock:
                self._waiting -= 1
            try:
                getattr(self, f"_do_{item[0]}")(*item[1:])
            except Exception:
                log.exception("ROS 2 adapter: %s failed", item[0])
                self._rescue(item)

    def _rescue(self, item: tuple) -> None:
        """After a failure handling ``item``: the call it concerns still gets its one response."""
        error = ServiceError(ErrorCode.INTERNAL, None, "internal error in the ROS 2 adapter", retryable=True)
        try:
            if item[0] == "call":
                self._reply(item[1], self._meta_or_blank(item[3]), _response_of_error(self.types, error, ""))
            elif item[0] in ("answer", "error"):
                answer = item[1]
                self._reply(answer.query, answer.meta, _response_of_error(self.types, error, answer.request_id))
        except Exception:
            log.exception("ROS 2 adapter: could not answer after a failure")

    def _do_call(self, query: zenoh.Query, payload: bytes, attachment: bytes | None) -> None:
        request_id = "ros-" + uuid.uuid4().hex[:12]
        try:
            meta = wire.unpack_attachment(attachment)
        except wire.WireError as exc:
            self._refuse(query, wire.Attachment(0, 0, bytes(wire.GID_SIZE)), request_id, None, str(exc))
            return
        if len(payload) > self.limits.max_payload_bytes:
            self._reply(query, meta, _response_of_error(self.types, ServiceError(
                ErrorCode.TOO_LARGE, None, f"request of {len(payload)} bytes exceeds this service's limit of "
                f"{self.limits.max_payload_bytes} bytes", retryable=False), request_id))
            return
        try:
            request = self.types.decode(payload, REQUEST_TYPE)
        except CdrError as exc:
            self._refuse(query, meta, request_id, None, f"malformed request: {exc}")
            return
        try:
            envelope = self._envelope(request, request_id)
        except ServiceError as exc:
            self._reply(query, meta, _response_of_error(self.types, exc, request_id))
            return
        answer = RosAnswer(self, query, meta, request_id, self.service_key)
        reason = self._submit(answer, envelope) if self._submit is not None else "the service has not started"
        if reason is not None:
            answer.err(ServiceError(ErrorCode.BUSY, None, reason, retryable=True))

    def _refuse(self, query, meta: wire.Attachment, request_id: str, fieldname: str | None, reason: str) -> None:
        log.warning("ROS 2 request %s refused: %s", request_id, reason)
        self._reply(query, meta, _response_of_error(
            self.types, ServiceError(ErrorCode.BAD_REQUEST, fieldname, reason, retryable=False), request_id))

    def _do_answer(self, answer: RosAnswer, payload: bytes, encoding: str, attachment: bytes | None) -> None:
        solution = decode_reply(payload, "ros" if encoding == ROS_MEDIA_TYPE else "binary")
        if not isinstance(solution, Solution):  # the adapter asks for the binary form
            raise TypeError(f"expected a Solution, got {type(solution).__name__}")
        ros = to_ros(solution)
        trajectory = self.types.trajectory(ros)
        v = solution.verification
        response = self.types.response(
            status=solution.status.value, success=solution.ok, message=solution.message, trajectory=trajectory,
            verified=bool(v.passed), max_relative_defect=_float(v.max_relative_defect), defect_tol=_float(v.defect_tol),
            max_limit_violation=_float(v.max_limit_violation), final_time=_float(solution.final_time),
            objective=_float(solution.objective), request_id=answer.request_id)
        self._reply(answer.query, answer.meta, response)
        if self._publishes(solution.status, bool(ros["points"])):
            self._publish(trajectory)

    def _do_error(self, answer: RosAnswer, error: ServiceError) -> None:
        self._reply(answer.query, answer.meta, _response_of_error(self.types, error, answer.request_id))

    def _do_publish(self, payload: bytes, encoding: str, attachment: bytes | None) -> None:
        if encoding == ROS_MEDIA_TYPE:
            ros = decode_reply(payload, "ros")
            status = ReplyMeta.from_bytes(attachment).extra.get("status")
        else:
            solution = decode_reply(payload, "binary")
            ros, status = to_ros(solution), solution.status.value
        try:
            state = Status(status)
        except ValueError:
            state = Status.ERROR
        if self._publishes(state, bool(ros.get("points"))):
            self._publish(self.types.trajectory(ros))

    def _publishes(self, status: Status, has_points: bool) -> bool:
        policy = self.options.publish
        return has_points and (policy == "all" or (policy == "ok" and status.ok))

    def _publish(self, trajectory: Any) -> None:
        if self._publisher is None:
            return
        data = self.types.encode(trajectory, TRAJECTORY_TYPE)
        meta = wire.Attachment(next(self._sequence), wire.now_ns(), self._pub_gid)
        self._publisher.put(data, attachment=meta.pack())

    def _reply(self, query: zenoh.Query, meta: wire.Attachment, response: Any) -> None:
        """The one response to a call (the client's sequence number and GID echoed), then drop."""
        try:
            data = self.types.encode(response, RESPONSE_TYPE)
            att = wire.Attachment(meta.sequence, wire.now_ns(), meta.gid).pack()
            query.reply(self.service_key, data, attachment=att)
        except Exception:
            log.exception("ROS 2: could not send a response")
        finally:
            try:
                query.drop()
            except Exception:
                log.exception("ROS 2: could not drop a query")

    @staticmethod
    def _meta_or_blank(attachment: bytes | None) -> wire.Attachment:
        try:
            return wire.unpack_attachment(attachment)
        except wire.WireError:
            return wire.Attachment(0, 0, bytes(wire.GID_SIZE))

    # -- a request as the JSON service's envelope -----------------------------------------------
    def _envelope(self, request: Any, request_id: str) -> bytes:
        """The JSON envelope of a ``PlanJointTrajectory`` request.

        Raises:
            ServiceError: ``BAD_REQUEST`` naming ``problem``, ``format``, ``start_state.*`` or ``deadline``.
        """
        def bad(fieldname: str, reason: str) -> ServiceError:
            return ServiceError(ErrorCode.BAD_REQUEST, fieldname, reason, retryable=False, request_id=request_id)

        text = request.problem
        fmt = request.format.strip().lower() or ("json" if text.lstrip().startswith("{") else "toml")
        if not text.strip():
            raise bad("problem", "empty: expected the problem as TOML or JSON text")
        if fmt == "toml":
            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as exc:
                raise bad("problem", f"malformed TOML: {exc}") from None
        elif fmt == "json":
            try:
                data = json.loads(text)
            except (ValueError, RecursionError) as exc:
                raise bad("problem", f"malformed JSON: {exc}") from None
            if not isinstance(data, dict):
                raise bad("problem", f"expected a JSON object, got {type(data).__name__}")
        else:
            raise bad("format", f"expected toml, json or '' (detect), got {request.format!r}")
        self._apply_start_state(data, request.start_state, bad)
        envelope: dict[str, Any] = {"problem": data, "request_id": request_id, "encoding": "binary"}
        deadline = float(request.deadline)
        if not math.isfinite(deadline) or deadline < 0:
            raise bad("deadline", f"expected seconds >= 0 (0: the service's limit), got {deadline}")
        if deadline > 0:
            envelope["deadline"] = deadline
        return json.dumps(envelope, allow_nan=True, default=str).encode()

    def _apply_start_state(self, data: dict, state: Any, bad: Callable[[str, str], ServiceError]) -> None:
        names = [str(n) for n in state.name]
        position = [float(x) for x in state.position]
        velocity = [float(x) for x in state.velocity]
        if not position:
            if velocity:
                raise bad("start_state.velocity", "given without position: give both, or neither")
            return
        initial = data.setdefault("initial", {})
        if not isinstance(initial, dict):
            raise bad("problem", "initial: expected a table")
        if velocity and len(velocity) != len(position):
            raise bad("start_state.velocity", f"{len(velocity)} values for {len(position)} positions")
        if names:
            if len(names) != len(position):
                raise bad("start_state.name", f"{len(names)} names for {len(position)} positions")
            joints = self._joint_names(data)
            if joints is None:
                raise bad("start_state.name", "the model's joint names are not known before the solve: leave name "
                          "empty and give the positions in the model's joint order")
            unknown = [n for n in names if n not in joints]
            missing = [j for j in joints if j not in names]
            if unknown or missing or len(set(names)) != len(names):
                raise bad("start_state.name", f"expected each of the model's joints once ({', '.join(joints)}); "
                          f"unknown: {', '.join(unknown) or '-'}, missing: {', '.join(missing) or '-'}")
            order = [names.index(j) for j in joints]
            position = [position[k] for k in order]
            velocity = [velocity[k] for k in order] if velocity else []
        initial["q"] = position
        if velocity:
            initial["qd"] = velocity

    def _joint_names(self, data: dict) -> list[str] | None:
        model = data.get("model")
        name = model.get("name") if isinstance(model, dict) else None
        if not isinstance(name, str):
            return None
        if self._catalog is None:
            from planner.dynamics import model_catalog
            self._catalog = model_catalog()
        entry = self._catalog.get(name) or {}
        names = entry.get("joint_names") or entry.get("state_names")
        return list(names) if names else None

    # -- for tests and the ready line ------------------------------------------------------------
    def describe(self) -> str:
        """``node=... service=... topic=... domain=...`` (the ready line's part)."""
        o = self.options
        return (f"node={wire.resolve_name('~', o.namespace, o.node)} service={self.service_name} "
                f"topic={self.topic_name} domain={o.domain} distro={o.distro}")


__all__ = ["DEFAULT_ROUTER", "PUBLISH", "Ros2Options", "RosAnswer", "Ros2Adapter"]
