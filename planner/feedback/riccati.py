"""The Riccati differential equation integrated backward along a trajectory, and the gains fitted per interval.

On each interval of the trajectory's mesh, in local time ``s`` (``t = t_k + h_k s``), the cost-to-go
matrix obeys ``-dS/dt = Q + A^T S + S A - S B R^-1 B^T S`` with ``A(t), B(t)`` the model's
Jacobians at the returned state and effort polynomials, so it is integrated from ``s = 1`` back to
``s = 0`` by CVODES (BDF, relative and absolute tolerances :data:`RICCATI_RTOL` and
:data:`RICCATI_ATOL` on ``S / c``, ``c`` the weights' scale), one interval after the other from
``S(T) = Qf``: the same care as verification's forward integrations (an integrator call per
interval, its polynomials as parameters).  Only the upper triangle of ``S`` is integrated, so
``S`` stays exactly symmetric.

The gains ``K = R^-1 B^T S`` are sampled at the :data:`NODES` of each interval (the
Chebyshev–Lobatto points of degree 24) and fitted by one polynomial per interval, of degree 4, 6, 8
or 12 (the lowest whose error at the nodes it does not interpolate is within :data:`FIT_RTOL` of
max |K|): those polynomials are the returned gains, ``K(t)`` at any ``t``.
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np

from planner.feedback.linearize import StatePieces, jacobians

RICCATI_RTOL = 1e-12
RICCATI_ATOL = 1e-14
NODE_DEGREE = 24
NODES = 0.5 * (1.0 - np.cos(np.pi * np.arange(NODE_DEGREE + 1) / NODE_DEGREE))  # s in [0, 1], nested by halving
FIT_DEGREES = (4, 6, 8, 12)  # each divides NODE_DEGREE: its nodes are every (24 / degree)-th
FIT_RTOL = 1e-9


def _triangle(nx: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(nx)


def unpack(v: np.ndarray, nx: int) -> np.ndarray:
    """A symmetric matrix from its upper triangle (row-major), shape (..., nx, nx)."""
    iu = _triangle(nx)
    v = np.asarray(v, dtype=float)
    S = np.zeros(v.shape[:-1] + (nx, nx))
    S[..., iu[0], iu[1]] = v
    S[..., iu[1], iu[0]] = v
    return S


def pack(S: np.ndarray) -> np.ndarray:
    """The upper triangle (row-major) of symmetric matrices, shape (..., nx (nx + 1) / 2)."""
    iu = _triangle(S.shape[-1])
    return np.asarray(S, dtype=float)[..., iu[0], iu[1]]


@lru_cache(maxsize=16)
def riccati_integrator(ode: ca.Function, nx: int, nu: int, dx: int, du: int) -> ca.Function:
    """CVODES over one interval, backward: ``(x0 = S(s = 1) / c packed, p) -> xf``, the packed ``S / c``
    at ``s = NODES[-2], NODES[-3], ..., NODES[0]`` (columns).

    ``p = [vec(Xc) (nx (dx + 1)), vec(Uc) (nu (du + 1)), h, model parameters, vec(Q), vec(R^-1), c]``:
    the interval's state and effort polynomials in local time, its length, the weights and the scale.
    """
    jac = jacobians(ode)
    ntri = nx * (nx + 1) // 2
    v, sigma = ca.SX.sym("v", ntri), ca.SX.sym("sigma")
    Xc, Uc = ca.SX.sym("Xc", nx, dx + 1), ca.SX.sym("Uc", nu, du + 1)
    h = ca.SX.sym("h")
    p_model = ca.SX.sym("p_model", ode.size1_in(2))
    Q, Rinv = ca.SX.sym("Q", nx, nx), ca.SX.sym("Rinv", nu, nu)
    c = ca.SX.sym("c")
    s = 1 - sigma
    x = sum(Xc[:, k] * s**k for k in range(dx + 1))
    u = sum(Uc[:, k] * s**k for k in range(du + 1))
    A, B = jac(x, u, p_model)
    S = ca.SX(nx, nx)
    iu = _triangle(nx)
    for k, (i, j) in enumerate(zip(*iu)):
        S[int(i), int(j)] = v[k]
        S[int(j), int(i)] = v[k]
    dS = Q / c + A.T @ S + S @ A - c * (S @ B @ Rinv @ B.T @ S)
    rhs = ca.vertcat(*[h * dS[int(i), int(j)] for i, j in zip(*iu)])
    p = ca.vertcat(ca.vec(Xc), ca.vec(Uc), h, p_model, ca.vec(Q), ca.vec(Rinv), c)
    dae = {"x": v, "t": sigma, "p": p, "ode": rhs}
    return ca.integrator("riccati", "cvodes", dae, 0.0, NODES[1:].tolist(),
                         {"abstol": RICCATI_ATOL, "reltol": RICCATI_RTOL, "max_num_steps": 200000})


class Riccati(NamedTuple):
    """The backward Riccati solution at every interval's :data:`NODES`.

    Attributes:
        S: cost-to-go matrices, shape (N, len(NODES), nx, nx).
        K: gains ``R^-1 B^T S`` there, shape (N, len(NODES), nu, nx).
    """

    S: np.ndarray
    K: np.ndarray


def backward_riccati(ode: ca.Function, params: np.ndarray, pieces: StatePieces, Q: np.ndarray, R: np.ndarray,
                     Qf: np.ndarray) -> Riccati:
    """Integrate the Riccati equation from ``S(T) = Qf`` back to ``t = 0`` along ``pieces``.

    Args:
        ode: the model's ``xdot = ode(x, u, p)``; params: ``p``, shape (np,).
        pieces: the trajectory's state and effort polynomials.
        Q: (nx, nx) >= 0; R: (nu, nu) > 0; Qf: (nx, nx) >= 0.

    Raises:
        RuntimeError: CVODES failed on an interval (named in the message).
    """
    N, nx, nu = pieces.x.shape[0], pieces.x.shape[2], pieces.u.shape[2]
    dx, du = pieces.x.shape[1] - 1, pieces.u.shape[1] - 1
    F = riccati_integrator(ode, nx, nu, dx, du)
    c = float(max(1.0, np.max(np.abs(Q)), np.max(np.abs(Qf))))
    Rinv = np.linalg.inv(R)
    h = np.diff(pieces.breaks)
    fixed = np.concatenate([np.asarray(params, dtype=float), Q.T.ravel(), Rinv.T.ravel(), [c]])
    nodes = len(NODES)
    V = np.zeros((N, nodes, nx * (nx + 1) // 2))
    v = pack(0.5 * (Qf + Qf.T)) / c
    for k in range(N - 1, -1, -1):
        p = np.concatenate([pieces.x[k].ravel(), pieces.u[k].ravel(), [h[k]], fixed])  # vec of (n, d+1): column-major
        try:
            out = np.array(F(x0=v, p=p)["xf"], dtype=float)  # (ntri, nodes - 1): s = NODES[-2], ..., NODES[0]
        except RuntimeError as exc:
            raise RuntimeError(f"the Riccati integration failed on interval {k} "
                               f"[{pieces.breaks[k]:.4g}, {pieces.breaks[k + 1]:.4g}] s: {exc}") from None
        V[k, -1] = v
        V[k, : nodes - 1] = out[:, ::-1].T
        v = out[:, -1]
    S = unpack(V, nx) * c
    xs, us = pieces.states(NODES), pieces.efforts(NODES)
    jac = jacobians(ode).map(N * nodes)
    Bs = np.array(jac(xs.reshape(-1, nx).T, us.reshape(-1, nu).T, params)[1], dtype=float)  # (nx, nu * N * nodes)
    Bs = Bs.reshape(nx, N * nodes, nu).transpose(1, 0, 2).reshape(N, nodes, nx, nu)
    K = np.einsum("ab,nsxb,nsxy->nsay", Rinv, Bs, S)
    return Riccati(S, K)


class FittedGains(NamedTuple):
    """The gains as one polynomial per interval: ``coeffs`` (N, degree + 1, nu * nx), its degree, and
    its largest error at the nodes it does not interpolate, relative to max |K|."""

    coeffs: np.ndarray
    degree: int
    error: float


def fit_gains(K: np.ndarray) -> FittedGains:
    """Fit ``K`` (N, len(NODES), nu, nx) at the :data:`NODES` by one polynomial per interval.

    The lowest degree of :data:`FIT_DEGREES` whose interpolation of every ``NODE_DEGREE / degree``-th node
    meets the other nodes within :data:`FIT_RTOL` of max |K|; else the highest, with its error.
    """
    N, nodes, nu, nx = K.shape
    flat = K.reshape(N, nodes, nu * nx)
    scale = max(float(np.max(np.abs(flat))), np.finfo(float).tiny)
    best = None
    for degree in FIT_DEGREES:
        idx = np.arange(0, nodes, NODE_DEGREE // degree)
        V = NODES[idx, None] ** np.arange(degree + 1)[None, :]
        coeffs = np.linalg.solve(V, flat[:, idx, :].transpose(1, 0, 2).reshape(degree + 1, -1))
        coeffs = coeffs.reshape(degree + 1, N, nu * nx).transpose(1, 0, 2)
        fitted = np.einsum("sp,npd->nsd", NODES[:, None] ** np.arange(degree + 1)[None, :], coeffs)
        error = float(np.max(np.abs(fitted - flat))) / scale
        best = FittedGains(coeffs, degree, error)
        if error <= FIT_RTOL:
            break
    return best


__all__ = ["RICCATI_RTOL", "RICCATI_ATOL", "NODES", "FIT_DEGREES", "FIT_RTOL", "riccati_integrator", "backward_riccati",
           "fit_gains", "Riccati", "FittedGains", "pack", "unpack"]
