"""``solver.starts = K``: solve from K diverse starts and keep the best verified answer.

A nonconvex problem (a swing-up) ends in whichever local optimum its start leads to.  The first
start is the usual one (the problem's guess, the warm start, or the coarse start); the others are
:func:`planner.collocation.attempts.diverse_starts` (final times across the horizon, straight and
swing-shaped guesses).  The answer is the lowest objective among the starts whose verification
passed, else among the converged ones; ``stats.starts`` lists every start's status and objective.
"""

from __future__ import annotations

import time

import numpy as np

from planner.collocation.attempts import diverse_starts
from planner.collocation.setup import make_setup
from planner.collocation.solver import solve_once
from planner.problem import Bound
from planner.solution import Solution, StartResult
from planner.trajectory import TimeFunction


def _rank(sol: Solution) -> tuple:
    """Sort key: passed first, then converged, then the lower objective."""
    obj = sol.objective if sol.objective is not None else float("inf")
    return (not sol.verification.passed, not sol.ok, obj)


def best_of_starts(bound: Bound, warm_start: Solution | None, deadline_at: float | None,
                   mesh: np.ndarray | None = None) -> tuple[Solution, TimeFunction | None]:
    """The best of ``solver.starts`` solves (see the module docstring): ``(solution, time function)``.

    Its iterations and times are the sums over the starts.
    """
    K = bound.problem.solver.starts
    first = solve_once(bound, warm_start, deadline_at, mesh)
    starts = diverse_starts(make_setup(bound, deadline_at, mesh), K)
    results = [("usual start", *first)]
    for label, w0 in starts:
        if deadline_at is not None and time.monotonic() >= deadline_at:
            break
        sol, fn = solve_once(bound, None, deadline_at, mesh, start=lambda setup, w0=w0: w0, retry=False)
        results.append((label, sol, fn))
    best = min(range(len(results)), key=lambda i: _rank(results[i][1]))
    label, sol, fn = results[best]
    st = sol.stats
    st.iterations = sum(int(r[1].stats.iterations or 0) for r in results)
    st.solve_time = sum(r[1].stats.solve_time for r in results)
    st.build_time = sum(r[1].stats.build_time for r in results)
    st.verify_time = sum(r[1].stats.verify_time for r in results)
    st.starts = [StartResult(label=lab, status=s.status.value, objective=s.objective, passed=s.verification.passed,
                             chosen=i == best) for i, (lab, s, _) in enumerate(results)]
    objectives = [s.objective for _, s, _ in results if s.ok and s.objective is not None]
    sol.message += (f"; best of {len(results)} starts ({label}); converged objectives "
                    + ", ".join(f"{o:.6g}" for o in sorted(objectives)))
    return sol, fn


__all__ = ["best_of_starts"]
