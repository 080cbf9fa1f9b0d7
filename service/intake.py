"""Reading a plan query: parse, validate and size it, on the scheduler thread or in a parse process.

A small payload (at most :data:`INLINE_PARSE_BYTES`) costs the scheduler thread well under a
millisecond to a few milliseconds and is read there.  A larger one goes to the instance's bounded
parse pool (a :class:`~service.pool.WorkerPool` of its own spawn processes running
:func:`parse_job`), so that one caller's 4 MiB request never delays another caller's answer: its
JSON decoding, the schema's validation and the URDF's validation run in that process, and the
scheduler gets the validated :class:`~service.protocol.Request` back, pickled.  Both paths run
:func:`read_request`, so they refuse the same requests with the same errors.
"""

from __future__ import annotations

import pickle
from dataclasses import dataclass

from planner.dynamics.models import family_of
from planner.errors import CollocateError
from service.errors import ErrorCode, ServiceError
from service.jobs import WorkerResult
from service.limits import RequestLimits
from service.protocol import Request, parse_request

INLINE_PARSE_BYTES = 64 * 1024  # payloads up to this size are read on the scheduler thread
PARSE_JOB = "service.intake:parse_job"


def read_request(payload: bytes, limits: RequestLimits, workers: int) -> Request:
    """Parse and validate a plan query for this instance: :func:`~service.protocol.parse_request`,
    then what only a service refuses (URDF file paths) and the model registry.

    Raises:
        ServiceError: ``BAD_REQUEST``, ``TOO_LARGE`` or ``UNKNOWN_MODEL``, naming the field.
    """
    request = parse_request(payload, limits, workers)
    spec = request.problem.model
    if spec.urdf is not None:  # a request never makes the server read its files
        raise ServiceError(ErrorCode.BAD_REQUEST, "model.urdf", "the service reads no files: send the URDF inline as "
                           "model.urdf_text, or name a shipped robot with model.robot", retryable=False,
                           request_id=request.request_id)
    if not spec.is_urdf:
        try:
            family_of(spec.name)
        except CollocateError as exc:
            raise ServiceError.from_collocate(exc, request_id=request.request_id) from None
    return request


@dataclass(frozen=True)
class ParseJob:
    """A plan query for a parse process.

    Attributes:
        payload: the raw query payload.
        limits: the instance's limits.
        workers: the instance's solver workers (a ``solver.starts`` query fans out over several).
    """

    payload: bytes
    limits: RequestLimits
    workers: int


def parse_job(job: ParseJob) -> WorkerResult:
    """The parse processes' job: ``ok`` with the pickled :class:`~service.protocol.Request`, or the
    JSON error body of its refusal."""
    try:
        request = read_request(job.payload, job.limits, job.workers)
    except ServiceError as exc:
        return WorkerResult(False, exc.to_bytes())
    return WorkerResult(True, pickle.dumps(request, protocol=pickle.HIGHEST_PROTOCOL))


__all__ = ["INLINE_PARSE_BYTES", "PARSE_JOB", "ParseJob", "parse_job", "read_request"]
