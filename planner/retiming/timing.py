"""The timing along a path: toppra passes, the constant-acceleration rule, the self-check.

:func:`retime` runs toppra (reachability analysis) for the fastest path-velocity profile
``sd(s)`` on a grid, then :class:`ConstAccelTiming` turns it into ``s(t)`` with constant path
acceleration between grid points (toppra's ``ParametrizeConstAccel``; its default spline
parametrizer overshoots torque limits by up to ~15 %).  Every answer is checked on a grid twice as
fine as the verification grid; where a limit is exceeded between grid points, it is tightened by
1.5x the excess and toppra runs again (a few passes at most), so the returned trajectory holds
the limits on the dense grid.  Each toppra run is one :func:`one_pass`, returning a
:class:`PassResult`; :func:`retime` combines them into a :class:`RetimeResult`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from planner.errors import ProblemError
from planner.problem import Bound
from planner.results.solution import Status
from planner.verify import dense_grid

from planner.retiming.common import Budget, OutOfTime, RetimedTrajectory
from planner.retiming.constraints import NOMINAL, TorqueCoefficients, WorkingLimits
from planner.retiming.path import JointPath, as_toppra_path, load_toppra, quiet_toppra

MAX_PASSES = 6            # toppra runs per solve: the first, then tightened limits where exceeded
CHECK_FACTOR = 2          # the self-check grid is this much finer than the verification grid
DEFAULT_GRID_POINTS = 200
CHECK_EVERY = 256         # toppra's stage problems between two looks at the clock
EXCESS_CHUNK = 4000       # self-check points evaluated between two looks at the clock
SETUP_COST_RATIO = 1.5    # toppra's solver setup (uninterruptible) costs up to this x the torque coefficients


def duration(grid: np.ndarray, sd: np.ndarray) -> float:
    """Duration of the constant-acceleration timing with path speeds ``sd`` on ``grid``, s (inf if it stops)."""
    with np.errstate(divide="ignore"):
        return float(np.sum(2.0 * np.diff(grid) / (sd[:-1] + sd[1:])))


@dataclass
class ConstAccelTiming:
    """``s(t)`` with constant path acceleration between grid points (toppra's ``ParametrizeConstAccel``).

    Attributes:
        grid: path positions ``s_i``, shape (N + 1,).
        sd: path velocities at them, shape (N + 1,).
        t: times of the grid points, shape (N + 1,).
        u: path accelerations per interval, shape (N,).
    """

    grid: np.ndarray
    sd: np.ndarray
    t: np.ndarray = field(init=False)
    u: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        ds = np.diff(self.grid)
        self.t = np.concatenate([[0.0], np.cumsum(2.0 * ds / (self.sd[:-1] + self.sd[1:]))])
        self.u = (self.sd[1:] ** 2 - self.sd[:-1] ** 2) / (2.0 * ds)

    def time_at(self, s: np.ndarray) -> np.ndarray:
        """The times at which the motion passes path positions ``s`` (inverse of ``s(t)``)."""
        s = np.clip(np.asarray(s, dtype=float), self.grid[0], self.grid[-1])
        k = np.clip(np.searchsorted(self.grid, s, side="right") - 1, 0, len(self.u) - 1)
        ds = s - self.grid[k]
        root = np.sqrt(np.maximum(self.sd[k] ** 2 + 2.0 * self.u[k] * ds, 0.0))
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = np.where(ds > 0, 2.0 * ds / (self.sd[k] + root), 0.0)
        return self.t[k] + tau

    def __call__(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(s, sd, sdd)`` at times ``t``."""
        k = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.u) - 1)
        tau = t - self.t[k]
        u = self.u[k]
        s = np.clip(self.grid[k] + self.sd[k] * tau + 0.5 * u * tau**2, self.grid[k], self.grid[k + 1])
        return s, np.maximum(self.sd[k] + u * tau, 0.0), u


def retimed_function(bound: Bound, path: JointPath, timing: ConstAccelTiming) -> RetimedTrajectory:
    """The time function of ``path`` retimed by ``timing``."""
    def kinematics(t):
        s, sd, sdd = timing(t)
        p1 = path(s, 1)
        return path(s, 0), p1 * sd[:, None], path(s, 2) * (sd**2)[:, None] + p1 * sdd[:, None]

    # breakpoints: the grid points (the path acceleration jumps) and the spline knots (p''' jumps)
    knots = timing.time_at(path.s_knots[1:-1])
    br = np.unique(np.concatenate([timing.t, knots]))
    br = br[np.concatenate([[True], np.diff(br) > 1e-12 * max(1.0, br[-1])])]
    br[-1] = timing.t[-1]
    return RetimedTrajectory(final_time=float(timing.t[-1]), breakpoints=br,
                             interpolation="toppra: cubic-spline path, constant path acceleration between "
                                           "grid points, efforts from inverse dynamics",
                             bound=bound, kinematics=kinematics)


def limit_excess(bound: Bound, fn: RetimedTrajectory, timing: ConstAccelTiming,
                 budget: Budget | None = None) -> dict[str, np.ndarray]:
    """Largest amount by which each limit is exceeded on the fine self-check grid.

    The grid is evaluated in chunks of ``EXCESS_CHUNK`` points, checking ``budget`` between them.

    Returns:
        ``tau_hi``/``tau_lo``: per grid interval and actuator, shape (N, nu); ``qd``/``qdd``: per
        joint, shape (nq,).  Negative where the limit holds with room.

    Raises:
        OutOfTime: the budget ran out.
    """
    br = dense_grid(fn)
    s = np.linspace(0.0, 1.0, CHECK_FACTOR + 1)[:-1]
    t = np.append((br[:-1, None] + np.diff(br)[:, None] * s[None, :]).ravel(), fn.final_time)
    N = len(timing.u)
    k = np.clip(np.searchsorted(timing.t, t, side="right") - 1, 0, N - 1)
    nu, nq = bound.model.nu, bound.model.nq
    out = {"tau_hi": np.full((N, nu), -np.inf), "tau_lo": np.full((N, nu), -np.inf)}
    qd_peak, qdd_peak = np.zeros(nq), np.zeros(nq)
    for start in range(0, len(t), EXCESS_CHUNK):
        if budget is not None:
            budget.check("toppra's check between grid points")
        part = slice(start, start + EXCESS_CHUNK)
        _, qd, qdd, tau = fn.evaluate(t[part])
        np.maximum.at(out["tau_hi"], k[part], tau - bound.tau_max)
        np.maximum.at(out["tau_lo"], k[part], bound.tau_min - tau)
        qd_peak = np.maximum(qd_peak, np.max(np.abs(qd), axis=0))
        qdd_peak = np.maximum(qdd_peak, np.max(np.abs(qdd), axis=0))
    out["qd"] = qd_peak - bound.qd_max
    out["qdd"] = qdd_peak - bound.qdd_max
    return out


class BudgetedSolverWrapper:
    """toppra's stage-wise solver, looking at the clock every ``CHECK_EVERY`` stage problems.

    toppra's passes are Python loops over the grid stages calling
    ``solver_wrapper.solve_stagewise_optim``; wrapping that object lets a pass stop between
    stages when the budget runs out (:class:`OutOfTime` propagates out of toppra).  Everything
    else is delegated to the wrapped solver.
    """

    def __init__(self, inner, budget: Budget, during: str) -> None:
        self._inner = inner
        self._budget = budget
        self._during = during
        self._calls = 0

    def solve_stagewise_optim(self, *args):
        self._calls += 1
        if self._calls % CHECK_EVERY == 0:
            self._budget.check(self._during)
        return self._inner.solve_stagewise_optim(*args)

    def __getattr__(self, name):
        return getattr(self._inner, name)


@dataclass(frozen=True)
class PassResult:
    """The outcome of one toppra run (:func:`one_pass`).

    Attributes:
        status: ``optimal`` when a timing was found, else why not.
        message: readable, for the Solution.
        return_code: toppra's ``ParameterizationReturnCode`` name.
        timing: the timing (``None`` unless ``status`` is ok).
        fn: its time function (``None`` unless ``status`` is ok).
        time_optimal_duration: toppra's time-optimal duration, s (``None`` if not reached).
        build_time, solve_time: seconds in toppra's setup and its passes.
    """

    status: Status
    message: str
    return_code: str = ""
    timing: ConstAccelTiming | None = None
    fn: RetimedTrajectory | None = None
    time_optimal_duration: float | None = None
    build_time: float = 0.0
    solve_time: float = 0.0

    @property
    def ok(self) -> bool:
        """A timing was found."""
        return self.fn is not None


@dataclass(frozen=True)
class RetimeResult:
    """The outcome of :func:`retime` (``fn`` is ``None`` exactly when ``status`` is not ok).

    Attributes:
        status, message, return_code, timing, fn: of the pass whose answer is returned.
        grid: toppra's grid, shape (N + 1,) (``None`` when no pass succeeded).
        time_optimal_duration: of the first pass, s.
        passes: toppra runs made.
        build_time, solve_time: summed over the passes, s.
        first_pass_excess: how far the first answer exceeded each limit between grid points.
        tightened: how far the limits were tightened (:meth:`WorkingLimits.report`).
    """

    status: Status
    message: str
    return_code: str = ""
    timing: ConstAccelTiming | None = None
    fn: RetimedTrajectory | None = None
    time_optimal_duration: float | None = None
    passes: int = 0
    build_time: float = 0.0
    solve_time: float = 0.0
    first_pass_excess: dict[str, float] = field(default_factory=dict)
    tightened: dict[str, dict] = field(default_factory=dict)

    @property
    def grid(self) -> np.ndarray | None:
        return None if self.timing is None else self.timing.grid

    @property
    def sd(self) -> np.ndarray | None:
        return None if self.timing is None else self.timing.sd


def retime(bound: Bound, path: JointPath, *, sd_start: float = 0.0, sd_end: float = 0.0,
           window: tuple[float, float] | None = None, grid_points: int | None = None,
           budget: Budget | None = None) -> RetimeResult:
    """Time-optimal (or windowed-duration) retiming of ``path`` under the bound's limits.

    Args:
        bound: problem bound to a fully actuated model; its tau, qd and qdd limits apply.
        path: the geometric path.
        sd_start, sd_end: path speeds at the ends (``|qd| / |p'|``; 0 = rest).
        window: ``(T_lo, T_hi)``: the duration must lie in it (equal ends: a fixed duration);
            ``None``: time-optimal.
        grid_points: toppra grid size (default ``path.grid_points`` of the problem).
        budget: the time budget, looked at between passes, inside them every ``CHECK_EVERY``
            stages, and between chunks of the constraint setup and the self-check; ``None``:
            unbounded.

    Returns:
        A :class:`RetimeResult` (status ``timeout`` when the budget ran out); never raises for an
        infeasible or uncontrollable path.

    Raises:
        ProblemError: no limit is finite (field ``limits``).
    """
    n = grid_points or (bound.problem.path.grid_points if bound.problem.path is not None else DEFAULT_GRID_POINTS)
    grid = np.linspace(0.0, path.length, n)
    tpath = as_toppra_path(path)
    coefficients = TorqueCoefficients(bound, path, budget)
    limits = WorkingLimits.nominal(bound, n)
    answer: PassResult | None = None   # the last pass that found a timing
    first_excess: dict[str, float] = {}
    passes, build, solve = 0, 0.0, 0.0
    T_opt = None
    note = ""
    setup = 0.0  # estimated seconds of toppra's solver setup, which cannot be interrupted
    try:
        if budget is not None and (np.isfinite(bound.tau_max).any() or np.isfinite(bound.tau_min).any()):
            # measured: the setup of toppra's seidel solver costs about as much as the coefficients
            t_coeff = time.perf_counter()
            coefficients(grid)
            setup = SETUP_COST_RATIO * (time.perf_counter() - t_coeff)
        for attempt in range(MAX_PASSES):
            label = f"toppra pass {attempt + 1}"
            if budget is not None:
                budget.check(label)
                if budget.left() < setup:
                    raise OutOfTime(f"{label} (not started: its solver setup would take about {setup:.2g} s)")
            passes += 1
            res = one_pass(bound, path, tpath, grid, limits, coefficients, sd_start, sd_end, window,
                           budget=budget, label=label)
            build, solve = build + res.build_time, solve + res.solve_time
            if attempt == 0:
                T_opt = res.time_optimal_duration
            if not res.ok:
                if answer is None:
                    return RetimeResult(status=res.status, message=res.message, return_code=res.return_code,
                                        time_optimal_duration=T_opt, passes=passes, build_time=build,
                                        solve_time=solve, first_pass_excess=first_excess,
                                        tightened=limits.report(bound))
                # a tightened pass failed: keep the last answer, whose excess verification reports
                note = "; tightening the limits between grid points failed (see verification)"
                break
            answer = res
            excess = limit_excess(bound, res.fn, res.timing, budget)
            if attempt == 0:
                first_excess = {NOMINAL[k]: float(max(0.0, np.max(v))) if v.size else 0.0
                                for k, v in excess.items()}
            tighter = limits.tightened(bound, excess)
            if tighter is None:
                break
            limits = tighter
        else:
            note = f" (limits still exceeded after {MAX_PASSES} passes: see verification)"
    except OutOfTime as exc:
        return RetimeResult(status=Status.TIMEOUT, message=f"{budget.timeout_message(str(exc))} (toppra, {n} grid "
                                                           f"points, {passes} pass{'es' if passes != 1 else ''} "
                                                           "started)",
                            return_code="timeout", time_optimal_duration=T_opt, passes=passes, build_time=build,
                            solve_time=solve, first_pass_excess=first_excess, tightened=limits.report(bound))
    message = answer.message + note
    if passes > 1 and answer is res:
        message += f"; limits tightened between grid points in {passes - 1} extra pass{'es' if passes > 2 else ''}"
    return RetimeResult(status=answer.status, message=message, return_code=answer.return_code, timing=answer.timing,
                        fn=answer.fn, time_optimal_duration=T_opt, passes=passes, build_time=build, solve_time=solve,
                        first_pass_excess=first_excess, tightened=limits.report(bound))


def one_pass(bound: Bound, path: JointPath, tpath, grid: np.ndarray, limits: WorkingLimits,
             coefficients: TorqueCoefficients, sd_start: float, sd_end: float,
             window: tuple[float, float] | None, budget: Budget | None = None,
             label: str = "toppra pass") -> PassResult:
    """One toppra run under ``limits`` (and TOPPRAsd where the window asks to slow down).

    Raises:
        ProblemError: no limit is finite (field ``limits``).
        OutOfTime: ``budget`` ran out (checked every ``CHECK_EVERY`` stage problems).
    """
    tp = load_toppra()
    ok = tp.algorithm.ParameterizationReturnCode.Ok
    n = len(grid)
    t0 = time.perf_counter()
    cons = limits.constraints(coefficients)
    if not cons:
        raise ProblemError("limits", "toppra needs at least one finite limit among tau_max, tau_min, qd_max "
                                     "and qdd_max (without limits the time-optimal motion takes no time)")
    with quiet_toppra():
        algo = tp.algorithm.TOPPRA(cons, tpath, gridpoints=grid, solver_wrapper="seidel")
        if budget is not None:
            algo.solver_wrapper = BudgetedSolverWrapper(algo.solver_wrapper, budget, label)
        build_time = time.perf_counter() - t0
        t1 = time.perf_counter()
        algo.compute_parameterization(sd_start, sd_end)
        solve_time = time.perf_counter() - t1
    data = algo.problem_data
    code = data.return_code.name
    if data.return_code != ok or data.sd_vec is None:
        status, message = diagnose(bound, path, grid, algo, data.return_code, sd_start, sd_end, coefficients)
        return PassResult(status, message, code, build_time=build_time, solve_time=solve_time)
    sd = np.asarray(data.sd_vec, dtype=float)
    T_opt = duration(grid, sd)
    if not math.isfinite(T_opt):
        return PassResult(Status.INFEASIBLE, "toppra's path velocity vanishes inside the path: the path cannot be "
                          "traversed", code, build_time=build_time, solve_time=solve_time)

    def failed(status: Status, message: str) -> PassResult:
        return PassResult(status, message, code, time_optimal_duration=T_opt, build_time=build_time,
                          solve_time=solve_time)

    message = f"time-optimal along the path (toppra, {n} grid points)"
    if window is not None:
        T_lo, T_hi = window
        if T_opt > T_hi * (1 + 1e-9):
            what = f"horizon.T = {T_hi:.6g} s" if T_lo == T_hi else f"horizon.T_max = {T_hi:.6g} s"
            return failed(Status.INFEASIBLE,
                          f"{what} is shorter than the time-optimal duration along the path, {T_opt:.6g} s (toppra)")
        if T_opt < T_lo:
            t1 = time.perf_counter()
            with quiet_toppra():
                slow = tp.algorithm.TOPPRAsd(cons, tpath, gridpoints=grid, solver_wrapper="seidel")
                if budget is not None:
                    slow.solver_wrapper = BudgetedSolverWrapper(slow.solver_wrapper, budget, f"{label} (fixed duration)")
                slow.set_desired_duration(T_lo)
                slow.compute_parameterization(sd_start, sd_end, atol=1e-10 * T_lo)
            solve_time += time.perf_counter() - t1
            sdata = slow.problem_data
            if sdata.return_code != ok or sdata.sd_vec is None:
                return failed(Status.ERROR, f"toppra's fixed-duration pass failed: {sdata.return_code.value}")
            sd = np.asarray(sdata.sd_vec, dtype=float)
            T_got = duration(grid, sd)
            if not abs(T_got - T_lo) <= 1e-6 * T_lo:
                return failed(Status.INFEASIBLE, f"toppra cannot stretch the motion to {T_lo:.6g} s (reached "
                                                 f"{T_got:.6g} s; the slowest controllable profile is faster)")
            sd = sd * (T_got / T_lo)  # a uniform time scaling of ~1e-10 hits the duration exactly
            which = "horizon.T" if T_lo == T_hi else "horizon.T_min"
            message = (f"fixed duration {which} = {T_lo:.6g} s along the path (toppra, time-optimal would be "
                       f"{T_opt:.6g} s)")
    timing = ConstAccelTiming(grid, sd)
    return PassResult(Status.OPTIMAL, message, code, timing=timing, fn=retimed_function(bound, path, timing),
                      time_optimal_duration=T_opt, build_time=build_time, solve_time=solve_time)


def diagnose(bound: Bound, path: JointPath, grid: np.ndarray, algo, code, sd_start: float, sd_end: float,
             coefficients: TorqueCoefficients) -> tuple[Status, str]:
    """A readable reason why toppra found no parameterization (it returns ``None`` and logs)."""
    tp = load_toppra()
    codes = tp.algorithm.ParameterizationReturnCode
    if code == codes.FailUncontrollable:
        lo, hi = bound.tau_min, bound.tau_max
        if np.isfinite(lo).any() or np.isfinite(hi).any():
            c = coefficients(grid)[2]
            bad = np.flatnonzero(np.any((c > hi) | (c < lo), axis=1))
            if bad.size:
                i = int(bad[0])
                j = int(np.argmax(np.maximum(c[i] - hi, lo - c[i])))
                q = np.array2string(path(grid[i]), precision=4)
                return Status.INFEASIBLE, (
                    f"not controllable: holding the path at s = {grid[i]:.4g} (q = {q}) takes "
                    f"tau[{j}] = {c[i, j]:.4g} against gravity, outside the limits [{lo[j]:.4g}, {hi[j]:.4g}]; "
                    "no timing can follow this path (toppra)")
        with quiet_toppra():
            K = algo.compute_controllable_sets(sd_end, sd_end)
        if not np.isnan(K).any() and not K[0, 0] - 1e-5 <= sd_start**2 <= K[0, 1] + 1e-5:
            return Status.INFEASIBLE, (f"not controllable: the initial path speed {sd_start:.4g} is outside the "
                                       f"controllable range [{math.sqrt(K[0, 0]):.4g}, {math.sqrt(K[0, 1]):.4g}] "
                                       "(toppra)")
        return Status.INFEASIBLE, ("not controllable: no path velocity profile from the initial to the final "
                                   "path speed satisfies the limits (toppra)")
    if code == codes.ErrShortPath:
        return Status.ERROR, "the path is too short for toppra"
    return Status.ERROR, f"toppra failed: {code.value}"


__all__ = ["ConstAccelTiming", "PassResult", "RetimeResult", "retime", "one_pass", "retimed_function",
           "limit_excess", "duration", "diagnose", "BudgetedSolverWrapper", "MAX_PASSES"]
