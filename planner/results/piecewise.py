"""Piecewise polynomials in local time: the one evaluator behind every time function and ``Solution.at``.

On interval ``k`` of ``breaks`` (shape (N + 1,)), a quantity is ``sum_p c[k, p, :] * s**p`` with
``s = (t - breaks[k]) / h_k``; coefficients are monomial, lowest power first, shape (N, degree + 1,
dim).  This module depends on NumPy only, so the schema of a Solution and the time functions of
every method share it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class PiecewisePolynomial:
    """Polynomials in local time ``s = (t - t_k) / h_k`` on each interval.

    Attributes:
        breaks: interval boundaries, shape (N + 1,).
        coeffs: monomial coefficients in ``s``, lowest power first, shape (N, degree + 1, dim).
    """

    breaks: np.ndarray
    coeffs: np.ndarray

    def __call__(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Values (or time derivatives) at times ``t``, shape (m, dim)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, len(self.breaks) - 2)
        h = self.breaks[k + 1] - self.breaks[k]
        s = (t - self.breaks[k]) / h
        c = self.coeffs[k]  # (m, deg+1, dim)
        for _ in range(derivative):
            c = c[:, 1:, :] * np.arange(1, c.shape[1])[None, :, None]
        if c.shape[1] == 0:
            return np.zeros((len(t), self.coeffs.shape[2]))
        powers = s[:, None] ** np.arange(c.shape[1])[None, :]
        return np.einsum("mp,mpd->md", powers, c) / (h[:, None] ** derivative)

    def local(self, s: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Every interval's polynomial (or its time derivative) at the same local times ``s`` in
        [0, 1], each on its own interval (both one-sided values at a mesh point), shape (N, len(s), dim)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        c = self.coeffs
        for _ in range(derivative):
            c = c[:, 1:, :] * np.arange(1, c.shape[1])[None, :, None]
        if c.shape[1] == 0:
            return np.zeros((c.shape[0], len(s), self.coeffs.shape[2]))
        h = np.diff(self.breaks)[:, None, None]
        return np.einsum("sp,npd->nsd", s[:, None] ** np.arange(c.shape[1])[None, :], c) / h ** derivative

    def derivative(self) -> "PiecewisePolynomial":
        """The time derivative as its own piecewise polynomial (one degree lower, scaled by 1/h)."""
        h = np.diff(self.breaks)[:, None, None]
        c = self.coeffs[:, 1:, :] * np.arange(1, self.coeffs.shape[1])[None, :, None] / h
        if c.shape[1] == 0:
            c = np.zeros((self.coeffs.shape[0], 1, self.coeffs.shape[2]))
        return PiecewisePolynomial(self.breaks, c)


def hermite_coeffs(y: np.ndarray, dy: np.ndarray, breaks: np.ndarray) -> np.ndarray:
    """Cubic Hermite pieces through values ``y`` and time derivatives ``dy`` at ``breaks``.

    Args:
        y, dy: shape (m, dim) at the m = N + 1 breaks.
        breaks: shape (m,), strictly increasing.

    Returns:
        Coefficients, shape (N, 4, dim).
    """
    h = np.diff(breaks)[:, None]
    y0, y1, d0, d1 = y[:-1], y[1:], dy[:-1] * h, dy[1:] * h
    return np.stack([y0, d0, -3 * y0 - 2 * d0 + 3 * y1 - d1, 2 * y0 + d0 - 2 * y1 + d1], axis=1)


def linear_coeffs(y: np.ndarray) -> np.ndarray:
    """Linear pieces through values ``y`` (shape (N + 1, dim)): coefficients (N, 2, dim)."""
    return np.stack([y[:-1], y[1:] - y[:-1]], axis=1)


__all__ = ["PiecewisePolynomial", "hermite_coeffs", "linear_coeffs"]
