"""Solve attempts: IPOPT from a start, and the multi-start tried in turn until one converges."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Iterator

import numpy as np

from planner.collocation.setup import WARM_OPTIONS, Setup, block_mask
from planner.collocation.guess import linear_guess, modal_guess
from planner.terms.costs import parameter_slices
from planner.results.solution import Status

_IPOPT_STATUS = {
    "Solve_Succeeded": (Status.OPTIMAL, "converged to the requested tolerance"),
    "Solved_To_Acceptable_Level": (Status.ACCEPTABLE, "converged to the acceptable tolerance only"),
    "Infeasible_Problem_Detected": (Status.INFEASIBLE, "the constraints cannot be satisfied (locally infeasible)"),
    "Maximum_Iterations_Exceeded": (Status.MAX_ITERATIONS, "solver.max_iter reached before convergence"),
    "Maximum_WallTime_Exceeded": (Status.TIMEOUT, "solver.max_wall_time ran out before convergence"),
    "Maximum_CpuTime_Exceeded": (Status.TIMEOUT, "the CPU time limit ran out before convergence"),
    "Restoration_Failed": (Status.ERROR, "IPOPT's feasibility restoration failed"),
    "Search_Direction_Becomes_Too_Small": (Status.ERROR, "the search direction became too small"),
    "Diverging_Iterates": (Status.ERROR, "the iterates diverged"),
    "Invalid_Number_Detected": (Status.ERROR, "NaN or Inf in the problem functions"),
    "Not_Enough_Degrees_Of_Freedom": (Status.INFEASIBLE, "more equality constraints than free variables"),
}


def status_of(return_status: str, success: bool) -> tuple[Status, str]:
    """The Solution status and message of an IPOPT return status."""
    if return_status in _IPOPT_STATUS:
        return _IPOPT_STATUS[return_status]
    if success:
        return Status.OPTIMAL, f"converged ({return_status})"
    return Status.ERROR, f"solver stopped: {return_status}"


@dataclass
class Outcome:
    """The result of the attempts: the chosen IPOPT result (``None`` when none started)."""

    result: dict | None = None
    solver_stats: dict = field(default_factory=dict)
    status: Status = Status.ERROR
    message: str = "no attempt was made"
    iterations: int = 0
    solve_time: float = 0.0
    tried: list[str] = field(default_factory=list)


@dataclass
class Attempt:
    """One initialization: a start, final-time bounds and cost weights (a relaxation changes them)."""

    label: str
    w0: np.ndarray
    T_bounds: tuple[float, float]
    weights: np.ndarray
    then_fix: bool = False  # a relaxation: re-solve the real problem from its answer
    duals: tuple[np.ndarray, np.ndarray] | None = None  # (lam_x, lam_g): a primal-dual warm start


def _ipopt(setup: Setup, w0, lo, hi, weights, duals=None, max_iter: int | None = None) -> tuple[dict, dict, float]:
    nlp = setup.nlp
    started = time.perf_counter()
    nlp.deadline.arm(setup.deadline, max_iter)
    args = dict(x0=np.clip(w0, lo, hi), lbx=lo, ubx=hi, lbg=setup.lbg, ubg=setup.ubg, p=setup.params_with(weights))
    solver = nlp.solver
    if duals is not None:
        solver = nlp.warm_solver(WARM_OPTIONS)
        args.update(lam_x0=duals[0], lam_g0=duals[1])
    res = solver(**args)
    st = dict(solver.stats())
    if nlp.deadline.capped and not nlp.deadline.expired:
        st["return_status"] = "Maximum_Iterations_Exceeded"
        st["success"] = False
    elif nlp.deadline.expired or st.get("return_status") == "User_Requested_Stop":
        st["return_status"] = "Maximum_WallTime_Exceeded"
        st["success"] = False
    return res, st, time.perf_counter() - started


def multistart(setup: Setup, first: np.ndarray, duals=None) -> Iterator[Attempt]:
    """The initializations tried in turn until one converges.

    1. the given start (problem guess, warm start, coarse start, or the straight line), with its
       multipliers when it is a primal-dual warm start (``duals``);
    2. the straight line with passive (zero) efforts;
    3. free final time: the straight line stretched to T_max, then to the middle of the range;
       fixed final time: a time relaxation, T free in [T/2, 2T] with a time cost added, whose
       answer then starts the real problem (waiting or stretching is cheap to undo).
    """
    bound, nlp, T_bounds, weights = setup.bound, setup.nlp, setup.T_bounds, setup.weights
    T_lo, T_hi = T_bounds
    T0 = float(nlp.layout.view(first, "T")[0, 0])
    yield Attempt("primal-dual warm start" if duals is not None else "initial guess", first, T_bounds, weights,
                  duals=duals)
    passive = linear_guess(bound, nlp, T0, setup.mesh)
    passive[block_mask(nlp.layout, "U")] = 0.0
    yield Attempt("passive efforts", passive, T_bounds, weights)
    if T_lo < T_hi:
        for T in (T_hi, 0.5 * (T_lo + T_hi)):
            if abs(T - T0) > 1e-9 * T_hi:
                yield Attempt(f"straight line over T = {T:.4g} s", linear_guess(bound, nlp, T, setup.mesh), T_bounds, weights)
    else:
        relaxed = weights.copy()
        i_time = parameter_slices(bound.model)["time"].start
        relaxed[i_time] = max(relaxed[i_time], 1.0)
        yield Attempt("time relaxation", linear_guess(bound, nlp, T_lo, setup.mesh), (0.5 * T_lo, 2.0 * T_lo), relaxed,
                      then_fix=True)


START_MODES = 3  # sine modes per joint in a diverse start
START_SEED = 0   # the scrambled Halton sequence's seed: the same K starts on every run


def start_reach(bound) -> np.ndarray:
    """The largest first-mode amplitude of a diverse start per joint, shape (nq,) (empty for an ODE
    model): pi rad on a revolute joint; on a prismatic one the larger of its boundary distance and
    half its finite range, at least 0.1 m."""
    model = bound.model
    nq = model.nq if model.mechanical else 0
    reach = np.full(nq, np.pi)
    for j in range(nq):
        if model.joint_types[j] == "prismatic":
            span = bound.q_max[j] - bound.q_min[j]
            dist = abs(bound.xf[j] - bound.x0[j]) if np.isfinite(bound.xf[j] - bound.x0[j]) else 0.0
            reach[j] = max(dist, 0.5 * span if np.isfinite(span) else 0.0, 0.1)
    return reach


def diverse_starts(setup: Setup, count: int, per_start: int = 1, start: int | None = None) -> list[tuple[str, np.ndarray]]:
    """``(count - 1) * per_start`` labelled start points besides the usual first start
    (``solver.starts`` = count, ``solver.screen`` = per_start); with ``start`` = i (1 to count - 1)
    only that start's ``per_start`` points (points i, i + count - 1, ...), the others not built.

    Each is :func:`planner.collocation.guess.modal_guess`: a final time in the horizon (free T)
    and the straight line plus ``START_MODES`` sine modes per joint, amplitude up to ``A / k`` on
    mode k (``A``: :func:`start_reach`), with the efforts that follow that motion.
    The final times and amplitudes are the first points of a scrambled Halton sequence (seed
    ``START_SEED``): spread evenly over the whole box, and the same on every run.  With
    ``per_start`` = S (``solver.screen``) the sequence has S points per diverse start, and start i
    takes points i, i + K - 1, ... (:func:`planner.collocation.starts.solve_start`); its first
    ``count - 1`` points are those of S = 1.  Measured on the Drake-benchmark acrobot
    (docs/engineering/accuracy.md): with ``solver.starts = 8`` the answer is 3.5 / 5.8 / 7.1 / 5.8 % above the
    best of 50 refined random starts for seeds 0-3 with S = 4 (7.1 / 5.8 / 7.1 / 7.1 % with S = 1).
    """
    bound, nlp = setup.bound, setup.nlp
    T_lo, T_hi = setup.T_bounds
    if count <= 1:
        return []
    from scipy.stats import qmc  # scipy.stats takes seconds to import: only a K-start solve pays it

    reach = start_reach(bound)
    nq = len(reach)
    points = qmc.Halton(d=1 + nq * START_MODES, scramble=True, seed=START_SEED).random((count - 1) * per_start)
    per_mode = reach[:, None] / np.arange(1, START_MODES + 1)[None, :]  # (nq, M)
    out = []
    for i, u in enumerate(points):
        if start is not None and i % (count - 1) != start - 1:
            continue
        T = T_lo + (T_hi - T_lo) * float(u[0])
        amps = (2.0 * u[1:].reshape(nq, START_MODES) - 1.0) * per_mode
        label = (f"modes {i + 1} over T = {T:.4g} s" if nq else f"straight line over T = {T:.4g} s")
        out.append((label, modal_guess(bound, nlp, T, amps, setup.mesh)))
    return out


def run_attempts(setup: Setup, w0: np.ndarray, *, retry: bool = True, outcome: Outcome | None = None,
                 duals: tuple[np.ndarray, np.ndarray] | None = None, max_iter: int | None = None) -> Outcome:
    """Run IPOPT from ``w0`` and, when ``retry`` and it fails, from the other starts of :func:`multistart`.

    The first converged attempt wins; a timeout ends the attempts.  Counts add to ``outcome`` when
    one is given (the coarse stage's iterations count in the total).  ``max_iter`` caps each
    attempt's iterations below ``solver.max_iter`` (a screening solve; the status is then
    ``max_iterations``).
    """
    out = outcome if outcome is not None else Outcome()
    for attempt in multistart(setup, w0, duals):
        if time.monotonic() > setup.deadline:
            break
        lo, hi = setup.bounds_for(attempt.T_bounds)
        r, st, dt = _ipopt(setup, attempt.w0, lo, hi, attempt.weights, attempt.duals, max_iter)
        out.solve_time += dt
        n = int(st.get("iter_count", 0) or 0)
        if attempt.then_fix and st.get("success"):
            r, st, dt = _ipopt(setup, np.array(r["x"]).ravel(), setup.lo, setup.hi, setup.weights, max_iter=max_iter)
            out.solve_time += dt
            n += int(st.get("iter_count", 0) or 0)
        out.iterations += n
        status, message = status_of(st.get("return_status", ""), bool(st.get("success")))
        out.tried.append(f"{attempt.label}: {status.value} in {n} iterations")
        if out.result is None or status.ok or status == Status.TIMEOUT:
            out.result, out.solver_stats, out.status, out.message = r, st, status, message
        if status.ok or status == Status.TIMEOUT or not retry:
            break
    return out


__all__ = ["Attempt", "Outcome", "multistart", "start_reach", "diverse_starts", "run_attempts", "status_of"]
