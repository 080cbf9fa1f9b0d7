"""One collocation solve on one mesh: start point -> solve attempts -> the packaged Solution."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from planner.verify.sampled import sampled_and_verified
from planner.verify.verdict import VerificationDeadline
from planner.collocation.attempts import Outcome, run_attempts
from planner.collocation.estimate import objective_error
from planner.collocation.readout import knots_of, time_function, trajectory_from_knots, unpack
from planner.collocation.setup import Setup, coarse_bound, make_setup, uses_coarse_start
from planner.collocation.guess import built_start, guess_from_problem, guess_from_warm_start
from planner.errors import ProblemError
from planner.problem import Bound
from planner.results.solution import Multipliers, Solution, Stats, Status
from planner.results.trajectory import CollocationTrajectory


def _coarse_start(setup: Setup, outcome: Outcome) -> tuple[np.ndarray | None, float]:
    """Solve on N / 4 intervals (one attempt) and evaluate its answer on this grid.

    Mesh continuation: the coarse NLP has a quarter of the variables, so the exploratory
    iterations of a nonconvex swing-up are cheap, and the fine solve then starts close.  When the
    coarse solve fails, the fine grid's own multi-start follows.

    Returns:
        ``(start or None, the coarse NLP's build time)``; its iterations and time add to ``outcome``.
    """
    coarse = make_setup(coarse_bound(setup.bound), None)
    coarse.deadline = setup.deadline
    first = guess_from_problem(coarse.bound, coarse.nlp)
    if first is None:
        first = built_start(coarse.bound, coarse.nlp)
    part = run_attempts(coarse, first, retry=False)
    outcome.iterations += part.iterations
    outcome.solve_time += part.solve_time
    outcome.tried.append(f"coarse start on N = {coarse.bound.problem.transcription.N}: {part.status.value} "
                         f"in {part.iterations} iterations")
    build = 0.0 if coarse.cache_hit else coarse.nlp.build_time
    if not part.status.ok:
        return None, build
    fn, _ = _read(coarse, part)
    return guess_from_warm_start(setup, fn), build


def _duals_of(setup: Setup, warm_start: Solution | None):
    """``(x, (lam_x, lam_g))`` of a warm start of the same structure, else ``None``."""
    m = warm_start.multipliers if warm_start is not None and warm_start.ok else None
    nlp = setup.nlp
    if m is None or m.structure != nlp.key.digest() or len(m.x) != nlp.layout.size or len(m.lam_g) != nlp.n_g:
        return None
    x = np.asarray(m.x, dtype=float).copy()
    hz = setup.bound.problem.horizon
    if hz.T is not None:  # a fixed final time is a variable with equal bounds: take the new one
        x[nlp.layout.blocks["T"][0]] = hz.T
    _move_ends(setup, x)
    return x, (np.asarray(m.lam_x, dtype=float), np.asarray(m.lam_g, dtype=float))


def _move_ends(setup: Setup, x: np.ndarray) -> None:
    """Shift a warm start's states (in ``x``, in place) by the change of the fixed boundary states,
    blended linearly in time from the initial change to the final one, so that a neighbouring
    query starts on its own boundary conditions (the +0.05 rad acrobot at N = 550: 69 iterations
    from the unshifted point)."""
    lay, bound = setup.nlp.layout, setup.bound
    X = lay.view(x, "X")  # (nx, columns): every grid point, or the knots (compressed)
    if X.shape[1] < 2:
        return
    d0 = np.where(np.isnan(bound.x0), 0.0, bound.x0 - X[:, 0])
    df = np.where(np.isnan(bound.xf), 0.0, bound.xf - X[:, -1])
    if not (np.any(d0) or np.any(df)):
        return
    times = setup.nlp.grid.times(setup.mesh)
    s = times if X.shape[1] == len(times) else np.linspace(0.0, 1.0, X.shape[1])
    shifted = X + np.outer(d0, 1.0 - s) + np.outer(df, s)
    start, (rows, cols) = lay.blocks["X"]
    x[start:start + rows * cols] = shifted.T.ravel()


def _start_point(setup: Setup, warm_start: Solution | None, outcome: Outcome):
    """The first start: the problem's guess, a warm start, the coarse start, or the built start
    (:func:`planner.collocation.guess.built_start`: the straight line or rest).

    A warm start of the same structure that carries its multipliers starts IPOPT from its
    primal-dual point (the problem's new bounds and parameters apply); otherwise from its
    trajectory evaluated on this grid.

    Returns:
        ``(start, build time of a coarse NLP, multipliers or None)``.
    """
    bound = setup.bound
    if warm_start is not None and warm_start.model not in (None, bound.model.name):
        raise ProblemError("warm_start", f"a solution of model {warm_start.model!r} cannot start a problem of model "
                                         f"{bound.model.name!r}")
    w0 = guess_from_problem(bound, setup.nlp, setup.mesh)
    if w0 is None:
        warm = _duals_of(setup, warm_start)
        if warm is not None:
            return warm[0], 0.0, warm[1]
    if w0 is None and warm_start is not None and warm_start.ok and warm_start.knots is not None:
        try:
            w0 = guess_from_warm_start(setup, trajectory_from_knots(bound, warm_start.knots))
        except Exception as exc:  # noqa: BLE001 - an unusable warm start falls back to the default guess, said
            outcome.tried.append(f"warm start unusable ({type(exc).__name__}: {exc})")
            w0 = None
    build = 0.0
    if w0 is None and uses_coarse_start(bound.problem):
        w0, build = _coarse_start(setup, outcome)
    if w0 is None:
        w0 = built_start(bound, setup.nlp, setup.mesh)
    return w0, build, None


def _read(setup: Setup, outcome: Outcome):
    """The time function and knots of an outcome's result."""
    w = np.array(outcome.result["x"]).ravel()
    X, U, F, T = unpack(setup.bound, setup.nlp, w, setup.params)
    fn = time_function(setup.bound, setup.scheme, setup.breaks * T, X, U, F)
    return fn, knots_of(setup.bound, setup.scheme, setup.nlp.grid, X, U, F, T, fn, setup.mesh)


def _package(setup: Setup, outcome: Outcome, extra_build: float) -> tuple[Solution, CollocationTrajectory | None]:
    """The Solution of the chosen attempt (trajectory at ``output.dt``, knots, verification, stats)
    and its time function (``None`` for a failure without one)."""
    bound, nlp = setup.bound, setup.nlp
    pr = bound.problem
    message = outcome.message
    if len(outcome.tried) > 1:
        message += " (attempts: " + "; ".join(outcome.tried) + ")"
    build = (0.0 if setup.cache_hit else nlp.build_time) + extra_build
    common = dict(problem=pr.name, method="collocation", model=bound.model.name, spec=pr.to_data())
    if outcome.result is None:  # the budget ran out before the first iteration (e.g. during the build)
        stats = Stats(solver=nlp.key.solver, build_time=0.0 if setup.cache_hit else nlp.build_time,
                      cache_hit=setup.cache_hit, return_status="not started", n_variables=nlp.layout.size,
                      n_constraints=nlp.n_g)
        return Solution.failure(Status.TIMEOUT, f"solver.max_wall_time ({pr.solver.max_wall_time} s) ran out before "
                                f"the solve started (NLP build took {nlp.build_time:.3g} s)", stats=stats,
                                **common), None
    stats = Stats(solver=nlp.key.solver, iterations=outcome.iterations, build_time=build,
                  solve_time=outcome.solve_time, cache_hit=setup.cache_hit,
                  return_status=str(outcome.solver_stats.get("return_status", "")), n_variables=nlp.layout.size,
                  n_constraints=nlp.n_g)
    w = np.array(outcome.result["x"]).ravel()
    objective = float(outcome.result["f"])
    if not np.all(np.isfinite(w)) or not math.isfinite(objective):
        return Solution.failure(Status.ERROR, "the solver returned non-finite values", stats=stats, **common), None
    fn, knots = _read(setup, outcome)
    deadline = setup.deadline if math.isfinite(setup.deadline) else None
    try:
        traj, verification, stats.verify_time = sampled_and_verified(bound, fn, outcome.status.ok, deadline)
    except VerificationDeadline as exc:
        return Solution.failure(Status.TIMEOUT, f"solver.max_wall_time ran out: {exc} (the solve had ended "
                                f"{outcome.status.value})", stats=stats, **common), None
    res = outcome.result
    multipliers = Multipliers(structure=nlp.key.digest(), x=w, lam_x=np.array(res["lam_x"]).ravel(),
                              lam_g=np.array(res["lam_g"]).ravel())
    sol = Solution(status=outcome.status, message=message, objective=objective, final_time=fn.final_time,
                   trajectory=traj, knots=knots, multipliers=multipliers, verification=verification, stats=stats,
                   **common)
    if outcome.status.ok:
        sol._estimate = objective_error(bound, nlp, sol, fn)
        stats.objective_error = sol._estimate.relative
    return sol, fn


def solve_once(bound: Bound, warm_start: Solution | None = None, deadline_at: float | None = None,
               mesh: np.ndarray | None = None, start: Callable[[Setup], np.ndarray] | None = None,
               retry: bool = True, max_iter: int | None = None) -> tuple[Solution, CollocationTrajectory | None]:
    """One solve on one mesh: ``(solution, its time function or None)``.

    Args:
        bound: the problem bound to its model.
        warm_start: a previous solution (see :func:`planner.collocation.solve_collocation`).
        deadline_at: a ``time.monotonic()`` instant the solve must end by.
        mesh: interval fractions, shape (N,) (default: uniform).
        start: ``start(setup) -> w0`` or ``(w0, (lam_x, lam_g) or None)``, the start point (a
            refinement round, one of K starts) instead of the problem's guess, the warm start or the
            coarse start; with multipliers, a primal-dual warm start.
        retry: when the first start fails, try the other starts of the multi-start.
        max_iter: an iteration cap below ``solver.max_iter`` (a screening solve of ``solver.screen``).
    """
    setup = make_setup(bound, deadline_at, mesh)
    outcome = Outcome()
    if start is not None:
        got = start(setup)
        (w0, duals), coarse_build = (got if isinstance(got, tuple) else (got, None)), 0.0
    else:
        w0, coarse_build, duals = _start_point(setup, warm_start, outcome)
    run_attempts(setup, w0, outcome=outcome, duals=duals, retry=retry, max_iter=max_iter)
    return _package(setup, outcome, coarse_build)


def rebuild_collocation(bound: Bound, solution: Solution) -> CollocationTrajectory | None:
    """The exact time function of a saved collocation solution (``None`` without knots)."""
    return trajectory_from_knots(bound, solution.knots) if solution.knots is not None else None


__all__ = ["solve_once", "rebuild_collocation"]
