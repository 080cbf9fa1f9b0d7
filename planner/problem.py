"""Problems in: reading files and JSON, naming the field of every error, binding to the model.

The schema itself (``Problem`` and its sections) lives in :mod:`planner.schema` and is re-exported
here.  ``Problem`` checks types and ranges on its own; :func:`bind` then checks it against its model
(vector lengths, actuator counts, bound consistency) and returns NumPy arrays ready for the
planner.  Every error is a :class:`~planner.errors.ProblemError` (or ``ModelError``) whose
``field`` is a dotted path such as ``limits.tau_max`` and whose text says why.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np
from pydantic import ValidationError

from planner.constraints import check_blocks, check_boundary_acceleration, check_waypoints
from planner.costs import check_cost_table
from planner.dynamics import Model, build_model
from planner.dynamics.urdf import read_urdf_file, robot_model, shipped_model
from planner.errors import CollocateError, ProblemError
from planner.methods import method_names
from planner.schema import (FREE, SCHEMA_VERSION, Boundary, Cost, Horizon, InitialGuess, Limits, ModelSpec, Output,
                            PathSpec, Problem, Solver, Transcription)
from planner.solution import JSON_SCHEMA_DIALECT


_TYPE_TAGS = {"float", "int", "str", "bool", "none", "dict", "list"}


def _is_type_tag(part) -> bool:
    """pydantic inserts union-member names (``float``, ``list[float]``...) into error locations."""
    return isinstance(part, str) and (part in _TYPE_TAGS or ("[" in part and part.endswith("]")))


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not _is_type_tag(part):
            out += ("." if out else "") + str(part)
    return out


_STRICT_TYPES = {"int_type", "float_type", "bool_type", "string_type", "list_type", "dict_type", "model_type"}
_JSON_TYPES = {"str": "a string", "bool": "a boolean", "int": "an integer", "float": "a number", "list": "an array",
               "dict": "an object", "NoneType": "null"}


def _from_validation(err: ValidationError) -> ProblemError:
    """The most informative pydantic error as one ProblemError naming its field."""
    errors = err.errors(include_url=False)
    # union members produce one error each; prefer the one that is not a type mismatch
    best = errors[0]
    for e in errors:
        if e["type"] not in ("float_type", "literal_error", "none_required", "int_type", "list_type", "float_parsing"):
            best = e
            break
    field = _loc(best["loc"]) or None
    msg = best["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        if ":" in msg and msg.split(":")[0].replace("_", "").isalnum() and msg.split(":")[0] in Problem.model_fields:
            field, msg = msg.split(":", 1)[0], msg.split(":", 1)[1].strip()
    if msg.startswith("[") and "]: " in msg and field is not None:  # a list validator names the entry
        index, msg = msg.split(": ", 1)
        field += index
    if best["type"] == "extra_forbidden":
        msg = "unknown field"
    if best["type"] == "missing":
        msg = "required field is missing"
    if "input" in best and best["type"] in _STRICT_TYPES:  # strict mode: say what came instead
        got = best["input"]
        if best["type"] == "float_type" and type(got) is int:
            msg = "too large a number"  # an integer beyond the float range
        else:
            msg = f"{msg}, got {_JSON_TYPES.get(type(got).__name__, type(got).__name__)}"
    if "input" in best and best["type"] in ("finite_number",):
        msg = f"must be finite, got {best['input']}"
        if field and field.startswith(("initial.", "final.")):
            msg += "; an entry left free is written \"free\" (or null in JSON)"
    return ProblemError(field, msg)


def parse_problem(data: Mapping | str | bytes | Problem, *, strict: bool = False) -> Problem:
    """Validate a problem given as a mapping, a JSON text or a :class:`Problem`.

    Args:
        data: the problem.
        strict: no type coercion (pydantic strict mode): ``"20"`` is not an integer and ``true``
            is not a number (what the service asks of remote requests).

    Raises:
        ProblemError: naming the first offending field.
    """
    if isinstance(data, Problem):
        return data
    if isinstance(data, (str, bytes, bytearray)):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ProblemError(None, f"malformed JSON: {exc}") from None
    if not isinstance(data, Mapping):
        raise ProblemError(None, f"a problem is a JSON object / TOML table, got {type(data).__name__}")
    try:
        return Problem.model_validate(dict(data), strict=strict)
    except ValidationError as exc:
        raise _from_validation(exc) from None


def load_problem(path: str | Path) -> Problem:
    """Read a problem file (``.toml`` or ``.json``).

    Raises:
        ProblemError: unreadable file, bad syntax (field ``None``, reason with the line), or an
            invalid field.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ProblemError(None, f"cannot read {path}: {exc.strerror or exc}") from None
    if path.suffix.lower() == ".json":
        return _resolve_files(parse_problem(text), path.parent)
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProblemError(None, f"{path.name}: invalid TOML: {exc}") from None
    return _resolve_files(parse_problem(data), path.parent)


def _resolve_files(problem: Problem, folder: Path) -> Problem:
    """A relative ``model.urdf`` is relative to the problem file's folder."""
    urdf = problem.model.urdf
    if urdf is None or Path(urdf).is_absolute():
        return problem
    model = problem.model.model_copy(update={"urdf": str((folder / urdf).resolve())})
    return problem.model_copy(update={"model": model})


def problem_json_schema() -> dict:
    """JSON Schema of a problem (the request schema of the service)."""
    schema = Problem.model_json_schema()
    schema["properties"]["method"]["enum"] = list(method_names())
    return {"$schema": JSON_SCHEMA_DIALECT, "$id": f"urn:collocate:problem:v{SCHEMA_VERSION}", **schema}


# --- binding a problem to its model -----------------------------------------------------------

@dataclass(frozen=True)
class Bound:
    """A problem checked against its model, as arrays (NaN marks a free entry or no bound).

    Attributes:
        problem: the validated problem.
        model: the built model.
        x0, xf: boundary states ``[q, qd]``, shape (nx,), NaN = free.
        xf_tol: per-component tolerance of the given final-state entries, shape (nx,) (0 = exact;
            ``final.q_tolerance`` / ``final.qd_tolerance``).
        tau_min, tau_max: actuator bounds, shape (nu,), +-inf = unbounded.
        q_min, q_max, qd_max, qdd_max, jerk_max: shape (nq,), +-inf = unbounded; ``qd_max`` and
            ``qdd_max`` already scaled by ``max_velocity_scaling_factor`` / ``max_acceleration_scaling_factor``.
    """

    problem: Problem
    model: Model
    x0: np.ndarray
    xf: np.ndarray
    tau_min: np.ndarray
    tau_max: np.ndarray
    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray
    jerk_max: np.ndarray
    xf_tol: np.ndarray | None = None

    @property
    def final_tolerance(self) -> np.ndarray:
        """``xf_tol``, zeros when no tolerance was given."""
        return np.zeros_like(self.xf) if self.xf_tol is None else self.xf_tol


def _goal_tolerance(problem: Problem, model: Model, joints: str, nqd: int) -> np.ndarray | None:
    """The final state's per-component tolerances (MoveIt's goal tolerances), or ``None``."""
    fin, ini = problem.final, problem.initial
    for key in ("q_tolerance", "qd_tolerance"):
        if getattr(ini, key) is not None:
            raise ProblemError(f"initial.{key}", "a tolerance applies to the goal: give it under final")
    if fin.q_tolerance is None and fin.qd_tolerance is None:
        return None
    if problem.method != "collocation":
        field = "final.q_tolerance" if fin.q_tolerance is not None else "final.qd_tolerance"
        raise ProblemError(field, f"goal tolerances are honoured by collocation; {problem.method} reaches the goal exactly")
    if model.kind != "mechanical" and fin.qd_tolerance is not None:
        raise ProblemError("final.qd_tolerance", f"model {model.name} is a first-order ODE: it has no qd")
    nq = model.nq
    tol_q = _vector("final.q_tolerance", fin.q_tolerance, nq, joints, model, 0.0)
    tol_qd = _vector("final.qd_tolerance", fin.qd_tolerance, nq, joints, model, 0.0) if nqd else np.zeros(0)
    return np.concatenate([tol_q, tol_qd])


def _vector(field: str, values, n: int, what: str, model: Model, free=np.nan) -> np.ndarray:
    if values is None:
        return np.full(n, free)
    if len(values) != n:
        raise ProblemError(field, f"expected {n} value{'s' if n != 1 else ''} for model {model.name} ({n} {what}), "
                                  f"got {len(values)}")
    return np.array([free if (v is None or v == FREE) else float(v) for v in values], dtype=float)


def model_from_spec(spec: ModelSpec | Mapping, allow_files: bool = True) -> Model:
    """The model of a ``[model]`` table (a registered name or a URDF), e.g. a saved solution's spec.

    Raises:
        ProblemError / ModelError: naming the field.
    """
    if not isinstance(spec, ModelSpec):
        try:
            spec = ModelSpec.model_validate(dict(spec))
        except ValidationError as exc:
            inner = _from_validation(exc)
            raise ProblemError(f"model.{inner.field}" if inner.field else "model", inner.reason) from None
    return _model_of(spec, allow_files)[0]


def _model_of(spec: ModelSpec, allow_files: bool) -> tuple[Model, dict]:
    """The model of a spec, and the default limits its URDF gives (empty for registered models)."""
    if not spec.is_urdf:
        return build_model(spec.name, spec.params), {}
    if spec.robot is not None:
        model, robot = shipped_model(spec.robot, spec.params, spec.base, spec.tip)
        model = model if spec.name == spec.robot else replace(model, name=spec.name)
    elif spec.urdf is not None:
        if not allow_files:
            raise ProblemError("model.urdf", "file paths are not accepted here; send the URDF inline as "
                                             "model.urdf_text")
        model, robot = robot_model(read_urdf_file(spec.urdf), spec.name, spec.params, spec.base, spec.tip,
                                   "model.urdf")
    else:
        model, robot = robot_model(spec.urdf_text, spec.name, spec.params, spec.base, spec.tip)
    return model, robot.limits()


def _json_bound(v: float) -> float | None:
    """A URDF limit as a problem entry: None (free) where the URDF has none."""
    return float(v) if math.isfinite(v) else None


def bind(problem: Problem | Mapping, allow_files: bool = True) -> Bound:
    """Build the model of a problem and check every vector against it.

    A URDF model's ``<limit>`` values are the defaults of ``limits.tau_max`` (effort),
    ``limits.qd_max`` (velocity) and ``limits.q_min``/``q_max`` (lower/upper) where the problem
    leaves them out; ``allow_files=False`` (a service) refuses ``model.urdf`` paths.

    Raises:
        ProblemError / ModelError: naming the field, e.g.
            ``limits.tau_max: expected 1 value for model acrobot (1 actuator), got 2``.
    """
    problem = parse_problem(problem)
    model, defaults = _model_of(problem.model, allow_files)
    nq, nu = model.nq, model.nu
    joints = "joints" if model.kind == "mechanical" else "states"
    acts = "actuator" + ("s" if nu != 1 else "")
    nqd = nq if model.kind == "mechanical" else 0
    x0 = np.concatenate([_vector("initial.q", problem.initial.q, nq, joints, model),
                         _vector("initial.qd", problem.initial.qd, nq, joints, model) if nqd else np.zeros(0)])
    xf = np.concatenate([_vector("final.q", problem.final.q, nq, joints, model),
                         _vector("final.qd", problem.final.qd, nq, joints, model) if nqd else np.zeros(0)])
    if model.kind == "ode" and (problem.initial.qd is not None or problem.final.qd is not None):
        field = "initial.qd" if problem.initial.qd is not None else "final.qd"
        raise ProblemError(field, f"model {model.name} is a first-order ODE: give its state as q only")
    lim = problem.limits
    if defaults:
        lim = lim.model_copy(update={k: [_json_bound(v) for v in vec] for k, vec in defaults.items()
                                     if getattr(lim, k) is None})
    tau_max = _vector("limits.tau_max", lim.tau_max, nu, acts, model, np.inf)
    tau_min = _vector("limits.tau_min", lim.tau_min, nu, acts, model, -np.inf) if lim.tau_min is not None else -tau_max
    for k in range(nu):
        if tau_min[k] > tau_max[k]:
            raise ProblemError(f"limits.tau_min[{k}]", f"{tau_min[k]} exceeds tau_max[{k}] = {tau_max[k]}")
    q_min = _vector("limits.q_min", lim.q_min, nq, joints, model, -np.inf)
    q_max = _vector("limits.q_max", lim.q_max, nq, joints, model, np.inf)
    for k in range(nq):
        if q_min[k] > q_max[k]:
            raise ProblemError(f"limits.q_min[{k}]", f"{q_min[k]} exceeds q_max[{k}] = {q_max[k]}")
    rates = {}
    for key in ("qd_max", "qdd_max", "jerk_max"):
        vec = _vector(f"limits.{key}", getattr(lim, key), nq, joints, model, np.inf)
        for k, v in enumerate(vec):
            if not v > 0:
                raise ProblemError(f"limits.{key}[{k}]", f"must be > 0, got {v}")
        rates[key] = vec
    # MoveIt's scaling factors: the limits the motion must respect are the scaled ones
    rates["qd_max"] = rates["qd_max"] * problem.max_velocity_scaling_factor
    rates["qdd_max"] = rates["qdd_max"] * problem.max_acceleration_scaling_factor
    if problem.allowed_planning_time is not None:
        budget = problem.solver.max_wall_time
        budget = problem.allowed_planning_time if budget is None else min(budget, problem.allowed_planning_time)
        problem = problem.model_copy(update={"solver": problem.solver.model_copy(update={"max_wall_time": budget})})
    for side, vec in (("initial", x0), ("final", xf)):
        for k in range(nq):
            v = vec[k]
            if not math.isnan(v) and not q_min[k] <= v <= q_max[k]:
                raise ProblemError(f"{side}.q[{k}]", f"{v} is outside the joint limits [{q_min[k]}, {q_max[k]}]")
        if nqd:
            for k in range(nq):
                v = vec[nq + k]
                if not math.isnan(v) and abs(v) > rates["qd_max"][k]:
                    raise ProblemError(f"{side}.qd[{k}]", f"|{v}| exceeds limits.qd_max[{k}] = {rates['qd_max'][k]}")
    guess = problem.initial_guess
    if guess is not None and guess.t is not None:
        m = len(guess.t)
        if m < 2 or any(b <= a for a, b in zip(guess.t, guess.t[1:])):
            raise ProblemError("initial_guess.t", "expected at least 2 strictly increasing times")
        for key, width in (("q", nq), ("qd", nqd), ("tau", nu)):
            rows = getattr(guess, key)
            if rows is None:
                continue
            if len(rows) != m:
                raise ProblemError(f"initial_guess.{key}", f"expected {m} rows (one per time in initial_guess.t), got {len(rows)}")
            for r, row in enumerate(rows):
                if len(row) != width:
                    raise ProblemError(f"initial_guess.{key}[{r}]", f"expected {width} values, got {len(row)}")
    if problem.path is not None and problem.path.waypoints is not None:
        for r, row in enumerate(problem.path.waypoints):
            if len(row) != nq:
                raise ProblemError(f"path.waypoints[{r}]", f"expected {nq} values for model {model.name}, got {len(row)}")
    check_cost_table(model, problem.cost)
    check_waypoints(problem, model)
    check_boundary_acceleration(problem, model)
    check_blocks(problem, model)  # the blocks' own checks: task-space goals, obstacles
    return Bound(problem=problem, model=model, x0=x0, xf=xf, tau_min=tau_min, tau_max=tau_max,
                 q_min=q_min, q_max=q_max, xf_tol=_goal_tolerance(problem, model, joints, nqd), **rates)


def validate(problem: Problem | Mapping) -> Bound:
    """Alias of :func:`bind` for callers that only want the checks."""
    return bind(problem)


def with_overrides(problem: Problem, overrides: Mapping[str, Any]) -> Problem:
    """A copy of ``problem`` with dotted fields replaced, e.g. ``{"limits.tau_max": [4.0]}``.

    Raises:
        ProblemError: the path does not exist or the new value is invalid.
    """
    data = problem.to_data()
    data.pop("sweep", None)
    for path, value in overrides.items():
        parts = path.split(".")
        node = data
        for part in parts[:-1]:
            if not isinstance(node, dict):
                raise ProblemError(f"sweep.{path}", "not a field of the problem")
            if node.get(part) is None:  # an optional section left out
                node[part] = {}
            node = node[part]
        if not isinstance(node, dict):
            raise ProblemError(f"sweep.{path}", "not a field of the problem")
        node[parts[-1]] = value
    try:
        return Problem.model_validate(data)
    except ValidationError as exc:
        inner = _from_validation(exc)
        raise ProblemError(f"sweep.{path}" if inner.field is None else inner.field, inner.reason) from None


__all__ = ["Problem", "ModelSpec", "Boundary", "Horizon", "Limits", "Cost", "Transcription", "Solver",
           "InitialGuess", "PathSpec", "Output", "Bound", "bind", "validate", "parse_problem", "load_problem",
           "problem_json_schema", "with_overrides", "model_from_spec", "CollocateError", "SCHEMA_VERSION"]
