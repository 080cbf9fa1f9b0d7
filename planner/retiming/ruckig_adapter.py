"""Jerk-limited state-to-state motions with ruckig (offline, no network).

ruckig computes the time-optimal (or, with ``horizon``, the fixed- or minimum-duration) motion
from ``initial`` to ``final`` under per-joint velocity, acceleration and jerk limits, every joint
finishing together.  Its answer is piecewise cubic in time per joint; the efforts follow from the
model's inverse dynamics.  Things ruckig does not do, and how they are handled here:

* torque limits: not part of its problem; verification checks them on a dense grid;
* position limits: ruckig 0.19 silently ignores ``min_position``/``max_position``, so they are
  not passed; the trajectory's exact position extrema (computed here: ruckig's own
  ``position_extrema`` misses extrema inside phases) are compared with the joint limits and
  reported in verification;
* intermediate waypoints: the Python binding computes those through a cloud service, so they
  are refused (use ``method = "toppra"`` with ``path.waypoints``).
"""

from __future__ import annotations

import math
import re
import time

import numpy as np

from planner.terms.costs import check_terms
from planner.errors import CollocateError, ProblemError
from planner.problem import Bound
from planner.results.solution import Solution, Stats, Status
from planner.verify import LIMIT_RTOL

from planner.retiming.common import (Budget, RetimedTrajectory, check_samples, failure, finish, horizon_window,
                                     knots_at, require_given, require_mechanical, rest_if_free)

PIECES = 200        # the phase boundaries are refined to at least this many pieces (simulation, checks)
MAX_DURATION = 7.6e3  # s: ruckig refuses longer motions (result ErrorTrajectoryDuration, -101)
WORKING = 0         # offline calculate: Working (0) is success; negative codes are errors

# every ruckig Result code, by number: (name, what it means).  The Python binding 0.19.4 lacks some
# (it raises "ValueError: -101 is not a valid Result"), so codes are handled as integers here.
RESULTS = {
    0: ("Working", "the trajectory was calculated"),
    1: ("Finished", "the trajectory has reached its target"),
    -1: ("Error", "an unclassified ruckig error"),
    -100: ("ErrorInvalidInput", "ruckig rejects the input"),
    -101: ("ErrorTrajectoryDuration", f"the motion would last longer than {MAX_DURATION:g} s, the longest ruckig "
                                      "supports"),
    -102: ("ErrorPositionalLimits", "the motion exceeds the position limits"),
    -103: ("ErrorNoPhaseSynchronization", "the joints cannot be phase-synchronized"),
    -104: ("ErrorZeroLimits", "a zero limit conflicts with the requested motion"),
    -110: ("ErrorExecutionTimeCalculation", "ruckig's minimum-duration calculation (step 1) failed"),
    -111: ("ErrorSynchronizationCalculation", "ruckig's time synchronization of the joints (step 2) failed"),
}


def result_text(code: int) -> str:
    """A readable ruckig result: ``"ErrorTrajectoryDuration (-101): the motion would last ..."``."""
    name, meaning = RESULTS.get(code, ("unknown result", "a result code this version of collocate does not know"))
    return f"{name} ({code}): {meaning}"


def phase_boundaries(trajectory) -> np.ndarray:
    """Times where any joint's jerk changes (brake, seven ruckig phases, post-profile), 0 and T included."""
    T = float(trajectory.duration)
    times = [0.0, T]
    for profile in trajectory.profiles[0]:  # one section: no intermediate waypoints
        start = 0.0
        for dt in profile.brake.t:
            start += dt
            times.append(start)
        start = profile.brake.duration
        for dt in profile.t:
            start += dt
            times.append(start)
        for dt in profile.accel.t:
            start += dt
            times.append(start)
    t = np.unique(np.clip(np.asarray(times, dtype=float), 0.0, T))
    keep = np.concatenate([[True], np.diff(t) > 1e-12 * max(1.0, T)])
    t = t[keep]
    t[-1] = T
    return t


def _refine(t: np.ndarray, pieces: int) -> np.ndarray:
    h_max = t[-1] / pieces
    out = [t[:1]]
    for a, b in zip(t[:-1], t[1:]):
        k = max(1, int(math.ceil((b - a) / h_max - 1e-9)))
        out.append(a + (b - a) * np.arange(1, k + 1) / k)
    r = np.concatenate(out)
    r[-1] = t[-1]
    return r


def _field_of(message: str) -> str:
    """The problem field a ruckig input error is about (ruckig names DoFs and quantities)."""
    m = re.search(r"DoF (\d+)", message)
    k = f"[{m.group(1)}]" if m else ""
    lower = message.lower()
    for words, field_name in (("current velocity", "initial.qd"), ("target velocity", "final.qd"),
                              ("current position", "initial.q"), ("target position", "final.q"),
                              ("velocity limit", "limits.qd_max"), ("acceleration limit", "limits.qdd_max"),
                              ("jerk limit", "limits.jerk_max"), ("duration", "horizon")):
        if words in lower:
            return field_name + (k if field_name != "horizon" else "")
    return "limits"


def _input(bound: Bound):
    """ruckig's InputParameter of the problem, and the joint count."""
    from ruckig import InputParameter

    model = bound.model
    nq = model.nq
    q0, qf = bound.x0[:nq], bound.xf[:nq]
    require_given(q0, "initial.q", "ruckig plans from a given state")
    require_given(qf, "final.q", "ruckig plans to a given state")
    for k, v in enumerate(bound.qdd_max):
        if not math.isfinite(v):
            raise ProblemError(f"limits.qdd_max[{k}]", "ruckig needs a finite acceleration limit for every joint "
                                                       "(velocity and jerk limits may be left out)")
    inp = InputParameter(nq)
    inp.current_position = q0.tolist()
    inp.current_velocity = rest_if_free(bound.x0[nq:]).tolist()
    inp.current_acceleration = [0.0] * nq
    inp.target_position = qf.tolist()
    inp.target_velocity = rest_if_free(bound.xf[nq:]).tolist()
    inp.target_acceleration = [0.0] * nq
    inp.max_velocity = bound.qd_max.tolist()
    inp.max_acceleration = bound.qdd_max.tolist()
    inp.max_jerk = bound.jerk_max.tolist()
    window = horizon_window(bound)
    if window is not None:
        inp.minimum_duration = window[0]
    return inp, nq


def _calculate(bound: Bound):
    """Validate and run ruckig offline: ``(result code, Trajectory, joint count, seconds)``.

    Raises:
        ProblemError: ruckig rejects the input (naming the field), or the limits make the motion
            longer than ruckig supports (naming the limit).
    """
    from ruckig import Ruckig, RuckigError, Trajectory

    inp, nq = _input(bound)
    otg = Ruckig(nq)
    trajectory = Trajectory(nq)
    started = time.perf_counter()
    try:
        otg.validate_input(inp, check_current_state_within_limits=True, check_target_state_within_limits=True)
        code = int(otg.calculate(inp, trajectory))
    except RuckigError as exc:
        text = str(exc).strip().replace("[ruckig] ", "").splitlines()[0].strip()
        step = re.search(r"error in step ([12])", text)
        if step:  # the calculation itself failed: the values are outside what ruckig computes reliably
            raise ProblemError("limits", f"ruckig's calculation failed ({result_text(-110 if step.group(1) == '1' else -111)}"
                                         f"; {text}): the limits or states are outside the range ruckig computes "
                                         "reliably (keep them within about 1e-6 to 1e6 of each other)") from None
        raise ProblemError(_field_of(text), f"ruckig rejects the input: {text}") from None
    except ValueError as exc:  # a code the binding's Result enum lacks
        m = re.match(r"\s*(-?\d+) is not a valid Result", str(exc))
        if m is None:
            raise
        code = int(m.group(1))
    if code == -101 or (code == WORKING and trajectory.duration > MAX_DURATION):  # one joint: no -101, but
        _too_long(bound)                                                            # the same numeric limit
    return code, trajectory, nq, time.perf_counter() - started


def _too_long(bound: Bound) -> None:
    """Name the limit that makes the motion longer than ruckig supports (result -101).

    Each limit alone bounds a joint's rest-to-rest duration from below: ``d / v`` (velocity),
    ``2 sqrt(d / a)`` (acceleration), ``(32 d / j)^(1/3)`` (jerk), for the joint's distance ``d``;
    the largest of them names the field.

    Raises:
        ProblemError: always.
    """
    nq = bound.model.nq
    d = np.abs(bound.xf[:nq] - bound.x0[:nq])
    with np.errstate(divide="ignore", invalid="ignore"):
        bounds = {"qd_max": d / bound.qd_max, "qdd_max": 2.0 * np.sqrt(d / bound.qdd_max),
                  "jerk_max": np.cbrt(32.0 * d / bound.jerk_max)}
    t, name, k = 0.0, "", 0
    for n, values in bounds.items():
        for j, v in enumerate(values):
            if not np.isnan(v) and v > t:
                t, name, k = float(v), n, j
    window = horizon_window(bound)
    if window is not None and window[0] > MAX_DURATION:
        raise ProblemError("horizon", f"{window[0]:g} s is longer than the {MAX_DURATION:g} s ruckig supports "
                                      "(ruckig result ErrorTrajectoryDuration, -101)")
    if t > MAX_DURATION:
        limit = float(getattr(bound, name)[k])
        raise ProblemError(f"limits.{name}[{k}]", f"{limit:g} is too small for this motion: joint {k} alone needs at "
                                                  f"least {t:.4g} s, longer than the {MAX_DURATION:g} s ruckig "
                                                  f"supports (ruckig result ErrorTrajectoryDuration, -101); raise "
                                                  "the limit")
    raise ProblemError("limits", f"with these limits the motion lasts longer than the {MAX_DURATION:g} s ruckig "
                                 "supports (ruckig result ErrorTrajectoryDuration, -101); raise the velocity, "
                                 "acceleration or jerk limits")


KINEMATICS_CHUNK = 4096  # samples between two deadline checks (ruckig's at_time costs ~10 us a sample)


def _time_function(bound: Bound, trajectory, nq: int, phases: np.ndarray,
                   budget: Budget | None = None) -> RetimedTrajectory:
    def kinematics(t):
        rows = []
        for start in range(0, len(t), KINEMATICS_CHUNK):
            if budget is not None and start:  # between chunks: a short evaluation never stops
                budget.check(f"sampling ruckig's trajectory, {start} of {len(t)} samples")
            rows.extend(trajectory.at_time(float(ti)) for ti in t[start:start + KINEMATICS_CHUNK])
        return tuple(np.array([r[k] for r in rows], dtype=float).reshape(len(t), nq) for k in range(3))

    return RetimedTrajectory(final_time=float(trajectory.duration), breakpoints=_refine(phases, PIECES),
                             interpolation="ruckig: piecewise cubic positions (constant jerk per phase), "
                                           "efforts from inverse dynamics",
                             bound=bound, kinematics=kinematics)


def rebuild_ruckig(bound: Bound, solution: Solution) -> RetimedTrajectory | None:
    """The exact time function of a saved ruckig solution, for re-verification.

    ruckig is deterministic, so it is run again on the saved problem.

    Returns:
        The time function, or ``None`` when ruckig finds no trajectory for the saved problem
        (whether it still reproduces the saved samples is :mod:`planner.verify.saved`'s test).
    """
    if solution.trajectory is None:
        return None
    try:
        code, trajectory, nq, _ = _calculate(bound)
    except CollocateError:
        return None
    if code != WORKING:
        return None
    fn = _time_function(bound, trajectory, nq, phase_boundaries(trajectory))
    return fn


def solve_ruckig(bound: Bound, warm_start: Solution | None = None, deadline_at: float | None = None) -> Solution:
    """Solve a ``method = "ruckig"`` problem: the jerk-limited motion between two states.

    Initial and final accelerations are zero; free boundary velocities mean rest.  A horizon
    makes the motion last ``T`` (or at least ``T_min`` and at most ``T_max``).

    Args:
        bound: the problem bound to its model.
        warm_start: unused (ruckig has no starting point); accepted for the method interface.
        deadline_at: a ``time.monotonic()`` instant after which the solve stops with ``timeout``.

    Returns:
        A :class:`Solution`; position and torque limits, which ruckig does not enforce, are
        checked and reported in ``verification``.

    Raises:
        ProblemError: the problem does not suit ruckig (naming the field), including input that
            ruckig's own validation rejects.
    """
    budget = Budget.of(bound, deadline_at)
    require_mechanical(bound, "ruckig", fully_actuated=False)
    check_terms(bound.model, bound.problem.cost, retiming_method="ruckig")
    if bound.problem.path is not None and bound.problem.path.waypoints is not None:
        raise ProblemError("path.waypoints", "ruckig plans state-to-state motions here: its intermediate waypoints "
                                             "need a cloud service, which collocate never calls; use method = "
                                             "\"toppra\" to follow waypoints")
    window = horizon_window(bound)
    if window is not None:
        check_samples(bound, window[0], exact=False)
    code, trajectory, nq, solve_time = _calculate(bound)
    stats = Stats(solver="ruckig", iterations=None, solve_time=solve_time,
                  return_status=RESULTS.get(code, ("unknown",))[0])
    if code != WORKING:
        return failure(bound, Status.ERROR, f"ruckig found no trajectory: {result_text(code)}", stats=stats)
    T = float(trajectory.duration)
    message = "time-optimal under velocity, acceleration and jerk limits (ruckig)"
    if window is not None:
        T_lo, T_hi = window
        if T > T_hi * (1 + 1e-12) + 1e-12:
            what = f"horizon.T = {T_hi:.6g} s" if T_lo == T_hi else f"horizon.T_max = {T_hi:.6g} s"
            return failure(bound, Status.INFEASIBLE, f"{what} is shorter than the time-optimal duration {T:.6g} s "
                                                     "(ruckig)", stats=stats, extra={"ruckig_duration": T})
        if abs(T - T_lo) <= 1e-9 * T_lo:
            message = f"duration {T_lo:.6g} s (ruckig, time-synchronized to the horizon)"
    phases = phase_boundaries(trajectory)
    fn = _time_function(bound, trajectory, nq, phases, budget)
    extrema = position_extrema(fn)
    reported = [(float(e.min), float(e.max)) for e in trajectory.position_extrema]

    def checks(f: RetimedTrajectory, _t_dense: np.ndarray) -> dict:
        lo = np.array([e[0] for e in extrema])
        hi = np.array([e[1] for e in extrema])
        out = {"q_max": _over(hi, bound.q_max), "q_min": _over(-lo, -bound.q_min)}
        if np.isfinite(bound.jerk_max).any():
            out["jerk_max"] = _over(np.max(np.abs(_jerk(f)), axis=0), bound.jerk_max)
        return out

    extra = {"ruckig_duration": T,
             "ruckig": {"phase_boundaries": phases.tolist(), "result": RESULTS[code][0],
                        "independent_min_durations": [float(v) for v in trajectory.independent_min_durations],
                        "position_extrema": [{"min": a, "max": b, "t_min": c, "t_max": d} for a, b, c, d in extrema],
                        "position_extrema_reported_by_ruckig": [{"min": a, "max": b} for a, b in reported]}}
    lo = np.array([e[0] for e in extrema])
    hi = np.array([e[1] for e in extrema])
    if np.any(hi > bound.q_max) or np.any(lo < bound.q_min):
        message += ("; the motion leaves the joint limits (ruckig does not enforce position limits): "
                    "see verification")
    knots = knots_at(fn, phases, "ruckig")
    return finish(bound, fn, method="ruckig", status=Status.OPTIMAL, message=message, knots=knots, stats=stats,
                  extra=extra, extra_checks=checks, budget=budget)


def _over(values: np.ndarray, limit: np.ndarray) -> float:
    """Largest excess of ``values`` over finite ``limit`` beyond the verification tolerance, else 0."""
    finite = np.isfinite(limit)
    if not finite.any():
        return 0.0
    excess = values[finite] - limit[finite] - LIMIT_RTOL * np.maximum(1.0, np.abs(limit[finite]))
    return float(max(0.0, np.max(excess)))


def position_extrema(fn: RetimedTrajectory) -> list[tuple[float, float, float, float]]:
    """Exact ``(min, max, t_min, t_max)`` of each joint's position.

    Within a piece the jerk is constant, so the velocity is quadratic and its roots give the
    interior extrema.  (ruckig 0.19.4's own ``Trajectory.position_extrema`` misses interior
    extrema when the motion reverses, in about 60 % of random 1-DOF cases with a nonzero initial
    velocity; it is reported alongside, not trusted.)
    """
    br = np.asarray(fn.breakpoints, dtype=float)
    h = np.diff(br)
    _, v0, _ = fn.kinematics(br[:-1])
    a_mid = fn.kinematics(br[:-1] + 0.5 * h)[2]
    j = _jerk(fn)
    a0 = a_mid - 0.5 * j * h[:, None]
    A, B, C = 0.5 * j, a0, v0  # v(tau) = A tau^2 + B tau + C on each piece
    disc = B**2 - 4 * A * C
    root = np.sqrt(np.maximum(disc, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.abs(A) > 1e-12 * np.maximum(1.0, np.abs(B))
        r1 = np.where(quad, (-B - root) / (2 * A), -C / B)
        r2 = np.where(quad, (-B + root) / (2 * A), np.nan)
    roots = []
    for r in (r1, r2):
        ok = np.isfinite(r) & (r > 0) & (r < h[:, None]) & (~quad | (disc >= 0))
        roots.append((br[:-1, None] + np.where(ok, r, 0.0))[ok])
    t = np.unique(np.concatenate([br, *roots]))
    q = fn.kinematics(t)[0]
    lo, hi = np.argmin(q, axis=0), np.argmax(q, axis=0)
    return [(float(q[lo[d], d]), float(q[hi[d], d]), float(t[lo[d]]), float(t[hi[d]])) for d in range(q.shape[1])]


def _jerk(fn: RetimedTrajectory) -> np.ndarray:
    """Jerk per piece (constant within each, the pieces refine every joint's phases), shape (N, nq)."""
    br = np.asarray(fn.breakpoints, dtype=float)
    h = np.diff(br)
    a1 = fn.kinematics(br[:-1] + 0.25 * h)[2]
    a2 = fn.kinematics(br[:-1] + 0.75 * h)[2]
    return (a2 - a1) / (0.5 * h)[:, None]


__all__ = ["solve_ruckig", "rebuild_ruckig", "phase_boundaries", "position_extrema"]
