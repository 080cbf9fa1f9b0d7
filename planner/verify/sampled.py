"""The tail every method shares: sample a time function at the requested rate and verify it."""

from __future__ import annotations

import time

from planner.errors import ProblemError
from planner.problem import Bound
from planner.results.solution import Trajectory, Verification
from planner.results.trajectory import TimeFunction, sample
from planner.verify import verify
from planner.verify.verdict import check_deadline


def sampled_and_verified(bound: Bound, fn: TimeFunction, converged: bool,
                         deadline_at: float | None = None) -> tuple[Trajectory, Verification, float]:
    """The returned trajectory at ``output.dt`` and its verification.

    Args:
        bound: the problem bound to its model.
        fn: the answer's time function.
        converged: the solve converged (an unconverged iterate is checked but not simulated).
        deadline_at: a ``time.monotonic()`` instant, checked between sampling and each check.

    Returns:
        ``(trajectory, verification, seconds spent)``.

    Raises:
        ProblemError: ``output.dt`` gives more than ``output.max_samples`` samples.
        planner.verify.verdict.VerificationDeadline: ``deadline_at`` passed.
    """
    started = time.perf_counter()
    out = bound.problem.output
    try:
        traj = sample(fn, out.dt, out.max_samples, bound.model)
    except ValueError as exc:
        raise ProblemError("output.dt", str(exc)) from None
    check_deadline(deadline_at, "sampling")
    return traj, verify(bound, fn, simulate=converged, deadline_at=deadline_at), time.perf_counter() - started


__all__ = ["sampled_and_verified"]
