"""Shared problems and independent references of the feedback tests.

The swing-ups are the shipped ones (the cart-pole on a smaller fixed mesh), each answer verified; the independent references (finite-difference Jacobians of the
model's forward dynamics, a backward Riccati integration by SciPy) share no code with
:mod:`planner.feedback`.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from planner.problem import load_problem
from tests.support import REPO

PERTURBATION = 0.05  # rad, on every joint together (the issue's +0.05 rad start)
TOL = 0.05           # the stated tolerance on the closed loop's final-state error (max over states)
FAR = 1.0            # the open loop from the same start ends farther than this


def acrobot_problem(**feedback) -> dict:
    """The shipped acrobot swing-up (|tau| <= 10 N m, HS refined to tol 1e-3) from N = 200, least effort
    in T = 5 s, with the issue's weights Q = diag(10, 10, 1, 1), R = 0.1; [feedback] as given."""
    pr = load_problem(REPO / "problems" / "acrobot_swingup.toml").to_data()
    pr["horizon"] = {"T": 5.0}
    pr["cost"] = {"effort": 1.0}
    pr["transcription"]["N"] = 200
    pr["feedback"] = {"Q": [10.0, 10.0, 1.0, 1.0], "R": 0.1, "starts": "positions", **feedback}
    return pr


def cartpole_problem(**feedback) -> dict:
    """The shipped cart-pole swing-up (T = 2 s, |u| <= 20 N), HS N = 60 without refinement."""
    pr = load_problem(REPO / "problems" / "cartpole_swingup.toml").to_data()
    pr["transcription"] = {"method": "hermite_simpson", "N": 60, "tol": "off"}
    pr["feedback"] = {"starts": "positions", **feedback}
    return pr


def fd_jacobians(ode, x: np.ndarray, u: np.ndarray, p: np.ndarray, step: float = 1e-3):
    """``A = df/dx``, ``B = df/du`` of ``xdot = ode(x, u, p)`` by fourth-order central differences of its
    values (truncation ~ step^4, rounding ~ 1e-16 / step: about 1e-12 relative, below the tolerances of
    the integrations that read them), all points in one call of the model's function."""
    nx, nu = len(x), len(u)
    n = nx + nu
    z = np.concatenate([x, u])
    d = step * np.maximum(1.0, np.abs(z))
    shifts = np.concatenate([np.diag(d) * c for c in (2.0, 1.0, -1.0, -2.0)], axis=1)  # (n, 4 n)
    Z = z[:, None] + shifts
    F = np.asarray(_mapped(ode, 4 * n)(Z[:nx], Z[nx:], p), dtype=float)  # (nx, 4 n)
    f2, f1, m1, m2 = (F[:, i * n:(i + 1) * n] for i in range(4))
    J = (-f2 + 8.0 * f1 - 8.0 * m1 + m2) / (12.0 * d[None, :])
    return J[:, :nx], J[:, nx:]


_MAPS: dict = {}


def _mapped(ode, n: int):
    key = (id(ode), n)
    if key not in _MAPS:
        _MAPS[key] = ode.map(n)
    return _MAPS[key]


def _local(coeffs: np.ndarray, k: int, s: float) -> np.ndarray:
    return (s ** np.arange(coeffs.shape[1])) @ coeffs[k]


def reference_gains(solution, ode, params, Q, R, Qf):
    """``K`` at every break and interval middle by SciPy's DOP853 (rtol 1e-11) backward, per interval, on
    the returned polynomials linearized by finite differences: ``(times (2N + 1,), K (2N + 1, nu, nx))``."""
    pc = solution.trajectory.pieces
    br = np.asarray(pc.breaks, dtype=float)
    cq, cqd, cu = (np.asarray(a, dtype=float) for a in (pc.q, pc.qd, pc.tau))
    nx = 2 * cq.shape[2]
    Rinv = np.linalg.inv(R)
    scale = max(1.0, float(np.max(np.abs(Qf))))

    def rhs(k):
        h = br[k + 1] - br[k]

        def f(t, v):
            s = (t - br[k]) / h
            x = np.concatenate([_local(cq, k, s), _local(cqd, k, s)])
            A, B = fd_jacobians(ode, x, _local(cu, k, s), params)
            S = v.reshape(nx, nx) * scale
            dS = -(Q + A.T @ S + S @ A - S @ B @ Rinv @ B.T @ S)
            return (0.5 * (dS + dS.T)).ravel() / scale
        return f

    def gain(k, s, S):
        x = np.concatenate([_local(cq, k, s), _local(cqd, k, s)])
        _, B = fd_jacobians(ode, x, _local(cu, k, s), params)
        return Rinv @ B.T @ S

    S = np.asarray(Qf, dtype=float)
    times, gains = [br[-1]], [gain(len(br) - 2, 1.0, S)]
    for k in range(len(br) - 2, -1, -1):
        mid = 0.5 * (br[k] + br[k + 1])
        sol = solve_ivp(rhs(k), (br[k + 1], br[k]), S.ravel() / scale, method="DOP853", t_eval=[mid, br[k]],
                        rtol=1e-11, atol=1e-13)
        assert sol.success, sol.message
        S_mid, S = (sol.y[:, j].reshape(nx, nx) * scale for j in range(2))
        times += [mid, br[k]]
        gains += [gain(k, 0.5, S_mid), gain(k, 0.0, S)]
    return np.array(times[::-1]), np.array(gains[::-1])


def simulate_closed_loop(solution, ode, params, x0, tau_min, tau_max, feedback: bool = True) -> np.ndarray:
    """The final state of ``u = sat(tau(t) - K(t) (x - x(t)))`` (or of ``tau(t)`` alone) from ``x0`` by
    SciPy's DOP853 (rtol 1e-10), interval by interval, with the solution's ``at`` and ``gain``."""
    br = np.asarray(solution.trajectory.pieces.breaks, dtype=float)
    x = np.asarray(x0, dtype=float)

    def f(t, xx):
        st = solution.at(t)
        u = st.tau.copy()
        if feedback:
            u = np.clip(u - solution.gain(t) @ (xx - np.concatenate([st.q, st.qd])), tau_min, tau_max)
        return np.asarray(ode(xx, u, params), dtype=float).ravel()

    for k in range(len(br) - 1):
        out = solve_ivp(f, (br[k], br[k + 1]), x, method="DOP853", rtol=1e-10, atol=1e-12)
        if not out.success:
            return np.full_like(x, np.nan)
        x = out.y[:, -1]
    return x
