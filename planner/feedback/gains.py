"""The gains of an answer: ``[feedback]``'s weights, the Riccati tail, the backward solve and the fit together."""

from __future__ import annotations

import numpy as np

from planner.feedback.linearize import jacobians, state_pieces
from planner.feedback.riccati import FIT_RTOL, NODE_DEGREE, RICCATI_RTOL, backward_riccati, fit_gains
from planner.feedback.tail import EQUILIBRIUM_RTOL, equilibrium_input, lqr_tail
from planner.problem import Bound
from planner.results.solution import Gains
from planner.results.trajectory import TimeFunction


def state_labels(model) -> list[str]:
    """The state each column of ``K`` multiplies: ``q_<joint>``..., ``qd_<joint>``... (an ODE model: its state names)."""
    if not model.mechanical:
        return list(model.state_names)
    return [f"q_{j}" for j in model.joint_names] + [f"qd_{j}" for j in model.joint_names]


def _final_weight(bound: Bound, pieces, jac, Q: np.ndarray, R: np.ndarray, notes: list[str]):
    """``(Qf (nx, nx), how, tail gain or None)`` for ``feedback.Qf``."""
    fb, model = bound.feedback, bound.model
    if not isinstance(fb.Qf, str):
        return np.diag(fb.Qf), "given", None
    if fb.Qf == "Q":
        return Q, "Q", None
    x_T = pieces.states(np.array([1.0]))[-1, 0]
    u_T = pieces.efforts(np.array([1.0]))[-1, 0]
    params = np.asarray(model.param_values, dtype=float)
    u_eq, residual = equilibrium_input(model.f_ode, params, x_T, u_T, jac)
    if residual > EQUILIBRIUM_RTOL:
        if fb.Qf == "auto":
            notes.append(f"Qf = Q: the final state is not an equilibrium (a state rate of {residual:.2g} remains "
                         "at the nearest holding effort), so no stabilizer takes over at T")
            return Q, "Q", None
        notes.append(f"Qf = \"lqr\" at a final state that is not an equilibrium (state rate {residual:.2g} at the "
                     "nearest holding effort): the linearization there is no stabilizer's")
    A, B = (np.asarray(m, dtype=float) for m in jac(x_T, u_eq, params))
    tail = lqr_tail(A, B, Q, R)
    if tail is None:
        notes.append(f"Qf = Q: the linearization at the final state is not stabilizable with these weights "
                     f"(feedback.Qf = {fb.Qf!r} asked for its infinite-horizon LQR cost-to-go)")
        return Q, "Q", None
    return tail.S, "lqr", tail.K


def lqr_gains(bound: Bound, fn: TimeFunction, t: np.ndarray) -> Gains:
    """The finite-horizon LQR gains along an answer, sampled at ``t`` and as polynomials per interval.

    Args:
        bound: the problem bound to its model, with ``[feedback]`` (``bound.feedback``).
        fn: the answer's time function (a collocation answer: its own polynomials, on its refined mesh).
        t: the sample times of the returned trajectory, s, shape (m,).

    Raises:
        ValueError: ``bound`` has no ``[feedback]``, or ``fn`` has no polynomial pieces.
        RuntimeError: the Riccati integration failed.
    """
    fb, model = bound.feedback, bound.model
    if fb is None:
        raise ValueError("the problem has no [feedback] section")
    pieces = state_pieces(fn)
    jac = jacobians(model.f_ode)
    Q, R = np.diag(fb.Q), np.diag(fb.R)
    notes: list[str] = []
    Qf, how, tail_K = _final_weight(bound, pieces, jac, Q, R, notes)
    params = np.asarray(model.param_values, dtype=float)
    ric = backward_riccati(model.f_ode, params, pieces, Q, R, Qf)
    fit = fit_gains(ric.K)
    if fit.error > FIT_RTOL:
        notes.append(f"the gains' polynomials of degree {fit.degree} miss the Riccati solution by {fit.error:.2g} of "
                     "max |K| between their nodes")
    nu, nx = model.nu, model.nx
    gains = Gains(t=np.asarray(t, dtype=float), K=np.zeros((len(t), nu, nx)), breaks=pieces.breaks, coeffs=fit.coeffs,
                  S0=ric.S[0, 0], Qf=Qf, Q=[float(v) for v in fb.Q], R=[float(v) for v in fb.R], qf=how,
                  tail_K=tail_K if tail_K is not None else np.zeros((0, 0)), state_names=state_labels(model),
                  input_names=list(model.actuator_names), fit_error=fit.error,
                  method=(f"Riccati equation backward per interval by CVODES (rtol {RICCATI_RTOL:g}), gains fitted "
                          f"at {NODE_DEGREE + 1} Chebyshev-Lobatto nodes by polynomials of degree {fit.degree}"),
                  notes=notes)
    gains.K = gains.at(np.asarray(t, dtype=float)) if len(t) else gains.K
    return gains


__all__ = ["lqr_gains", "state_labels"]
