"""Forward simulations of a returned trajectory: each interval from its own start, and open loop."""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from planner.numeric import Repeated, call
from planner.problem import Bound
from planner.results.trajectory import TimeFunction
from planner.verify.dense import _Dense
from planner.verify.integrators import (RK4_MAX_SUBSTEPS, RK4_SUBSTEPS, _integrator, _interval_integrator, _is_rk4,
                                        _mapped)


@dataclass
class _Sims:
    final_error: float | None = None
    max_deviation: float | None = None
    local: np.ndarray | None = None
    ends: np.ndarray | None = None  # (n, nx): each interval's integrated end state
    note: str | None = None
    method: str | None = None  # how the local integration was made


SIM_ATOL = 1e-9


SIM_RTOL = 1e-3


def _open_loop(F: ca.Function, x0: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The interval integrator chained over every interval from ``x0``: states (n * per + 1, nx).

    A loop of calls with bound buffers (about 5 us each beyond the integration), not a CasADi
    ``mapaccum``: that one unrolls n calls into a graph, 7 ms to build for n = 100 in every fresh
    process and again for every new interval count.
    """
    x = np.asarray(x0, dtype=float).copy()
    n = P.shape[1]
    blocks = [x[None, :]]
    if not _is_rk4(F):  # CVODES, rarely used: one ordinary call per interval
        for k in range(n):
            xs = np.array(F(x0=x, p=P[:, k])["xf"]).T  # (per, nx)
            blocks.append(xs)
            x = xs[-1].copy()
        return np.vstack(blocks)
    step = Repeated(F)  # (x0, p) -> xf (nx, per), i.e. inputs (1, nx), (1, n_p) and output (per, nx)
    x_in, p_in, xs = step.inputs[0], step.inputs[1], step.outputs[0]
    Pt = np.ascontiguousarray(P.T)
    x_in[0] = x
    for k in range(n):
        p_in[0] = Pt[k]
        step.evaluate()
        blocks.append(xs.copy())
        x_in[0] = xs[-1]
    return np.vstack(blocks)


@dataclass
class _Local:
    """The local integrations of every interval and how they were made."""

    x: np.ndarray            # (nx, n, per) simulated states
    F: ca.Function           # the interval integrator used
    method: str


def _local(model, P: np.ndarray, starts: np.ndarray, ref: np.ndarray, degree: int, per: int) -> _Local:
    """Integrate every interval from its returned start state, accurate enough for what is measured.

    RK4 with step doubling (see RK4_SUBSTEPS); CVODES when the doubling does not settle.

    Args:
        P: interval parameters, shape (n_p, n); starts: (n, nx); ref: returned states (nx, n, per).
    """
    n = P.shape[1]

    def run(F):
        mapped = _mapped(F, n)
        if _is_rk4(F):
            (xf,) = call(mapped, starts.T, P)  # (nx, n * per)
        else:
            xf = np.array(mapped(x0=starts.T, p=P)["xf"])
        return xf.reshape(model.nx, n, per)

    M = RK4_SUBSTEPS
    F = _integrator(model, degree, per, M)
    coarse = run(F)
    while 2 * M <= RK4_MAX_SUBSTEPS:
        M *= 2
        F = _integrator(model, degree, per, M)
        fine = run(F)
        with np.errstate(invalid="ignore"):
            est = np.max(np.abs(fine - coarse), axis=(0, 2)) / 15.0  # per interval
            err = np.max(np.abs(fine - ref), axis=(0, 2))
        if np.all(np.isfinite(fine)) and np.all(est <= np.maximum(SIM_ATOL, SIM_RTOL * err)):
            return _Local(fine, F, f"RK4, {M} steps per dense point")
        coarse = fine
    F = _interval_integrator(model.f_ode, model.nx, model.nu, degree, per)
    return _Local(run(F), F, "CVODES")


def _simulate(bound: Bound, fn: TimeFunction, dense: _Dense) -> _Sims:
    """Local (per interval, from the returned state) and open-loop (whole horizon) integrations."""
    model = bound.model
    x_ref = dense.x
    pieces = getattr(fn, "tau_pieces", None)
    out = _Sims()
    try:
        if pieces is None:
            sim = _simulate_generic(model, fn, dense.t, x_ref[0])
            out.note = "no local state error: this time function has no effort pieces to integrate per interval"
        else:
            breaks, coeffs = pieces()
            n = len(breaks) - 1
            per = (len(dense.t) - 1) // n
            # one column per interval: vec of its (nu, deg + 1) coefficients, h, the model parameters
            P = np.vstack([coeffs.reshape(n, -1).T, np.diff(breaks)[None, :],
                           np.repeat(np.asarray(model.param_values, dtype=float)[:, None], n, axis=1)])
            starts = x_ref[:-1:per]  # (n, nx): the returned state at each interval's start
            ref = x_ref[1:].reshape(n, per, model.nx).transpose(2, 0, 1)
            local = _local(model, P, starts, ref, coeffs.shape[1] - 1, per)
            out.method = local.method
            out.local = np.max(np.abs(local.x - ref), axis=(0, 2))
            if not np.all(np.isfinite(out.local)):
                out.local = None
                out.note = "local integration failed (non-finite states)"
            else:
                out.ends = np.ascontiguousarray(local.x[:, :, -1].T)
            sim = _open_loop(local.F, x_ref[0], P)
    except Exception as exc:  # noqa: BLE001 - report, do not crash the solve
        out.note = f"forward simulation failed: {exc}"
        return out
    if sim.shape != x_ref.shape or not np.all(np.isfinite(sim)):
        out.note = "open-loop simulation diverged or stopped early (reported, not judged)"
        return out
    err = np.abs(sim - x_ref)
    out.final_error, out.max_deviation = float(np.max(err[-1])), float(np.max(err))
    return out


def _simulate_generic(model, fn: TimeFunction, t: np.ndarray, x0: np.ndarray) -> np.ndarray:
    from scipy.integrate import solve_ivp  # heavy import, only needed for time functions without pieces

    ode, p = model.f_ode, model.param_values

    def rhs(ti, xi):
        u = fn.evaluate(np.array([ti]))[3][0]
        return np.asarray(ode(xi, u, p), dtype=float).ravel()

    sol = solve_ivp(rhs, (0.0, fn.final_time), x0, method="DOP853", t_eval=t, rtol=1e-10, atol=1e-10)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y.T


__all__ = ["SIM_ATOL", "SIM_RTOL"]
