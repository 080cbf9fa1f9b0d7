"""Reply payload encodings of a :class:`~planner.results.solution.Solution`: JSON text, a compact binary
form, or a ROS 2 ``JointTrajectory``-shaped JSON object.

JSON of 10k samples costs ~170 ms to encode and decode; the binary form carries the arrays as raw
little-endian float64 after a small JSON header, which costs ~0.5 ms.  The ROS form
(:func:`planner.results.output.to_ros`, serialized by :func:`planner.results.output.ros_json`, as ``collocate solve --format ros``) is one-way: it carries the
trajectory (``joint_names``, ``points``) but not the status or the verification, which travel in
the reply's attachment (:class:`~service.protocol.ReplyMeta`, ``extra["status"]``).
"""

from __future__ import annotations

import json
import struct
from typing import Any

import numpy as np
from pydantic import BaseModel

from planner.results.output import ros_json
from planner.results.solution import Solution

ENCODINGS = ("json", "binary", "ros")
BINARY_MAGIC = b"CLCB"
BINARY_MEDIA_TYPE = "application/octet-stream;collocate-solution-v1"
JSON_MEDIA_TYPE = "application/json"
ROS_MEDIA_TYPE = "application/json;collocate-ros-joint-trajectory-v1"
_HEADER = struct.Struct("<4sHHI")  # magic, format version, flags, metadata length


def _split_arrays(model: BaseModel, path: tuple[str, ...], arrays: list[tuple[tuple[str, ...], np.ndarray]]) -> dict:
    """A model's JSON data with every ndarray field moved into ``arrays`` (by path)."""
    plain = []
    out: dict[str, Any] = {}
    for name in type(model).model_fields:
        value = getattr(model, name)
        if isinstance(value, np.ndarray):
            arrays.append((path + (name,), value))
        elif isinstance(value, BaseModel):
            out[name] = _split_arrays(value, path + (name,), arrays)
        else:
            plain.append(name)
    out.update(model.model_dump(mode="json", include=set(plain)))
    return out


def encode_solution(solution: Solution, encoding: str = "json") -> bytes:
    """Serialize a solution for a reply.

    ``json`` is ``Solution.to_json()``.  ``binary`` is::

        magic "CLCB" | u16 version (1) | u16 flags (0) | u32 n | n bytes of UTF-8 JSON metadata
        | zero padding to a multiple of 8 | little-endian float64 array data

    where the metadata is ``{"solution": <the solution's JSON without its arrays>, "arrays":
    [{"path": ["trajectory", "q"], "shape": [m, nq], "offset": bytes from the data start}]}``.

    ``ros`` is the JSON of :func:`planner.results.output.to_ros`.

    Args:
        solution: the solution.
        encoding: ``json``, ``binary`` or ``ros``.

    Returns:
        The payload bytes.
    """
    if encoding == "json":
        return solution.to_json().encode()
    if encoding == "ros":
        return ros_json(solution)
    if encoding != "binary":
        raise ValueError(f"unknown encoding {encoding!r}")
    arrays: list[tuple[tuple[str, ...], np.ndarray]] = []
    body = _split_arrays(solution, (), arrays)
    specs = []
    blocks = []
    offset = 0
    for path, value in arrays:
        data = np.ascontiguousarray(value, dtype="<f8")
        specs.append({"path": list(path), "shape": list(data.shape), "offset": offset})
        blocks.append(data.tobytes())
        offset += data.nbytes
    meta = json.dumps({"solution": body, "arrays": specs}, allow_nan=True).encode()
    head = _HEADER.pack(BINARY_MAGIC, 1, 0, len(meta))
    pad = b"\0" * (-(len(head) + len(meta)) % 8)
    return b"".join([head, meta, pad, *blocks])


def decode_solution(payload: bytes | bytearray | memoryview) -> Solution:
    """Parse a reply payload in either encoding (recognized by its first bytes).

    Raises:
        ValueError: the payload is neither a JSON solution nor a well-formed binary one.
    """
    payload = bytes(payload)
    if not payload.startswith(BINARY_MAGIC):
        return Solution.from_json(payload)
    if len(payload) < _HEADER.size:
        raise ValueError("truncated binary solution")
    _, version, _flags, n = _HEADER.unpack_from(payload)
    if version != 1:
        raise ValueError(f"unsupported binary solution version {version}")
    start = _HEADER.size
    meta = json.loads(payload[start:start + n])
    data_start = start + n + (-(start + n) % 8)
    body = meta["solution"]
    for spec in meta["arrays"]:
        shape = tuple(int(s) for s in spec["shape"])
        count = int(np.prod(shape)) if shape else 1
        begin = data_start + int(spec["offset"])
        if begin + 8 * count > len(payload):
            raise ValueError("truncated binary solution")
        arr = np.frombuffer(payload, dtype="<f8", count=count, offset=begin).reshape(shape).copy()
        node = body
        for part in spec["path"][:-1]:
            node = node.setdefault(part, {})
        node[spec["path"][-1]] = arr
    return Solution.model_validate(body)


def decode_reply(payload: bytes | bytearray | memoryview, encoding: str) -> Solution | dict:
    """A reply payload sent in ``encoding``: a :class:`Solution` (``json``, ``binary``) or the
    ``JointTrajectory``-shaped dict (``ros``).

    Raises:
        ValueError: the payload is not well-formed for its encoding.
    """
    if encoding == "ros":
        data = json.loads(bytes(payload))
        if not isinstance(data, dict) or not {"joint_names", "points"} <= data.keys():
            raise ValueError("a ros reply must be a JSON object with joint_names and points")
        return data
    return decode_solution(payload)


def media_type(encoding: str) -> str:
    """The Zenoh encoding string of a reply payload."""
    return {"binary": BINARY_MEDIA_TYPE, "ros": ROS_MEDIA_TYPE}.get(encoding, JSON_MEDIA_TYPE)


__all__ = ["ENCODINGS", "BINARY_MAGIC", "BINARY_MEDIA_TYPE", "JSON_MEDIA_TYPE", "ROS_MEDIA_TYPE", "encode_solution",
           "decode_solution", "decode_reply", "media_type"]
