"""The problem schema: one pydantic model for TOML files, JSON queries and Python callers.

The sections of a problem (``model``, ``initial``/``final``, ``horizon``, ``limits``, ``cost``,
``transcription``, ``solver``, ``initial_guess``, ``path``, ``waypoints``, ``goals``, ``obstacles``,
``output``, ``feedback``) check their own types and ranges here; :mod:`planner.problem` reads files, names every
error's field and binds a problem to its model.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, create_model, field_validator, model_validator

from planner.terms.constraints import Waypoint
from planner.terms.costs import cost_fields
from planner.dynamics.urdf import URDF_TEXT_LIMIT
from planner.errors import ProblemError
from planner.problem.methods import get_method
from planner.terms.task_space import Obstacles, PoseGoal  # registers the task-space blocks and cost terms

SCHEMA_VERSION = 1
# transcription.tol: the largest dynamics defect between collocation points, relative to the effort scale,
# 0.1 % of an actuator's range (verification's tolerance too).  Measured on the shipped problems at their
# fixed meshes (docs/engineering/testing.md): 1e-15 to 8e-4 for the accurate meshes, 1.2e-3 to 1.6e-2 for
# four coarse ones, 0.39 for the Drake-benchmark acrobot at N = 100.
DEFAULT_TOL = 1e-3
DEFAULT_OBJECTIVE_TOL = 1e-6  # transcription.objective_tol, relative to max(1, |J|)
JSON_SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"  # what pydantic generates
FREE = "free"

Number = Annotated[float, Field(allow_inf_nan=False)]
Entry = Number | Literal["free"] | None  # one boundary-vector entry; "free"/null leaves it free


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, populate_by_name=True)


class ModelSpec(_Strict):
    """Which model: a registered one by ``name``, or a robot from a URDF (see ``collocate models``).

    A URDF comes from a file (``urdf``), inline text (``urdf_text``, for service requests) or a
    robot shipped by example-robot-data (``robot``); ``base`` and ``tip`` pick the serial chain.
    With a URDF, ``name`` only labels the model (default: the robot name or the file's stem).
    """

    name: str | None = Field(default=None, description="registered model name, e.g. acrobot; a label for a URDF")
    params: dict[str, Number | list[Number] | list[int]] = Field(
        default_factory=dict, description="model parameters by name; the rest keep their defaults (collocate models "
                                          "lists them with their units)")
    urdf: str | None = Field(default=None, description="URDF file path (relative to the problem file)")
    urdf_text: str | None = Field(default=None, max_length=URDF_TEXT_LIMIT,
                                  description=f"inline URDF text, at most {URDF_TEXT_LIMIT} characters")
    robot: str | None = Field(default=None, description="robot shipped by example-robot-data, e.g. panda")
    urdf_sha256: str | None = Field(default=None, pattern=r"^[0-9a-f]{64}$",
                                    description="SHA-256 (hex) the URDF text must have; a solve records it for a "
                                                "shipped robot, so a saved solution is checked against the same file")
    base: str | None = Field(default=None, description="URDF link the chain starts from (default: the root)")
    tip: str | None = Field(default=None, description="URDF link the chain ends at (default: the last link)")

    @model_validator(mode="after")
    def _one_source(self) -> "ModelSpec":
        sources = [k for k in ("urdf", "urdf_text", "robot") if getattr(self, k) is not None]
        if len(sources) > 1:
            raise ValueError(f"give one of model.urdf, model.urdf_text and model.robot, not {' and '.join(sources)}")
        if not sources:
            if self.name is None:
                raise ValueError("give model.name (a registered model) or a URDF (model.urdf, model.urdf_text "
                                 "or model.robot)")
            if self.base is not None or self.tip is not None:
                raise ValueError("model.base and model.tip pick a chain out of a URDF; this model has none")
            if self.urdf_sha256 is not None:
                raise ValueError("model.urdf_sha256 names the URDF text of a URDF model; this model has none")
        elif self.name is None:
            self.name = self.robot or (Path(self.urdf).stem if self.urdf else "urdf")
        return self

    @property
    def is_urdf(self) -> bool:
        """True when the model comes from a URDF."""
        return self.urdf is not None or self.urdf_text is not None or self.robot is not None


class Boundary(_Strict):
    """A boundary state; a vector left out is free, and so is an entry given as \"free\" or null."""

    q: list[Entry] | None = Field(default=None, description="joint positions, rad or m")
    qd: list[Entry] | None = Field(default=None, description="joint velocities, rad/s or m/s")
    qdd: list[Entry] | None = Field(default=None, description="joint accelerations, rad/s^2 or m/s^2 (collocation; "
                                                              "rest to rest under a jerk limit: give 0)")
    q_tolerance: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        default=None, description="final only: per-joint goal tolerance |q(T) - q| <= tol (MoveIt's JointConstraint "
                                  "tolerance_above = tolerance_below), rad or m; collocation")
    qd_tolerance: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        default=None, description="final only: per-joint goal tolerance on the velocity, rad/s or m/s; collocation")


class Horizon(_Strict):
    """Fixed final time ``T``, or free in ``[T_min, T_max]`` starting from ``T_guess``."""

    T: Number | None = Field(default=None, gt=0, description="fixed final time, s")
    T_min: Number | None = Field(default=None, gt=0, description="lower bound of a free final time, s")
    T_max: Number | None = Field(default=None, gt=0, description="upper bound of a free final time, s")
    T_guess: Number | None = Field(default=None, gt=0, description="initial guess of a free final time, s")

    @model_validator(mode="after")
    def _consistent(self) -> "Horizon":
        if self.T is not None:
            if any(v is not None for v in (self.T_min, self.T_max, self.T_guess)):
                raise ValueError("give either T (fixed) or T_min/T_max/T_guess (free), not both")
            return self
        if self.T_min is None or self.T_max is None:
            raise ValueError("give T (fixed final time) or both T_min and T_max (free final time)")
        if self.T_min > self.T_max:
            raise ValueError(f"T_min ({self.T_min}) exceeds T_max ({self.T_max})")
        if self.T_guess is not None and not self.T_min <= self.T_guess <= self.T_max:
            raise ValueError(f"T_guess ({self.T_guess}) is outside [T_min, T_max]")
        return self

    @property
    def free(self) -> bool:
        """True when the final time is a decision variable."""
        return self.T is None

    def guess(self) -> float:
        """The final time to start from."""
        if self.T is not None:
            return self.T
        return self.T_guess if self.T_guess is not None else 0.5 * (self.T_min + self.T_max)


_LOWER_LIMITS = ("tau_min", "q_min")
_UNBOUNDED_SPELLING = "leave it unbounded with +inf/-inf (TOML) or null/\"free\" (JSON, TOML)"


def _unbounded_infinities(name: str, values: Any) -> Any:
    """A limit list with its infinities read as "unbounded" (TOML has no null; users write -inf).

    An infinity on the side it bounds (``-inf`` in ``q_min``, ``+inf`` elsewhere) becomes ``None``;
    the other infinity, which no value could satisfy, and NaN are refused with the right spelling.
    """
    if not isinstance(values, (list, tuple)):
        return values
    out = list(values)
    lower = name in _LOWER_LIMITS
    for k, v in enumerate(out):
        if isinstance(v, bool) or not isinstance(v, float) or math.isfinite(v):
            continue
        if math.isnan(v):
            raise ValueError(f"[{k}]: nan is not a limit; {_UNBOUNDED_SPELLING}")
        if (v < 0) == lower:
            out[k] = None
        else:
            side, spelling = ("a lower", "-inf") if lower else ("an upper", "+inf")
            raise ValueError(f"[{k}]: {v} as {side} limit excludes every value; for no limit write {spelling} "
                             "(TOML) or null/\"free\"")
    return out


class Limits(_Strict):
    """Bounds, per actuator (``tau_*``) or per joint (the rest).

    An entry given as null, \"free\", or the infinity on its side (``+inf`` in a ``*_max``,
    ``-inf`` in a ``*_min``: TOML has no null) is unbounded.
    """

    tau_max: list[Entry] | None = Field(default=None, description="upper actuator limit per actuator, N m or N")
    tau_min: list[Entry] | None = Field(default=None, description="lower actuator limit (default -tau_max)")
    q_min: list[Entry] | None = Field(default=None, description="lower joint limit per joint")
    q_max: list[Entry] | None = Field(default=None, description="upper joint limit per joint")
    qd_max: list[Entry] | None = Field(default=None, description="|qd| limit per joint")
    qdd_max: list[Entry] | None = Field(default=None, description="|qdd| limit per joint (retiming, collocation)")
    jerk_max: list[Entry] | None = Field(default=None, description="|jerk| limit per joint (ruckig; collocation "
                                                                   "with trapezoidal or hermite_simpson)")

    @field_validator("tau_max", "tau_min", "q_min", "q_max", "qd_max", "qdd_max", "jerk_max", mode="before")
    @classmethod
    def _infinities(cls, v: Any, info) -> Any:
        return _unbounded_infinities(info.field_name, v)


Cost = create_model(
    "Cost", __base__=_Strict, __doc__="Named, weighted cost terms (planner.terms.costs); the objective is their weighted sum.",
    **cost_fields())


class Transcription(_Strict):
    """How the continuous problem becomes an NLP."""

    method: Literal["trapezoidal", "hermite_simpson", "radau"] = Field(
        default="hermite_simpson", description="collocation scheme (radau: of transcription.degree)")
    N: int = Field(default=50, ge=2, le=5000, description="number of intervals")
    degree: int = Field(default=3, ge=1, le=9, description="collocation points per interval (radau)")
    variant: Literal["separated", "compressed"] = Field(
        default="separated",
        description="hermite_simpson only: midpoint states as variables (separated) or eliminated (compressed)")
    coarse_start: Literal["auto", "on", "off"] = Field(
        default="auto",
        description="first solve on N/4 intervals and start from its answer (auto: when N >= 80 and no guess "
                    "or warm start is given)")
    dynamics: Literal["implicit", "explicit"] = Field(
        default="implicit",
        description="implicit: accelerations are variables and ID(q, qd, qdd) = B tau is imposed; "
                    "explicit: qdd = FD(q, qd, tau)")
    tol: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] | Literal["off"] = Field(
        default=DEFAULT_TOL,
        description="mesh refinement, on by default: refine until the largest dynamics defect between "
                    "collocation points, relative to the effort scale, is at most tol, and the objective's "
                    "estimated error is within objective_tol; verification judges the defect against the same "
                    f"tol. \"off\" (or 0, or null): the fixed mesh of N intervals, verified against {DEFAULT_TOL:g}")
    objective_tol: Annotated[float, Field(gt=0, lt=1, allow_inf_nan=False)] | Literal["off"] = Field(
        default=DEFAULT_OBJECTIVE_TOL,
        description="mesh refinement: the largest estimated error of the objective, relative to max(1, |J|): "
                    "the scheme's quadrature of the running cost against an exact one, the objective the "
                    "conservative between-point limits cost, the dynamics' dual-weighted local errors, and the "
                    "change between rounds where a switch or a limit's junction was bracketed; refining for it "
                    "alone stops at 4x the intervals the defect needed; \"off\": the defect alone decides")
    max_intervals: int | None = Field(
        default=None, ge=2, le=5000,
        description="mesh refinement: the most intervals a refined mesh may have (null: scaled to the problem, "
                    "as many as keep the NLP near 200 000 variables, between 1000 and 5000)")
    max_rounds: int = Field(default=12, ge=1, le=50, description="mesh refinement: the most solves (rounds)")
    max_degree: int | None = Field(
        default=None, ge=1, le=9,
        description="mesh refinement, radau: the highest degree p-refinement may raise the collocation degree to "
                    "where the solution is smooth (null: 9; equal to degree: h-refinement only)")

    @field_validator("tol", "objective_tol", mode="before")
    @classmethod
    def _off(cls, v):
        return "off" if v is None or (isinstance(v, (int, float)) and not isinstance(v, bool) and v == 0) else v

    @property
    def refine_tol(self) -> float | None:
        """``tol`` as a number, ``None`` when refinement is off (a fixed mesh)."""
        return None if self.tol in ("off", None, 0) else float(self.tol)

    @property
    def objective_tolerance(self) -> float | None:
        """``objective_tol`` as a number, ``None`` when off."""
        return None if self.objective_tol in ("off", None, 0) else float(self.objective_tol)

    @field_validator("max_degree")
    @classmethod
    def _max_degree(cls, v: int | None, info) -> int | None:
        degree = info.data.get("degree")
        if v is not None and degree is not None and v < degree:
            raise ValueError(f"must be at least transcription.degree ({degree})")
        return v


SCREEN_MAX_ITER = 300  # iterations a candidate of solver.screen may take on the first mesh


class Solver(_Strict):
    """NLP solver settings."""

    name: Literal["ipopt", "fatrop"] = Field(
        default="ipopt",
        description="the NLP solver: ipopt (IPOPT with MUMPS), or fatrop (a Riccati-based interior point "
                    "on the NLP's stage-wise form, planner.nlp.stagewise; built in memory, never compiled "
                    "to the disk cache; solver.max_wall_time and solver.screen's iteration cap are checked "
                    "between its solves, not inside one: solver.max_iter bounds each)")
    tol: Number = Field(default=1e-8, gt=0, lt=1, description="IPOPT's convergence tolerance (its tol option)")
    max_iter: int = Field(default=3000, ge=1, le=100000, description="IPOPT's iteration limit per solve")
    max_wall_time: Number | None = Field(default=60.0, gt=0, description="seconds; the solve stops with 'timeout'")
    print_level: int = Field(default=0, ge=0, le=12, description="IPOPT's print_level (0: silent)")
    starts: int = Field(default=1, ge=1, le=64,
                        description="solve from this many starts (the usual one, then final times across the "
                                    "horizon with joint paths of sine modes, the same on every run), each "
                                    "mesh-refined when transcription.tol is set, and return the best verified "
                                    "answer; every start's objective is listed in stats.starts")
    screen: int = Field(default=4, ge=1, le=16,
                        description="with solver.starts > 1: each start after the usual one solves this many "
                                    f"candidate starts on the first mesh (at most {SCREEN_MAX_ITER} iterations each) and "
                                    "continues, refined, from the one with the lowest converged objective; "
                                    "1: one candidate per start")


class InitialGuess(_Strict):
    """Starting point: linear interpolation of the boundary states (default), the system at rest in
    its initial posture (``start = "rest"``), or a trajectory."""

    start: Literal["line", "rest"] = Field(
        default="line",
        description="without a guess trajectory: 'line', the straight line between the boundary states with "
                    "the efforts that follow it; 'rest', the initial positions held at zero velocity with the "
                    "efforts that hold them (every dynamics defect zero but the final condition's). A swing-up "
                    "whose straight line the actuators cannot follow often finds a lower optimum from rest, "
                    "not always (docs/accuracy.md)")
    t: list[Number] | None = Field(default=None, description="sample times of a guess trajectory, s")
    q: list[list[Number]] | None = Field(default=None, description="joint positions, one row of nq per time in t")
    qd: list[list[Number]] | None = Field(default=None, description="joint velocities, one row of nq per time in t")
    tau: list[list[Number]] | None = Field(default=None, description="actuator efforts, one row of nu per time in t")
    T: Number | None = Field(default=None, gt=0, description="final time of the guess, s")

    @model_validator(mode="after")
    def _one_start(self) -> "InitialGuess":
        if self.start == "rest" and any(getattr(self, k) is not None for k in ("t", "q", "qd", "tau", "T")):
            raise ValueError("initial_guess.start = 'rest' builds its own start; give it without a guess "
                             "trajectory (t, q, qd, tau, T)")
        return self

    @property
    def has_trajectory(self) -> bool:
        """A guess trajectory's ``t`` or ``T`` is given (never with ``start = "rest"``): the coarse
        start is then off, as it was for any ``initial_guess`` before ``start`` existed."""
        return self.t is not None or self.T is not None


class PathSpec(_Strict):
    """A geometric joint-space path for retiming (toppra), and toppra's discretization.

    The path is the not-a-knot cubic spline through the waypoints over their chord length;
    ``initial.q`` and ``final.q`` are joined on at the ends where the waypoints do not start or
    end there.  Without waypoints, ``method = "toppra"`` retimes the straight joint-space line
    from ``initial.q`` to ``final.q``.  See docs/retiming.md.
    """

    waypoints: list[list[Number]] | None = Field(
        default=None, description="joint positions the path passes through, in order (rad or m)")
    grid_points: int = Field(default=200, ge=10, le=100000,
                             description="toppra grid points along the path (toppra, collocation+toppra)")


class Output(_Strict):
    """How the answer is sampled."""

    dt: Number = Field(default=0.01, gt=0, description="sample period of the returned trajectory, s")
    max_samples: int = Field(default=200000, ge=2, description="the most samples the returned trajectory may have; "
                                                             "an output.dt that gives more is refused")


Weight = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveWeight = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Factor = Annotated[float, Field(gt=0, allow_inf_nan=False)]
DEFAULT_Q_POSITION = 10.0   # feedback.Q on a position (and on every state of an ODE model: 1)
DEFAULT_Q_VELOCITY = 1.0
DEFAULT_R = 0.1
DEFAULT_PERTURBATION = 0.05
DEFAULT_FEEDBACK_TOL = 0.05  # as the default perturbation: the closed loop ends no farther off than it started


class Feedback(_Strict):
    """Time-varying LQR gains along the answer, and a closed-loop check of them (docs/feedback.md).

    With ``[feedback]`` the answer carries the gains ``K(t)`` (``Solution.gains``) of the
    finite-horizon LQR of the dynamics linearized along the returned trajectory, for the feedback
    ``u = tau(t) - K(t) (x - x(t))`` with ``x = [q, qd]`` (an ODE model: its state), and
    verification simulates that feedback, saturated at the effort limits, from the nominal and
    from perturbed initial states (and with a model mismatch when one is given): ``passed`` then
    also needs every closed-loop run to end within ``tol`` of the final state.
    """

    Q: Weight | list[Weight] | None = Field(
        default=None, description=f"state weight of the LQR cost: one number for every state, or one per state "
                                  f"(nx: positions then velocities); null: {DEFAULT_Q_POSITION:g} per position and "
                                  f"{DEFAULT_Q_VELOCITY:g} per velocity (an ODE model: {DEFAULT_Q_VELOCITY:g} per "
                                  "state), in 1/(state unit)^2")
    R: PositiveWeight | list[PositiveWeight] = Field(
        default=DEFAULT_R, description="effort weight of the LQR cost, > 0: one number for every actuator, or one "
                                       "per actuator (nu), in 1/(N m)^2 or 1/N^2")
    Qf: Literal["auto", "lqr", "Q"] | Weight | list[Weight] = Field(
        default="auto", description="final-state weight (the cost-to-go at T): \"lqr\": the infinite-horizon LQR "
                                    "cost-to-go of the linearization at the final state (an algebraic Riccati "
                                    "solve), so the trajectory hands over to a stabilizer at T; \"Q\": the state "
                                    "weight; \"auto\": \"lqr\" when the answer ends at an equilibrium that LQR "
                                    "stabilizes, else \"Q\"; or weights as for Q")
    perturbation: Weight | list[Weight] = Field(
        default=DEFAULT_PERTURBATION, description="size of the initial-state perturbations the closed loop is "
                                                  "simulated from: one number for every state, or one per state (nx), "
                                                  "state units (rad, m, rad/s, m/s); 0 leaves a state unperturbed")
    starts: Literal["each", "positions", "nominal"] = Field(
        default="each", description="which perturbed starts: \"each\": every state moved by +perturbation and by "
                                    "-perturbation in turn (2 nx runs), plus all positions moved by +perturbation "
                                    "together; \"positions\": all positions moved together, by +perturbation and "
                                    "by -perturbation (2 runs); \"nominal\": none. The nominal start always runs")
    mismatch: dict[str, Factor] = Field(
        default_factory=dict, description="model parameters the closed loop is also simulated with, as factors of "
                                          "the planned values, e.g. {m2 = 1.05} (5 % more mass); the gains are "
                                          "those of the planned model")
    mismatch_link_mass: dict[str, Factor] = Field(
        default_factory=dict, description="mechanical models: links whose mass and inertia the mismatched model "
                                          "scales by a factor, e.g. {wrist_3_link = 1.05} (a payload error on the "
                                          "last link of a UR5); a URDF link riding on the chain (its rigid body: "
                                          "every link fixed to it), or the joint that moves a link; the centre of "
                                          "mass stays")
    tol: PositiveWeight = Field(
        default=DEFAULT_FEEDBACK_TOL, description="the largest final-state error |x(T) - x_ref(T)| (max over "
                                                  "states, state units) a closed-loop run may end with for "
                                                  "verification to pass")
    check: bool = Field(default=True, description="simulate the closed loop during verification (false: return "
                                                  "the gains unchecked; passed then ignores them)")


class Problem(_Strict):
    """An optimal-control or retiming problem, as in ``problems/*.toml``."""

    name: str = Field(default="problem", description="label of the problem and of its Solution, 1 to 200 characters")
    description: str = Field(default="", description="free text (shown by collocate problems)")
    method: str = Field(default="collocation", description="how the problem is answered (planner.problem.methods)")
    model: ModelSpec = Field(description="the dynamics: a registered model or a URDF robot")
    initial: Boundary = Field(default_factory=Boundary, description="the state at t = 0")
    final: Boundary = Field(default_factory=Boundary, description="the state at t = T")
    horizon: Horizon | None = Field(default=None, description="the final time, fixed or free (collocation needs it)")
    limits: Limits = Field(default_factory=Limits, description="effort, joint, velocity, acceleration and jerk limits")
    cost: Cost = Field(default_factory=Cost, description="the objective: weighted cost terms")
    transcription: Transcription = Field(default_factory=Transcription,
                                         description="the collocation scheme, its mesh and mesh refinement")
    solver: Solver = Field(default_factory=Solver, description="IPOPT, the time budget and the starts")
    initial_guess: InitialGuess | None = Field(default=None, description="a trajectory to start the solve from")
    path: PathSpec | None = Field(default=None, description="the geometric path a retiming method times")
    waypoints: list[Waypoint] | None = Field(
        default=None, description="collocation via-points, in order: {t = 1.2, q = [...]} or "
                                  "{t = \"free\", q = [...], tol = 1e-3} (planner.terms.constraints)")
    goals: list[PoseGoal] | None = Field(
        default=None, description="task-space pose of named frames at t = T, exact or within tolerances "
                                  "(URDF robots, collocation; planner.terms.task_space)")
    obstacles: Obstacles | None = Field(
        default=None, description="spheres and boxes the link capsules keep a margin away from "
                                  "(URDF robots, collocation; planner.terms.task_space)")
    output: Output = Field(default_factory=Output, description="how the returned trajectory is sampled")
    feedback: Feedback | None = Field(
        default=None, description="time-varying LQR gains with the answer and a closed-loop check (collocation; "
                                  "docs/feedback.md)")
    sweep: dict[str, list[Any]] | None = Field(default=None, description="dotted field -> values, one solve each")
    # MoveIt's MotionPlanRequest names and meanings (docs/interfaces.md)
    max_velocity_scaling_factor: Number = Field(
        default=1.0, gt=0, le=1, description="MoveIt: scales every joint velocity limit (limits.qd_max), in (0, 1]")
    max_acceleration_scaling_factor: Number = Field(
        default=1.0, gt=0, le=1, description="MoveIt: scales every joint acceleration limit (limits.qdd_max), in (0, 1]")
    allowed_planning_time: Number | None = Field(
        default=None, gt=0, description="MoveIt: the wall-time budget of the solve, s (tightens solver.max_wall_time)")

    def to_data(self) -> dict:
        """The problem as JSON-ready data, every field included (null stays null), so that
        ``Problem.model_validate(p.to_data()) == p``."""
        return self.model_dump(mode="json")

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        if not v or len(v) > 200:
            raise ValueError("must be 1 to 200 characters")
        return v

    @field_validator("method")
    @classmethod
    def _method(cls, v: str) -> str:
        try:
            get_method(v)
        except ProblemError as exc:
            raise ValueError(exc.reason) from None
        return v

    @model_validator(mode="after")
    def _needs_horizon(self) -> "Problem":
        if get_method(self.method).needs_horizon and self.horizon is None:
            raise ValueError(f"horizon: {self.method} needs a horizon (T, or T_min and T_max)")
        return self
