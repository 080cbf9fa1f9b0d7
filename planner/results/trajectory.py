"""Time functions: a trajectory you can evaluate at any time, and sampling it at a rate.

Every method returns a :class:`TimeFunction`: collocation a :class:`PiecewisePolynomial` built
from the scheme's own interpolation, retiming its adapters.  Verification, sampling and plots only
use this interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from planner.results.piecewise import PiecewisePolynomial
from planner.results.solution import Pieces, Trajectory


class TimeFunction(Protocol):
    """A trajectory defined for every ``t`` in ``[0, final_time]``."""

    final_time: float
    breakpoints: np.ndarray  # times where the derivatives may jump (mesh points), including 0 and T
    interpolation: str

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(q, qd, qdd, tau)`` at times ``t`` (shape (m,)), each shape (m, n)."""


@dataclass
class CollocationTrajectory:
    """The trajectory a collocation scheme defines (see :mod:`planner.transcription.base`).

    ``q`` and ``qd`` are the scheme's state polynomials, ``qdd`` the derivative of ``qd``'s
    polynomial (the Lagrange polynomial of the accelerations at the points), ``tau`` the control
    polynomial.  For explicit-ODE models ``q`` is the state, ``qd`` its derivative polynomial.
    """

    final_time: float
    breakpoints: np.ndarray
    interpolation: str
    q_poly: PiecewisePolynomial
    qd_poly: PiecewisePolynomial
    tau_poly: PiecewisePolynomial
    second_order: bool = True

    def evaluate(self, t):
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.final_time)
        q = self.q_poly(t)
        if self.second_order:
            qd = self.qd_poly(t)
            qdd = self.qd_poly(t, 1)
        else:
            qd = self.q_poly(t, 1)
            qdd = self.q_poly(t, 2)
        return q, qd, qdd, self.tau_poly(t)

    def tau_pieces(self) -> tuple[np.ndarray, np.ndarray]:
        """The effort as polynomials in local time: ``(breaks, coeffs (N, deg + 1, nu))``."""
        return self.tau_poly.breaks, self.tau_poly.coeffs


@dataclass
class SampledTrajectory:
    """A time function rebuilt from samples (for saved solutions of any method).

    ``q`` is the cubic Hermite interpolant of (q, qd), ``qd`` that of (qd, qdd), ``qdd`` and
    ``tau`` are piecewise linear.
    """

    final_time: float
    breakpoints: np.ndarray
    interpolation: str
    samples: Trajectory

    @classmethod
    def from_samples(cls, traj: Trajectory) -> "SampledTrajectory":
        t = np.asarray(traj.t, dtype=float)
        return cls(float(t[-1]), t, "sampled: cubic Hermite positions and velocities, linear torques", traj)

    def evaluate(self, t):
        tr = self.samples
        ts = np.asarray(tr.t, dtype=float)
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.final_time)
        k = np.clip(np.searchsorted(ts, t, side="right") - 1, 0, len(ts) - 2)
        h = (ts[k + 1] - ts[k])[:, None]
        s = ((t - ts[k])[:, None]) / h
        q, qd, qdd, tau = (np.asarray(a, dtype=float) for a in (tr.q, tr.qd, tr.qdd, tr.tau))

        def hermite(y, dy):
            y0, y1, d0, d1 = y[k], y[k + 1], dy[k] * h, dy[k + 1] * h
            return ((2 * s**3 - 3 * s**2 + 1) * y0 + (s**3 - 2 * s**2 + s) * d0 + (-2 * s**3 + 3 * s**2) * y1
                    + (s**3 - s**2) * d1)

        def linear(y):
            return y[k] + s * (y[k + 1] - y[k])

        return hermite(q, qd), hermite(qd, qdd), linear(qdd), linear(tau)

    def tau_pieces(self) -> tuple[np.ndarray, np.ndarray]:
        """The effort as linear pieces between samples: ``(breaks, coeffs (m - 1, 2, nu))``."""
        tau = np.asarray(self.samples.tau, dtype=float)
        return self.breakpoints, np.stack([tau[:-1], tau[1:] - tau[:-1]], axis=1)


def sample_count(final_time: float, dt: float) -> int:
    """The most samples :func:`sample_times` returns for ``final_time`` at period ``dt`` (the count it checks)."""
    return int(np.floor(final_time / dt + 1e-9)) + 2


def sample_times(final_time: float, dt: float, max_samples: int = 200000) -> np.ndarray:
    """``0, dt, 2 dt, ...`` up to and always including ``final_time``.

    Raises:
        ValueError: the rate would give more than ``max_samples`` samples.
    """
    count = sample_count(final_time, dt)
    if count > max_samples:
        raise ValueError(f"output.dt = {dt} gives {count} samples over {final_time:.4g} s (max {max_samples})")
    n = count - 2
    t = np.arange(n + 1) * dt
    if final_time - t[-1] > 1e-9 * max(1.0, final_time):
        t = np.append(t, final_time)
    else:
        t[-1] = final_time
    return t


def pieces_of(fn: TimeFunction) -> Pieces | None:
    """The explicit piecewise polynomial of a time function, when it has one (collocation)."""
    if not isinstance(fn, CollocationTrajectory):
        return None
    polys = (fn.q_poly, fn.qd_poly, fn.tau_poly)
    if any(not np.array_equal(p.breaks, fn.q_poly.breaks) for p in polys):
        return None
    qd = fn.qd_poly if fn.second_order else fn.q_poly.derivative()
    return Pieces(breaks=fn.q_poly.breaks, q=fn.q_poly.coeffs, qd=qd.coeffs, qdd=qd.derivative().coeffs,
                  tau=fn.tau_poly.coeffs, source=f"the scheme's own polynomials ({fn.interpolation})")


@dataclass
class PiecewiseTrajectory:
    """A time function given by :class:`~planner.results.solution.Pieces` (e.g. read back from a Solution JSON)."""

    pieces: Pieces

    @property
    def final_time(self) -> float:
        return float(np.asarray(self.pieces.breaks)[-1])

    @property
    def breakpoints(self) -> np.ndarray:
        return np.asarray(self.pieces.breaks, dtype=float)

    @property
    def interpolation(self) -> str:
        return self.pieces.source

    def evaluate(self, t):
        return self.pieces.evaluate(t)


def column_labels(model) -> dict:
    """Names and SI units of a model's trajectory columns, as :class:`Trajectory` fields.

    Args:
        model: a :class:`planner.dynamics.Model`.

    Returns:
        ``{"joint_names": [...], "actuator_names": [...], "units": {"t": "s", "q": [...], ...}}``.
    """
    units = list(model.joint_units)
    return {"joint_names": list(model.joint_names), "actuator_names": list(model.actuator_names),
            "units": {"t": "s", "q": units, "qd": [f"{u}/s" if u else "" for u in units],
                      "qdd": [f"{u}/s^2" if u else "" for u in units], "tau": list(model.actuator_units)}}


def sample(fn: TimeFunction, dt: float, max_samples: int = 200000, model=None) -> Trajectory:
    """Sample a time function at period ``dt`` (the last sample is at ``final_time``).

    Args:
        fn: the time function.
        dt: sample period, s.
        max_samples: refuse more samples than this.
        model: the :class:`planner.dynamics.Model`, whose joint and actuator names and units label
            the columns (unlabelled without it).

    Returns:
        The samples, with ``pieces``: the function's own polynomial (collocation), or cubic Hermite
        pieces through the samples for a function without one, so ``Solution.at`` is defined.
    """
    t = sample_times(fn.final_time, dt, max_samples)
    q, qd, qdd, tau = fn.evaluate(t)
    pieces = pieces_of(fn)
    if pieces is None and len(t) >= 2:
        pieces = Pieces.from_samples(t, q, qd, qdd, tau)
    labels = column_labels(model) if model is not None else {}
    return Trajectory(t=t, q=q, qd=qd, qdd=qdd, tau=tau, interpolation=fn.interpolation, pieces=pieces, **labels)


def polynomial_from_basis(basis: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Coefficients of ``sum_j values[k, j] * basis_j`` per interval.

    Args:
        basis: (s, deg + 1) monomial coefficients of the basis polynomials.
        values: (N, s, dim) values multiplying each basis polynomial.

    Returns:
        (N, deg + 1, dim).
    """
    return np.einsum("jp,njd->npd", basis, values)


def integrate_poly(coeffs: np.ndarray) -> np.ndarray:
    """Antiderivative (zero at s = 0) of per-interval polynomials, shape (N, deg + 2, dim)."""
    N, p, d = coeffs.shape
    out = np.zeros((N, p + 1, d))
    out[:, 1:, :] = coeffs / np.arange(1, p + 1)[None, :, None]
    return out


__all__ = ["TimeFunction", "PiecewisePolynomial", "CollocationTrajectory", "SampledTrajectory", "PiecewiseTrajectory",
           "pieces_of", "column_labels", "sample",
           "sample_count", "sample_times", "polynomial_from_basis", "integrate_poly"]
