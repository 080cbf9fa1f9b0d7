"""What one request may ask of an instance: size, time and memory limits, one code per field.

Every size-limited field has exactly one limit and one error code: a value above the service's
limit is ``TOO_LARGE`` naming the field, whatever the schema's own (larger) bound, because the
raw request is checked against the service limits *before* the schema validates it
(:func:`check_raw_sizes`), and the service refuses limits above the schema's bounds at start-up
(:func:`schema_upper_bound`).  Derived sizes (collocation points, returned samples, the memory
estimate) are checked on the validated problem (:func:`check_limits`).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping

from pydantic import BaseModel

from planner.problem import PathSpec, Problem, Transcription
from planner.problem.methods import get_method
from planner.transcription import get_scheme
from service.errors import ErrorCode, ServiceError

GiB = 1024 ** 3
# Address space of a worker after its first collocation solve (CasADi, IPOPT, MUMPS loaded): ~0.5 GiB,
# measured; each collocation point then costs about 2 kB per (variables per point)^2 (a 10-link chain,
# N = 100 Hermite-Simpson: +0.7 GiB of address space).
WORKER_BASE_BYTES = GiB // 2
BYTES_PER_POINT_VAR2 = 2000
BYTES_PER_SAMPLE_VALUE = 32  # a float64 in the trajectory, its JSON text and a copy


@dataclass(frozen=True)
class RequestLimits:
    """What one request may ask of an instance (set at server start-up).

    Attributes:
        max_payload_bytes: largest accepted query payload.
        max_N: largest ``transcription.N``.
        max_knots: largest number of collocation points, ``N`` times points per interval
            (trapezoidal 1, Hermite–Simpson 2, Radau ``degree``).
        max_horizon: largest final time (``horizon.T`` or ``horizon.T_max``; for retiming, the
            retimed duration), s.
        max_samples: largest number of returned samples, final time / ``output.dt``.
        max_grid_points: largest ``path.grid_points`` (toppra).
        max_dof: longest per-link list in ``model.params`` (``planar_chain`` links).
        max_solve_time: cap of ``solver.max_wall_time``, s (a request that leaves it out gets this).
        max_deadline: largest ``deadline``, s.
        max_worker_memory: address space of one worker process, bytes (``RLIMIT_AS``); a request
            whose estimated size exceeds it is refused before it is built.
    """

    max_payload_bytes: int = 4 * 1024 * 1024
    max_N: int = 2000
    max_knots: int = 8000
    max_horizon: float = 600.0
    max_samples: int = 200_000
    max_grid_points: int = 20_000
    max_dof: int = 30
    max_solve_time: float = 300.0
    max_deadline: float = 3600.0
    max_worker_memory: int = 4 * GiB

    def to_dict(self) -> dict:
        """The limits as JSON data (reported by ``health``)."""
        return asdict(self)


# (dotted field, limit attribute, the field's JSON type): checked on the raw request
RAW_SIZE_FIELDS = (("transcription.N", "max_N", int), ("path.grid_points", "max_grid_points", int),
                   ("horizon.T", "max_horizon", float), ("horizon.T_max", "max_horizon", float),
                   ("solver.max_wall_time", "max_solve_time", float))
# (limit attribute, schema model, field): service limits that must not exceed the schema's bound
SCHEMA_BOUNDED = (("max_N", Transcription, "N"), ("max_grid_points", PathSpec, "grid_points"))


def _bad(fieldname: str | None, reason: str, code: ErrorCode = ErrorCode.BAD_REQUEST) -> ServiceError:
    return ServiceError(code, fieldname, reason, retryable=False)


def schema_upper_bound(model: type[BaseModel], name: str) -> float | None:
    """The schema's own upper bound (``le``) of a field, or ``None``."""
    for meta in model.model_fields[name].metadata:
        le = getattr(meta, "le", None)
        if le is not None:
            return float(le)
    return None


def _lookup(data: Mapping, dotted: str) -> Any:
    node: Any = data
    for part in dotted.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def _show(value: int | float) -> str:
    """A number for a message: ``%g`` for floats and short ints, digits counted for huge ints."""
    if isinstance(value, int) and abs(value) >= 10 ** 15:
        return f"a {len(str(abs(value)))}-digit number"
    return f"{value:g}"


def check_raw_sizes(data: Mapping, limits: RequestLimits) -> None:
    """Refuse a size-limited field above its service limit, before the schema sees it.

    Only values of the field's own JSON type are checked (a string or a boolean is the schema's
    ``BAD_REQUEST``).

    Raises:
        ServiceError: ``TOO_LARGE`` naming the field.
    """
    for dotted, attr, kind in RAW_SIZE_FIELDS:
        value = _lookup(data, dotted)
        if isinstance(value, bool) or not isinstance(value, (int, float) if kind is float else int):
            continue
        limit = getattr(limits, attr)
        if isinstance(value, float) and not math.isfinite(value):
            continue  # the schema's BAD_REQUEST
        if value > limit:  # an int is compared exactly, however many digits it has
            unit = " s" if kind is float else ""
            raise _bad(dotted, f"{_show(value)}{unit} exceeds this service's limit of {limit:g}{unit}",
                       ErrorCode.TOO_LARGE)


def _encodable(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def find_bad_text(value: Any, path: str = "") -> str | None:
    """The dotted path of the first string that is not valid Unicode (a lone surrogate from a
    ``\\ud800`` escape), or ``None``; a bad key reports the object holding it ("" for the top)."""
    if isinstance(value, str):
        return None if _encodable(value) else path
    if isinstance(value, Mapping):
        for key, item in value.items():
            if isinstance(key, str) and not _encodable(key):
                return path
            sub = f"{path}.{key}" if path else str(key)
            found = find_bad_text(item, sub)
            if found is not None:
                return found
    elif isinstance(value, list):
        for i, item in enumerate(value):
            found = find_bad_text(item, f"{path}[{i}]")
            if found is not None:
                return found
    return None


def points_per_interval(problem: Problem) -> int:
    """Collocation points an interval adds to the grid (the scheme's own count)."""
    t = problem.transcription
    return get_scheme(t.method, t.degree).new_points_per_interval


def degrees_of_freedom(problem: Problem) -> int:
    """The joint count a problem implies before its model is built: the longest of its vectors
    and per-link parameter lists (at least 1)."""
    lengths = [1]
    for part in (problem.initial, problem.final, problem.limits):
        lengths.extend(len(v) for v in part.model_dump().values() if isinstance(v, list))
    lengths.extend(len(v) for v in problem.model.params.values() if isinstance(v, list))
    return max(lengths)


def estimate_memory(problem: Problem) -> tuple[int, str, str]:
    """Estimated address space of a worker solving this problem.

    Collocation: ``N x points per interval`` grid points with about ``4 n`` variables each (states,
    controls, accelerations of ``n`` joints), the KKT system growing with the square of the
    variables per point; plus the returned samples.

    Returns:
        ``(bytes, field, explanation)``: the estimate, the field that makes it big, how it was made.
    """
    n = degrees_of_freedom(problem)
    per_sample = BYTES_PER_SAMPLE_VALUE * (4 * n + 1)
    horizon = problem.horizon
    t_end = None if horizon is None else (horizon.T if horizon.T is not None else horizon.T_max)
    samples = min(problem.output.max_samples, int(t_end / problem.output.dt) + 2) if t_end else 0
    sample_bytes = samples * per_sample
    if not get_method(problem.method).transcribes:
        return WORKER_BASE_BYTES + sample_bytes, "output.dt", f"{samples} samples of {4 * n + 1} values"
    points = problem.transcription.N * points_per_interval(problem) + 1
    per_point = 4 * n
    nlp_bytes = BYTES_PER_POINT_VAR2 * points * per_point ** 2
    if sample_bytes > nlp_bytes:
        return WORKER_BASE_BYTES + nlp_bytes + sample_bytes, "output.dt", f"{samples} samples of {4 * n + 1} values"
    return (WORKER_BASE_BYTES + nlp_bytes + sample_bytes, "transcription.N",
            f"{points} collocation points x {per_point} variables per point ({n} joints)")


def check_limits(problem: Problem, limits: RequestLimits) -> None:
    """Check a validated problem against the service's limits.

    Raises:
        ServiceError: ``TOO_LARGE`` naming the field, or ``BAD_REQUEST`` for what a service
            does not do (``sweep``).
    """
    if problem.sweep:
        raise _bad("sweep", "the service solves one problem per query; send one query per sweep value")
    n = problem.transcription.N
    if n > limits.max_N:
        raise _bad("transcription.N", f"{n} exceeds this service's limit of {limits.max_N}", ErrorCode.TOO_LARGE)
    ppi = points_per_interval(problem)
    knots = n * ppi
    if knots > limits.max_knots:
        raise _bad("transcription.N", f"{n} intervals x {ppi} points = {knots} collocation points exceed this "
                                      f"service's limit of {limits.max_knots}", ErrorCode.TOO_LARGE)
    horizon = problem.horizon
    t_end = None
    if horizon is not None:
        key, t_end = ("horizon.T", horizon.T) if horizon.T is not None else ("horizon.T_max", horizon.T_max)
        if t_end is not None and t_end > limits.max_horizon:
            raise _bad(key, f"{t_end:g} s exceeds this service's limit of {limits.max_horizon:g} s", ErrorCode.TOO_LARGE)
    if t_end is not None:
        samples = t_end / problem.output.dt
        if samples > limits.max_samples:
            raise _bad("output.dt", f"a {t_end:g} s trajectory sampled every {problem.output.dt:g} s has "
                                    f"{samples:.0f} samples, above this service's limit of {limits.max_samples}",
                       ErrorCode.TOO_LARGE)
    if problem.path is not None and problem.path.grid_points > limits.max_grid_points:
        raise _bad("path.grid_points", f"{problem.path.grid_points} exceeds this service's limit of "
                                       f"{limits.max_grid_points}", ErrorCode.TOO_LARGE)
    for key, value in problem.model.params.items():
        if isinstance(value, list) and len(value) > limits.max_dof:
            raise _bad(f"model.params.{key}", f"{len(value)} entries exceed this service's limit of "
                                              f"{limits.max_dof}", ErrorCode.TOO_LARGE)
    wall = problem.solver.max_wall_time
    if "max_wall_time" in problem.solver.model_fields_set and wall is not None and wall > limits.max_solve_time:
        raise _bad("solver.max_wall_time", f"{wall:g} s exceeds this service's limit of {limits.max_solve_time:g} s",
                   ErrorCode.TOO_LARGE)
    size, fieldname, how = estimate_memory(problem)
    if size > limits.max_worker_memory:
        raise _bad(fieldname, f"about {size / GiB:.1f} GiB estimated ({how}) exceeds this service's worker memory "
                              f"limit of {limits.max_worker_memory / GiB:.1f} GiB", ErrorCode.TOO_LARGE)


__all__ = ["GiB", "RequestLimits", "check_raw_sizes", "check_limits", "estimate_memory", "find_bad_text",
           "schema_upper_bound", "points_per_interval", "SCHEMA_BOUNDED"]
