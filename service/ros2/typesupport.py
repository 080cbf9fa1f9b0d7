"""The ROS 2 types collocate speaks, their RIHS01 hashes and their CDR, through rosbags.

* ``trajectory_msgs/msg/JointTrajectory``: every answer, published on a topic;
* ``collocate_interfaces/srv/PlanJointTrajectory`` (``ros2/collocate_interfaces/`` in the repository,
  :data:`SRV_DEFINITION` here): the service; its request carries a ``sensor_msgs/msg/JointState``.

rosbags (a maintained, pure-Python library) holds each distro's message definitions, serializes
and parses CDR (little-endian, the 4-byte header ``00 01 00 00``) and computes REP 2011 type
hashes.  Two things are added here:

* the service's own types, registered under the names rosidl gives them (``<pkg>/srv/<Name>_Request``,
  ``_Response``, ``_Event``, and ``<pkg>/srv/<Name>`` whose fields are ``request_message``,
  ``response_message`` and ``event_message``), since a service's hash is that of this last type;
* hashes computed on a copy of the definitions in which the ``.msg`` type ``char`` reads ``uint8``:
  rosidl's adapter turns ``char`` into IDL ``uint8`` before the type description is made, while
  rosbags keeps ``char`` (``service_msgs/msg/ServiceEventInfo.client_gid``, inside every service
  hash, is ``char[16]``).  Both serialize to one byte, so CDR is not affected.

tests/service/ros2/test_official.py checks every hash against the official generator
(rosidl_generator_type_description) and the CDR against rclpy.
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

SERVICE_TYPE = "collocate_interfaces/srv/PlanJointTrajectory"
REQUEST_TYPE = SERVICE_TYPE + "_Request"
RESPONSE_TYPE = SERVICE_TYPE + "_Response"
EVENT_TYPE = SERVICE_TYPE + "_Event"
TRAJECTORY_TYPE = "trajectory_msgs/msg/JointTrajectory"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"

DISTROS = ("jazzy", "kilted")
_REFUSED = {
    "humble": "Humble's rmw_zenoh puts TypeHashNotSupported where the type hash goes and sends another "
              "attachment, so no Humble node could call or hear this adapter",
}

# ros2/collocate_interfaces/srv/PlanJointTrajectory.srv, byte for byte (tests/service/ros2/test_typesupport.py
# compares them): the adapter works without the repository's ros2/ folder.
SRV_DEFINITION = """\
# Plan a joint trajectory with collocate (direct collocation, IPOPT, verified by simulation).
#
# The problem is text: TOML as in collocate's problems/*.toml, or the JSON object the JSON
# service takes ("collocate schema" prints its JSON Schema).
string problem
# "toml" or "json"; "" tells them apart by the first character ("{" is JSON).
string format
# Optional start state.  With no position, the problem's [initial] holds.  Otherwise position
# (and velocity, when given) replace initial.q (initial.qd): by joint name when name is given,
# else in the model's joint order.  effort is ignored.
sensor_msgs/JointState start_state
# Seconds the caller will wait, counted from receipt; 0: the service's own limit.
float64 deadline
---
# optimal, acceptable, infeasible, max_iterations, timeout or error: the planner's status;
# BAD_REQUEST, TOO_LARGE, UNKNOWN_MODEL, BUSY, TIMEOUT, UNAVAILABLE or INTERNAL: the service
# answered with that error instead.
string status
# True when the status is optimal or acceptable (the trajectory is the planner's answer).
bool success
# What happened, in words: the planner's message, or the error's reason.
string message
# The field the message is about (a dotted path such as limits.tau_max), or "".
string field
# True when trying again (later, or elsewhere) may succeed: BUSY, TIMEOUT of a queued request, ...
bool retryable
# The trajectory: per joint positions, velocities, accelerations and efforts, time_from_start.
trajectory_msgs/JointTrajectory trajectory
# The verification summary (collocate's solution.verification): passed, the largest relative
# dynamics defect and its bound, the largest limit violation.
bool verified
float64 max_relative_defect
float64 defect_tol
float64 max_limit_violation
# Duration of the trajectory, s; the optimal cost (NaN when none was computed).
float64 final_time
float64 objective
# The request's id in collocate's logs and replies.
string request_id
"""


class CdrError(ValueError):
    """A payload that is not the CDR of the type it was sent as (the message says why)."""


def check_distro(distro: str) -> str:
    """``jazzy`` or ``kilted``; anything else is refused with the reason.

    Raises:
        ValueError: naming ``--ros2-distro``.
    """
    name = str(distro).strip().lower()
    if name in _REFUSED:
        raise ValueError(f"--ros2-distro {name}: not supported: {_REFUSED[name]}; collocate speaks the "
                         f"rmw_zenoh_cpp of Jazzy (>= 0.2.4) and Kilted")
    if name not in DISTROS:
        raise ValueError(f"--ros2-distro {distro!r}: expected one of {', '.join(DISTROS)}")
    return name


def _srv_types() -> dict:
    """The service's four types as rosbags parse trees, under rosidl's names."""
    from rosbags.typesys import get_types_from_msg
    from rosbags.typesys.base import Nodetype

    def rename(text: str) -> str:  # rosbags files a parsed srv part under <pkg>/srv/msg/<Name>
        return text.replace("collocate_interfaces/srv/msg/", "collocate_interfaces/srv/")

    def field_type(desc):
        kind, rest = desc
        if kind == Nodetype.NAME:
            return kind, rename(rest)
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            return kind, (field_type(rest[0]), rest[1])
        return desc

    request, response = SRV_DEFINITION.split("\n---\n")
    event = (f"service_msgs/msg/ServiceEventInfo info\n{REQUEST_TYPE}[<=1] request\n"
             f"{RESPONSE_TYPE}[<=1] response\n")
    service = f"{REQUEST_TYPE} request_message\n{RESPONSE_TYPE} response_message\n{EVENT_TYPE} event_message\n"
    out = {}
    for text, name in ((request, REQUEST_TYPE), (response, RESPONSE_TYPE), (event, EVENT_TYPE), (service, SERVICE_TYPE)):
        for key, (consts, fields) in get_types_from_msg(text, name).items():
            out[rename(key)] = (consts, [(n, field_type(d)) for n, d in fields])
    return out


def _as_idl(fielddefs: dict) -> None:
    """In place: every ``char`` of a ``.msg`` definition as ``uint8``, as rosidl's adapter writes it."""
    from rosbags.typesys.base import Nodetype

    def fix(desc):
        kind, rest = desc
        if kind == Nodetype.BASE and rest[0] == "char":
            return kind, ("uint8", rest[1])
        if kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            return kind, (fix(rest[0]), rest[1])
        return desc

    for name, (consts, fields) in list(fielddefs.items()):
        fielddefs[name] = (consts, [(n, fix(d)) for n, d in fields])


class TypeSupport:
    """The types of one distro: hashes, CDR, and the messages collocate builds.

    Args:
        distro: ``jazzy`` or ``kilted`` (:func:`check_distro`).
    """

    def __init__(self, distro: str = "jazzy") -> None:
        from rosbags.typesys import Stores, get_typestore

        self.distro = check_distro(distro)
        store = {"jazzy": Stores.ROS2_JAZZY, "kilted": Stores.ROS2_KILTED}[self.distro]
        types = _srv_types()
        self.store = get_typestore(store)
        self.store.register(types)
        hashing = get_typestore(store)  # a copy for the hashes only: char as uint8
        _as_idl(hashing.fielddefs)
        hashing.register(types)
        self._hashing = hashing
        self._hashes: dict[str, str] = {}

    # -- hashes and CDR ------------------------------------------------------------------------
    def type_hash(self, type_name: str) -> str:
        """The ``RIHS01_<sha256>`` of a type, as rosidl_generator_type_description computes it."""
        if type_name not in self._hashes:
            self._hashes[type_name] = self._hashing.hash_rihs01(type_name)
        return self._hashes[type_name]

    def encode(self, message: object, type_name: str) -> bytes:
        """The CDR of a message (little-endian, with its 4-byte header)."""
        return bytes(self.store.serialize_cdr(message, type_name, little_endian=True))

    def decode(self, data: bytes, type_name: str) -> Any:
        """Parse a CDR payload (either byte order) as ``type_name``.

        Bytes after the message are ignored, as CDR readers do: rclpy's ``serialize_message`` (Fast
        DDS) sends its size estimate, a few bytes more than the message, and rosbags' own
        ``deserialize_cdr`` would refuse more than 3 of them.

        Raises:
            CdrError: the payload is not of that type.
        """
        raw = memoryview(bytes(data))
        if len(raw) < 4 or bytes(raw[:2]) not in (b"\x00\x00", b"\x00\x01"):
            raise CdrError(f"not a {type_name} in CDR: expected the header 00 01 00 00 (or 00 00 00 00), got "
                           f"{bytes(raw[:4]).hex(' ') or 'nothing'}")
        msgdef = self.store.get_msgdef(type_name)
        parse = msgdef.deserialize_cdr_le if raw[1] else msgdef.deserialize_cdr_be
        try:
            message, _end = parse(raw[4:], 0, msgdef.cls, self.store)
        except Exception as exc:  # noqa: BLE001 - any parse failure of foreign bytes is a bad request
            raise CdrError(f"not a {type_name} in CDR: {type(exc).__name__}: {exc}") from None
        return message

    def new(self, type_name: str, **fields) -> Any:
        """A message of ``type_name`` with every field not given at its zero value."""
        cls = self.store.types[type_name]
        values = {}
        for name, desc in self.store.fielddefs[type_name][1]:
            if name in fields:
                values[name] = fields[name]
            else:
                values[name] = self._zero(desc)
        return cls(**values)

    def _zero(self, desc) -> Any:
        from rosbags.typesys.base import Nodetype

        kind, rest = desc
        if kind == Nodetype.NAME:
            return self.new(rest)
        if kind == Nodetype.BASE:
            base = rest[0]
            if base == "string" or base == "wstring":
                return ""
            if base == "bool":
                return False
            return 0.0 if base.startswith("float") else 0
        inner_kind, inner = rest[0]
        if inner_kind == Nodetype.BASE and inner[0] not in ("string", "wstring"):
            dtype = np.dtype({"byte": "uint8", "char": "uint8", "octet": "uint8"}.get(inner[0], inner[0]))
            count = rest[1] if kind == Nodetype.ARRAY else 0
            return np.zeros(count, dtype=dtype)
        if kind == Nodetype.ARRAY:
            return [self._zero(rest[0]) for _ in range(rest[1])]
        return []

    # -- the messages ----------------------------------------------------------------------------
    def trajectory(self, ros: Mapping) -> Any:
        """A ``JointTrajectory`` from the JSON-shaped dict of :func:`planner.results.output.to_ros`."""
        Duration = self.store.types["builtin_interfaces/msg/Duration"]
        Point = self.store.types["trajectory_msgs/msg/JointTrajectoryPoint"]
        points = [Point(positions=np.asarray(p["positions"], dtype=np.float64),
                        velocities=np.asarray(p["velocities"], dtype=np.float64),
                        accelerations=np.asarray(p["accelerations"], dtype=np.float64),
                        effort=np.asarray(p["effort"], dtype=np.float64),
                        time_from_start=Duration(sec=int(p["time_from_start"]["sec"]),
                                                 nanosec=int(p["time_from_start"]["nanosec"])))
                  for p in ros.get("points", [])]
        header = self.new("std_msgs/msg/Header", frame_id=str(ros.get("header", {}).get("frame_id", "")))
        return self.new(TRAJECTORY_TYPE, header=header, joint_names=[str(n) for n in ros.get("joint_names", [])],
                        points=points)

    def request(self, problem: str, *, fmt: str = "", names: Sequence[str] = (), positions: Sequence[float] = (),
                velocities: Sequence[float] = (), deadline: float = 0.0) -> Any:
        """A ``PlanJointTrajectory`` request (what a ROS 2 client sends)."""
        state = self.new(JOINT_STATE_TYPE, name=list(names), position=np.asarray(positions, dtype=np.float64),
                         velocity=np.asarray(velocities, dtype=np.float64))
        return self.new(REQUEST_TYPE, problem=problem, format=fmt, start_state=state, deadline=float(deadline))

    def response(self, *, status: str, success: bool = False, message: str = "", field: str = "",
                 retryable: bool = False, trajectory: Any = None, verified: bool = False,
                 max_relative_defect: float = math.nan, defect_tol: float = math.nan,
                 max_limit_violation: float = math.nan, final_time: float = math.nan, objective: float = math.nan,
                 request_id: str = "") -> Any:
        """A ``PlanJointTrajectory`` response."""
        return self.new(RESPONSE_TYPE, status=status, success=bool(success), message=message, field=field,
                        retryable=bool(retryable), trajectory=trajectory if trajectory is not None else self.new(TRAJECTORY_TYPE),
                        verified=bool(verified), max_relative_defect=float(max_relative_defect),
                        defect_tol=float(defect_tol), max_limit_violation=float(max_limit_violation),
                        final_time=float(final_time), objective=float(objective), request_id=request_id)


def trajectory_dict(message: Any) -> dict:
    """A decoded ``JointTrajectory`` as plain data (lists, ``time_from_start`` as ``(sec, nanosec)``)."""
    return {"joint_names": list(message.joint_names), "frame_id": message.header.frame_id,
            "points": [{"positions": list(map(float, p.positions)), "velocities": list(map(float, p.velocities)),
                        "accelerations": list(map(float, p.accelerations)), "effort": list(map(float, p.effort)),
                        "time_from_start": (int(p.time_from_start.sec), int(p.time_from_start.nanosec))}
                       for p in message.points]}


__all__ = ["SERVICE_TYPE", "REQUEST_TYPE", "RESPONSE_TYPE", "EVENT_TYPE", "TRAJECTORY_TYPE", "JOINT_STATE_TYPE",
           "DISTROS", "SRV_DEFINITION", "CdrError", "check_distro", "TypeSupport", "trajectory_dict"]
