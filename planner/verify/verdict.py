"""Independent checks of a returned trajectory.

1. **Limits** on a dense grid: every torque, joint, velocity and acceleration limit, and the jerk
   of a collocation trajectory's acceleration polynomial (every interval, both ends).
2. **Dynamics defect** on the dense grid: ``|M qdd + c + g + D qd - B tau|`` of the returned
   trajectory itself (zero at collocation points, the scheme's error in between), divided by an
   **effort scale** per joint (the actuator limit where finite, else the largest effort
   magnitude), per mesh interval.  This is the accuracy check: a relative defect of 0.39 means a
   controller fed this feed-forward torque is missing 39 % of the actuator's range somewhere.
3. **Local state error** per interval: from the returned state at the interval's start, the
   returned efforts are integrated over that interval only (fixed-step RK4 whose step is halved
   until its step-doubling error estimate is below 1e-9 or 0.1 % of the error it measures, on every
   interval; CVODES at tolerances 1e-11 when that does not settle) and compared with the
   returned state at the interval's interior dense points and its end.  Local,
   so it measures the interpolant and not the system's stability.
4. **Open-loop drift**: the returned efforts applied from the returned initial state over the
   whole horizon.  An unstable system (a swing-up held upright) diverges open-loop however
   accurate the trajectory is, so the drift is reported and never decides ``passed``.

``passed`` = the answer is a converged solve, every limit holds and the largest relative defect
is at most ``defect_tol`` (``transcription.tol`` when the problem sets one, else
:data:`planner.verify.dense.DEFAULT_DEFECT_TOL`).
"""

from __future__ import annotations

import time

import numpy as np

from planner.problem import Bound
from planner.problem.methods import get_method
from planner.results.solution import Verification
from planner.results.trajectory import TimeFunction
from planner.terms.constraints import dense_checks
from planner.verify.dense import LIMIT_RTOL, _dense, defect_tolerance, limit_violations, polynomial_jerk
from planner.verify.simulate import _simulate

class VerificationDeadline(Exception):
    """The deadline given to :func:`verify` passed; ``during`` names the check under way."""

    def __init__(self, during: str) -> None:
        super().__init__(f"the deadline passed during verification ({during})")
        self.during = during


def check_deadline(deadline_at: float | None, during: str) -> None:
    """Raise :class:`VerificationDeadline` when ``deadline_at`` (``time.monotonic()``) has passed."""
    if deadline_at is not None and time.monotonic() > deadline_at:
        raise VerificationDeadline(during)


DRIFT_NOTE = ("open-loop drift (the efforts replayed from the initial state over the whole horizon) is reported, "
              "not judged: an unstable system diverges open-loop however accurate the trajectory is")


def verify(bound: Bound, fn: TimeFunction, simulate: bool = True, deadline_at: float | None = None) -> Verification:
    """Run every check on a time function.

    Args:
        bound: the problem bound to its model.
        fn: the returned trajectory.
        simulate: the answer is a converged solution: integrate it (locally and open-loop).  An
            unconverged iterate is checked but not simulated, and never passes.
        deadline_at: a ``time.monotonic()`` instant; checked between the checks (the dense grid,
            the simulations), so verification stops within one check of it.

    Raises:
        VerificationDeadline: ``deadline_at`` passed before every check ran.

    Returns:
        The :class:`Verification` (see the module docstring for what ``passed`` means).
    """
    notes: list[str] = []
    check_deadline(deadline_at, "before the dense grid")
    dense, (q, qd, qdd, tau) = _dense(bound, fn)
    check_deadline(deadline_at, "the dense grid")
    viol = limit_violations(bound, q, qd, qdd, tau)
    for check in dense_checks(bound, dense.t, q):  # the constraint blocks' own (task-space goals, obstacles)
        viol[check.name] = check.violation
        if check.note:
            notes.append(check.note)
    jerk = polynomial_jerk(fn)
    if jerk is not None and np.isfinite(bound.jerk_max).any():
        excess = jerk - bound.jerk_max - LIMIT_RTOL * np.maximum(1.0, bound.jerk_max)
        viol["jerk_max"] = float(max(0.0, np.max(excess)))
    max_viol = max(viol.values()) if viol else 0.0
    per_interval = dense.relative_defect_per_interval()
    rel_defect = float(np.max(per_interval)) if per_interval.size else 0.0
    tol = defect_tolerance(bound)
    final_err = dev = local = ends = None
    local_per: list[float] = []
    if not simulate:
        notes.append("not simulated: the solve did not converge, so this is the last iterate (not a solution)")
    else:
        check_deadline(deadline_at, "the limits and the dynamics defect")
        sims = _simulate(bound, fn, dense)
        check_deadline(deadline_at, "the forward simulations")
        if sims.note:
            notes.append(sims.note)
        final_err, dev, ends = sims.final_error, sims.max_deviation, sims.ends
        if sims.local is not None:
            local_per = [float(v) for v in sims.local]
            local = float(np.max(sims.local)) if len(local_per) else 0.0
        notes.append(DRIFT_NOTE)
    failed = [k for k, v in viol.items() if v > 0]
    if failed:
        notes.append("limits exceeded on the dense grid: " + ", ".join(f"{k} by {viol[k]:.3g}" for k in failed))
    if rel_defect > tol:
        worst = int(np.argmax(per_interval))
        pr = bound.problem
        if not get_method(pr.method).transcribes:
            fix = "a finer path or sampling"
        elif pr.transcription.refine_tol is not None:
            fix = "mesh refinement stopped short of it (see why below)"
        else:
            fix = "mesh refinement is off: set transcription.tol (e.g. 1e-3) to refine to it, or raise transcription.N"
        notes.append(f"dynamics defect {rel_defect:.3g} of the effort scale exceeds defect_tol = {tol:.3g} "
                     f"(worst on interval {worst} of {len(per_interval)}): {fix}")
    out = Verification(
        passed=bool(simulate and max_viol <= 0 and rel_defect <= tol),
        final_state_error=final_err, max_state_deviation=dev,
        max_defect=float(np.max(np.abs(dense.residual))) if dense.residual.size else 0.0,
        max_relative_defect=rel_defect, defect_tol=tol, effort_scale=[float(v) for v in dense.scale],
        interval_defects=[float(v) for v in per_interval], max_local_state_error=local,
        interval_state_errors=local_per, breakpoints=[float(v) for v in np.asarray(fn.breakpoints, dtype=float)],
        max_limit_violation=max_viol, limit_violations=viol, dense_points=len(dense.t), notes=notes)
    out._interval_ends = ends
    out._dense_efforts = (dense.t, tau)
    return out


__all__ = ["DRIFT_NOTE", "VerificationDeadline", "check_deadline", "verify"]
