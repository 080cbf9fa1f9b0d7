"""``solver.starts = K``: solve from K diverse starts and keep the best verified answer.

A nonconvex problem (a swing-up) ends in whichever local optimum its start leads to.  Start 0 is
the usual one (the problem's guess, the warm start, or the coarse start); starts 1 to K - 1 are
:func:`planner.collocation.attempts.diverse_starts` (final times across the horizon, joint paths
with sine modes).  The answer is the lowest objective among the starts whose verification passed,
else among the converged ones; ``stats.starts`` lists every start's status and objective.

With ``solver.screen = S > 1`` (the default, 4) each diverse start is the best of S candidates:
start i solves candidates i, i + K - 1, i + 2 (K - 1), ... of the same sequence on the first mesh
(one attempt each, at most ``SCREEN_MAX_ITER`` iterations) and continues from the one with the
lowest converged objective.  Measured on that acrobot (docs/engineering/accuracy.md): the 32 first Halton
candidates' first-mesh objectives range from 46.2 to 373; the lowest refined to 47.2, while the
first 7 candidates alone refine to 49.6 at best.

A start is a whole solve: its first mesh and then, with ``transcription.tol``, its own mesh
refinement, so the starts are ranked by answers of the requested accuracy.  Ranking them on the
first mesh and refining only the best misleads where that mesh is coarse: on the Drake-benchmark
acrobot (N = 100, defects of 40 % of the torque limit) the fourth-best first-mesh objective of 50
random starts (53.1) refined to the best answer (45.6), the best (48.2) to 49.2.

The starts are independent: :func:`solve_start` solves start ``i`` of K alone (one process may
solve them in turn, :func:`best_of_starts`, or a service's workers one each), and
:func:`combine_starts` makes the answer of the K results wherever they were solved, so both
paths rank, count and list the starts the same way.  ``solver.starts = 1`` is start 0 alone.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planner.collocation.attempts import diverse_starts
from planner.collocation.refine import refine
from planner.collocation.setup import make_setup
from planner.collocation.one_mesh import solve_once
from planner.problem import Bound
from planner.problem.schema import SCREEN_MAX_ITER
from planner.results.solution import Solution, StartResult, Status

USUAL_START = "usual start"


@dataclass
class StartRun:
    """One start of ``solver.starts`` and what it gave.

    Attributes:
        index: the start's number, 0 (the usual start) to K - 1.
        label: what the start was (e.g. ``modes 3 over T = 3.396 s``).
        solution: its solution, ``None`` when it did not run or its result was lost.
        status: a missing start's status (``timeout``: not run or not finished by the deadline;
            ``error``: lost, e.g. its worker died).
        reason: why a start is missing.
    """

    index: int
    label: str
    solution: Solution | None = None
    status: str = Status.TIMEOUT.value
    reason: str = ""


def missing_start(index: int, status: Status, reason: str) -> StartRun:
    """A start without a result (not run before the deadline, or lost with its worker)."""
    return StartRun(index, USUAL_START if index == 0 else f"start {index + 1}", status=status.value, reason=reason)


def solve_start(bound: Bound, index: int, warm_start: Solution | None = None, deadline_at: float | None = None,
                mesh: np.ndarray | None = None) -> StartRun:
    """Solve start ``index`` of ``solver.starts`` alone, mesh refinement included.

    Args:
        bound: the problem bound to its model (``solver.starts`` = K).
        index: 0 (the usual start, which may use ``warm_start``) to K - 1 (a diverse start).
        warm_start: a previous solution (start 0 only).
        deadline_at: a ``time.monotonic()`` instant the solve must end by; a diverse start not
            begun by then is not run (a missing start, ``timeout``).
        mesh: interval fractions of the first solve, shape (N,) (default: uniform).

    Raises:
        ValueError: ``index`` is outside 0 to K - 1.
    """
    count = bound.problem.solver.starts
    if not 0 <= index < count:
        raise ValueError(f"start {index} of solver.starts = {count}")
    started = time.perf_counter()
    if index == 0:
        label = USUAL_START
        sol, fn = solve_once(bound, warm_start, deadline_at, mesh)
    else:
        screen = bound.problem.solver.screen
        candidates = diverse_starts(make_setup(bound, deadline_at, mesh), count, screen, start=index)
        if deadline_at is not None and time.monotonic() >= deadline_at:
            return StartRun(index, candidates[0][0], reason="the deadline passed before it began")
        label = sol = fn = None
        if screen > 1:
            label, sol, fn = _screened(bound, candidates, deadline_at, mesh)
        if sol is None:  # no screening, or no candidate converged within the cap: the first, with retries
            label, w0 = candidates[0]
            sol, fn = solve_once(bound, None, deadline_at, mesh, start=lambda setup: w0)
    if bound.problem.transcription.refine_tol is not None:
        # on a refined warm start's final mesh, its objective is the previous round's
        previous = warm_start if mesh is not None and warm_start is not None and warm_start.ok else None
        sol = refine(bound, sol, fn, deadline_at, started, on_mesh=mesh is not None, previous=previous)
    return StartRun(index, label, sol)


def _screened(bound: Bound, candidates: list, deadline_at: float | None, mesh: np.ndarray | None):
    """``(label, solution, time function)`` of the candidate with the lowest converged objective on
    the first mesh (each solved once, at most ``SCREEN_MAX_ITER`` iterations), its work counting
    the others'; ``(None, None, None)`` when none converged."""
    best, tried, iterations, solve_time = None, [], 0, 0.0
    for label, w0 in candidates:
        if deadline_at is not None and time.monotonic() >= deadline_at:
            break
        sol, fn = solve_once(bound, None, deadline_at, mesh, start=lambda setup, w0=w0: w0, retry=False,
                             max_iter=SCREEN_MAX_ITER)
        iterations += int(sol.stats.iterations or 0)
        solve_time += sol.stats.solve_time
        tried.append(f"{sol.objective:.6g}" if sol.ok and sol.objective is not None else sol.status.value)
        if sol.ok and sol.objective is not None and (best is None or sol.objective < best[1].objective):
            best = (label, sol, fn)
    if best is None:
        return None, None, None
    label, sol, fn = best
    sol.stats.iterations, sol.stats.solve_time = iterations, solve_time  # every candidate's work
    sol.message += f"; chosen on the first mesh among {len(tried)} candidates ({', '.join(tried)})"
    return f"{label} (best first-mesh objective of {len(tried)})", sol, fn


def _rank(sol: Solution) -> tuple:
    """Sort key: passed first, then converged, then the lower objective."""
    obj = sol.objective if sol.objective is not None else float("inf")
    return (not sol.verification.passed, not sol.ok, obj)


def combine_starts(runs: list[StartRun]) -> Solution:
    """The answer of K starts: the best-ranked solution with every start listed in ``stats.starts``.

    Its iterations, build, solve and verification times are the sums over the starts that ran;
    a missing start is listed with its status (``timeout`` or ``error``) and no objective.

    Args:
        runs: the K starts in any order (one per index).

    Raises:
        ValueError: no start has a solution.
    """
    runs = sorted(runs, key=lambda r: r.index)
    solved = [r for r in runs if r.solution is not None]
    if not solved:
        raise ValueError("no start of solver.starts has a solution")
    best = min(solved, key=lambda r: (_rank(r.solution), r.index))
    sol = best.solution
    st = sol.stats
    st.iterations = sum(int(r.solution.stats.iterations or 0) for r in solved)
    st.solve_time = sum(r.solution.stats.solve_time for r in solved)
    st.build_time = sum(r.solution.stats.build_time for r in solved)
    st.verify_time = sum(r.solution.stats.verify_time for r in solved)
    st.starts = [StartResult(label=r.label, status=r.solution.status.value, objective=r.solution.objective,
                             passed=r.solution.verification.passed, chosen=r is best) if r.solution is not None
                 else StartResult(label=f"{r.label} ({r.reason})" if r.reason else r.label, status=r.status)
                 for r in runs]
    objectives = [r.solution.objective for r in solved if r.solution.ok and r.solution.objective is not None]
    missing = len(runs) - len(solved)
    sol.message += (f"; best of {len(solved)} starts ({best.label})" + (f", {missing} without a result"
                                                                         if missing else "")
                    + "; converged objectives " + ", ".join(f"{o:.6g}" for o in sorted(objectives)))
    return sol


def best_of_starts(bound: Bound, warm_start: Solution | None, deadline_at: float | None,
                   mesh: np.ndarray | None = None) -> Solution:
    """The best of ``solver.starts`` solves, one after the other (see the module docstring).

    Returns:
        The answer of :func:`combine_starts`.
    """
    runs = [solve_start(bound, i, warm_start, deadline_at, mesh) for i in range(bound.problem.solver.starts)]
    return combine_starts(runs)


__all__ = ["StartRun", "USUAL_START", "missing_start", "solve_start", "combine_starts", "best_of_starts"]
