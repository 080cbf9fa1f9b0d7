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

from planner.dynamics.models import model_dims
from planner.errors import CollocateError
from planner.dynamics.urdf import SHIPPED, outline_urdf, shipped_robot_text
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
        max_joints: most joints of the model (a URDF's chain from base to tip, counted in one cheap
            pass over its text; a registered model's, from its parameters).
        max_obstacles: most obstacles (``obstacles.spheres`` plus ``obstacles.boxes``).
        max_goals: most task-space goals (``goals``).
        max_waypoints: most rows of ``path.waypoints`` and, separately, of ``waypoints``.
        max_urdf_links: most ``<link>`` elements of an inline URDF.
        max_numbers: the per-request complexity budget: numbers in the whole request.
        max_server_memory: bytes the server process may hold for the answers of the requests in
            flight (a fanned-out ``solver.starts`` query holds every start's result until its
            gather); a request estimated above it alone is ``TOO_LARGE``, one that would cross it
            now is ``BUSY``.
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
    max_joints: int = 30
    max_obstacles: int = 256
    max_goals: int = 32
    max_waypoints: int = 20_000
    max_urdf_links: int = 1000
    max_numbers: int = 200_000
    max_server_memory: int = GiB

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


@dataclass
class Scan:
    """What one walk over a decoded request finds (:func:`scan_request`).

    Attributes:
        bad_text: the dotted path of the first string that is not valid Unicode, or ``None``.
        non_finite: the dotted path of the first number that is not finite (``NaN``,
            ``Infinity``, or a literal such as ``1e999`` that overflows to it), or ``None``.
        numbers: how many numbers the request holds.
        longest: the dotted path of its longest list (what a complexity refusal names).
        longest_len: that list's length.
    """

    bad_text: str | None = None
    non_finite: str | None = None
    numbers: int = 0
    longest: str = ""
    longest_len: int = 0


def scan_request(data: Any) -> Scan:
    """One walk over a decoded request: bad text, non-finite numbers, the count of numbers.

    Raises:
        RecursionError: nested too deeply (the caller's ``BAD_REQUEST``).
    """
    scan = Scan()
    stack: list[tuple[Any, str]] = [(data, "")]
    while stack:
        value, path = stack.pop()
        if isinstance(value, float):
            scan.numbers += 1
            if scan.non_finite is None and not math.isfinite(value):
                scan.non_finite = path
        elif isinstance(value, int) and not isinstance(value, bool):
            scan.numbers += 1
        elif isinstance(value, str):
            if scan.bad_text is None and not _encodable(value):
                scan.bad_text = path
        elif isinstance(value, Mapping):
            for key, item in value.items():
                if scan.bad_text is None and isinstance(key, str) and not _encodable(key):
                    scan.bad_text = path
                stack.append((item, f"{path}.{key}" if path else str(key)))
        elif isinstance(value, list):
            if len(value) > scan.longest_len:
                scan.longest, scan.longest_len = path, len(value)
            stack.extend((item, f"{path}[{i}]") for i, item in enumerate(value))
    return scan


def _count(data: Mapping, dotted: str) -> int:
    value = _lookup(data, dotted)
    return len(value) if isinstance(value, list) else 0


def check_complexity(data: Mapping, scan: Scan, limits: RequestLimits) -> None:
    """The per-request complexity budget, on the raw request, before the schema validates it
    (so that no caller's request costs the parser more than the budget allows).

    Raises:
        ServiceError: ``BAD_REQUEST`` for ``sweep`` (one problem per query), ``TOO_LARGE``
            naming the field above its limit (obstacles, goals, waypoints, URDF links, numbers).
    """
    if "sweep" in data:
        raise _bad("sweep", "the service solves one problem per query; send one query per sweep value")
    spheres, boxes = _count(data, "obstacles.spheres"), _count(data, "obstacles.boxes")
    if spheres + boxes > limits.max_obstacles:
        raise _bad("obstacles.spheres" if spheres >= boxes else "obstacles.boxes",
                   f"{spheres} spheres and {boxes} boxes exceed this service's limit of {limits.max_obstacles} "
                   "obstacles", ErrorCode.TOO_LARGE)
    for dotted, limit in (("goals", limits.max_goals), ("path.waypoints", limits.max_waypoints),
                          ("waypoints", limits.max_waypoints)):
        count = _count(data, dotted)
        if count > limit:
            raise _bad(dotted, f"{count} entries exceed this service's limit of {limit}", ErrorCode.TOO_LARGE)
    text = _lookup(data, "model.urdf_text")
    if isinstance(text, str):
        links = text.count("<link")  # an upper bound of the <link> elements, before any XML is parsed
        if links > limits.max_urdf_links:
            raise _bad("model.urdf_text", f"about {links} <link> elements exceed this service's limit of "
                                          f"{limits.max_urdf_links}", ErrorCode.TOO_LARGE)
    if scan.numbers > limits.max_numbers:
        raise _bad(scan.longest or None, f"the request holds {scan.numbers} numbers ({scan.longest_len} in this "
                                         f"list), above this service's budget of {limits.max_numbers}",
                   ErrorCode.TOO_LARGE)


def points_per_interval(problem: Problem) -> int:
    """Collocation points an interval adds to the grid (the scheme's own count)."""
    t = problem.transcription
    return get_scheme(t.method, t.degree).new_points_per_interval


def degrees_of_freedom(problem: Problem) -> int:
    """The joint count a problem implies before its model is built: the longest of its vectors
    and per-link parameter lists (at least 1).  A fallback: :func:`model_size` reads the model."""
    lengths = [1]
    for part in (problem.initial, problem.final, problem.limits):
        lengths.extend(len(v) for v in part.model_dump().values() if isinstance(v, list))
    lengths.extend(len(v) for v in problem.model.params.values() if isinstance(v, list))
    return max(lengths)


@dataclass(frozen=True)
class ModelSize:
    """A model's size, read from the request before any worker builds it.

    Attributes:
        nq, nu: joints (an ODE: states) and actuators.
        mechanical: a rigid-body model (it has velocities).
        field: where the joint count comes from (``model.urdf_text``, ``model.robot``, ``model.name``
            or the longest ``model.params`` list).
    """

    nq: int
    nu: int
    mechanical: bool
    field: str


def model_size(problem: Problem) -> ModelSize | None:
    """The model's size: a URDF's chain from one cheap pass over its text (validated as physics
    on the way, :func:`planner.dynamics.urdf.outline_urdf`), a registered model's from its
    parameters (:func:`planner.dynamics.models.model_dims`), without building either.

    Returns:
        The size, or ``None`` for a registered model whose name or parameters are wrong (the
        registry check or the worker names them).

    Raises:
        CollocateError: a bad URDF, naming its field and the link or joint.
    """
    spec = problem.model
    if spec.urdf_text is not None or spec.robot is not None:
        fieldname = "model.urdf_text" if spec.urdf_text is not None else "model.robot"
        text = spec.urdf_text if spec.urdf_text is not None else shipped_robot_text(spec.robot)
        tip = spec.tip if spec.tip is not None or spec.robot is None else SHIPPED[spec.robot].tip
        n = outline_urdf(text, fieldname).moving_joints(spec.base, tip)
        return ModelSize(max(n, 1), max(n, 1), True, fieldname)
    if spec.urdf is not None:  # a file: the CLI's; sized from the vectors
        n = degrees_of_freedom(problem)
        return ModelSize(n, n, True, "model.urdf")
    try:
        nq, nu, mechanical = model_dims(spec.name, spec.params)
    except CollocateError:  # an unknown name or a bad parameter: answered by the registry check or the worker
        return None
    lists = [(len(v), f"model.params.{k}") for k, v in spec.params.items() if isinstance(v, list)]
    return ModelSize(nq, nu, mechanical, max(lists)[1] if lists else "model.name")


_JOINT_VECTORS = (("initial", "q"), ("initial", "qd"), ("initial", "qdd"), ("final", "q"), ("final", "qd"),
                  ("final", "qdd"), ("final", "q_tolerance"), ("final", "qd_tolerance"), ("limits", "q_min"),
                  ("limits", "q_max"), ("limits", "qd_max"), ("limits", "qdd_max"), ("limits", "jerk_max"))
_ACTUATOR_VECTORS = (("limits", "tau_max"), ("limits", "tau_min"))


def check_lengths(problem: Problem, size: ModelSize) -> None:
    """Every joint and actuator vector has the model's length (as ``planner.problem.bind`` checks
    it, in the same words), before any size estimate reads them.

    Raises:
        ServiceError: ``BAD_REQUEST`` naming the first vector of the wrong length.
    """
    name = problem.model.name
    joints = "joints" if size.mechanical else "states"
    acts = "actuator" + ("s" if size.nu != 1 else "")
    for vectors, n, what in ((_JOINT_VECTORS, size.nq, joints), (_ACTUATOR_VECTORS, size.nu, acts)):
        for section, key in vectors:
            values = getattr(getattr(problem, section), key, None)
            if values is not None and len(values) != n:
                raise _bad(f"{section}.{key}", f"expected {n} value{'s' if n != 1 else ''} for model {name} ({n} "
                                               f"{what}), got {len(values)}")


TYPICAL_JOINTS = 7  # an arm: a request whose estimate fits with this many joints was made big by its joints


def _obstacle_rows(problem: Problem, n: int) -> tuple[int, str]:
    """Clearance rows per collocation point (obstacles x the links' capsules), and the larger field."""
    obstacles = problem.obstacles
    if obstacles is None:
        return 0, "obstacles.spheres"
    spheres, boxes = len(obstacles.spheres), len(obstacles.boxes)
    capsules = len(obstacles.links) if obstacles.links else n + 1
    return (spheres + boxes) * capsules, "obstacles.spheres" if spheres >= boxes else "obstacles.boxes"


def _nlp_bytes(points: int, n: int, rows: int) -> int:
    """The KKT system of ``points`` grid points of ``4 n`` variables, and ``rows`` clearance rows per
    point (each depends on the ``n`` positions: linear in the rows, not squared)."""
    per_point = 4 * n
    return BYTES_PER_POINT_VAR2 * points * (per_point ** 2 + rows * per_point)


def sample_count(problem: Problem) -> int:
    """Samples of the returned trajectory (the horizon's end over ``output.dt``, capped), 0 without a horizon."""
    horizon = problem.horizon
    t_end = None if horizon is None else (horizon.T if horizon.T is not None else horizon.T_max)
    return min(problem.output.max_samples, int(t_end / problem.output.dt) + 2) if t_end else 0


def estimate_memory(problem: Problem, size: ModelSize | None = None, limit: int | None = None) -> tuple[int, str, str]:
    """Estimated address space of a worker solving this problem.

    Collocation: ``N x points per interval`` grid points with about ``4 n`` variables each (states,
    controls, accelerations of ``n`` joints), the KKT system growing with the square of the
    variables per point, plus ``4 n`` per obstacle clearance row (obstacles x link capsules); plus
    the returned samples.

    Args:
        problem: the validated problem.
        size: its model's size (:func:`model_size`); default: the longest of its vectors.
        limit: the limit the estimate is compared with: the field named is then the one that made
            it big (the joints when the estimate with :data:`TYPICAL_JOINTS` would fit, the
            obstacles when it would fit without them, else ``transcription.N``).

    Returns:
        ``(bytes, field, explanation)``: the estimate, the field that makes it big, how it was made.
    """
    n = size.nq if size is not None else degrees_of_freedom(problem)
    per_sample = BYTES_PER_SAMPLE_VALUE * (4 * n + 1)
    samples = sample_count(problem)
    sample_bytes = samples * per_sample
    if not get_method(problem.method).transcribes:
        return WORKER_BASE_BYTES + sample_bytes, "output.dt", f"{samples} samples of {4 * n + 1} values"
    points = problem.transcription.N * points_per_interval(problem) + 1
    rows, obstacle_field = _obstacle_rows(problem, n)
    nlp_bytes = _nlp_bytes(points, n, rows)
    total = WORKER_BASE_BYTES + nlp_bytes + sample_bytes
    how = f"{points} collocation points x {4 * n} variables per point ({n} joints)" + (
        f" and {rows} obstacle clearance rows" if rows else "")
    if sample_bytes > nlp_bytes:
        return total, "output.dt", f"{samples} samples of {4 * n + 1} values"
    fieldname = "transcription.N"
    if limit is not None and total > limit:
        fits = lambda nlp: WORKER_BASE_BYTES + nlp + sample_bytes <= limit  # noqa: E731
        if size is not None and n > TYPICAL_JOINTS and fits(_nlp_bytes(points, TYPICAL_JOINTS, rows * TYPICAL_JOINTS // n)):
            fieldname = size.field
        elif rows and fits(_nlp_bytes(points, n, 0)):
            fieldname = obstacle_field
    return total, fieldname, how


def estimate_server_memory(problem: Problem, size: ModelSize | None, workers: int) -> tuple[int, str]:
    """Bytes the server process holds for this request's answer: the encoded answer (and its copy
    on the way out), and, for a ``solver.starts = K`` query fanned out over several workers, the
    K start results it keeps until the gather (each with its sampled trajectory).

    Returns:
        ``(bytes, field)``: ``solver.starts`` when the starts make it big, else ``output.dt``.
    """
    n = size.nq if size is not None else degrees_of_freedom(problem)
    answer = sample_count(problem) * BYTES_PER_SAMPLE_VALUE * (4 * n + 1)
    starts = problem.solver.starts if workers > 1 and get_method(problem.method).fans_out else 1
    if starts > 1:
        return answer * (starts + 2), "solver.starts"
    return answer * 2, "output.dt"


def check_limits(problem: Problem, limits: RequestLimits, workers: int = 1) -> ModelSize | None:
    """Check a validated problem against the service's limits: direct sizes, then the model's
    size and the vector lengths, then the estimates (so a vector of the wrong length is its own
    ``BAD_REQUEST``, never taken for a big model).

    Returns:
        The model's size (``None`` for a model only a worker can size: a URDF file).

    Raises:
        ServiceError: ``TOO_LARGE`` naming the field, or ``BAD_REQUEST`` for what a service
            does not do (``sweep``) and for vectors of the wrong length.
        CollocateError: a bad URDF, parameter or model name, naming its field.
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
    size = model_size(problem) if problem.model.urdf is None else None
    if size is not None:
        if size.nq > limits.max_joints:
            raise _bad(size.field, f"the model has {size.nq} joints, above this service's limit of "
                                   f"{limits.max_joints}", ErrorCode.TOO_LARGE)
        check_lengths(problem, size)
    if problem.goals is not None and len(problem.goals) > limits.max_goals:
        raise _bad("goals", f"{len(problem.goals)} entries exceed this service's limit of {limits.max_goals}",
                   ErrorCode.TOO_LARGE)
    estimate, fieldname, how = estimate_memory(problem, size, limits.max_worker_memory)
    if estimate > limits.max_worker_memory:
        raise _bad(fieldname, f"about {estimate / GiB:.1f} GiB estimated ({how}) exceeds this service's worker "
                              f"memory limit of {limits.max_worker_memory / GiB:.1f} GiB", ErrorCode.TOO_LARGE)
    held, fieldname = estimate_server_memory(problem, size, workers)
    if held > limits.max_server_memory:
        what = (f"{problem.solver.starts} starts' results of about {held / (problem.solver.starts + 2) / 2 ** 20:.0f} "
                "MiB each held until their gather" if fieldname == "solver.starts" else "the answer")
        raise _bad(fieldname, f"about {held / GiB:.2f} GiB estimated for {what} exceeds this service's server memory "
                              f"limit of {limits.max_server_memory / GiB:.2f} GiB", ErrorCode.TOO_LARGE)
    return size


__all__ = ["GiB", "RequestLimits", "Scan", "ModelSize", "scan_request", "check_complexity", "check_raw_sizes",
           "check_limits", "check_lengths", "model_size", "estimate_memory", "estimate_server_memory", "find_bad_text",
           "schema_upper_bound", "points_per_interval", "SCHEMA_BOUNDED"]
