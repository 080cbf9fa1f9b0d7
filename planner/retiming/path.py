"""The geometric path toppra retimes: a joint-space cubic spline over its chord length.

The path of a ``method = "toppra"`` problem is the spline through ``path.waypoints`` (with
``initial.q`` and ``final.q`` joined on at the ends) or the straight line ``initial.q ->
final.q``; for ``collocation+toppra`` it is re-fitted to the collocation's trajectory.  This
module also holds the lazy toppra import (toppra imports matplotlib.pyplot at import time) and
the context that silences its logger.
"""

from __future__ import annotations

import logging
import math
from contextlib import contextmanager

import numpy as np
from scipy.interpolate import CubicSpline

from planner.errors import ProblemError
from planner.problem import Bound
from planner.results.trajectory import TimeFunction

from planner.retiming.common import require_given, rest_if_free

TANGENT_RTOL = 1e-8       # boundary velocities must be this parallel to the path's tangent
MIN_CHORD = 1e-12         # consecutive path points closer than this (joint-space norm) coincide
MIN_LENGTH = 1e-9         # shorter paths are refused (toppra's grid and the spline lose their meaning)
LIMIT_SAMPLES = 4001      # joint limits are checked at this many points along the path


def load_toppra():
    """Import toppra lazily (it imports matplotlib.pyplot at import time)."""
    import toppra
    import toppra.algorithm
    import toppra.constraint
    return toppra


@contextmanager
def quiet_toppra():
    """toppra logs expected failures (e.g. an uncontrollable path) as warnings; we report them."""
    log = logging.getLogger("toppra")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)


class JointPath:
    """A joint-space path ``p(s)``, ``s`` in ``[0, L]``, as a cubic spline (toppra's path interface).

    Attributes:
        kind: ``waypoints``, ``line`` or ``collocation`` (where it came from).
        s_knots: spline knots, shape (k,), strictly increasing, k >= 2.
        q_knots: joint values at the knots, shape (k, nq).
    """

    def __init__(self, s_knots: np.ndarray, q_knots: np.ndarray, kind: str) -> None:
        self.kind = kind
        self.s_knots = np.asarray(s_knots, dtype=float)
        self.q_knots = np.asarray(q_knots, dtype=float)
        self._spline = CubicSpline(self.s_knots, self.q_knots, bc_type="not-a-knot", axis=0)
        self._derivs = (self._spline, self._spline.derivative(1), self._spline.derivative(2))

    @classmethod
    def through(cls, points: np.ndarray, kind: str = "waypoints") -> "JointPath":
        """The not-a-knot cubic spline through ``points`` (k, nq) over chord length (a line for k = 2)."""
        points = np.asarray(points, dtype=float)
        chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
        return cls(np.concatenate([[0.0], np.cumsum(chords)]), points, kind)

    @classmethod
    def from_time_function(cls, fn: TimeFunction, per_interval: int = 8) -> "JointPath":
        """The geometric path of a trajectory: samples of ``q(t)`` re-fitted over their chord length.

        Samples where the motion stands still (zero chord) are dropped, so the path is regular
        even where the trajectory starts or ends at rest.

        Raises:
            ValueError: the trajectory does not move.
        """
        br = np.asarray(fn.breakpoints, dtype=float)
        s = np.linspace(0.0, 1.0, per_interval + 1)[:-1]
        t = np.append((br[:-1, None] + np.diff(br)[:, None] * s[None, :]).ravel(), fn.final_time)
        q = fn.evaluate(t)[0]
        chords = np.linalg.norm(np.diff(q, axis=0), axis=1)
        total = float(chords.sum())
        keep = np.concatenate([[True], chords > 1e-9 * max(total, 1e-12)])
        keep[-1] = True
        q = q[keep]
        chords = np.linalg.norm(np.diff(q, axis=0), axis=1)
        if q.shape[0] < 2 or chords.sum() <= 0:
            raise ValueError("the trajectory does not move: there is no path to retime")
        return cls(np.concatenate([[0.0], np.cumsum(chords)]), q, "collocation")

    def __call__(self, ss, order: int = 0) -> np.ndarray:
        scalar = np.ndim(ss) == 0
        out = self._derivs[order](np.atleast_1d(np.asarray(ss, dtype=float)))
        return out[0] if scalar else out

    @property
    def dof(self) -> int:
        """Number of joints."""
        return self.q_knots.shape[1]

    @property
    def length(self) -> float:
        """Path length ``L`` (chord length of the knots), joint-space units."""
        return float(self.s_knots[-1])

    @property
    def path_interval(self) -> np.ndarray:
        """``[0, L]``."""
        return np.array([0.0, self.length])

    @property
    def waypoints(self):
        """``(s_knots, q_knots)``."""
        return self.s_knots, self.q_knots


def as_toppra_path(path: JointPath):
    """Wrap a :class:`JointPath` in toppra's abstract path type (for toppra's own constraints)."""
    from toppra.interpolator import AbstractGeometricPath

    class _Path(AbstractGeometricPath):
        def __call__(self, ss, order=0):
            return path(ss, order)

        @property
        def dof(self):
            return path.dof

        @property
        def path_interval(self):
            return path.path_interval

        @property
        def waypoints(self):
            return path.waypoints

    return _Path()


def problem_path(bound: Bound) -> JointPath:
    """The path of a ``method = "toppra"`` problem: the waypoints, or the straight line.

    ``initial.q`` and ``final.q``, where given, are joined on at the ends when the waypoints do
    not already start / end there.

    Raises:
        ProblemError: no path can be formed (naming the field).
    """
    nq = bound.model.nq
    q0, qf = bound.x0[:nq], bound.xf[:nq]
    spec = bound.problem.path
    if spec is None or spec.waypoints is None:
        require_given(q0, "initial.q", "toppra retimes the straight line from initial.q to final.q "
                                       "(or give path.waypoints)")
        require_given(qf, "final.q", "toppra retimes the straight line from initial.q to final.q "
                                     "(or give path.waypoints)")
        points = np.vstack([q0, qf])
        kind = "line"
    else:
        points = np.asarray(spec.waypoints, dtype=float).reshape(-1, nq)
        if points.shape[0] == 0:
            raise ProblemError("path.waypoints", "is empty: give at least one point, or leave path.waypoints out "
                                                 "to retime the straight line from initial.q to final.q")
        if not np.isnan(q0).any() and not np.allclose(points[0], q0, rtol=0, atol=1e-12):
            points = np.vstack([q0, points])
        elif np.isnan(q0).any() and not np.all(np.isnan(q0) | np.isclose(points[0], q0, rtol=0, atol=1e-12)):
            raise ProblemError("path.waypoints[0]", "disagrees with the given entries of initial.q")
        if not np.isnan(qf).any() and not np.allclose(points[-1], qf, rtol=0, atol=1e-12):
            points = np.vstack([points, qf])
        elif np.isnan(qf).any() and not np.all(np.isnan(qf) | np.isclose(points[-1], qf, rtol=0, atol=1e-12)):
            raise ProblemError(f"path.waypoints[{len(spec.waypoints) - 1}]", "disagrees with the given entries of final.q")
        kind = "waypoints"
    field_name = "final.q" if kind == "line" else "path.waypoints"
    if points.shape[0] < 2:
        raise ProblemError(field_name, "the path is a single point (the waypoints, initial.q and final.q coincide): "
                                       "there is no motion to retime")
    with np.errstate(over="ignore", invalid="ignore"):
        chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
        length = float(np.sum(chords))
    if not math.isfinite(length):
        raise ProblemError(field_name, "the path points are too far apart for floating point (the path length "
                                       "overflows)")
    if np.any(chords <= MIN_CHORD):
        k = int(np.flatnonzero(chords <= MIN_CHORD)[0])
        raise ProblemError(field_name, f"consecutive path points coincide (points {k} and {k + 1} of the path "
                                       "through initial.q, the waypoints and final.q): the path has a zero-length "
                                       "piece")
    if length < MIN_LENGTH:
        raise ProblemError(field_name, f"the path is {length:.3g} long, shorter than the {MIN_LENGTH:g} (rad or m of "
                                       "joint space) toppra can time")
    return JointPath.through(points, kind)


def path_speed(v: np.ndarray, tangent: np.ndarray, field_name: str, strict: bool = True) -> float:
    """Path speed ``sd`` with ``v = sd * tangent``; the velocity must be along the tangent, forwards.

    Args:
        v: a boundary joint velocity, shape (nq,) (NaN entries: rest).
        tangent: the path's tangent ``p'(s)`` there, shape (nq,).
        field_name: the field ``v`` came from (for the error).
        strict: ``False`` projects onto the tangent instead (a path fitted to a trajectory).

    Raises:
        ProblemError: ``strict`` and ``v`` is not a forward multiple of the tangent.
    """
    v = rest_if_free(v)
    if not np.any(v):
        return 0.0
    sd = float(v @ tangent / (tangent @ tangent))
    if not strict:
        return max(sd, 0.0)
    if sd < 0 or np.max(np.abs(v - sd * tangent)) > TANGENT_RTOL * max(1.0, float(np.max(np.abs(v)))):
        raise ProblemError(field_name, f"toppra moves along the path, so a boundary velocity must point along "
                                       f"its tangent {np.array2string(tangent / np.linalg.norm(tangent), precision=4)} "
                                       "(forwards); give 0 for rest")
    return sd


def path_leaves_limits(bound: Bound, path: JointPath) -> str | None:
    """Why the path leaves the joint limits (no timing can fix that), or ``None`` when it stays inside."""
    if not (np.isfinite(bound.q_min).any() or np.isfinite(bound.q_max).any()):
        return None
    s = np.linspace(0.0, path.length, LIMIT_SAMPLES)
    q = path(s)
    over = np.maximum(q - bound.q_max, bound.q_min - q)
    i, j = np.unravel_index(np.argmax(over), over.shape)
    if over[i, j] <= 1e-9 * max(1.0, abs(q[i, j])):
        return None
    return (f"the path leaves the joint limits: q[{j}] = {q[i, j]:.6g} at s = {s[i]:.4g} of {path.length:.4g}, "
            f"outside [{bound.q_min[j]:.6g}, {bound.q_max[j]:.6g}]; no timing can fix a fixed path")


__all__ = ["JointPath", "as_toppra_path", "problem_path", "path_speed", "path_leaves_limits", "load_toppra",
           "quiet_toppra"]
