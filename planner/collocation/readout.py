"""Reading an NLP solution back: knots, and the scheme's own piecewise polynomials through them."""

from __future__ import annotations

import numpy as np

from planner.nlp.compiled import CompiledNLP
from planner.nlp.layout import Grid
from planner.problem import Bound
from planner.results.solution import Knots
from planner.results.trajectory import CollocationTrajectory, PiecewisePolynomial, polynomial_from_basis
from planner.transcription import Scheme, get_scheme


def unpack(bound: Bound, nlp: CompiledNLP, w: np.ndarray, p: np.ndarray):
    """``(X, U, F, T)``: states on the grid, efforts and state derivatives at the collocation points, T."""
    lay = nlp.layout
    X = np.array(nlp.x_full(w, p))
    U = lay.view(w, "U")
    T = float(lay.view(w, "T")[0, 0])
    model = bound.model
    Mf = len(nlp.grid.f_grid)
    pm = model.param_values
    if model.mechanical:
        if "Z" in lay.blocks:
            A = lay.view(w, "Z")
        else:
            Xf = X[:, nlp.grid.f_grid]
            A = np.array(model.f_forward_dynamics.map(Mf)(Xf[: model.nq], Xf[model.nq:], U, pm))
        F = np.vstack([X[model.nq:, nlp.grid.f_grid], A])
    else:
        F = np.array(model.f_ode.map(Mf)(X[:, nlp.grid.f_grid], U, pm))
    return X, U, F, T


def time_function(bound: Bound, scheme: Scheme, breaks: np.ndarray, X: np.ndarray, U: np.ndarray,
                  F: np.ndarray) -> CollocationTrajectory:
    """The scheme's interpolation of a solution: states integrate the derivative polynomial.

    Args:
        breaks: the mesh points in seconds, shape (N + 1,), from 0 to T.
    """
    breaks = np.asarray(breaks, dtype=float)
    N = len(breaks) - 1
    T = float(breaks[-1])
    grid = Grid.make(scheme, N)
    h = np.diff(breaks)[:, None, None]
    fvals = np.stack([F[:, grid.f_idx[k]].T for k in range(N)])  # (N, s, nx)
    uvals = np.stack([U[:, grid.f_idx[k]].T for k in range(N)])  # (N, s, nu)
    xc = polynomial_from_basis(scheme.integrated_basis, fvals) * h  # (N, s+1, nx)
    xc[:, 0, :] += X[:, grid.state_idx[:, 0]].T
    uc = polynomial_from_basis(scheme.basis, uvals)
    model = bound.model
    mech = model.mechanical
    nq = model.nq
    q_poly = PiecewisePolynomial(breaks, xc[:, :, :nq])
    qd_poly = PiecewisePolynomial(breaks, xc[:, :, nq:]) if mech else q_poly
    return CollocationTrajectory(final_time=T, breakpoints=breaks, interpolation=scheme.interpolation,
                                 q_poly=q_poly, qd_poly=qd_poly, tau_poly=PiecewisePolynomial(breaks, uc),
                                 second_order=mech)


def knots_of(bound: Bound, scheme: Scheme, grid: Grid, X, U, F, T, fn: CollocationTrajectory,
             mesh: np.ndarray | None = None) -> Knots:
    """The solution's values at every grid point (``mesh``: the interval fractions, default uniform)."""
    t = grid.times(mesh) * T
    model = bound.model
    nq = model.nq
    M = grid.M
    tau = np.zeros((M, model.nu))
    acc = np.zeros((M, F.shape[0] - (nq if model.mechanical else 0)))
    tau[grid.f_grid] = U.T
    if model.mechanical:
        acc[grid.f_grid] = F[nq:].T
        qd = X[nq:].T
    else:
        acc = np.zeros((M, model.nq))
        qd = np.zeros((M, model.nq))
        qd[grid.f_grid] = F.T
    if not scheme.includes_start:  # Radau: the start is not a collocation point; extrapolate
        q0, qd0, qdd0, tau0 = fn.evaluate(np.array([0.0]))
        tau[0] = tau0[0]
        if model.mechanical:
            acc[0] = qdd0[0]
        else:
            qd[0] = qd0[0]
    starts = grid.state_idx[:, 0].tolist() + [M - 1]
    q = X[:nq].T
    return Knots(t=t, q=q, qd=qd, qdd=acc, tau=tau, interval_starts=starts, scheme=scheme.name)


def trajectory_from_knots(bound: Bound, knots: Knots) -> CollocationTrajectory:
    """Rebuild the exact collocation trajectory of saved knots."""
    scheme = get_scheme(knots.scheme)
    N = len(knots.interval_starts) - 1
    grid = Grid.make(scheme, N)
    model = bound.model
    q, qd, qdd, tau = (np.asarray(a, dtype=float) for a in (knots.q, knots.qd, knots.qdd, knots.tau))
    if model.mechanical:
        X = np.hstack([q, qd]).T
        F = np.hstack([qd, qdd]).T[:, grid.f_grid]
    else:
        X = q.T
        F = qd.T[:, grid.f_grid]
    U = tau.T[:, grid.f_grid]
    breaks = np.asarray(knots.t, dtype=float)[np.asarray(knots.interval_starts, dtype=int)]
    return time_function(bound, scheme, breaks, X, U, F)


__all__ = ["unpack", "time_function", "knots_of", "trajectory_from_knots"]
