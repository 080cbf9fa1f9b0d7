"""The baseline users write by hand: CasADi Opti, a Python loop, one ``subject_to`` per defect.

Hermite–Simpson (separated), explicit ODE ``xdot = f(x, u)`` (the same dynamics function as
collocate's), the same N, bounds, costs and tolerance.  Opti rebuilds its NLP on every solve.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from planner.problem import Bound


def solve_naive(bound: Bound, T_guess: float | None = None) -> dict:
    """Build and solve ``bound`` the naive way; returns timings, status, objective, final time."""
    pr = bound.problem
    model = bound.model
    N = pr.transcription.N
    nx, nu = model.nx, model.nu
    p = model.param_values
    started = time.perf_counter()
    opti = ca.Opti()
    X = opti.variable(nx, N + 1)
    U = opti.variable(nu, N + 1)
    Xm = opti.variable(nx, N)
    Um = opti.variable(nu, N)
    hz = pr.horizon
    if hz.T is not None:
        T = hz.T
    else:
        T = opti.variable()
        opti.subject_to(opti.bounded(hz.T_min, T, hz.T_max))
        opti.set_initial(T, T_guess or hz.guess())
    h = T / N

    def f(x, u):
        return model.f_ode(x, u, p)

    J = 0
    for k in range(N):
        fk, fk1, fm = f(X[:, k], U[:, k]), f(X[:, k + 1], U[:, k + 1]), f(Xm[:, k], Um[:, k])
        opti.subject_to(Xm[:, k] == (X[:, k] + X[:, k + 1]) / 2 + h / 8 * (fk - fk1))
        opti.subject_to(X[:, k + 1] == X[:, k] + h / 6 * (fk + 4 * fm + fk1))
        J = J + h / 6 * (ca.sumsqr(U[:, k]) + 4 * ca.sumsqr(Um[:, k]) + ca.sumsqr(U[:, k + 1]))
    J = pr.cost.effort * J + pr.cost.time * T
    for k in range(N + 1):
        for i in range(nu):
            if np.isfinite(bound.tau_max[i]):
                opti.subject_to(opti.bounded(bound.tau_min[i], U[i, k], bound.tau_max[i]))
                if k < N:
                    opti.subject_to(opti.bounded(bound.tau_min[i], Um[i, k], bound.tau_max[i]))
        for i in range(model.nq):
            if np.isfinite(bound.q_max[i]):
                opti.subject_to(opti.bounded(bound.q_min[i], X[i, k], bound.q_max[i]))
    for i in range(nx):
        if not np.isnan(bound.x0[i]):
            opti.subject_to(X[i, 0] == bound.x0[i])
        if not np.isnan(bound.xf[i]):
            opti.subject_to(X[i, N] == bound.xf[i])
    x0 = np.nan_to_num(bound.x0)
    xf = np.nan_to_num(bound.xf)
    for k in range(N + 1):
        opti.set_initial(X[:, k], x0 + (xf - x0) * k / N)
    opti.minimize(J)
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes", "tol": pr.solver.tol,
                                                "max_iter": pr.solver.max_iter})
    built = time.perf_counter()
    try:
        sol = opti.solve()
        ok = True
        stats = sol.stats()
        objective = float(sol.value(J))
        T_out = float(sol.value(T)) if not isinstance(T, float) else T
    except RuntimeError:
        ok = False
        stats = opti.stats()
        objective = float("nan")
        T_out = float("nan")
    done = time.perf_counter()
    return {"build": built - started, "solve": done - built, "total": done - started, "ok": ok,
            "status": stats.get("return_status", "?"), "iterations": stats.get("iter_count"),
            "objective": objective, "T": T_out}
