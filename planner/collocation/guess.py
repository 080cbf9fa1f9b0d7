"""Where a collocation solve starts: a given guess, a warm start, the coarse mesh, a straight line or rest."""

from __future__ import annotations

import numpy as np

from planner.collocation.setup import Setup, state_box
from planner.nlp.compiled import CompiledNLP
from planner.problem import Bound
from planner.results.trajectory import TimeFunction


def _fill_nan(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.where(np.isnan(a), np.where(np.isnan(b), 0.0, b), a)
    b = np.where(np.isnan(b), a, b)
    return a, b


def linear_arrays(bound: Bound, nlp: CompiledNLP, mesh: np.ndarray | None = None, rest: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The straight line between the boundary states on every grid point, with efforts that hold
    its inverse dynamics where the limits allow, and zero accelerations at the collocation points.

    Args:
        mesh: the interval fractions, shape (N,) (default: uniform).
        rest: the system at rest instead: the initial positions on every grid point, zero
            velocities (an ODE model: its initial state), the efforts that hold that posture
            (zero where none is needed), so every dynamics defect is zero where the limits allow
            and only the final condition is violated.
    """
    model, grid = bound.model, nlp.grid
    x0, xf = _fill_nan(bound.x0.copy(), bound.xf.copy())
    s = grid.times(mesh)
    nq = model.nq
    if rest:
        X = np.repeat(x0[:, None], len(s), axis=1)
        if model.mechanical:
            X[nq:] = 0.0
    else:
        X = x0[:, None] + (xf - x0)[:, None] * s[None, :]
    Mf = len(grid.f_grid)
    U = np.zeros((model.nu, Mf))
    Z = np.zeros((nq, Mf))
    if model.mechanical:
        Xf = X[:, grid.f_grid]
        Q = model.inverse_dynamics_rows(Xf[:nq].T, Xf[nq:].T, Z.T).T
        U = np.linalg.lstsq(model.B, Q, rcond=None)[0]
        U = np.clip(U, bound.tau_min[:, None], bound.tau_max[:, None])
    lo, hi = state_box(bound)
    X = np.clip(X, lo[:, None], hi[:, None])
    return X, U, Z


def linear_guess(bound: Bound, nlp: CompiledNLP, T: float, mesh: np.ndarray | None = None,
                 rest: bool = False) -> np.ndarray:
    """:func:`linear_arrays` over final time ``T``, packed."""
    X, U, Z = linear_arrays(bound, nlp, mesh, rest)
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def built_start(bound: Bound, nlp: CompiledNLP, mesh: np.ndarray | None = None) -> np.ndarray:
    """The start a problem without a guess trajectory begins from (``initial_guess.start``): the
    straight line, or the system at rest, over the horizon's guess of T."""
    g = bound.problem.initial_guess
    return linear_guess(bound, nlp, bound.problem.horizon.guess(), mesh, rest=g is not None and g.start == "rest")


def modal_guess(bound: Bound, nlp: CompiledNLP, T: float, amplitudes: np.ndarray,
                mesh: np.ndarray | None = None) -> np.ndarray:
    """The straight line plus sine modes on each joint, over final time ``T``, packed.

    ``q_j(s) += sum_k amplitudes[j, k - 1] sin(k pi s)`` for s = t / T in [0, 1] (every mode is 0
    at both ends, so the boundary positions hold); velocities and accelerations are the motion's
    own (the boundary velocities are left to the solver's bounds), and the efforts are what the
    actuators would apply to follow it (the least-squares inverse dynamics, clipped to the
    limits).  A swing-up's local optima differ in how the joints pump; such paths reach them
    where the straight line never leaves the bottom.  An ODE model
    takes the straight line over ``T``.

    Args:
        amplitudes: shape (nq, M), in each joint's unit (rad or m).
        mesh: the interval fractions, shape (N,) (default: uniform).
    """
    X, U, Z = linear_arrays(bound, nlp, mesh)
    model = bound.model
    if model.mechanical:
        nq, grid = model.nq, nlp.grid
        a = np.asarray(amplitudes, dtype=float).reshape(nq, -1)
        k = np.pi * np.arange(1, a.shape[1] + 1)  # (M,) the modes' angular rates in s
        s = grid.times(mesh)
        line_rate = (X[:nq, -1] - X[:nq, 0]) / T  # the straight line's own velocity
        X[:nq] += a @ np.sin(np.outer(k, s))
        X[nq:] = line_rate[:, None] + (a * k[None, :] / T) @ np.cos(np.outer(k, s))
        sf = s[grid.f_grid]
        Xf = X[:, grid.f_grid]
        Z = -(a * (k[None, :] / T) ** 2) @ np.sin(np.outer(k, sf))
        Q = model.inverse_dynamics_rows(Xf[:nq].T, Xf[nq:].T, Z.T).T
        U = np.clip(np.linalg.lstsq(model.B, Q, rcond=None)[0], bound.tau_min[:, None], bound.tau_max[:, None])
        lo, hi = state_box(bound)
        X = np.clip(X, lo[:, None], hi[:, None])
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def guess_from_function(bound: Bound, nlp: CompiledNLP, fn: TimeFunction, T: float,
                        mesh: np.ndarray | None = None) -> np.ndarray:
    """A previous trajectory evaluated on this grid, its time axis stretched to ``T``, packed."""
    grid, model = nlp.grid, bound.model
    t_grid = grid.times(mesh)
    q, qd, qdd, tau = fn.evaluate(t_grid * fn.final_time)
    scale = fn.final_time / T
    X = np.vstack([q.T, (qd * scale).T]) if model.mechanical else q.T
    f = grid.f_grid
    return nlp.layout.pack(X=X, U=tau[f].T, Z=(qdd[f] * scale**2).T, T=[[T]])


def guess_from_problem(bound: Bound, nlp: CompiledNLP, mesh: np.ndarray | None = None) -> np.ndarray | None:
    """The problem's ``initial_guess`` trajectory interpolated on this grid (``None`` without one)."""
    g = bound.problem.initial_guess
    if g is None or g.t is None:
        return None
    t_src = np.asarray(g.t, dtype=float)
    T = g.T or float(t_src[-1])
    grid, model = nlp.grid, bound.model
    tg = grid.times(mesh) * T

    def interp(rows) -> np.ndarray:
        return np.array([np.interp(tg, t_src, col) for col in np.asarray(rows, dtype=float).T])

    X, U, Z = linear_arrays(bound, nlp, mesh)
    if g.q is not None:
        X[: model.nq] = interp(g.q)
    if g.qd is not None and model.mechanical:
        X[model.nq:] = interp(g.qd)
    if g.tau is not None:
        U = interp(g.tau)[:, grid.f_grid]
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def guess_from_warm_start(setup: Setup, fn: TimeFunction) -> np.ndarray:
    """A previous solution's trajectory as this problem's start, its final time clipped to the bounds."""
    hz = setup.bound.problem.horizon
    T = float(np.clip(fn.final_time, *setup.T_bounds)) if hz.T is None else hz.T
    return guess_from_function(setup.bound, setup.nlp, fn, T, setup.mesh)


__all__ = ["linear_arrays", "linear_guess", "built_start", "modal_guess", "guess_from_function", "guess_from_problem", "guess_from_warm_start"]
