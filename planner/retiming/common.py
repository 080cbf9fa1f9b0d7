"""What the toppra and ruckig adapters share: the retimed time function, efforts, checks.

A retiming method produces kinematics only, ``q(t), qd(t), qdd(t)``.  The efforts follow from
the model's own inverse dynamics: the generalized force ``Q = ID(q, qd, qdd)`` is split into the
actuated part by least squares, ``tau = argmin |B tau - Q|`` (exact for a fully actuated model);
what remains, ``Q - B tau``, are forces the unactuated joints would need and is reported.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from planner.verify.sampled import sampled_and_verified
from planner.verify.verdict import VerificationDeadline
from planner.errors import ProblemError
from planner.problem import Bound
from planner.results.solution import Knots, Solution, Stats, Status, Verification
from planner.results.trajectory import sample_count
from planner.verify import dense_grid

Kinematics = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]

TAU_FIT_DEGREE = 5          # effort polynomial per piece handed to the forward simulation
UNACTUATED_RTOL = 1e-9      # |Q - B tau| above this (relative to max(1, |Q|)) is reported


class OutOfTime(Exception):
    """The time budget ran out (raised between chunks of work; answered as status ``timeout``)."""


@dataclass(frozen=True)
class Budget:
    """The time a retiming solve may take: ``solver.max_wall_time`` from its start, and a deadline.

    Attributes:
        started: ``time.monotonic()`` at the start of the solve.
        deadline: the instant the work must stop (``inf`` when unbounded).
        reason: which limit sets ``deadline``, in words (for the timeout message).
    """

    started: float
    deadline: float
    reason: str

    @classmethod
    def of(cls, bound: Bound, deadline_at: float | None) -> "Budget":
        """The budget of a solve starting now: the earlier of ``solver.max_wall_time`` and ``deadline_at``."""
        now = time.monotonic()
        wall = bound.problem.solver.max_wall_time
        deadline, reason = math.inf, "no limit"
        if wall is not None:
            deadline, reason = now + float(wall), f"solver.max_wall_time = {float(wall):g} s"
        if deadline_at is not None and deadline_at < deadline:
            deadline, reason = float(deadline_at), f"the deadline ({max(0.0, deadline_at - now):.3g} s from the start)"
        return cls(started=now, deadline=deadline, reason=reason)

    def left(self) -> float:
        """Seconds left (negative once past the deadline)."""
        return self.deadline - time.monotonic()

    def check(self, during: str) -> None:
        """Raise :class:`OutOfTime` naming the work under way when the deadline has passed."""
        if time.monotonic() > self.deadline:
            raise OutOfTime(during)

    def timeout_message(self, during: str) -> str:
        """Why a solve stopped, for a ``timeout`` Solution."""
        return (f"{self.reason} ran out during {during}, after {time.monotonic() - self.started:.3g} s; "
                "give more time or a smaller problem")


def check_samples(bound: Bound, duration: float, *, exact: bool) -> int:
    """The sample count of an answer lasting ``duration`` s at ``output.dt``, refused above ``output.max_samples``.

    Retiming problems need no horizon, so the count is known only once the duration is computed
    (``exact``), or bounded from below before solving by the horizon's shortest duration.

    Returns:
        The count :func:`planner.results.trajectory.sample_times` would produce at most.

    Raises:
        ProblemError: field ``output.dt``, with the count and the limit.
    """
    out = bound.problem.output
    count = sample_count(duration, out.dt)
    if count > out.max_samples:
        what = "the computed duration" if exact else "the shortest duration the horizon allows"
        raise ProblemError("output.dt", f"{out.dt:g} s over {duration:.6g} s ({what}) gives {count} samples, more "
                                        f"than output.max_samples = {out.max_samples}")
    return count


def actuated_part(bound: Bound, Q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares efforts ``tau`` with ``B tau ~ Q`` and the residual ``Q - B tau``.

    Args:
        bound: the bound problem (its model's ``B``, shape (nq, nu)).
        Q: generalized forces, shape (m, nq).

    Returns:
        ``(tau (m, nu), residual (m, nq))``.
    """
    B = bound.model.B
    tau = Q @ np.linalg.pinv(B).T
    return tau, Q - tau @ B.T


def _lobatto(n: int) -> np.ndarray:
    """``n`` Chebyshev–Lobatto points on [0, 1], endpoints included."""
    return 0.5 - 0.5 * np.cos(np.pi * np.arange(n) / (n - 1))


@dataclass
class RetimedTrajectory:
    """A :class:`~planner.results.trajectory.TimeFunction` from kinematics plus inverse dynamics.

    Attributes:
        final_time: duration, s.
        breakpoints: times where accelerations (or jerks) may jump, including 0 and T.
        interpolation: the rule, in words.
        bound: the problem bound to its model.
        kinematics: ``t (m,) -> (q, qd, qdd)`` each shape (m, nq).
    """

    final_time: float
    breakpoints: np.ndarray
    interpolation: str
    bound: Bound
    kinematics: Kinematics = field(repr=False)

    def evaluate(self, t):
        """``(q, qd, qdd, tau)`` at times ``t``; ``tau`` is the actuated part of ``ID(q, qd, qdd)``."""
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.final_time)
        q, qd, qdd = self.kinematics(t)
        tau, _ = actuated_part(self.bound, self.bound.model.inverse_dynamics_rows(q, qd, qdd))
        return q, qd, qdd, tau

    def unactuated_residual(self, t: np.ndarray) -> tuple[float, float]:
        """``(max |Q - B tau|, max |Q|)`` over ``t``: the force the unactuated joints would need, and its scale."""
        q, qd, qdd = self.kinematics(np.clip(t, 0.0, self.final_time))
        Q = self.bound.model.inverse_dynamics_rows(q, qd, qdd)
        _, res = actuated_part(self.bound, Q)
        return (float(np.max(np.abs(res))) if res.size else 0.0), (float(np.max(np.abs(Q))) if Q.size else 1.0)

    def tau_pieces(self) -> tuple[np.ndarray, np.ndarray]:
        """The effort as a degree-5 interpolant per piece (Chebyshev–Lobatto points), for simulation.

        Returns:
            ``(breaks, coeffs (N, 6, nu))`` in local time ``s = (t - t_k) / h_k``; continuous
            across pieces (the endpoints are interpolation points).
        """
        br = np.asarray(self.breakpoints, dtype=float)
        s = _lobatto(TAU_FIT_DEGREE + 1)
        s_eval = s.copy()
        s_eval[-1] -= 1e-9  # the left limit at the piece's end (accelerations may jump at breakpoints)
        t = (br[:-1, None] + np.diff(br)[:, None] * s_eval[None, :]).ravel()
        tau = self.evaluate(t)[3].reshape(len(br) - 1, len(s), -1)
        vander = s[:, None] ** np.arange(TAU_FIT_DEGREE + 1)[None, :]
        coeffs = np.linalg.solve(vander[None, :, :], tau)  # (N, deg + 1, nu)
        return br, coeffs


def rest_if_free(v: np.ndarray) -> np.ndarray:
    """Boundary velocities with free (NaN) entries taken as rest."""
    return np.where(np.isnan(v), 0.0, v)


def require_mechanical(bound: Bound, method: str, *, fully_actuated: bool) -> None:
    """Reject explicit-ODE models (and, where asked, underactuated ones) naming field ``method``."""
    model = bound.model
    if not model.mechanical:
        raise ProblemError("method", f"{method} retimes joint-space motions of mechanical models; "
                                     f"{model.name} is an explicit ODE (use method = \"collocation\")")
    if fully_actuated and np.linalg.matrix_rank(model.B) < model.nq:
        raise ProblemError(
            "method", f"{method} needs every joint actuated, but model {model.name} actuates {model.nu} of "
                      f"{model.nq} joints: along a fixed path the unactuated rows of the dynamics fix the "
                      "timing by themselves (an ODE in the path coordinate), so time-optimal retiming "
                      "does not apply (see docs/retiming.md); use method = \"collocation\"")


def require_given(vec: np.ndarray, field_name: str, why: str) -> None:
    """Every entry of a boundary vector must be given."""
    free = np.flatnonzero(np.isnan(vec))
    if free.size:
        raise ProblemError(f"{field_name}[{int(free[0])}]", f"must be given: {why}")


def horizon_window(bound: Bound) -> tuple[float, float] | None:
    """``(T_lo, T_hi)`` of the problem's horizon (equal for a fixed T), or ``None`` when absent."""
    hz = bound.problem.horizon
    if hz is None:
        return None
    if hz.T is not None:
        return float(hz.T), float(hz.T)
    return float(hz.T_min), float(hz.T_max)


def finish(bound: Bound, fn: RetimedTrajectory, *, method: str, status: Status, message: str, knots: Knots,
           stats: Stats, extra: dict, extra_checks: Callable[[RetimedTrajectory, np.ndarray], dict] | None = None,
           budget: Budget | None = None) -> Solution:
    """Sample, verify and package a retimed trajectory as a :class:`Solution`.

    Beyond :func:`planner.verify.verify`, it checks the unactuated residual ``Q - B tau`` on the
    dense grid and runs ``extra_checks(fn, t_dense) -> {limit name: violation}`` (e.g. jerk).
    ``extra["samples"]`` is the number of returned samples.  With a ``budget``, sampling and
    verification check its deadline as they go (:func:`planner.verify.verify`'s ``deadline_at``,
    and the time function's own :class:`OutOfTime`): an answer they could not finish in time is a
    ``timeout``, one they could is returned, whatever a guess of their cost would have said.

    Raises:
        ProblemError: ``output.dt`` gives more than ``output.max_samples`` samples over the duration.
    """
    pr = bound.problem
    started = time.perf_counter()
    check_samples(bound, fn.final_time, exact=True)
    t_dense = dense_grid(fn)
    # the instant the budget leaves (Budget.left: the same stages' one clock)
    deadline_at = time.monotonic() + budget.left() if budget is not None and math.isfinite(budget.deadline) else None
    try:
        residual, force_scale = fn.unactuated_residual(t_dense)
        # measured, not guessed: sampling and verification check the deadline as they go
        traj, ver, _ = sampled_and_verified(bound, fn, status.ok, deadline_at)
    except (OutOfTime, VerificationDeadline) as exc:
        stats.verify_time = time.perf_counter() - started
        during = exc.during if isinstance(exc, VerificationDeadline) else str(exc)
        return failure(bound, Status.TIMEOUT, budget.timeout_message(
            f"the verification: it stopped at the deadline during {during} (the {fn.final_time:.6g} s motion was "
            "found, not verified)"), stats=stats, extra=extra)
    notes = list(ver.notes)
    passed = ver.passed
    if residual > UNACTUATED_RTOL * max(1.0, force_scale):
        passed = False
        notes.append(f"the unactuated joints would need generalized forces up to {residual:.3g} "
                     "(B tau = ID has no exact solution): the motion is not dynamically feasible")
    viol = dict(ver.limit_violations)
    if extra_checks is not None:
        for name, value in extra_checks(fn, t_dense).items():
            if value > viol.get(name, 0.0):
                passed = False
                notes.append(f"limit exceeded: {name} by {value:.3g}")
            viol[name] = max(viol.get(name, 0.0), value)
    # the retiming's own checks join verify's (every field of it kept: defects, intervals, tolerances)
    ver = ver.model_copy(update={"passed": bool(passed), "notes": notes, "limit_violations": viol,
                                 "max_limit_violation": max(viol.values()) if viol else 0.0})
    extra = dict(extra)
    extra["unactuated_residual"] = residual
    extra["samples"] = len(traj.t)
    stats.verify_time = time.perf_counter() - started
    return Solution(problem=pr.name, method=pr.method, model=bound.model.name, status=status, message=message,
                    objective=fn.final_time, final_time=fn.final_time, trajectory=traj, knots=knots,
                    verification=ver, stats=stats, extra=extra, spec=pr.to_data())


def failure(bound: Bound, status: Status, message: str, *, stats: Stats, extra: dict | None = None) -> Solution:
    """A failed retiming: status and reason, no trajectory (never ``None``)."""
    pr = bound.problem
    return Solution.failure(status, message, problem=pr.name, method=pr.method, model=bound.model.name,
                            stats=stats, extra=extra or {}, spec=pr.to_data(),
                            verification=Verification(passed=False, notes=[message]))


def knots_at(fn: RetimedTrajectory, t: np.ndarray, scheme: str) -> Knots:
    """Knots of a retimed trajectory at ``t`` (toppra grid points, ruckig phase boundaries)."""
    q, qd, qdd, tau = fn.evaluate(t)
    return Knots(t=t, q=q, qd=qd, qdd=qdd, tau=tau, interval_starts=list(range(len(t))), scheme=scheme)

