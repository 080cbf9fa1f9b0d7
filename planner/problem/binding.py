"""Binding a problem to its model: vector lengths, actuator counts and bound consistency, as arrays.

:func:`bind` checks a validated :class:`~planner.problem.schema.Problem` against its model and
returns a :class:`Bound` with NumPy arrays ready for the planner.  Every error is a
:class:`~planner.errors.ProblemError` (or ``ModelError``) naming its field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Mapping

import numpy as np
from pydantic import ValidationError

from planner.dynamics import Model, build_model
from planner.dynamics.urdf import read_urdf_file, robot_model, shipped_model
from planner.errors import ModelError, ProblemError
from planner.problem.feedback import FeedbackBound, bind_feedback
from planner.problem.methods import get_method, require_feature
from planner.problem.reading import _from_validation, parse_problem
from planner.problem.schema import FREE, ModelSpec, Problem
from planner.terms.constraints import check_blocks, check_boundary_acceleration, check_waypoints
from planner.terms.costs import check_cost_table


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
        feedback: ``[feedback]`` as arrays (:mod:`planner.problem.feedback`), ``None`` without one.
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
    feedback: FeedbackBound | None = None

    @property
    def final_tolerance(self) -> np.ndarray:
        """``xf_tol``, zeros when no tolerance was given."""
        return np.zeros_like(self.xf) if self.xf_tol is None else self.xf_tol


MIN_OUTPUT_INTERVALS = 10  # output.dt gives at least this many sample intervals over the horizon


def _check_output_rate(problem: Problem) -> None:
    """Refuse an ``output.dt`` too coarse for the horizon of a transcribed problem: fewer than
    :data:`MIN_OUTPUT_INTERVALS` intervals over ``T`` (over ``T_max`` when the final time is free)
    is a period in the wrong unit (``dt = 10`` meaning 10 ms), not a trajectory anyone can follow.

    Raises:
        ProblemError: naming ``output.dt``.
    """
    hz, dt = problem.horizon, problem.output.dt
    if hz is None or not get_method(problem.method).transcribes:
        return  # a retiming's duration is known only once it is computed
    T = hz.T if hz.T is not None else hz.T_max
    if T is None or T / dt >= MIN_OUTPUT_INTERVALS:
        return
    over = f"T = {T:g} s" if hz.T is not None else f"T <= T_max = {T:g} s"
    whole = math.floor(T / dt)
    samples = whole + 1 + (T - whole * dt > 1e-9 * T)  # the last sample is at T
    raise ProblemError("output.dt", f"{dt:g} s gives {samples} samples "
                                    f"over {over}: output.dt is the sample period in seconds (10 ms is 0.01); give "
                                    f"at most T / {MIN_OUTPUT_INTERVALS} = {T / MIN_OUTPUT_INTERVALS:g} s")


def _check_features(problem: Problem) -> None:
    """Every feature the problem uses is honoured by its method (:data:`planner.problem.methods.FEATURES`).

    Raises:
        ProblemError: naming the first field that uses a feature the method does not honour.
    """
    fin, obs = problem.final, problem.obstacles
    used = {
        "waypoints": "waypoints" if problem.waypoints else None,
        "boundary_acceleration": next((f"{side}.qdd" for side in ("initial", "final")
                                       if getattr(problem, side).qdd is not None), None),
        "goal_tolerance": ("final.q_tolerance" if fin.q_tolerance is not None
                           else "final.qd_tolerance" if fin.qd_tolerance is not None else None),
        "goals": "goals" if problem.goals else None,
        "obstacles": "obstacles" if obs is not None and (obs.spheres or obs.boxes) else None,
        "feedback": "feedback" if problem.feedback is not None else None,
    }
    for feature, field in used.items():
        if field is not None:
            require_feature(problem.method, feature, field)


def _goal_tolerance(problem: Problem, model: Model, joints: str, nqd: int) -> np.ndarray | None:
    """The final state's per-component tolerances (MoveIt's goal tolerances), or ``None``."""
    fin, ini = problem.final, problem.initial
    for key in ("q_tolerance", "qd_tolerance"):
        if getattr(ini, key) is not None:
            raise ProblemError(f"initial.{key}", "a tolerance applies to the goal: give it under final")
    if fin.q_tolerance is None and fin.qd_tolerance is None:
        return None
    if not model.mechanical and fin.qd_tolerance is not None:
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


def _model_of(spec: ModelSpec, allow_files: bool) -> tuple[Model, dict, ModelSpec]:
    """The model of a spec, the default limits its URDF gives (empty for registered models), and
    the spec as a saved solution records it: a URDF file's text inline (no machine path), a
    shipped robot with the SHA-256 of its URDF."""
    if not spec.is_urdf:
        return build_model(spec.name, spec.params), {}, spec
    if spec.robot is not None:
        model, robot = shipped_model(spec.robot, spec.params, spec.base, spec.tip)
        model = model if spec.name == spec.robot else replace(model, name=spec.name)
        portable = spec.model_copy(update={"urdf_sha256": robot.digest})
    elif spec.urdf is not None:
        if not allow_files:
            raise ProblemError("model.urdf", "file paths are not accepted here; send the URDF inline as "
                                             "model.urdf_text")
        text = read_urdf_file(spec.urdf)
        model, robot = robot_model(text, spec.name, spec.params, spec.base, spec.tip, "model.urdf")
        portable = spec.model_copy(update={"urdf": None, "urdf_text": text})
    else:
        model, robot = robot_model(spec.urdf_text, spec.name, spec.params, spec.base, spec.tip)
        portable = spec
    if spec.urdf_sha256 is not None and spec.urdf_sha256 != robot.digest:
        source = f"robot {spec.robot!r}" if spec.robot is not None else "the URDF text"
        raise ModelError("model.urdf_sha256", f"{source} has SHA-256 {robot.digest[:16]}..., not "
                                              f"{spec.urdf_sha256[:16]}... as recorded: another file (for a shipped "
                                              "robot, another version of example-robot-data) than the one solved")
    return model, robot.limits(), portable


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
    model, defaults, portable = _model_of(problem.model, allow_files)
    if portable is not problem.model:  # what the Solution's spec records: no machine path
        problem = problem.model_copy(update={"model": portable})
    nq, nu = model.nq, model.nu
    joints = "joints" if model.mechanical else "states"
    acts = "actuator" + ("s" if nu != 1 else "")
    nqd = nq if model.mechanical else 0
    x0 = np.concatenate([_vector("initial.q", problem.initial.q, nq, joints, model),
                         _vector("initial.qd", problem.initial.qd, nq, joints, model) if nqd else np.zeros(0)])
    xf = np.concatenate([_vector("final.q", problem.final.q, nq, joints, model),
                         _vector("final.qd", problem.final.qd, nq, joints, model) if nqd else np.zeros(0)])
    if not model.mechanical and (problem.initial.qd is not None or problem.final.qd is not None):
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
    _check_features(problem)
    _check_output_rate(problem)
    check_waypoints(problem, model)
    check_boundary_acceleration(problem, model)
    check_blocks(problem, model)  # the blocks' own checks: task-space goals, obstacles
    return Bound(problem=problem, model=model, x0=x0, xf=xf, tau_min=tau_min, tau_max=tau_max,
                 q_min=q_min, q_max=q_max, xf_tol=_goal_tolerance(problem, model, joints, nqd),
                 feedback=bind_feedback(problem.feedback, model), **rates)


def validate(problem: Problem | Mapping) -> Bound:
    """Alias of :func:`bind` for callers that only want the checks."""
    return bind(problem)


__all__ = ["Bound", "bind", "validate", "model_from_spec"]
