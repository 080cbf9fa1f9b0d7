"""``solve(problem) -> Solution``: the one entry point; the method comes from :mod:`planner.problem.methods`.

Never raises for a problem that is valid but cannot be solved: that is a Solution with a failed
status.  Invalid input raises :class:`~planner.errors.CollocateError` naming the field (callers
that must never raise, such as the service, use :func:`solve_safely`).
"""

from __future__ import annotations

import time
import traceback
from typing import Mapping

import planner.collocation  # registers the collocation method
import planner.retiming  # noqa: F401 - registers toppra, ruckig and collocation+toppra
from planner.errors import CollocateError
from planner.nlp.compiled import one_solve
from planner.problem.methods import get_method
from planner.problem import Problem, bind, parse_problem
from planner.results.solution import Solution, Status


def solve(problem: Problem | Mapping | str, *, warm_start: Solution | None = None,
          deadline_at: float | None = None) -> Solution:
    """Solve a problem by its method.

    Args:
        problem: a :class:`Problem`, a mapping, or JSON text.
        warm_start: a previous solution of a neighbouring problem to start from (collocation).
        deadline_at: a ``time.monotonic()`` instant after which the solve stops with ``timeout``
            (in addition to ``solver.max_wall_time``).

    Returns:
        The :class:`Solution` (check ``solution.status``).

    Raises:
        CollocateError: the problem is invalid (the error names the field).
    """
    started = time.perf_counter()
    bound = bind(parse_problem(problem))
    with one_solve():  # stats.cache_hit: the structure came from a cache before this solve
        sol = get_method(bound.problem.method).solve(bound, warm_start, deadline_at)
    sol.stats.total_time = time.perf_counter() - started
    return sol


def solve_safely(problem: Problem | Mapping | str, **kwargs) -> Solution:
    """Like :func:`solve` but turns every exception into a Solution with status ``error``."""
    try:
        return solve(problem, **kwargs)
    except CollocateError as exc:
        return Solution.failure(Status.ERROR, str(exc), extra={"error": exc.to_dict()})
    except Exception as exc:  # noqa: BLE001 - a remote caller must get an answer
        return Solution.failure(Status.ERROR, f"internal error: {type(exc).__name__}: {exc}",
                                extra={"traceback": traceback.format_exc(limit=5)})
