"""Where a collocation solve starts: a given guess, a warm start, the coarse mesh, or a straight line."""

from __future__ import annotations

import numpy as np

from planner.collocation.setup import Setup, state_box
from planner.nlp import CompiledNLP
from planner.problem import Bound
from planner.trajectory import TimeFunction


def _fill_nan(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.where(np.isnan(a), np.where(np.isnan(b), 0.0, b), a)
    b = np.where(np.isnan(b), a, b)
    return a, b


def linear_arrays(bound: Bound, nlp: CompiledNLP, mesh: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The straight line between the boundary states on every grid point, with efforts that hold
    its inverse dynamics where the limits allow, and zero accelerations at the collocation points.

    ``mesh``: the interval fractions, shape (N,) (default: uniform)."""
    model, grid = bound.model, nlp.grid
    x0, xf = _fill_nan(bound.x0.copy(), bound.xf.copy())
    s = grid.times(mesh)
    X = x0[:, None] + (xf - x0)[:, None] * s[None, :]
    nq = model.nq
    Mf = len(grid.f_grid)
    U = np.zeros((model.nu, Mf))
    Z = np.zeros((nq, Mf))
    if model.kind == "mechanical":
        Xf = X[:, grid.f_grid]
        Q = model.inverse_dynamics_rows(Xf[:nq].T, Xf[nq:].T, Z.T).T
        U = np.linalg.lstsq(model.B, Q, rcond=None)[0]
        U = np.clip(U, bound.tau_min[:, None], bound.tau_max[:, None])
    lo, hi = state_box(bound)
    X = np.clip(X, lo[:, None], hi[:, None])
    return X, U, Z


def linear_guess(bound: Bound, nlp: CompiledNLP, T: float, mesh: np.ndarray | None = None) -> np.ndarray:
    """:func:`linear_arrays` over final time ``T``, packed."""
    X, U, Z = linear_arrays(bound, nlp, mesh)
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def shaped_guess(bound: Bound, nlp: CompiledNLP, T: float, amplitude: float, waves: int,
                 mesh: np.ndarray | None = None) -> np.ndarray:
    """The straight line plus a swing: ``q += amplitude * sign_j * sin(pi * waves * s)`` on each joint
    (signs alternating along the chain), its velocity consistent, packed; efforts as the line's.

    A pumping (energy-shaped) start for swing-ups: the straight line never leaves the bottom.
    """
    X, U, Z = linear_arrays(bound, nlp, mesh)
    if bound.model.kind == "mechanical":
        nq = bound.model.nq
        s = nlp.grid.times(mesh)
        signs = np.where(np.arange(nq) % 2 == 0, 1.0, -1.0)[:, None]
        X[:nq] += amplitude * signs * np.sin(np.pi * waves * s)[None, :]
        X[nq:] += amplitude * signs * (np.pi * waves / T) * np.cos(np.pi * waves * s)[None, :]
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
    X = np.vstack([q.T, (qd * scale).T]) if model.kind == "mechanical" else q.T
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
    if g.qd is not None and model.kind == "mechanical":
        X[model.nq:] = interp(g.qd)
    if g.tau is not None:
        U = interp(g.tau)[:, grid.f_grid]
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def guess_from_warm_start(setup: Setup, fn: TimeFunction) -> np.ndarray:
    """A previous solution's trajectory as this problem's start, its final time clipped to the bounds."""
    hz = setup.bound.problem.horizon
    T = float(np.clip(fn.final_time, *setup.T_bounds)) if hz.T is None else hz.T
    return guess_from_function(setup.bound, setup.nlp, fn, T, setup.mesh)


__all__ = ["linear_arrays", "linear_guess", "shaped_guess", "guess_from_function", "guess_from_problem", "guess_from_warm_start"]
