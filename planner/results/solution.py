"""What every solve returns: a JSON-serializable :class:`Solution`, never ``None``.

Arrays are NumPy arrays in Python and nested lists in JSON.  A trajectory's arrays are
sample-major: ``q[k]`` is the joint vector at time ``t[k]``.
"""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Any, NamedTuple

import numpy as np
from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, PlainSerializer, PrivateAttr, WithJsonSchema

from planner.problem.schema import JSON_SCHEMA_DIALECT
from planner.results.piecewise import PiecewisePolynomial, hermite_coeffs, linear_coeffs




def _to_array(v: Any) -> np.ndarray:
    arr = np.asarray(v, dtype=float)
    return arr


Array = Annotated[
    np.ndarray,
    BeforeValidator(_to_array),
    PlainSerializer(lambda a: np.asarray(a, dtype=float).tolist(), return_type=list),
    WithJsonSchema({"type": "array", "items": {}}),
]


class Status(str, Enum):
    """How a solve ended.  Only ``optimal`` and ``acceptable`` carry a usable trajectory."""

    OPTIMAL = "optimal"            # converged to the requested tolerance
    ACCEPTABLE = "acceptable"      # converged to IPOPT's looser 'acceptable' tolerance
    INFEASIBLE = "infeasible"      # the solver reports the constraints cannot be met
    MAX_ITERATIONS = "max_iterations"
    TIMEOUT = "timeout"            # solver.max_wall_time (or a service deadline) ran out
    ERROR = "error"                # anything else: see message

    @property
    def ok(self) -> bool:
        """True for a converged solve."""
        return self in (Status.OPTIMAL, Status.ACCEPTABLE)


class State(NamedTuple):
    """Positions, velocities, accelerations and efforts at one time (n,) or several (m, n)."""

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


class _Arrays(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True)


class Pieces(_Arrays):
    """The trajectory as piecewise polynomials, so that a reader rebuilds the same function.

    On interval ``k`` (``breaks[k] <= t <= breaks[k + 1]``, ``h = breaks[k + 1] - breaks[k]``)
    each quantity is ``sum_p coeffs[k, p, :] * s**p`` in the local time ``s = (t - breaks[k]) / h``
    (monomials, lowest power first); ``qdd`` and ``qd`` are stored as their own polynomials, so no
    reader has to differentiate.  Evaluate with :meth:`Solution.at` or
    :class:`planner.results.trajectory.PiecewiseTrajectory`.

    Attributes:
        breaks: interval boundaries, s, shape (N + 1,), from 0 to the final time.
        q, qd, qdd: shape (N, degree + 1, nq), in rad or m (per second, per second squared).
        tau: shape (N, degree + 1, nu), in N m or N.
        source: what the polynomials are (the scheme's own, or an interpolation of samples).
    """

    breaks: Array
    q: Array
    qd: Array
    qdd: Array
    tau: Array
    source: str = ""

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd, tau)`` at times ``t`` (shape (m,), clipped to the breaks), each (m, n)."""
        breaks = np.asarray(self.breaks, dtype=float)
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), breaks[0], breaks[-1])
        return tuple(PiecewisePolynomial(breaks, np.asarray(getattr(self, key), dtype=float))(t)
                     for key in ("q", "qd", "qdd", "tau"))

    @classmethod
    def from_samples(cls, t: np.ndarray, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray,
                     tau: np.ndarray) -> "Pieces":
        """Pieces through samples: cubic Hermite ``q`` (from q, qd) and ``qd`` (from qd, qdd), linear
        ``qdd`` and ``tau``; they pass through every sample."""
        t = np.asarray(t, dtype=float)
        q, qd, qdd, tau = (np.asarray(a, dtype=float).reshape(len(t), -1) for a in (q, qd, qdd, tau))
        return cls(breaks=t, q=hermite_coeffs(q, qd, t), qd=hermite_coeffs(qd, qdd, t), qdd=linear_coeffs(qdd),
                   tau=linear_coeffs(tau), source="samples: cubic Hermite positions and velocities, linear "
                                               "accelerations and efforts")


class Trajectory(_Arrays):
    """A time-parameterized trajectory, sampled.

    Attributes:
        t: times, s, shape (m,).
        q, qd, qdd: joint positions, velocities, accelerations, shape (m, nq).
        tau: actuator efforts, shape (m, nu).
        interpolation: the rule that produced the samples from the knots.
        joint_names: the joint of each column of ``q``, ``qd``, ``qdd`` (as ROS ``joint_names``).
        actuator_names: the joint each column of ``tau`` drives.
        units: SI unit per column: ``{"t": "s", "q": [...], "qd": [...], "qdd": [...], "tau": [...]}``.
        pieces: the piecewise polynomial the samples were taken from, or ``None``.
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    tau: Array
    interpolation: str = ""
    joint_names: list[str] = Field(default_factory=list)
    actuator_names: list[str] = Field(default_factory=list)
    units: dict[str, str | list[str]] = Field(default_factory=dict)
    pieces: Pieces | None = None

    def __len__(self) -> int:
        return int(np.asarray(self.t).shape[0])


class Knots(_Arrays):
    """The raw decision values of the transcription.

    Attributes:
        t: knot times (interval boundaries and, for Hermite–Simpson/Radau, interior points), s.
        q, qd, qdd, tau: values at those times, shape (m, n).
        interval_starts: indices into ``t`` of the mesh points (interval boundaries).
        scheme: transcription name (``trapezoidal``, ``hermite_simpson``, ``radau3``, ``toppra``...).
    """

    t: Array
    q: Array
    qd: Array
    qdd: Array
    tau: Array
    interval_starts: list[int] = Field(default_factory=list)
    scheme: str = ""


class Multipliers(_Arrays):
    """The solver's primal-dual point at the answer, for a warm start of a neighbouring query.

    Attributes:
        structure: which NLP structure the vectors belong to (a digest; another structure
            ignores them and starts from the knots).
        x: the NLP decision vector, shape (n_variables,).
        lam_x: multipliers of the variable bounds, shape (n_variables,).
        lam_g: multipliers of the constraints, shape (n_constraints,).
    """

    structure: str
    x: Array
    lam_x: Array
    lam_g: Array


class ClosedLoopRun(BaseModel):
    """One closed-loop simulation of verification (``[feedback]``).

    Attributes:
        label: which start and model: ``nominal``, ``+q_<joint>``, ``-qd_<joint>``, ``+positions``...,
            with `` (mismatch)`` for the mismatched model.
        start: the initial-state perturbation, state units, length nx.
        mismatched: simulated with the mismatched model (``feedback.mismatch``, ``feedback.mismatch_link_mass``).
        final_state_error: ``|x_sim(T) - x(T)|_inf`` with the feedback, state units (``None``: diverged).
        max_state_deviation: the largest ``|x_sim(t) - x(t)|_inf`` along the run.
        open_loop_final_state_error: the same start and model with the returned efforts alone (no
            feedback), for comparison (``None``: diverged).
        max_effort: the largest ``|u|`` per actuator the feedback applied (after saturation), N m or N.
        saturated: the fraction of the run's points where some effort was at its limit.
    """

    label: str
    start: list[float] = Field(default_factory=list)
    mismatched: bool = False
    final_state_error: float | None = None
    max_state_deviation: float | None = None
    open_loop_final_state_error: float | None = None
    max_effort: list[float] = Field(default_factory=list)
    saturated: float = 0.0


class ClosedLoop(BaseModel):
    """Verification of the returned gains (``[feedback]``): the feedback ``u = tau(t) - K(t) (x - x(t))``,
    saturated at the effort limits, simulated from the nominal and from perturbed initial states.

    Attributes:
        passed: every run ended within ``tol`` of the final state (``worst_final_state_error <= tol``).
        tol: ``feedback.tol``, state units.
        worst_final_state_error: the largest ``final_state_error`` over the runs (``None``: a run diverged).
        worst_run: the label of that run.
        open_loop_worst_final_state_error: the largest open-loop final-state error over the same starts.
        max_effort: the largest ``|u|`` per actuator over every run, N m or N.
        mismatch: the mismatched model, e.g. ``{"m2": 1.05}`` or ``{"link wrist_3_joint mass": 1.05}`` (factors).
        runs: every run.
        method: how the runs were integrated.
        notes: anything a user should know.
    """

    passed: bool = False
    tol: float | None = None
    worst_final_state_error: float | None = None
    worst_run: str = ""
    open_loop_worst_final_state_error: float | None = None
    max_effort: list[float] = Field(default_factory=list)
    mismatch: dict[str, float] = Field(default_factory=dict)
    runs: list[ClosedLoopRun] = Field(default_factory=list)
    method: str = ""
    notes: list[str] = Field(default_factory=list)

    def summary(self) -> str:
        """One clause: ``closed loop: worst final-state error 1.8e-04 (<= tol 1e-02) over 10 runs (open loop 9.98)``."""
        if self.worst_final_state_error is None:
            return f"closed loop FAILED: a run diverged ({self.worst_run})" if self.runs else "closed loop not simulated"
        text = (f"closed loop: worst final-state error {self.worst_final_state_error:.2e} "
                f"({'<=' if self.passed else '>'} tol {self.tol:.0e}) over {len(self.runs)} runs")
        if self.open_loop_worst_final_state_error is not None:
            text += f" (open loop {self.open_loop_worst_final_state_error:.3g})"
        return text


class Verification(BaseModel):
    """Independent checks of what is returned (see :mod:`planner.verify`).

    Attributes:
        passed: the solve converged, every limit holds on the dense grid (within tolerance) and
            the largest relative dynamics defect is at most ``defect_tol``; with ``[feedback]`` (and
            ``feedback.check``), every closed-loop run also ends within ``feedback.tol``
            (``closed_loop.passed``).  The open-loop drift (``final_state_error``) never decides it.
        max_relative_defect: max over the dense grid of ``|M qdd + c + g + D qd - B tau|`` per joint
            divided by that joint's ``effort_scale``: 0.01 means the returned efforts miss the
            dynamics by 1 % of the actuator's range somewhere between collocation points.
        defect_tol: the bound on ``max_relative_defect`` that ``passed`` uses
            (``transcription.tol`` when set, else a default: see :mod:`planner.verify`).
        effort_scale: per joint, what its defect is measured against (the actuator limit where
            finite, else the largest effort applied), generalized force units, length nq.
        interval_defects: ``max_relative_defect`` of each mesh interval, length N.
        max_local_state_error: max over intervals of ``interval_state_errors``, state units
            (rad, m, rad/s, m/s), or ``None`` when not simulated.
        interval_state_errors: per interval, ``|x_sim - x|_inf`` at its interior dense points and
            its end, where ``x_sim`` integrates the returned efforts over that interval only from
            the returned state at its start (local, unlike the open-loop drift), length N.
        breakpoints: the interval boundaries the per-interval arrays refer to, s, length N + 1.
        final_state_error: open-loop drift, |x_sim(T) - x(T)|_inf after integrating the returned
            efforts from the initial state over the whole horizon.  An unstable system diverges
            open-loop however accurate the trajectory is: reported, not judged.
        max_state_deviation: max over the trajectory of that open-loop |x_sim(t) - x(t)|_inf.
        max_defect: max |M qdd + c + g + D qd - B tau|_inf on the dense grid (generalized force units).
        max_limit_violation: the largest amount by which any limit is exceeded (0 when all hold).
        limit_violations: the largest violation per limit name (``tau_max``, ``q_min``...).
        dense_points: how many points the dense grid had.
        closed_loop: the closed-loop runs of the returned gains (``[feedback]``), else ``None``.
        notes: anything a user should know (e.g. why a check could not run).
    """

    passed: bool = False
    max_relative_defect: float | None = None
    defect_tol: float | None = None
    effort_scale: list[float] = Field(default_factory=list)
    interval_defects: list[float] = Field(default_factory=list)
    max_local_state_error: float | None = None
    interval_state_errors: list[float] = Field(default_factory=list)
    breakpoints: list[float] = Field(default_factory=list)
    final_state_error: float | None = None
    max_state_deviation: float | None = None
    max_defect: float | None = None
    max_limit_violation: float | None = None
    limit_violations: dict[str, float] = Field(default_factory=dict)
    dense_points: int = 0
    closed_loop: ClosedLoop | None = None
    notes: list[str] = Field(default_factory=list)
    # the state at each interval's end integrated from its returned start (the local simulation),
    # shape (N, nx), or None; not part of the answer's data (the objective's dynamics estimate reads it)
    _interval_ends: Any = PrivateAttr(default=None)
    # the dense grid and the efforts on it, ``(t (m,), tau (m, nu))``; not part of the answer's data
    # (a refinement round's switch brackets read it instead of evaluating the trajectory again)
    _dense_efforts: Any = PrivateAttr(default=None)

    def worst_intervals(self, k: int = 3) -> list[tuple[int, float, float, float]]:
        """The ``k`` intervals of largest relative defect: ``(index, t_start s, t_end s, defect)``."""
        d = np.asarray(self.interval_defects, dtype=float)
        br = self.breakpoints if len(self.breakpoints) == d.size + 1 else [float("nan")] * (d.size + 1)
        return [(int(i), float(br[i]), float(br[i + 1]), float(d[i])) for i in np.argsort(-d)[:k]]

    def summary(self) -> str:
        """One line for a person: the verdict, then why (limits, defect), the local error, the drift.

        E.g. ``verification FAILED; limits hold on 3001 points; dynamics defect 2.33e-03 of the
        effort scale (> tol 1e-03), worst on interval 86 [0.7968, 0.8061] s; local state error
        4.05e-04; open-loop drift 4.04e-04 (reported, not judged)``.
        """
        parts = ["verification passed" if self.passed else "verification FAILED"]
        if self.max_limit_violation is not None:
            bad = [f"{k} by {v:.3g}" for k, v in self.limit_violations.items() if v > 0]
            parts.append("limits exceeded: " + ", ".join(bad) if bad else f"limits hold on {self.dense_points} points")
        if self.max_relative_defect is not None:
            text = f"dynamics defect {self.max_relative_defect:.2e} of the effort scale"
            if self.defect_tol is not None:
                text += f" ({'<=' if self.max_relative_defect <= self.defect_tol else '>'} tol {self.defect_tol:.0e})"
            worst = self.worst_intervals(1)
            if worst:
                text += f", worst on interval {worst[0][0]} [{worst[0][1]:.4g}, {worst[0][2]:.4g}] s"
            parts.append(text)
        if self.max_local_state_error is not None:
            parts.append(f"local state error {self.max_local_state_error:.2e}")
        if self.final_state_error is not None:
            parts.append(f"open-loop drift {self.final_state_error:.2e} (reported, not judged)")
        if self.closed_loop is not None:
            parts.append(self.closed_loop.summary())
        return "; ".join(parts)


class Gains(_Arrays):
    """Time-varying LQR gains along the trajectory (``[feedback]``; docs/feedback.md).

    A controller tracking the trajectory applies ``u = tau(t) - K(t) (x - x(t))``, saturated at the
    effort limits, where ``x = [q, qd]`` (an explicit-ODE model: its state ``q``) and ``x(t)``,
    ``tau(t)`` are the returned trajectory.  ``K(t) = R^-1 B(t)^T S(t)`` minimizes
    ``dx(T)^T Qf dx(T) + integral of dx^T Q dx + du^T R du`` for the dynamics linearized along the
    trajectory (``d/dt dx = A(t) dx + B(t) du``), with ``S`` the backward Riccati solution.

    Attributes:
        t: sample times, s, shape (m,) (the trajectory's).
        K: the gains at those times, shape (m, nu, nx), effort units per state unit (N m/rad, N m s/rad...).
        breaks: the interval boundaries of ``coeffs`` (the trajectory's mesh), s, shape (N + 1,).
        coeffs: ``K`` on each interval as a polynomial in the local time ``s = (t - breaks[k]) / h_k``
            (monomials, lowest power first), shape (N, degree + 1, nu * nx), ``K`` row-major;
            evaluate with :meth:`Solution.gain`.
        S0: the cost-to-go matrix at t = 0, shape (nx, nx).
        Qf: the final cost-to-go matrix used, shape (nx, nx).
        Q, R: the state and effort weights used (diagonals), lengths nx and nu.
        qf: how ``Qf`` was chosen: ``lqr`` (the infinite-horizon LQR cost-to-go at the final state, an
            algebraic Riccati solve), ``Q`` (the state weight) or ``given`` (``feedback.Qf`` weights).
        tail_K: the infinite-horizon LQR gain at the final state (the stabilizer to hand over to at T),
            shape (nu, nx), when ``qf`` is ``lqr``; else empty.
        state_names: the state each column of ``K`` multiplies (``q_<joint>``..., ``qd_<joint>``...).
        input_names: the actuator of each row of ``K``.
        fit_error: the largest difference between ``coeffs`` and the Riccati solution's gains at
            points between the fitted ones, relative to max |K|.
        method: how the Riccati equation was integrated and the polynomials fitted.
        notes: anything a user should know (e.g. why ``Qf`` fell back to ``Q``).
    """

    t: Array
    K: Array
    breaks: Array
    coeffs: Array
    S0: Array
    Qf: Array
    Q: list[float] = Field(default_factory=list)
    R: list[float] = Field(default_factory=list)
    qf: str = ""
    tail_K: Array = Field(default_factory=lambda: np.zeros((0, 0)))
    state_names: list[str] = Field(default_factory=list)
    input_names: list[str] = Field(default_factory=list)
    fit_error: float | None = None
    method: str = ""
    notes: list[str] = Field(default_factory=list)

    def at(self, t: float | np.ndarray) -> np.ndarray:
        """``K`` at any time(s) in ``[0, T]`` (clipped outside): shape (nu, nx), or (m, nu, nx) for an array."""
        breaks = np.asarray(self.breaks, dtype=float)
        coeffs = np.asarray(self.coeffs, dtype=float)
        nu = len(self.input_names) if self.input_names else np.asarray(self.K).shape[1]
        scalar = np.ndim(t) == 0
        tt = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), breaks[0], breaks[-1])
        K = PiecewisePolynomial(breaks, coeffs)(tt).reshape(len(tt), nu, -1)
        return K[0] if scalar else K


class Round(BaseModel):
    """One solve of a mesh refinement (``transcription.tol``).

    Attributes:
        intervals: mesh intervals of this round.
        max_defect: its largest relative dynamics defect (the verification's error estimate).
        iterations: IPOPT iterations; time: build + solve + verify of the round, s.
        status: the round's solve status; objective, final_time: its answer (s);
        switches: effort switching times bracketed by mesh points for this round, s;
        junctions: where limits' arcs begin or end (entries and exits of a saturated effort or a
            state on its limit), bracketed by mesh points for this round, s;
        degree: the Radau degree of this round (p-refinement raises it), else ``None``;
        objective_error: the round's estimated objective error relative to ``max(1, |J|)``
            (:mod:`planner.collocation.estimate`; from the second round on, at least the change of
            the objective where switches or junctions were bracketed).
    """

    intervals: int
    max_defect: float | None = None
    objective: float | None = None
    final_time: float | None = None
    iterations: int = 0
    time: float = 0.0
    status: str = ""
    switches: list[float] = Field(default_factory=list)
    junctions: list[float] = Field(default_factory=list)
    degree: int | None = None
    objective_error: float | None = None


class StartResult(BaseModel):
    """One start of ``solver.starts``: its label, status, objective and verification verdict."""

    label: str
    status: str
    objective: float | None = None
    passed: bool = False
    chosen: bool = False


class Stats(BaseModel):
    """Solver statistics and timings (wall seconds).

    ``rounds``: the mesh refinement's solves, first to last (empty on a fixed mesh); ``starts``:
    every start of ``solver.starts`` > 1 and what it gave (the chosen one is marked);
    ``objective_error``: the objective's estimated error relative to ``max(1, |J|)`` (collocation,
    :mod:`planner.collocation.estimate`), ``None`` where none was estimated; ``stopped_by``: the
    limit that ended a mesh refinement before its tolerances were met (``transcription.max_rounds``,
    ``transcription.max_intervals``, ``solver.max_wall_time``, a failed round), else ``None``.
    """

    solver: str = ""
    iterations: int | None = None
    build_time: float = 0.0
    solve_time: float = 0.0
    verify_time: float = 0.0
    feedback_time: float = 0.0
    total_time: float = 0.0
    cache_hit: bool = False
    return_status: str = ""
    n_variables: int | None = None
    n_constraints: int | None = None
    rounds: list[Round] = Field(default_factory=list)
    starts: list[StartResult] = Field(default_factory=list)
    objective_error: float | None = None
    stopped_by: str | None = None


class Solution(_Arrays):
    """The answer to a problem.

    Attributes:
        problem: the problem's name.
        method: ``collocation``, ``toppra``, ``ruckig`` or ``collocation+toppra``.
        model: model name.
        status: see :class:`Status`.
        message: readable explanation of the status.
        objective: the optimal cost, or ``None`` when none was computed.
        final_time: trajectory duration, s.
        trajectory: sampled at ``output.dt`` (always ends at ``final_time``).
        knots: raw decision values.
        multipliers: the solver's primal-dual point (collocation), for ``warm_start=``.
        verification: independent checks.
        gains: the time-varying LQR gains along the trajectory (``[feedback]``), else ``None``.
        stats: timings and solver statistics.
        extra: method-specific details (e.g. toppra's and collocation's durations in a cross-check).
        spec: the problem as JSON data, so a saved solution can be re-checked and plotted alone.
    """

    schema_version: int = 1
    problem: str = ""
    method: str = "collocation"
    _estimate: Any = PrivateAttr(default=None)  # a collocation answer's per-interval objective error estimate
    model: str = ""
    status: Status
    message: str = ""
    objective: float | None = None
    final_time: float | None = None
    trajectory: Trajectory | None = None
    knots: Knots | None = None
    multipliers: Multipliers | None = None
    verification: Verification = Field(default_factory=Verification)
    gains: Gains | None = None
    stats: Stats = Field(default_factory=Stats)
    extra: dict[str, Any] = Field(default_factory=dict)
    spec: dict[str, Any] | None = None

    @property
    def ok(self) -> bool:
        """True when the solve converged."""
        return self.status.ok

    @property
    def joint_names(self) -> list[str]:
        """The joint of each column of ``q`` (empty without a trajectory)."""
        return list(self.trajectory.joint_names) if self.trajectory is not None else []

    @property
    def actuator_names(self) -> list[str]:
        """The joint each column of ``tau`` drives (empty without a trajectory)."""
        return list(self.trajectory.actuator_names) if self.trajectory is not None else []

    def at(self, t: float | np.ndarray) -> "State":
        """The trajectory at any time(s) in ``[0, final_time]`` (clipped outside).

        Evaluates ``trajectory.pieces``, the scheme's own piecewise polynomial (the same function
        the samples were taken from); a trajectory without pieces is interpolated from its
        samples (cubic Hermite positions and velocities, linear accelerations and efforts).

        Args:
            t: a time in s, or an array of times, shape (m,).

        Returns:
            ``State(q, qd, qdd, tau)``: each shape (n,) for a scalar ``t``, (m, n) for an array.

        Raises:
            ValueError: the solution has no trajectory.
        """
        traj = self.trajectory
        if traj is None or len(traj) < 2:
            raise ValueError(f"the solution has no trajectory to evaluate (status {self.status.value})")
        scalar = np.ndim(t) == 0
        pieces = traj.pieces or Pieces.from_samples(traj.t, traj.q, traj.qd, traj.qdd, traj.tau)
        q, qd, qdd, tau = pieces.evaluate(np.atleast_1d(np.asarray(t, dtype=float)))
        if scalar:
            return State(q[0], qd[0], qdd[0], tau[0])
        return State(q, qd, qdd, tau)

    def gain(self, t: float | np.ndarray) -> np.ndarray:
        """The feedback gain ``K(t)`` at any time(s) in ``[0, final_time]`` (clipped outside).

        ``u = tau(t) - K(t) (x - x(t))`` with ``x = [q, qd]`` (see :class:`Gains`).

        Args:
            t: a time in s, or an array of times, shape (m,).

        Returns:
            Shape (nu, nx) for a scalar ``t``, (m, nu, nx) for an array.

        Raises:
            ValueError: the solution has no gains (the problem had no ``[feedback]``, or the solve failed).
        """
        if self.gains is None:
            raise ValueError("the solution has no gains: give the problem a [feedback] section "
                             f"(status {self.status.value})")
        return self.gains.at(t)

    def warm_point(self) -> "Solution | None":
        """What a later ``warm_start=`` of this solution reads, without the rest.

        The knots, the multipliers, the mesh rounds and the model are kept; the sampled
        trajectory, the verification and the problem data are dropped (a service keeps many of
        these, see ``service.warm``).  ``None`` when this solution cannot start another one: it
        did not converge, or it has no knots (a retiming answer).
        """
        if not self.ok or self.knots is None:
            return None
        return self.model_copy(update={"trajectory": None, "verification": Verification(), "spec": None, "extra": {},
                                       "gains": None,
                                       "stats": Stats(rounds=self.stats.rounds)})

    def to_json(self, **kwargs) -> str:
        """The JSON text of this solution."""
        return self.model_dump_json(**kwargs)

    @classmethod
    def from_json(cls, text: str | bytes) -> "Solution":
        """Parse a solution written by :meth:`to_json`."""
        return cls.model_validate_json(text)

    @classmethod
    def failure(cls, status: Status, message: str, **kwargs) -> "Solution":
        """A solution that carries only a failed status and its diagnostics."""
        return cls(status=status, message=message, **kwargs)


def solution_json_schema() -> dict:
    """JSON Schema of a Solution (the reply schema of the service), with ``$schema`` and a URN ``$id``."""
    schema = Solution.model_json_schema()
    version = Solution.model_fields["schema_version"].default
    return {"$schema": JSON_SCHEMA_DIALECT, "$id": f"urn:collocate:solution:v{version}", **schema}
