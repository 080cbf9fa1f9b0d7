"""The closed-loop check of returned gains (``[feedback]``), and the tail that attaches gains to an answer.

Verification simulates the feedback a tracking controller would apply,
``u = min(max(tau(t) - K(t) (x - x(t)), tau_min), tau_max)``, with the returned trajectory's own
polynomials for ``tau(t)`` and ``x(t)`` and the returned gains' polynomials for ``K(t)``, on the
interval integrators of the open-loop check (:mod:`planner.verify.integrators`: fixed-step RK4 in
local time, one parameter column per interval, the step halved until the step-doubling estimate of
every run's final state is within :data:`~planner.verify.simulate.SIM_ATOL` or
:data:`~planner.verify.simulate.SIM_RTOL` of the error it measures; CVODES at 1e-11 past
:data:`~planner.verify.integrators.RK4_MAX_SUBSTEPS`).

The runs start from the returned initial state (``nominal``) and from the perturbed states of
``feedback.starts`` (``+q_<joint>``, ``-qd_<joint>``, ``+positions``...), with the planned model and,
when ``feedback.mismatch`` or ``feedback.mismatch_link_mass`` is given, with the mismatched one.
Each run's open loop (the returned efforts alone, from the same start, on the same model) is
simulated too, for comparison.  The closed loop passes when every run ends within
``feedback.tol`` of the returned final state.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from planner.numeric import call
from planner.problem import Bound
from planner.results.plots import RunTrace
from planner.results.solution import ClosedLoop, ClosedLoopRun, Gains, Solution
from planner.results.trajectory import TimeFunction
from planner.verify.integrators import (RK4_MAX_SUBSTEPS, RK4_SUBSTEPS, _interval_integrator, _is_rk4, _mapped,
                                        closed_loop_integrator)
from planner.verify.simulate import SIM_ATOL, SIM_RTOL

CLOSED_LOOP_PER = 2  # output points per interval (its middle and its end): what the deviation and efforts are read at
# The step doubling of the closed-loop runs stops where every run's final-state estimate is within SIM_ATOL,
# SIM_RTOL of the error it measures, or CLOSED_LOOP_TOL_SHARE of feedback.tol (what that error is judged against).
CLOSED_LOOP_TOL_SHARE = 1e-3


@dataclass(frozen=True)
class Start:
    """One closed-loop run: its label, initial-state perturbation (nx,) and whether the model is mismatched."""

    label: str
    dx0: np.ndarray
    mismatched: bool = False


def starts(bound: Bound) -> list[Start]:
    """The runs of ``feedback.starts`` (see :class:`planner.problem.schema.Feedback`), planned model first."""
    fb, model = bound.feedback, bound.model
    nx = model.nx
    names = ([f"q_{j}" for j in model.joint_names] + [f"qd_{j}" for j in model.joint_names] if model.mechanical
             else list(model.state_names))
    size = np.asarray(fb.perturbation, dtype=float)
    positions = np.zeros(nx)
    positions[: model.nq] = size[: model.nq]
    together = "positions" if model.mechanical else "states"
    out = [Start("nominal", np.zeros(nx))]
    if fb.starts == "each":
        for i in range(nx):
            if size[i] > 0:
                e = np.zeros(nx)
                e[i] = size[i]
                out += [Start(f"+{names[i]}", e), Start(f"-{names[i]}", -e)]
        if np.any(positions) and np.count_nonzero(positions) > 1:
            out.append(Start(f"+{together}", positions))
    elif fb.starts == "positions" and np.any(positions):
        out += [Start(f"+{together}", positions), Start(f"-{together}", -positions)]
    if fb.mismatched:
        out += [Start(f"{s.label} (mismatch)", s.dx0, True) for s in list(out)]
    return out


def mismatch_label(bound: Bound) -> dict[str, float]:
    """The mismatch as ``{"m2": 1.05, "link wrist_3_joint mass": 1.05}`` (factors of the planned values)."""
    fb, model = bound.feedback, bound.model
    out = {k: float(v) for k, v in fb.spec.mismatch.items()}
    out.update({f"link {model.joint_names[k]} mass": float(f) for k, f in fb.link_scales})
    return out


def _mismatched_model(bound: Bound):
    """``(ode, parameter vector)`` of the mismatched model."""
    from planner.dynamics.mismatch import link_mass_ode

    fb, model = bound.feedback, bound.model
    params = fb.mismatch if fb.mismatch is not None else np.asarray(model.param_values, dtype=float)
    ode = link_mass_ode(model, fb.link_scales) if fb.link_scales else model.f_ode
    return ode, np.asarray(params, dtype=float)


@dataclass
class _Loop:
    """Everything a closed-loop run reads, per interval."""

    breaks: np.ndarray
    P_open: np.ndarray    # (n_open, N): efforts, h, model parameters (the open loop's parameters)
    P_tail: np.ndarray    # (n_tail, N): state and gain polynomials, lo, hi
    degree: int
    loop: tuple[int, int]


def _loop_parameters(bound: Bound, fn: TimeFunction, gains: Gains) -> _Loop:
    from planner.feedback.linearize import state_pieces

    model = bound.model
    pieces = state_pieces(fn)
    breaks = pieces.breaks
    coeffs = np.asarray(gains.coeffs, dtype=float)
    if coeffs.shape[0] != len(breaks) - 1 or not np.allclose(np.asarray(gains.breaks, dtype=float), breaks,
                                                                 rtol=1e-12, atol=1e-12):
        raise ValueError("the gains' intervals are not the trajectory's")
    n = len(breaks) - 1
    P_open = np.vstack([pieces.u.reshape(n, -1).T, np.diff(breaks)[None, :],
                        np.repeat(np.asarray(model.param_values, dtype=float)[:, None], n, axis=1)])
    lo, hi = np.asarray(bound.tau_min, dtype=float), np.asarray(bound.tau_max, dtype=float)
    P_tail = np.vstack([pieces.x.reshape(n, -1).T, coeffs.reshape(n, -1).T,
                        np.repeat(lo[:, None], n, axis=1), np.repeat(hi[:, None], n, axis=1)])
    return _Loop(breaks, P_open, P_tail, pieces.u.shape[1] - 1, (pieces.x.shape[1] - 1, coeffs.shape[1] - 1))


def _chain(F, X0: np.ndarray, P: np.ndarray) -> np.ndarray:
    """``F`` (one interval, ``(x0, p) -> xf (nx, per)``) mapped over the runs (columns of ``X0``, (nx, R))
    and chained over the intervals (columns of ``P``): states (R, N * per + 1, nx)."""
    nx, R = X0.shape
    n = P.shape[1]
    blocks = [X0.T[:, None, :]]
    X = X0.copy()
    if _is_rk4(F):
        mapped = _mapped(F, R)
        for k in range(n):
            (xf,) = call(mapped, X, P[:, k])  # (nx, R * per)
            per = xf.shape[1] // R
            xs = xf.reshape(nx, R, per).transpose(1, 2, 0)
            blocks.append(xs)
            X = np.ascontiguousarray(xs[:, -1, :].T)
    else:
        per = F.size2_out(0)
        for k in range(n):
            xs = np.stack([_cvodes_interval(F, X[:, r], P[:, k], per) for r in range(R)])
            blocks.append(xs)
            X = np.ascontiguousarray(xs[:, -1, :].T)
    with np.errstate(invalid="ignore", over="ignore"):
        return np.concatenate(blocks, axis=1)


def _cvodes_interval(F, x0: np.ndarray, p: np.ndarray, per: int) -> np.ndarray:
    """One CVODES interval of one run, (per, nx); NaN where it cannot go on (a diverged run, or one
    already NaN), so that run is reported as diverged and the others go on."""
    if not np.all(np.isfinite(x0)):
        return np.full((per, len(x0)), np.nan)
    try:
        return np.array(F(x0=x0, p=p)["xf"], dtype=float).T
    except RuntimeError:
        return np.full((per, len(x0)), np.nan)


def _final_errors(sim: np.ndarray, x_T: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore", over="ignore"):
        err = np.max(np.abs(sim[:, -1, :] - x_T[None, :]), axis=1)
    return np.where(np.isfinite(err), err, np.inf)


def _closed(ode, nx: int, nu: int, lp: _Loop, X0: np.ndarray, P: np.ndarray, x_T: np.ndarray, tol: float):
    """The closed-loop runs, step doubled: ``(states (R, N per + 1, nx), substeps (0: CVODES), method)``."""
    M = RK4_SUBSTEPS
    F = closed_loop_integrator(ode, nx, nu, lp.degree, CLOSED_LOOP_PER, M, lp.loop)
    coarse = _chain(F, X0, P)
    while 2 * M <= RK4_MAX_SUBSTEPS:
        M *= 2
        F = closed_loop_integrator(ode, nx, nu, lp.degree, CLOSED_LOOP_PER, M, lp.loop)
        fine = _chain(F, X0, P)
        with np.errstate(invalid="ignore", over="ignore"):
            est = np.max(np.abs(fine[:, -1, :] - coarse[:, -1, :]), axis=1) / 15.0
        err = _final_errors(fine, x_T)
        bound_ = np.maximum(max(SIM_ATOL, CLOSED_LOOP_TOL_SHARE * tol), SIM_RTOL * err)
        if np.all(np.isfinite(fine)) and np.all(est <= bound_):
            return fine, M, f"RK4, {M} steps per half interval"
        coarse = fine
    F = _interval_integrator(ode, nx, nu, lp.degree, CLOSED_LOOP_PER, 0, lp.loop)
    return _chain(F, X0, P), 0, "CVODES"


def _open(bound: Bound, ode, lp: _Loop, X0: np.ndarray, P_open: np.ndarray, substeps: int) -> np.ndarray:
    """The same starts with the returned efforts alone (RK4 at the closed loop's step: reported, never judged)."""
    model = bound.model
    F = _interval_integrator(ode, model.nx, model.nu, lp.degree, CLOSED_LOOP_PER, substeps or RK4_MAX_SUBSTEPS)
    return _chain(F, X0, P_open)


@dataclass
class Simulated:
    """The closed-loop runs of :func:`simulate_runs` at :func:`_output_times` ``t`` (N * per + 1,).

    Attributes:
        starts: the runs' starts (:func:`starts`).
        t: the output times, s.
        x_ref, tau_ref: the returned trajectory there, (m, nx) and (m, nu).
        closed: each run's states with the feedback, (R, m, nx) (NaN after a divergence).
        efforts: each run's applied, saturated efforts, (R, m, nu).
        opened: each run's states with the returned efforts alone, (R, m, nx), or ``None``.
        x_T: the returned final state, (nx,).
        methods: how the runs were integrated (one entry per model).
    """

    starts: list[Start]
    t: np.ndarray
    x_ref: np.ndarray
    tau_ref: np.ndarray
    closed: np.ndarray
    efforts: np.ndarray
    opened: np.ndarray | None
    x_T: np.ndarray
    methods: list[str]


def simulate_runs(bound: Bound, fn: TimeFunction, gains: Gains, open_loop: bool = True) -> Simulated:
    """Simulate the returned feedback (and, with ``open_loop``, the returned efforts alone) from every
    start of ``feedback.starts``, with the planned and the mismatched model.

    Args:
        bound: the problem bound to its model, with ``[feedback]``.
        fn: the answer's time function (its own polynomials).
        gains: the returned gains (their polynomials are what is simulated).
        open_loop: also simulate each start without feedback.
    """
    fb, model = bound.feedback, bound.model
    nx, nu = model.nx, model.nu
    lp = _loop_parameters(bound, fn, gains)
    x_T = np.concatenate(list(fn.evaluate(np.array([fn.final_time]))[:2]), axis=1)[0] if model.mechanical \
        else fn.evaluate(np.array([fn.final_time]))[0][0]
    t0 = np.array([0.0])
    x_0 = (np.concatenate([fn.evaluate(t0)[0][0], fn.evaluate(t0)[1][0]]) if model.mechanical
           else fn.evaluate(t0)[0][0])
    runs = starts(bound)
    t = _output_times(lp.breaks)
    closed = np.zeros((len(runs), len(t), nx))
    opened = np.zeros((len(runs), len(t), nx)) if open_loop else None
    methods = []
    for mismatched in (False, True):
        index = [i for i, s in enumerate(runs) if s.mismatched == mismatched]
        if not index:
            continue
        if mismatched:
            ode, params = _mismatched_model(bound)
        else:
            ode, params = model.f_ode, np.asarray(model.param_values, dtype=float)
        P_open = lp.P_open.copy()
        if len(params):
            P_open[-len(params):, :] = params[:, None]
        P = np.vstack([P_open, lp.P_tail])
        X0 = np.stack([x_0 + runs[i].dx0 for i in index], axis=1)
        sim, substeps, how = _closed(ode, nx, nu, lp, X0, P, x_T, fb.tol)
        methods.append(how)
        closed[index] = sim
        if opened is not None:
            opened[index] = _open(bound, ode, lp, X0, P_open, substeps)
    q, qd, _, tau = fn.evaluate(t)
    x_ref = np.hstack([q, qd]) if model.mechanical else q
    K = gains.at(t)
    lo, hi = np.asarray(bound.tau_min, dtype=float), np.asarray(bound.tau_max, dtype=float)
    with np.errstate(invalid="ignore", over="ignore"):
        efforts = np.clip(tau[None] - np.einsum("mab,rmb->rma", K, closed - x_ref[None]), lo, hi)
    return Simulated(runs, t, x_ref, tau, closed, efforts, opened, x_T, methods)


def closed_loop_check(bound: Bound, fn: TimeFunction, gains: Gains, open_loop: bool = True) -> ClosedLoop:
    """Simulate the returned feedback from every start of ``feedback.starts`` and judge it.

    Args:
        bound: the problem bound to its model, with ``[feedback]``.
        fn: the answer's time function (its own polynomials).
        gains: the returned gains (their polynomials are what is simulated).
        open_loop: also simulate each start without feedback, for comparison.

    Returns:
        The :class:`~planner.results.solution.ClosedLoop` (``passed``: every run ends within ``feedback.tol``).
    """
    fb, nu = bound.feedback, bound.model.nu
    sims = simulate_runs(bound, fn, gains, open_loop)
    out = ClosedLoop(tol=fb.tol, mismatch=mismatch_label(bound))
    lo, hi = np.asarray(bound.tau_min, dtype=float), np.asarray(bound.tau_max, dtype=float)
    efforts = np.zeros(nu)
    for i, start in enumerate(sims.starts):
        sim = sims.closed[i]
        run = ClosedLoopRun(label=start.label, start=[float(v) for v in start.dx0], mismatched=start.mismatched)
        if np.all(np.isfinite(sim)):
            dev = np.abs(sim - sims.x_ref)
            run.final_state_error = float(np.max(dev[-1]))
            run.max_state_deviation = float(np.max(dev))
            u = sims.efforts[i]
            run.max_effort = [float(v) for v in np.max(np.abs(u), axis=0)]
            at_limit = (np.isfinite(hi) & (u >= hi - 1e-12 * np.maximum(1, np.abs(hi)))) | (
                np.isfinite(lo) & (u <= lo + 1e-12 * np.maximum(1, np.abs(lo))))
            run.saturated = float(np.mean(np.any(at_limit, axis=1)))
            efforts = np.maximum(efforts, np.max(np.abs(u), axis=0))
        if sims.opened is not None:
            err = _final_errors(sims.opened[i][None], sims.x_T)[0]
            run.open_loop_final_state_error = float(err) if np.isfinite(err) else None
        out.runs.append(run)
    finals = [r.final_state_error for r in out.runs]
    if any(f is None for f in finals):
        out.worst_run = next(r.label for r in out.runs if r.final_state_error is None)
        out.notes.append(f"the closed loop diverged from start {out.worst_run}")
    else:
        worst = int(np.argmax(finals))
        out.worst_final_state_error, out.worst_run = float(finals[worst]), out.runs[worst].label
    if open_loop:
        opened = [r.open_loop_final_state_error for r in out.runs]
        out.open_loop_worst_final_state_error = (None if any(v is None for v in opened) else float(max(opened)))
        if out.open_loop_worst_final_state_error is None:
            out.notes.append("an open-loop run (no feedback) diverged")
    out.max_effort = [float(v) for v in efforts]
    out.method = "; ".join(dict.fromkeys(sims.methods))
    out.passed = out.worst_final_state_error is not None and out.worst_final_state_error <= fb.tol
    if not out.passed and out.worst_final_state_error is not None:
        out.notes.append(f"the closed loop from {out.worst_run} ends {out.worst_final_state_error:.3g} from the final "
                         f"state, above feedback.tol = {fb.tol:g}")
    return out


def run_traces(bound: Bound, fn: TimeFunction, gains: Gains) -> list[RunTrace]:
    """The closed-loop runs as curves for :func:`planner.results.plots.plot_solution` (``collocate plot
    --closed-loop``): each run's positions, velocities and applied efforts at its output times."""
    sims = simulate_runs(bound, fn, gains, open_loop=False)
    model = bound.model
    nq = model.nq if model.mechanical else model.nx
    out = []
    for i, start in enumerate(sims.starts):
        x = sims.closed[i]
        qd = x[:, nq:] if model.mechanical else np.zeros((len(sims.t), 0))
        out.append(RunTrace(start.label, sims.t, x[:, :nq], qd, sims.efforts[i]))
    return out


def _output_times(breaks: np.ndarray) -> np.ndarray:
    """The runs' output times: 0, then each interval's middle and end, shape (N * CLOSED_LOOP_PER + 1,)."""
    s = np.arange(1, CLOSED_LOOP_PER + 1) / CLOSED_LOOP_PER
    inner = (breaks[:-1, None] + np.diff(breaks)[:, None] * s[None, :]).ravel()
    return np.concatenate([[breaks[0]], inner])


def with_feedback(bound: Bound, solution: Solution, fn: TimeFunction | None = None) -> Solution:
    """The answer with its gains and, with ``feedback.check``, its closed-loop verification.

    Leaves the solution as it is without ``[feedback]`` or when the solve did not converge.
    ``passed`` then also needs ``closed_loop.passed``; a failure to compute the gains is a note
    and fails the verification.

    Args:
        bound: the problem bound to its model.
        solution: the answer (its trajectory sampled, its open-loop verification done).
        fn: the answer's time function; rebuilt by its method from the solution when ``None``.
    """
    if bound.feedback is None or not solution.ok or solution.trajectory is None:
        return solution
    from planner.feedback import lqr_gains
    from planner.problem.methods import get_method

    started = time.perf_counter()
    ver = solution.verification
    try:
        fn = fn if fn is not None else get_method(solution.method).rebuild(bound, solution)
        if fn is None:
            raise ValueError("the answer's time function cannot be rebuilt")
        solution.gains = lqr_gains(bound, fn, np.asarray(solution.trajectory.t, dtype=float))
        if bound.feedback.check:
            ver.closed_loop = closed_loop_check(bound, fn, solution.gains)
            ver.passed = bool(ver.passed and ver.closed_loop.passed)
            if not ver.closed_loop.passed:
                ver.notes.append("closed loop failed: " + "; ".join(ver.closed_loop.notes))
    except (ValueError, RuntimeError, ArithmeticError) as exc:
        ver.passed = False
        ver.notes.append(f"no feedback gains: {exc}")
    solution.stats.feedback_time = time.perf_counter() - started
    solution.stats.total_time += solution.stats.feedback_time
    return solution


def recheck(bound: Bound, solution: Solution, fn: TimeFunction) -> ClosedLoop | None:
    """The closed loop of a saved solution's own gains (``collocate check``), ``None`` without gains or ``[feedback]``."""
    if bound.feedback is None or solution.gains is None or not bound.feedback.check:
        return None
    return closed_loop_check(bound, fn, solution.gains)


__all__ = ["CLOSED_LOOP_PER", "CLOSED_LOOP_TOL_SHARE", "Start", "starts", "closed_loop_check", "simulate_runs",
           "Simulated", "run_traces", "with_feedback", "recheck", "mismatch_label"]
