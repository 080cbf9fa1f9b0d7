"""The collocation method's entry: one solve, or K starts, then mesh refinement to a tolerance."""

from __future__ import annotations

import dataclasses
import time

from planner.collocation.starts import best_of_starts, solve_start
from planner.collocation.refine import warm_degree, warm_mesh
from planner.collocation.setup import coarse_bound, uses_coarse_start
from planner.nlp.builder import obtain
from planner.nlp.compiled import CACHE
from planner.nlp.store import forced_mode
from planner.problem import Bound
from planner.verify import prepare
from planner.verify.closed_loop import with_feedback
from planner.results.solution import Solution


def solve_collocation(bound: Bound, warm_start: Solution | None = None, deadline_at: float | None = None) -> Solution:
    """Transcribe, solve and verify a collocation problem.

    The NLP is taken from the per-process cache when its structure was built before.  Without a
    guess or warm start, a problem with N >= ``COARSE_MIN_N`` is first solved on N / 4 intervals
    (``transcription.coarse_start``).  A solve that fails from its first start is restarted from
    other initializations (:func:`planner.collocation.attempts.multistart`) while
    ``solver.max_wall_time`` (and ``deadline_at``, a ``time.monotonic()`` instant) allow.
    With ``transcription.tol``, a warm start that was refined lends its final mesh and Radau degree
    (and, as the structure is then the same, its multipliers) to the first round.
    ``transcription.tol`` then refines the mesh (:func:`planner.collocation.refine.refine`).
    ``solver.starts = K > 1`` solves from K diverse starts, each refined, and keeps the best
    verified answer (:func:`planner.collocation.starts.best_of_starts`); with a converged warm
    start it solves from that answer alone (its starts chose it).  The answer's ``spec`` is
    the problem as posed; its knots hold the mesh and degree it was refined to.  With
    ``[feedback]`` the answer carries the LQR gains along it and their closed-loop verification
    (:func:`planner.verify.closed_loop.with_feedback`).

    Returns:
        A :class:`Solution`; a failed solve carries its status and message.
    """
    pr = bound.problem
    posed = pr.to_data()
    if pr.solver.max_wall_time is not None:  # one budget for every start and round
        budget_end = time.monotonic() + pr.solver.max_wall_time
        deadline_at = budget_end if deadline_at is None else min(deadline_at, budget_end)
    mesh = None
    if pr.transcription.refine_tol is not None:
        degree = warm_degree(bound, warm_start)
        if degree is not None:  # a p-refined warm start: its degree (and then its mesh) if they fit
            raised = pr.model_copy(deep=True)
            raised.transcription.degree = degree
            mesh = warm_mesh(dataclasses.replace(bound, problem=raised), warm_start)
            if mesh is not None:
                pr = raised
        if mesh is None:
            mesh = warm_mesh(bound, warm_start)
    if mesh is not None:  # start on the refined warm start's final mesh
        pr = pr.model_copy(deep=True)
        pr.transcription.N, pr.transcription.coarse_start = len(mesh), "off"
        bound = dataclasses.replace(bound, problem=pr)
    warm = warm_start is not None and warm_start.ok and warm_start.knots is not None
    if pr.solver.starts > 1 and not warm:
        sol = best_of_starts(bound, warm_start, deadline_at, mesh)
    else:  # a warm start is the answer its own starts chose: start there, never re-run them
        sol = solve_start(dataclasses.replace(bound, problem=pr.model_copy(
            update={"solver": pr.solver.model_copy(update={"starts": 1})})), 0, warm_start, deadline_at, mesh).solution
        if pr.solver.starts > 1:
            sol.message += f"; solver.starts = {pr.solver.starts} not re-run: started from the warm start's answer"
    if sol.spec is not None:
        sol.spec = posed  # the problem as posed: the knots hold the refined mesh and degree
    return with_feedback(bound, sol)  # [feedback]: the gains along the refined answer, and its closed loop



def prebuild(bound: Bound) -> int:
    """Compile the NLPs a solve of ``bound`` will use and the verification library of its mesh
    (:func:`planner.verify.prepare`), before a query needs them.

    The first round's structures (its own and its coarse start's) are compiled directly; with mesh
    refinement on, the problem is then solved once, compiling every later round's structure as it
    is met (their meshes are the solve's own, so no other way knows them).  A service worker calls
    it at start-up so that the first query of a known problem only solves.

    Returns:
        How many NLPs were built (0 when all were cached already).
    """
    misses = CACHE.misses
    with forced_mode("sync"):
        bounds = [bound] + ([coarse_bound(bound)] if uses_coarse_start(bound.problem) else [])
        first = [obtain(b, wait=True) for b in bounds]
        effort_degree = first[0][0].grid.f_idx.shape[1] - 1  # its collocation points per interval - 1
        prepare(bound.model, effort_degree, bound.problem.transcription.N)
        if bound.problem.transcription.refine_tol is not None:
            solve_collocation(bound)
    return CACHE.misses - misses


__all__ = ["solve_collocation", "prebuild"]
