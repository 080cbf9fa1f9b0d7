"""The linearization the gains are computed on: the model's Jacobians, along the trajectory's polynomials."""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import casadi as ca
import numpy as np


@lru_cache(maxsize=32)
def jacobians(ode: ca.Function) -> ca.Function:
    """``(x (nx), u (nu), p) -> (A (nx, nx), B (nx, nu))``: the exact Jacobians of ``xdot = ode(x, u, p)``
    (CasADi's symbolic derivatives of the model's own ODE: forward dynamics for a mechanical model)."""
    x = ca.SX.sym("x", ode.size1_in(0))
    u = ca.SX.sym("u", ode.size1_in(1))
    p = ca.SX.sym("p", ode.size1_in(2))
    f = ode(x, u, p)
    return ca.Function("linearization", [x, u, p], [ca.jacobian(f, x), ca.jacobian(f, u)], ["x", "u", "p"], ["A", "B"])


class StatePieces(NamedTuple):
    """A trajectory's state and effort as polynomials in local time on each interval.

    Attributes:
        breaks: interval boundaries, s, shape (N + 1,).
        x: state coefficients (monomials in ``s = (t - breaks[k]) / h_k``, lowest power first),
            shape (N, dx + 1, nx): ``[q, qd]`` for a mechanical model, the state of an ODE model.
        u: effort coefficients, shape (N, du + 1, nu).
    """

    breaks: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def states(self, s: np.ndarray) -> np.ndarray:
        """The state at local times ``s`` on every interval, shape (N, len(s), nx)."""
        return _local(self.x, s)

    def efforts(self, s: np.ndarray) -> np.ndarray:
        """The effort at local times ``s`` on every interval, shape (N, len(s), nu)."""
        return _local(self.u, s)


def _local(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    s = np.atleast_1d(np.asarray(s, dtype=float))
    return np.einsum("sp,npd->nsd", s[:, None] ** np.arange(c.shape[1])[None, :], c)


def _pad(c: np.ndarray, degree: int) -> np.ndarray:
    out = np.zeros((c.shape[0], degree + 1, c.shape[2]))
    out[:, : c.shape[1], :] = c
    return out


def state_pieces(fn) -> StatePieces:
    """The state and effort polynomials of a time function with explicit pieces (a collocation answer).

    Args:
        fn: a :class:`planner.results.trajectory.CollocationTrajectory` (``q_poly``, ``qd_poly``,
            ``tau_poly`` on the same breaks; ``second_order`` False for an ODE model).

    Raises:
        ValueError: the time function has no such pieces (a retimed or sampled trajectory).
    """
    polys = [getattr(fn, key, None) for key in ("q_poly", "qd_poly", "tau_poly")]
    if any(p is None for p in polys):
        raise ValueError("feedback gains need the answer's own state and effort polynomials (a collocation answer)")
    q, qd, tau = polys
    breaks = np.asarray(q.breaks, dtype=float)
    if any(not np.array_equal(np.asarray(p.breaks, dtype=float), breaks) for p in (qd, tau)):
        raise ValueError("the state and effort polynomials have different breaks")
    if getattr(fn, "second_order", True):
        degree = max(q.coeffs.shape[1], qd.coeffs.shape[1]) - 1
        x = np.concatenate([_pad(q.coeffs, degree), _pad(qd.coeffs, degree)], axis=2)
    else:
        x = np.asarray(q.coeffs, dtype=float)
    return StatePieces(breaks, np.asarray(x, dtype=float), np.asarray(tau.coeffs, dtype=float))


__all__ = ["jacobians", "state_pieces", "StatePieces"]
