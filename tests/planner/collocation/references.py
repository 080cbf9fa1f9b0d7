"""Reference problems and their solutions independent of any transcription, shared by the mesh
refinement tests (tests/planner/collocation/test_refine.py) and the refinement benchmark
(bench/bench_refine.py).

The references are computed here from the model's own forward dynamics with scipy (DOP853
shooting, a boundary-value solve of the maximum principle), never from a collocation NLP, so a
transcription error cannot hide in both the answer and its reference.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from scipy.integrate import solve_bvp, solve_ivp
from scipy.optimize import fsolve

from planner import bind, parse_problem

PI = math.pi


def double_integrator(method: str, N: int, tol: float | None) -> dict:
    """Double-integrator minimum time as problem data: a unit point mass, |u| <= 1 N, 1 m rest to
    rest, ``method`` on ``N`` intervals (odd N puts the switch at t = 1 s between knots), refined to
    ``tol`` if given.  The exact minimum time is 2 s (bang-bang, switch at 1 s)."""
    return dict(name="di", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": [1.0], "qd": [0.0]}, horizon={"T_min": 0.5, "T_max": 10.0, "T_guess": 3.0},
                limits={"tau_max": [1.0]}, cost={"time": 1.0},
                transcription={"method": method, "N": N, "tol": tol, "max_rounds": 10},
                solver={"tol": 1e-10}, output={"dt": 0.01})


def drake_acrobot(N: int) -> dict:
    """The Drake-benchmark acrobot as problem data (Drake's AcrobotPlant: Spong's parameters with
    b1 = b2 = 0.1; swing-up from hanging, T free in [2, 6] s, |u| <= 8 N m, cost int u^2 + T) on a
    fixed Hermite–Simpson mesh of ``N`` intervals (the same problem as bench/bench_drake.py's)."""
    return dict(name="acrobot", model={"name": "acrobot", "params": {"b1": 0.1, "b2": 0.1}},
                initial={"q": [-PI / 2, 0.0], "qd": [0.0, 0.0]}, final={"q": [PI / 2, 0.0], "qd": [0.0, 0.0]},
                horizon={"T_min": 2.0, "T_max": 6.0, "T_guess": 4.0}, limits={"tau_max": [8.0]},
                cost={"effort": 1.0, "time": 1.0}, transcription={"method": "hermite_simpson", "N": N, "tol": "off"},
                solver={"tol": 1e-8}, output={"dt": 0.01})


def arm_bang_bang(method: str, N: int, tol: float | None) -> dict:
    """The bang-bang minimum-time arm motion as problem data."""
    return dict(name="arm_bang_bang", model={"name": "arm2"}, initial={"q": [-PI / 2, 0.0], "qd": [0.0, 0.0]},
                final={"q": [0.0, PI / 2], "qd": [0.0, 0.0]}, horizon={"T_min": 0.1, "T_max": 5.0, "T_guess": 0.6},
                limits={"tau_max": [40.0, 40.0]}, cost={"time": 1.0},
                transcription={"method": method, "N": N, "tol": tol}, solver={"tol": 1e-10}, output={"dt": 0.01})


def shooting_minimum_time(data: dict, guess) -> np.ndarray:
    """The exact minimum time of :func:`arm_bang_bang` by shooting its switching structure.

    ``tau_1 = +40`` until ``t_2``, then -40; ``tau_2 = +40`` until ``t_1``, -40 until ``t_3``, +40
    to T.  Unknowns ``(t_1, t_2, t_3, T)``, equations: the rest state at the goal (4), integrated
    with scipy's DOP853 (tolerances 1e-12) on the model's forward dynamics, solved by Newton
    (``fsolve``) from ``guess``.  Independent of the transcription.

    Returns:
        ``(t_1, t_2, t_3, T)``, s.

    Raises:
        RuntimeError: the Newton iteration did not meet the goal to 1e-9.
    """
    bound = bind(parse_problem(data))
    model = bound.model

    def rhs(_, x, u):
        return np.asarray(model.f_ode(x, u, model.param_values), dtype=float).ravel()

    def miss(z):
        t1, t2, t3, T = z
        times = sorted({0.0, t1, t2, t3, T})
        x = np.array(bound.x0, dtype=float)
        for a, b in zip(times[:-1], times[1:]):
            mid = 0.5 * (a + b)
            u = np.array([40.0 if mid < t2 else -40.0, 40.0 if (mid < t1 or mid > t3) else -40.0])
            x = solve_ivp(rhs, (a, b), x, args=(u,), method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]
        return x - bound.xf

    z, _, ok, msg = fsolve(miss, np.asarray(guess, dtype=float), full_output=True, xtol=1e-13)
    if ok != 1 or np.max(np.abs(miss(z))) > 1e-9:
        raise RuntimeError(f"shooting did not converge: {msg}")
    return z


def pendulum_effort(N: int, tol: float | None, max_degree: int | None = None, degree: int = 3) -> dict:
    """A smooth problem: the pendulum (m = l = 1, b = 0.1) swung up from hanging to upright in
    T = 3 s, no torque limit, cost int u^2 (nothing saturates: an analytic optimum), Radau."""
    return dict(name="pendulum_effort", model={"name": "pendulum", "params": {"m": 1.0, "l": 1.0, "b": 0.1}},
                initial={"q": [-PI / 2], "qd": [0.0]}, final={"q": [PI / 2], "qd": [0.0]}, horizon={"T": 3.0},
                cost={"effort": 1.0},
                transcription={"method": "radau", "degree": degree, "N": N, "tol": tol, "max_degree": max_degree},
                solver={"tol": 1e-10}, output={"dt": 0.01})


def pmp_minimum_effort(data: dict, near) -> float:
    """The continuum optimum of a fixed-time ``int |u|^2`` problem with fixed end states, from the
    maximum principle, independent of the transcription.

    ``u* = -B(x)^T lam / 2`` (the dynamics are affine in u: ``B = df/du``), ``x' = f(x, u*)``,
    ``lam' = -dH/dx``, ``J' = |u*|^2``: the two-point boundary-value problem solved by scipy's
    ``solve_bvp`` (tolerance 1e-10) on the model's own forward dynamics (CasADi derivatives),
    started from the trajectory ``near`` (a Solution; the extremal it approximates) with costates
    from its efforts: ``lam_qd = -2 pinv(B_qd^T) u``, and for a mechanical model ``lam_q`` from the
    costate equation of ``qd``, ``lam_q = -lam_qd' - (df_qd/dqd)^T lam_qd``, to 1e-6; then its
    initial costate is corrected by shooting (DOP853, tolerances 1e-12, Newton on the end state).

    Returns:
        The optimal cost ``J(T)``.

    Raises:
        RuntimeError: the boundary-value solve did not converge.
    """
    bound = bind(parse_problem(data))
    model = bound.model
    nx, nu = model.nx, model.nu
    x, u, lam = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("lam", nx)
    f = model.f_ode(x, u, model.param_values)
    B = ca.jacobian(f, u)
    ustar = -0.5 * ca.mtimes(B.T, lam)
    fs = ca.substitute(f, u, ustar)
    H = ca.sumsqr(ustar) + ca.dot(lam, fs)
    rhs = ca.Function("pmp", [x, lam], [ca.vertcat(fs, -ca.gradient(H, x), ca.sumsqr(ustar))])
    mech = model.mechanical
    nq = model.nq if mech else 0
    lin = ca.Function("lin", [x, u], [B, ca.jacobian(f[nq:], x[nq:])])
    maps: dict = {}

    def ode(_, z):
        n = z.shape[1]
        if n not in maps:
            maps[n] = rhs.map(n)
        return np.array(maps[n](z[:nx], z[nx:2 * nx]))

    x0, xf = np.asarray(bound.x0, dtype=float), np.asarray(bound.xf, dtype=float)
    tr = near.trajectory
    t = np.asarray(tr.t, dtype=float)
    X = np.hstack([tr.q, tr.qd]).T if model.mechanical else np.asarray(tr.q, dtype=float).T
    U = np.asarray(tr.tau, dtype=float).T
    L = np.zeros_like(X)
    Jv = []
    for i in range(len(t)):
        Bi, Jv_i = (np.array(m) for m in lin(X[:, i], U[:, i]))
        L[nq:, i] = -2.0 * np.linalg.pinv(Bi[nq:].T) @ U[:, i]
        Jv.append(Jv_i)
    if mech:
        dL = np.gradient(L[nq:], t, axis=1)
        L[:nq] = np.column_stack([-dL[:, i] - Jv[i].T @ L[nq:, i] for i in range(len(t))])
    Jt = np.concatenate([[0.0], np.cumsum(0.5 * (np.sum(U[:, 1:] ** 2, 0) + np.sum(U[:, :-1] ** 2, 0)) * np.diff(t))])
    z0 = np.vstack([X, L, Jt[None, :]])

    def bc(a, b):
        return np.concatenate([a[:nx] - x0, b[:nx] - xf, [a[2 * nx]]])

    out = solve_bvp(ode, bc, t, z0, tol=1e-6, max_nodes=20000)
    if out.status != 0:
        raise RuntimeError(f"the boundary-value problem did not converge: {out.message}")

    def shoot(lam0):
        z = np.concatenate([x0, lam0, [0.0]])
        return solve_ivp(lambda _, z: np.array(rhs(z[:nx], z[nx:2 * nx])).ravel(), (t[0], t[-1]), z,
                         method="DOP853", rtol=1e-12, atol=1e-12).y[:, -1]

    lam0, _, ok, msg = fsolve(lambda l0: shoot(l0)[:nx] - xf, out.y[nx:2 * nx, 0], full_output=True, xtol=1e-13)
    end = shoot(lam0)
    if ok != 1 or np.max(np.abs(end[:nx] - xf)) > 1e-9:
        raise RuntimeError(f"shooting from the boundary-value solution did not meet the goal: {msg}")
    return float(end[2 * nx])
