"""One check of a trajectory, applied alike to every tool's answer: is it a motion of the system?

Neither collocate's nor Drake's code is used: the three benchmark systems' equations are written
here again in numpy, in Drake's coordinates (angles from hanging straight down), and a tool hands
over only its own interpolants ``x(t)`` and ``u(t)`` and its interval boundaries.  Two measures:

- **dense defect**: on ``DENSE`` points inside every interval, the central difference of the tool's
  state interpolant against the equations of motion at the tool's state and input,
  ``|dx/dt - f(x, u)|`` per state, relative to ``max(1, max over the trajectory |f_i|)``; the
  largest over points and states.  This is what a controller tracking the trajectory meets: an
  acceleration the system cannot produce with the given effort.
- **one-interval error**: from the tool's state at each interval's start, the tool's input
  integrated over the interval with ``SUBSTEPS`` RK4 steps; the distance to the tool's state at the
  interval's end, per state relative to ``max(1, range of x_i)``; the largest over intervals.

An answer *passes* when both are within ``TOL`` (collocate's default verification tolerance is
the same number, measured its own way; this function is the referee for both tools).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

TOL = 1e-3
DENSE = 9      # points inside each interval
SUBSTEPS = 40  # RK4 steps per interval
G = 9.81


def pendulum(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Drake's PendulumPlant: point mass 1 kg at 0.5 m, damping 0.1; ``x = (theta, theta')``, (m, 2)."""
    m, l, b = 1.0, 0.5, 0.1  # noqa: E741 - the pendulum's length
    th, w = x[:, 0], x[:, 1]
    return np.column_stack((w, (u[:, 0] - b * w - m * G * l * np.sin(th)) / (m * l * l)))


def cartpole(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Kelly's cart-pole (cart 1 kg, pole 0.3 kg at 0.5 m); ``x = (cart, theta, cart', theta')``."""
    m1, m2, l = 1.0, 0.3, 0.5  # noqa: E741
    th, thd, f = x[:, 1], x[:, 3], u[:, 0]
    den = m1 + m2 * (1.0 - np.cos(th) ** 2)
    xdd = (l * m2 * np.sin(th) * thd ** 2 + f + m2 * G * np.cos(th) * np.sin(th)) / den
    thdd = -(l * m2 * np.cos(th) * np.sin(th) * thd ** 2 + f * np.cos(th) + (m1 + m2) * G * np.sin(th)) / (l * den)
    return np.column_stack((x[:, 2], x[:, 3], xdd, thdd))


def acrobot(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Spong's acrobot as Drake's AcrobotPlant (l1 = 1, lc1 = 0.5, lc2 = 1, Ic1 = 0.083, Ic2 = 0.33,
    unit masses, damping 0.1 on both joints), torque at the elbow; ``x = (th1, th2, th1', th2')``."""
    m1, m2, l1, lc1, lc2, ic1, ic2, b1, b2 = 1.0, 1.0, 1.0, 0.5, 1.0, 0.083, 0.33, 0.1, 0.1
    t1, t2, w1, w2 = x[:, 0], x[:, 1], x[:, 2], x[:, 3]
    i1, i2 = ic1 + m1 * lc1 ** 2, ic2 + m2 * lc2 ** 2
    c2, s2 = np.cos(t2), np.sin(t2)
    m11 = i1 + i2 + m2 * l1 ** 2 + 2 * m2 * l1 * lc2 * c2
    m12 = i2 + m2 * l1 * lc2 * c2
    m22 = np.full_like(t1, i2)
    h1 = -2 * m2 * l1 * lc2 * s2 * w1 * w2 - m2 * l1 * lc2 * s2 * w2 ** 2
    h2 = m2 * l1 * lc2 * s2 * w1 ** 2
    g1 = m1 * G * lc1 * np.sin(t1) + m2 * G * (l1 * np.sin(t1) + lc2 * np.sin(t1 + t2))
    g2 = m2 * G * lc2 * np.sin(t1 + t2)
    r1 = -h1 - g1 - b1 * w1
    r2 = u[:, 0] - h2 - g2 - b2 * w2
    det = m11 * m22 - m12 * m12
    return np.column_stack((w1, w2, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det))


SYSTEMS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "pendulum": pendulum, "cartpole": cartpole, "acrobot": acrobot}


@dataclass
class Check:
    """The two measures and the verdict (see the module docstring)."""

    dense_defect: float
    interval_error: float
    intervals: int

    @property
    def passed(self) -> bool:
        return bool(self.dense_defect <= TOL and self.interval_error <= TOL)

    def as_dict(self) -> dict:
        return {"dense_defect": self.dense_defect, "interval_error": self.interval_error,
                "intervals": self.intervals, "passed": self.passed}


def check(system: str, x_of: Callable[[np.ndarray], np.ndarray], u_of: Callable[[np.ndarray], np.ndarray],
          breaks: np.ndarray) -> Check:
    """Check a trajectory of ``system`` given by its interpolants.

    Args:
        system: a key of :data:`SYSTEMS`.
        x_of: times (m,) -> states (m, nx), in Drake's coordinates.
        u_of: times (m,) -> inputs (m, nu).
        breaks: the tool's interval boundaries, s, shape (N + 1,), increasing from 0 to T.
    """
    f = SYSTEMS[system]
    breaks = np.asarray(breaks, dtype=float)
    h = np.diff(breaks)
    inner = (np.arange(1, DENSE + 1) / (DENSE + 1))
    t = (breaks[:-1, None] + h[:, None] * inner[None, :]).ravel()
    eps = 1e-6 * np.repeat(h, DENSE)  # inside the interval: the interpolant is one polynomial there
    x = x_of(t)
    xdot = (x_of(t + eps) - x_of(t - eps)) / (2 * eps[:, None])
    fx = f(x, u_of(t))
    dense = float(np.max(np.abs(xdot - fx) / np.maximum(1.0, np.max(np.abs(fx), axis=0))))

    x0, x1 = x_of(breaks[:-1]), x_of(breaks[1:])
    scale = np.maximum(1.0, np.ptp(np.vstack((x0, x1)), axis=0))
    xs = x0.copy()
    dt = h / SUBSTEPS
    for k in range(SUBSTEPS):  # every interval at once
        ta = breaks[:-1] + k * dt
        k1 = f(xs, u_of(ta))
        k2 = f(xs + 0.5 * dt[:, None] * k1, u_of(ta + 0.5 * dt))
        k3 = f(xs + 0.5 * dt[:, None] * k2, u_of(ta + 0.5 * dt))
        k4 = f(xs + dt[:, None] * k3, u_of(ta + dt))
        xs = xs + dt[:, None] / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    interval = float(np.max(np.abs(xs - x1) / scale))
    return Check(dense, interval, len(h))


def collocate_interpolants(name: str, sol):
    """``x_of``, ``u_of`` and the breaks of a collocate Solution, in Drake's coordinates (collocate's
    angles are measured from the X axis, Drake's from hanging down: theta = q + pi/2 for the first
    angle of the pendulum and the acrobot and the cart-pole's pole; the acrobot's elbow is relative
    in both)."""
    shift = {"pendulum": [math.pi / 2], "acrobot": [math.pi / 2, 0.0], "cartpole": [0.0, math.pi / 2]}[name]

    def x_of(t):
        s = sol.at(np.asarray(t, dtype=float))
        return np.hstack((np.atleast_2d(s.q) + shift, np.atleast_2d(s.qd)))

    def u_of(t):
        s = sol.at(np.asarray(t, dtype=float))
        tau = np.atleast_2d(s.tau)
        if name == "acrobot" and tau.shape[1] == 2:  # a full-size effort vector: the elbow's
            tau = tau[:, 1:]
        elif name == "cartpole" and tau.shape[1] == 2:
            tau = tau[:, :1]
        return tau

    return x_of, u_of, np.asarray(sol.trajectory.pieces.breaks, dtype=float)


def drake_interpolants(dircol, result):
    """``x_of``, ``u_of`` and the breaks of a Drake DirectCollocation result (its cubic Hermite
    states and first-order-hold inputs, as Drake reconstructs them)."""
    xt, ut = dircol.ReconstructStateTrajectory(result), dircol.ReconstructInputTrajectory(result)

    def x_of(t):
        return np.asarray(xt.vector_values(np.atleast_1d(np.asarray(t, dtype=float)).tolist())).T

    def u_of(t):
        return np.asarray(ut.vector_values(np.atleast_1d(np.asarray(t, dtype=float)).tolist())).T

    return x_of, u_of, np.asarray(dircol.GetSampleTimes(result), dtype=float)
