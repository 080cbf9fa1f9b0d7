"""The checks on verification's dense grid: limits, the dynamics defect and its effort scale."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from planner.problem import Bound
from planner.problem.schema import DEFAULT_TOL
from planner.results.trajectory import TimeFunction
from planner.verify.grid import DENSE_PER_INTERVAL, _per_interval, dense_grid
from planner.verify.integrators import _library_for


LIMIT_RTOL = 1e-6  # a limit counts as held within LIMIT_RTOL * max(1, |limit|)


# The largest dynamics defect between collocation points, relative to the effort scale, that passes
# when refinement is off: the default transcription.tol, 0.1 % of an actuator's range (one value).
DEFAULT_DEFECT_TOL = DEFAULT_TOL


def limit_violations(bound: Bound, q, qd, qdd, tau) -> dict[str, float]:
    """Largest violation of each limit (0 where it holds), over rows of samples.

    Args:
        bound: the problem bound to its model.
        q, qd, qdd: shape (m, nq); tau: shape (m, nu).

    Returns:
        ``{limit name: largest excess beyond LIMIT_RTOL * max(1, |limit|)}``: ``tau_max``,
        ``tau_min``, ``q_max``, ``q_min`` and, for mechanical models, ``qd_max``, ``qdd_max``
        (both on the magnitude).
    """
    def over(values, limit, sign):
        lim = np.broadcast_to(limit, values.shape[1:])
        finite = np.isfinite(lim)
        if not finite.any() or values.shape[0] == 0:
            return 0.0
        excess = sign * (values[:, finite] - lim[finite])
        tol = LIMIT_RTOL * np.maximum(1.0, np.abs(lim[finite]))
        return float(max(0.0, np.max(excess - tol)))

    out = {
        "tau_max": over(tau, bound.tau_max, 1.0), "tau_min": over(tau, bound.tau_min, -1.0),
        "q_max": over(q, bound.q_max, 1.0), "q_min": over(q, bound.q_min, -1.0),
    }
    if bound.model.mechanical:
        out["qd_max"] = over(np.abs(qd), bound.qd_max, 1.0)
        out["qdd_max"] = over(np.abs(qdd), bound.qdd_max, 1.0)
    return out


def effort_scale(bound: Bound, tau: np.ndarray, forces: np.ndarray | None = None) -> np.ndarray:
    """The size of generalized force each joint's defect is measured against, shape (nq,).

    Per actuator: the larger finite magnitude of its limits, else the largest ``|tau|`` it applies.
    A joint driven by actuators (``B[j, a] != 0``) takes ``sum_a |B[j, a]| * scale_a``; an
    unactuated joint the largest actuated joint's scale.  Where that is 0 (no limit, no effort),
    the largest generalized force ``forces`` of the motion on that joint, else 1.

    Args:
        bound: the problem bound to a mechanical model.
        tau: efforts on the dense grid, shape (m, nu).
        forces: ``ID(q, qd, qdd)`` on the dense grid, shape (m, nq), for the last fallback.
    """
    lim = np.vstack([np.abs(bound.tau_max), np.abs(bound.tau_min)])
    lim = np.where(np.isfinite(lim), lim, np.nan)
    per_act = np.nanmax(np.where(np.isnan(lim).all(axis=0), np.inf, lim), axis=0)
    used = np.max(np.abs(tau), axis=0) if tau.size else np.zeros(bound.model.nu)
    per_act = np.where(np.isfinite(per_act), per_act, used)
    B = np.abs(np.asarray(bound.model.B, dtype=float))
    scale = B @ per_act
    actuated = B.any(axis=1)
    if actuated.any():
        scale = np.where(actuated, scale, np.max(scale[actuated]))
    if forces is not None and forces.size:
        scale = np.where(scale > 0, scale, np.max(np.abs(forces), axis=0))
    return np.where(scale > 0, scale, 1.0)


def defect_tolerance(bound: Bound) -> float:
    """``transcription.tol`` when refinement is on, else DEFAULT_DEFECT_TOL."""
    tol = bound.problem.transcription.refine_tol
    return tol if tol is not None else DEFAULT_DEFECT_TOL


@dataclass
class _Dense:
    """The returned trajectory on the dense grid and its defect."""

    t: np.ndarray
    x: np.ndarray            # (m, nx) state samples
    residual: np.ndarray     # (m, rows): dynamics residual per row (force units, or state rates)
    scale: np.ndarray        # (rows,): what each residual row is measured against
    per: int                 # dense points per interval

    def relative_defect_per_interval(self) -> np.ndarray:
        """Max of ``|residual| / scale`` over each interval's dense points ``[t_k, t_k+1)`` (the last
        interval also at T): each point is evaluated on its own interval's polynomial."""
        rel = np.max(np.abs(self.residual) / self.scale[None, :], axis=1)
        n = (len(self.t) - 1) // self.per
        out = rel[:-1].reshape(n, self.per).max(axis=1)
        out[-1] = max(out[-1], rel[-1])
        return out


def _dense(bound: Bound, fn: TimeFunction):
    model = bound.model
    t = dense_grid(fn)
    q, qd, qdd, tau = fn.evaluate(t)
    if model.mechanical:
        lib = _library_for(model, fn)
        forces = model.inverse_dynamics_rows(q, qd, qdd, mapped=lib["verify_id_rows"] if lib else None)
        residual = forces - tau @ np.asarray(model.B, dtype=float).T
        scale = effort_scale(bound, tau, forces)
        x = np.hstack([q, qd])
    else:
        rhs = np.array(model.f_ode.map(len(t))(q.T, tau.T, model.param_values), dtype=float).T
        residual = qd - rhs
        big = float(np.max(np.abs(rhs))) if rhs.size else 0.0
        scale = np.full(residual.shape[1], big if big > 0 else 1.0)
        x = q
    return _Dense(t, x, residual, scale, _per_interval(np.asarray(fn.breakpoints, dtype=float))), (q, qd, qdd, tau)


def polynomial_jerk(fn: TimeFunction, per: int = DENSE_PER_INTERVAL) -> np.ndarray | None:
    """Largest |d qdd/dt| per joint of a collocation trajectory, shape (nq,) (``None`` for others).

    Each interval's velocity polynomial is differentiated twice and evaluated at ``per + 1``
    points of its own closed interval, so both one-sided values at every mesh point count.
    """
    poly = getattr(fn, "qd_poly", None)
    if poly is None or not getattr(fn, "second_order", False):
        return None
    c = poly.coeffs  # (N, deg + 1, nq), in local time s
    for _ in range(2):
        c = c[:, 1:, :] * np.arange(1, c.shape[1])[None, :, None]
    if c.shape[1] == 0:
        return np.zeros(c.shape[2])
    s = np.linspace(0.0, 1.0, per + 1)
    vals = np.einsum("sp,npd->nsd", s[:, None] ** np.arange(c.shape[1])[None, :], c)
    h = np.diff(poly.breaks)[:, None, None]
    return np.max(np.abs(vals) / h**2, axis=(0, 1))


__all__ = ["LIMIT_RTOL", "DEFAULT_DEFECT_TOL", "limit_violations", "effort_scale", "defect_tolerance", "polynomial_jerk"]
