"""The time-invariant tail: the infinite-horizon LQR of the final state's equilibrium (``Qf = "lqr"``).

A swing-up that ends at an equilibrium (upright, at rest) hands over to a stabilizer at ``T``: the
constant gain of the infinite-horizon LQR of the dynamics linearized there.  Its cost-to-go
``x^T S x`` (``S`` from the algebraic Riccati equation ``A^T S + S A - S B R^-1 B^T S + Q = 0``,
solved by SciPy) is then the natural final weight of the finite-horizon problem: the time-varying
gains at ``T`` equal the stabilizer's.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

EQUILIBRIUM_RTOL = 1e-6  # |f(x_T, u_eq)| within this of max(1, |f(x_T, 0)|): the final state is an equilibrium


def equilibrium_input(ode, params: np.ndarray, x: np.ndarray, u: np.ndarray, jac) -> tuple[np.ndarray, float]:
    """The input nearest ``u`` that holds the state ``x`` still, and the state rate left there.

    One Gauss-Newton step from ``u`` on ``f(x, u) = 0`` (exact for a mechanical model, whose
    accelerations are affine in the efforts), so a trajectory ending with a holding effort slightly
    off still counts as ending at its equilibrium.

    Args:
        ode: ``xdot = ode(x, u, p)``; params: ``p``, shape (np,).
        x: the state, shape (nx,); u: the effort to start from, shape (nu,).
        jac: :func:`planner.feedback.linearize.jacobians` of ``ode``.

    Returns:
        ``(u_eq (nu,), residual)``: ``residual = |f(x, u_eq)|_inf / max(1, |f(x, 0)|_inf)``.
    """
    f = np.asarray(ode(x, u, params), dtype=float).ravel()
    B = np.asarray(jac(x, u, params)[1], dtype=float)
    u_eq = u - np.linalg.lstsq(B, f, rcond=None)[0]
    rest = np.asarray(ode(x, u_eq, params), dtype=float).ravel()
    scale = max(1.0, float(np.max(np.abs(np.asarray(ode(x, np.zeros_like(u), params), dtype=float)))))
    return u_eq, float(np.max(np.abs(rest))) / scale


class Tail(NamedTuple):
    """The infinite-horizon LQR at a state: cost-to-go ``S`` (nx, nx) and gain ``K`` (nu, nx)."""

    S: np.ndarray
    K: np.ndarray


def lqr_tail(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> Tail | None:
    """The stabilizing solution of the algebraic Riccati equation, or ``None`` when it has none.

    Args:
        A: (nx, nx), B: (nx, nu): the linearization; Q: (nx, nx) >= 0, R: (nu, nu) > 0.

    Returns:
        :class:`Tail`, or ``None`` when ``(A, B)`` is not stabilizable with these weights (SciPy
        fails, or ``A - B K`` keeps an eigenvalue with a non-negative real part).
    """
    from scipy.linalg import solve_continuous_are  # heavy import, only with feedback

    try:
        S = solve_continuous_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError):
        return None
    if not np.all(np.isfinite(S)):
        return None
    S = 0.5 * (S + S.T)
    K = np.linalg.solve(R, B.T @ S)
    if np.max(np.linalg.eigvals(A - B @ K).real) >= 0:
        return None
    return Tail(S, K)


__all__ = ["EQUILIBRIUM_RTOL", "equilibrium_input", "lqr_tail", "Tail"]
