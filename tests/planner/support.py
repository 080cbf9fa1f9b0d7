"""Shared helpers of the planner tests: time functions built by hand from global polynomials (so every
expected number is known in closed form) and a bound point-mass problem."""

from __future__ import annotations

import numpy as np
from numpy.polynomial import Polynomial

from planner.problem import bind
from planner.results.trajectory import CollocationTrajectory, PiecewisePolynomial

BREAKS = np.linspace(0.0, 1.0, 9)  # h = 0.125


def local_coeffs(global_coeffs, breaks) -> np.ndarray:
    """Per-interval monomial coefficients in s = (t - t_k) / h_k of polynomials of t.

    Args:
        global_coeffs: one coefficient list (lowest power first) per output dimension.
        breaks: shape (N + 1,).

    Returns:
        (N, deg + 1, dim).
    """
    deg = max(len(c) for c in global_coeffs) - 1
    out = np.zeros((len(breaks) - 1, deg + 1, len(global_coeffs)))
    for k in range(len(breaks) - 1):
        sub = Polynomial([breaks[k], breaks[k + 1] - breaks[k]])
        for d, c in enumerate(global_coeffs):
            loc = Polynomial(c)(sub).coef
            out[k, : len(loc), d] = loc
    return out


def trajectory(breaks, q, qd, tau) -> CollocationTrajectory:
    """A second-order CollocationTrajectory from global polynomials (coefficient lists per joint)."""
    breaks = np.asarray(breaks, dtype=float)
    return CollocationTrajectory(float(breaks[-1]), breaks, "test", PiecewisePolynomial(breaks, local_coeffs(q, breaks)),
                                 PiecewisePolynomial(breaks, local_coeffs(qd, breaks)),
                                 PiecewisePolynomial(breaks, local_coeffs(tau, breaks)))


def point_mass(**extra):
    """A bound unit point mass, 0 to 1 m at rest in T = 1 s, cost effort; ``extra`` replaces whole sections."""
    pr = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
          "horizon": {"T": 1.0}, "cost": {"effort": 1.0}}
    pr.update(extra)
    return bind(pr)


def slow_iterations(monkeypatch, seconds: float = 0.02) -> None:
    """Make every IPOPT iteration of this process's solves last at least ``seconds`` (for the
    rest of the test): the deadline callback sleeps before it looks at the clock, so a solve of
    ``n`` iterations lasts at least ``n * seconds`` on any machine (the in-process counterpart of
    tests/service/slow_iterations.py)."""
    import time

    from planner.nlp.compiled import DeadlineCallback

    original = DeadlineCallback.eval

    def eval_slowly(self, arg):
        time.sleep(seconds)
        return original(self, arg)

    monkeypatch.setattr(DeadlineCallback, "eval", eval_slowly)
