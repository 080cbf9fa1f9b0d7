"""The wire contract of the planning service: keys, request envelope, replies, errors, encodings.

Everything here is pure Python (no Zenoh session), so the server, the client and the tests share
one definition of what travels over the network.

Request (the payload of a query on ``<prefix>/plan`` or ``<prefix>/<instance>/plan``), a JSON
object in one of two forms:

* envelope: ``{"problem": {...}, "request_id": "a1", "deadline": 30, "encoding": "json"}``;
* flat: the problem object itself (as in ``problems/*.toml``), optionally with the reserved
  keys ``request_id``, ``deadline``, ``encoding`` and ``warm_start`` beside the problem's own fields.

A payload with a top-level ``problem`` key is an envelope; anything else is flat.  The options:

* ``request_id``: a string (or integer) of at most 128 characters, echoed in the reply
  attachment and in error bodies; the server makes one up when it is missing.
* ``deadline``: seconds, counted from when the server receives the query, that the caller is
  willing to wait.  A request still queued at its deadline is answered ``TIMEOUT``; a running
  solve has at most the remaining time as its budget, NLP build included (see
  :mod:`service.scheduler`).
* ``encoding``: ``json`` (default), ``binary`` or ``ros`` (see :func:`encode_solution`).
* ``warm_start`` and ``warm_token``: the ``request_id`` of an earlier answer of the same instance
  to start from (a re-plan, :mod:`service.warm`) and the secret token that answer's reply carried
  (``extra["warm_token"]``): a warm start belongs to its caller.  The reply's
  ``extra["warm_start"]`` says ``used``, or ``unknown`` (solved cold) when the instance holds no
  answer under that id and token, whatever the reason.

Numbers: JSON has no infinity or NaN, and the service takes none: ``NaN``, ``Infinity`` and a
literal that overflows to it (``1e999``) are ``BAD_REQUEST`` naming their field, everywhere in the
request.  An unbounded limit is written ``null`` or ``"free"`` (the ``inf`` of TOML files).

Reply: one sample whose payload is the :class:`~planner.results.solution.Solution` (JSON text or the
binary form, or the ROS ``JointTrajectory``-shaped JSON), with a JSON attachment :class:`ReplyMeta`
(whose ``extra["status"]`` is the solution's status).  An infeasible problem is a normal
reply with its status.  Errors are ``reply_err`` with a JSON body
``{"code", "message", "field", "retryable", "request_id", "instance"}`` where ``field`` is a
dotted path relative to the problem (``transcription.N``, ``limits.tau_max``), the name of an
envelope option (``deadline``), or null when the payload as a whole is at fault.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Mapping

from planner.errors import CollocateError
from planner.problem import Problem, parse_problem
from service.errors import ErrorCode, ServiceError
from service.limits import ModelSize, RequestLimits, check_complexity, check_limits, check_raw_sizes, scan_request
from service.encoding import ENCODINGS, decode_reply, decode_solution, encode_solution, media_type

PROTOCOL_VERSION = 1
DEFAULT_PREFIX = "collocate/v1"
RESERVED_KEYS = ("request_id", "deadline", "encoding", "warm_start", "warm_token")
ENVELOPE_KEYS = ("problem", "schema_version") + RESERVED_KEYS
MAX_REQUEST_ID = 128


# --- keys ----------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Keys:
    """The key expressions of one service prefix (and optionally one instance).

    Attributes:
        prefix: e.g. ``collocate/v1``.
        instance: this instance's id, or ``None`` on the client side.
    """

    prefix: str = DEFAULT_PREFIX
    instance: str | None = None

    @property
    def plan(self) -> str:
        """Any instance (declared *complete*, so a default query reaches exactly one)."""
        return f"{self.prefix}/plan"

    def plan_on(self, instance: str) -> str:
        """One named instance."""
        return f"{self.prefix}/{instance}/plan"

    @property
    def models(self) -> str:
        """Registered models and their parameters."""
        return f"{self.prefix}/models"

    @property
    def problems(self) -> str:
        """The shipped problem files, as templates."""
        return f"{self.prefix}/problems"

    @property
    def schema(self) -> str:
        """The request JSON Schema."""
        return f"{self.prefix}/schema"

    @property
    def health(self) -> str:
        """Health of any instance."""
        return f"{self.prefix}/health"

    def health_of(self, instance: str) -> str:
        """Health of one instance (``*`` for all, each on its own key)."""
        return f"{self.prefix}/{instance}/health"

    def alive(self, instance: str) -> str:
        """Liveliness token of an instance."""
        return f"{self.prefix}/alive/{instance}"

    @property
    def alive_glob(self) -> str:
        """Liveliness tokens of all instances."""
        return f"{self.prefix}/alive/*"

    def instance_of_alive(self, key: str) -> str | None:
        """The instance id of a liveliness key, or ``None`` if it is not one of ours."""
        head = f"{self.prefix}/alive/"
        name = key[len(head):] if key.startswith(head) else ""
        return name if name and "/" not in name else None


# --- requests ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Request:
    """A parsed, validated planning request.

    Attributes:
        problem: the validated problem.
        request_id: the caller's id, or ``None`` (the server then assigns one).
        deadline: seconds the caller will wait, from receipt, or ``None``.
        encoding: ``json``, ``binary`` or ``ros``.
        warm_start: the request id of an earlier answer to start from, or ``None``.
        warm_token: the secret token that answer's reply carried, or ``None``.
        size: the model's size, read at parsing (:func:`service.limits.model_size`), or ``None``.
    """

    problem: Problem
    request_id: str | None = None
    deadline: float | None = None
    encoding: str = "json"
    warm_start: str | None = None
    warm_token: str | None = None
    size: ModelSize | None = None


def _bad(fieldname: str | None, reason: str, code: ErrorCode = ErrorCode.BAD_REQUEST) -> ServiceError:
    return ServiceError(code, fieldname, reason, retryable=False)


def _parse_request_id(value: Any, name: str = "request_id") -> str | None:
    """A request id (``request_id``, or the ``warm_start`` that names one)."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise _bad(name, f"expected a string, got {type(value).__name__}")
    text = str(value)
    if not 1 <= len(text) <= MAX_REQUEST_ID or not text.isprintable():
        raise _bad(name, f"expected 1 to {MAX_REQUEST_ID} printable characters")
    return text


def _parse_deadline(value: Any, limits: RequestLimits) -> float | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _bad("deadline", f"expected a number of seconds, got {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:  # an integer of hundreds of digits
        raise _bad("deadline", f"exceeds this service's limit of {limits.max_deadline:g} s", ErrorCode.TOO_LARGE) from None
    if not math.isfinite(v) or v <= 0:
        raise _bad("deadline", f"expected a finite number of seconds > 0, got {value}")
    if v > limits.max_deadline:
        raise _bad("deadline", f"{v:g} s exceeds this service's limit of {limits.max_deadline:g} s", ErrorCode.TOO_LARGE)
    return v


def _parse_encoding(value: Any) -> str:
    if value is None:
        return "json"
    if value not in ENCODINGS:
        raise _bad("encoding", f"expected one of {', '.join(ENCODINGS)}, got {value!r}")
    return str(value)


def parse_request(payload: bytes | bytearray | str | None, limits: RequestLimits = RequestLimits(),
                  workers: int = 1) -> Request:
    """Parse and validate a query payload (either form, see the module docstring).

    In order: the JSON, its text and numbers (non-finite numbers refused), the complexity budget
    and the size-limited fields on the raw data, the problem's own schema (strictly: a string or a
    boolean is never taken for a number), then the model's size (a URDF validated as physics),
    the vector lengths against it, and the size estimates.  What only the built model can tell
    is checked by the worker (``planner.problem.bind``).

    Args:
        payload: the query payload.
        limits: the service's limits.
        workers: the instance's workers (a ``solver.starts`` query fans out over more than one).

    Returns:
        The :class:`Request`.

    Raises:
        ServiceError: ``BAD_REQUEST`` or ``TOO_LARGE``, naming the field; ``UNKNOWN_MODEL`` is
            left to the caller, which knows the registry.
    """
    if payload is None or len(payload) == 0:
        raise _bad(None, "empty payload: expected a JSON problem (see the schema key)")
    if len(payload) > limits.max_payload_bytes:
        raise _bad(None, f"payload of {len(payload)} bytes exceeds this service's limit of "
                         f"{limits.max_payload_bytes} bytes", ErrorCode.TOO_LARGE)
    try:
        data = json.loads(payload)
    except (ValueError, UnicodeDecodeError) as exc:
        raise _bad(None, f"malformed JSON: {exc}") from None
    except RecursionError:
        raise _bad(None, "malformed JSON: nested too deeply") from None
    if not isinstance(data, dict):
        raise _bad(None, f"expected a JSON object (a problem or an envelope), got {type(data).__name__}")
    if "problem" in data:
        for key in data:
            if key not in ENVELOPE_KEYS:
                raise _bad(key, f"unknown envelope key (allowed: {', '.join(ENVELOPE_KEYS)})")
        version = data.get("schema_version")
        if version is not None and version != PROTOCOL_VERSION:
            raise _bad("schema_version", f"this service speaks version {PROTOCOL_VERSION}, got {version!r}")
        problem_data = data["problem"]
        if not isinstance(problem_data, dict):
            raise _bad("problem", f"expected a JSON object, got {type(problem_data).__name__}")
        options = data
    else:
        options = {key: data[key] for key in RESERVED_KEYS if key in data}
        problem_data = {key: value for key, value in data.items() if key not in RESERVED_KEYS}
    request_id = _parse_request_id(options.get("request_id"))
    deadline = _parse_deadline(options.get("deadline"), limits)
    encoding = _parse_encoding(options.get("encoding"))
    try:
        warm_start = _parse_request_id(options.get("warm_start"), "warm_start")
        warm_token = _parse_request_id(options.get("warm_token"), "warm_token")
    except ServiceError as exc:
        exc.request_id = request_id
        raise
    try:
        scan = scan_request(problem_data)
    except RecursionError:
        raise _bad(None, "problem nested too deeply") from None
    if scan.bad_text is not None:
        raise _bad(scan.bad_text or None, "not valid Unicode text (a lone surrogate such as \\ud800)")
    if scan.non_finite is not None:
        raise ServiceError(ErrorCode.BAD_REQUEST, scan.non_finite or None, "not a finite number (JSON has no NaN or "
                           "infinity, and a literal such as 1e999 overflows to one): write an unbounded limit as null "
                           "or \"free\"", retryable=False, request_id=request_id)
    try:
        check_complexity(problem_data, scan, limits)
        check_raw_sizes(problem_data, limits)
        problem = parse_problem(problem_data, strict=True)  # no "20" -> 20, no true -> 1.0
    except ServiceError as exc:
        exc.request_id = request_id
        raise
    except CollocateError as exc:
        raise ServiceError.from_collocate(exc, request_id=request_id) from None
    except RecursionError:
        raise _bad(None, "problem nested too deeply", ErrorCode.BAD_REQUEST) from None
    try:
        size = check_limits(problem, limits, workers)
    except ServiceError as exc:
        exc.request_id = request_id
        raise
    except CollocateError as exc:
        raise ServiceError.from_collocate(exc, request_id=request_id) from None
    return Request(problem=problem, request_id=request_id, deadline=deadline, encoding=encoding, warm_start=warm_start,
                   warm_token=warm_token, size=size)


def make_request(problem: Problem | Mapping, *, request_id: str | None = None, deadline: float | None = None,
                 encoding: str = "json", warm_start: str | None = None, warm_token: str | None = None) -> bytes:
    """The envelope payload for a problem (what :class:`~service.client.PlannerClient` sends).

    Args:
        problem: a :class:`Problem` (its fields that differ from the defaults are sent) or its JSON data (sent as
            is; the server validates it).
        request_id: optional id echoed in the reply.
        deadline: seconds the caller will wait.
        encoding: ``json``, ``binary`` or ``ros``.
        warm_start: the request id of an earlier answer of the same instance to start from.
        warm_token: the secret token that answer's reply carried (``extra["warm_token"]``).
    """
    if isinstance(problem, Problem):
        # what differs from the defaults: an explicit null (e.g. no wall-time limit) survives, a
        # server one version behind is not sent defaults of fields it does not know yet, and a
        # field assigned after parsing counts (``problem.solver.starts = 8`` on a problem without a
        # [solver] section: ``exclude_unset`` would drop the whole section and send starts = 1)
        data = problem.model_dump(mode="json", exclude_defaults=True)
    elif isinstance(problem, Mapping):
        data = dict(problem)
    else:
        raise TypeError(f"expected a Problem or a mapping, got {type(problem).__name__}")
    envelope: dict[str, Any] = {"problem": data, "encoding": encoding}
    if request_id is not None:
        envelope["request_id"] = request_id
    if deadline is not None:
        envelope["deadline"] = deadline
    if warm_start is not None:
        envelope["warm_start"] = warm_start
    if warm_token is not None:
        envelope["warm_token"] = warm_token
    return json.dumps(envelope, allow_nan=True).encode()


# --- replies -------------------------------------------------------------------------------------

@dataclass
class ReplyMeta:
    """The JSON attachment of a successful plan reply.

    Attributes:
        request_id: the request answered.
        instance: the instance that solved it.
        encoding: ``json``, ``binary`` or ``ros``.
        queued_s: seconds between receipt and dispatch to a worker.
        solve_s: seconds the worker spent (parse, solve, verify, encode).
        worker: the worker's pid.
    """

    request_id: str = ""
    instance: str = ""
    encoding: str = "json"
    queued_s: float = 0.0
    solve_s: float = 0.0
    worker: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_bytes(self) -> bytes:
        """UTF-8 JSON."""
        return json.dumps(asdict(self)).encode()

    @classmethod
    def from_bytes(cls, payload: bytes | None) -> "ReplyMeta":
        """Parse an attachment; a missing or foreign one gives an empty :class:`ReplyMeta`."""
        if not payload:
            return cls()
        try:
            body = json.loads(payload)
        except (ValueError, UnicodeDecodeError):
            return cls()
        if not isinstance(body, dict):
            return cls()
        known = {k: body[k] for k in cls.__dataclass_fields__ if k in body}
        return cls(**known)


__all__ = ["PROTOCOL_VERSION", "DEFAULT_PREFIX", "ENCODINGS", "RESERVED_KEYS", "ErrorCode", "ServiceError", "Keys",
           "RequestLimits", "Request", "check_limits", "parse_request", "make_request", "ReplyMeta",
           "encode_solution", "decode_solution", "decode_reply", "media_type"]
