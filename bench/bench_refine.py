"""Mesh refinement (``transcription.tol``) and ``solver.starts``: accuracy, objective and time.

Run: ``python -m bench.bench_refine [--random 50] [--seeds 4] [--quick] [--hp-only]``.  Writes bench/results/refine.md.
Every solve is in this process with ``COLLOCATE_COMPILE=off`` (NLPs built in memory, no
background compiles competing for the cores), wall-clock seconds.

1. The Drake-benchmark acrobot (Spong's parameters, b1 = b2 = 0.1, T free in [2, 6] s,
   |u| <= 8 N m, cost int u^2 + T, Hermite–Simpson N = 100): the fixed mesh, refined to
   ``tol = 1e-3`` (the largest defect on the dense grid <= 0.1 % of the torque limit), and
   ``solver.starts = 8`` on top (and with ``--seeds`` other start sequences); against the best of
   ``--random`` random starts (random final time, smooth random joint paths, random efforts within
   the limit), each solved as one start of ``solver.starts`` is: the fixed mesh, then refined to
   the same tol (equal accuracy).
2. Double integrator minimum time (|u| <= 1, 1 m rest to rest, N = 21: the switch at t = 1 lies
   between knots), every scheme, fixed mesh and refined: the error in T (exact: 2).
3. A bang-bang minimum-time arm motion (arm2, |tau| <= 40 N m, rest to rest, no other cost), its
   exact minimum time by shooting (:func:`shooting_minimum_time`), Hermite–Simpson refined from
   N = 30 against the uniform mesh with the same final interval count.
4. hp against h-only (Radau, ``max_degree`` null against ``max_degree = degree``): a smooth
   swing-up against its maximum-principle optimum (:func:`pmp_minimum_effort`), the saturating
   pendulum_mintime, and the two bang-bang problems above: rounds, NLP variables, time.
5. Every shipped collocation problem: fixed mesh (tol removed) against tol = 1e-3: passed, time.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("COLLOCATE_COMPILE", "off")

from bench.report import RESULTS, write_result  # noqa: E402
from planner import bind, load_problem, parse_problem, solve  # noqa: E402 - after the compile mode

HP_HEADING = "## hp (Radau p-refinement) against h-only (max_degree = degree)"
PROBLEMS = Path(__file__).resolve().parent.parent / "problems"
PI = math.pi


def acrobot(tol: float | None = None, starts: int = 1, guess: dict | None = None, screen: int | None = None) -> dict:
    """The Drake-benchmark acrobot as problem data."""
    data = dict(name="acrobot_drake", model={"name": "acrobot", "params": {"b1": 0.1, "b2": 0.1}},
                initial={"q": [-PI / 2, 0.0], "qd": [0.0, 0.0]}, final={"q": [PI / 2, 0.0], "qd": [0.0, 0.0]},
                horizon={"T_min": 2.0, "T_max": 6.0, "T_guess": 4.0}, limits={"tau_max": [8.0]},
                cost={"effort": 1.0, "time": 1.0}, transcription={"method": "hermite_simpson", "N": 100, "tol": tol},
                solver={"tol": 1e-8, "starts": starts, "max_wall_time": 600}, output={"dt": 0.01})
    if guess is not None:
        data["initial_guess"] = guess
    if screen is not None:
        data["solver"]["screen"] = screen
    return data


def random_guess(rng: np.random.Generator) -> dict:
    """A random start: T uniform in [2, 6] s, joint paths the straight line plus three random
    sine modes (amplitudes up to pi), efforts uniform in the limits (smoothed)."""
    T = float(rng.uniform(2.0, 6.0))
    t = np.linspace(0.0, T, 101)
    s = t / T
    q0, qf = np.array([-PI / 2, 0.0]), np.array([PI / 2, 0.0])
    q = q0[None, :] + (qf - q0)[None, :] * s[:, None]
    qd = np.repeat(((qf - q0) / T)[None, :], len(t), axis=0)
    for k in (1, 2, 3):
        a = rng.uniform(-PI, PI, size=2) / k
        q += a[None, :] * np.sin(k * PI * s)[:, None]
        qd += a[None, :] * (k * PI / T) * np.cos(k * PI * s)[:, None]
    tau = np.convolve(rng.uniform(-8.0, 8.0, size=len(t)), np.ones(9) / 9, mode="same")[:, None]
    return {"t": t.tolist(), "T": T, "q": q.tolist(), "qd": qd.tolist(), "tau": tau.tolist()}


def _timed(data) -> tuple:
    started = time.perf_counter()
    sol = solve(data)
    return sol, time.perf_counter() - started


def _rounds(sol, degree: bool = False) -> str:
    return " -> ".join(f"{r.intervals}{f' x {r.degree}' if degree and r.degree else ''} ({r.max_defect:.1e})"
                       for r in sol.stats.rounds) or "-"


def acrobot_section(n_random: int, seeds: int = 1) -> list[str]:
    rows = ["| run | status | objective | T s | max defect / torque limit | passed | mesh rounds: N (defect) | "
            "iterations | time s |", "|---|---|---|---|---|---|---|---|---|"]
    runs = {}
    for label, data in (("fixed mesh N = 100", acrobot()), ("tol = 1e-3", acrobot(1e-3)),
                        ("tol = 1e-3, starts = 8, screen = 1", acrobot(1e-3, starts=8, screen=1)),
                        ("tol = 1e-3, starts = 8", acrobot(1e-3, starts=8))):
        sol, dt = _timed(data)
        runs[label] = (sol, dt)
        v = sol.verification
        rows.append(f"| {label} | {sol.status.value} | {sol.objective:.6g} | {sol.final_time:.4f} | "
                    f"{v.max_relative_defect:.2e} | {v.passed} | {_rounds(sol)} | {sol.stats.iterations} | {dt:.1f} |")
    best8 = runs["tol = 1e-3, starts = 8"][0]
    plain8 = runs["tol = 1e-3, starts = 8, screen = 1"][0]
    for label, sol in (("starts = 8, screen = 1", plain8), ("starts = 8 (screen = 4, the default)", best8)):
        rows += ["", f"{label}: " + ", ".join(f"{s.label}: {s.objective:.5g}" + ("*" if s.chosen else "")
                                              + ("" if s.passed else " (not passed)")
                                              for s in sol.stats.starts if s.objective is not None)]
    rows += [""]
    if seeds > 1:  # the same starts = 8 with other Halton sequences: how much the answer depends on the draw
        from planner.collocation import attempts
        own = attempts.START_SEED
        others = []
        try:
            for seed in range(1, seeds):
                attempts.START_SEED = seed
                sol, dt = _timed(acrobot(1e-3, starts=8))
                others.append((seed, sol, dt))
        finally:
            attempts.START_SEED = own
        rows += ["starts = 8 with other start seeds (planner.collocation.attempts.START_SEED; the shipped one is 0): "
                 + "; ".join(f"seed {seed}: {sol.objective:.6g}{'' if sol.verification.passed else ' (not passed)'}, "
                             f"{dt:.0f} s" for seed, sol, dt in others), ""]
    if n_random:
        rng = np.random.default_rng(11)
        refined, total = [], 0.0
        for _ in range(n_random):  # each random start solved as a start of solver.starts is: first mesh, then refined
            sol, dt = _timed(acrobot(1e-3, guess=random_guess(rng)))
            total += dt
            if sol.ok and sol.verification.passed:
                refined.append(sol.objective)
        best = min(refined) if refined else float("nan")
        gap = (best8.objective - best) / best
        rows += [f"{n_random} random starts, each refined to tol = 1e-3 (as every start of solver.starts is): "
                 f"{len(refined)} passed, objectives {min(refined):.5g} to {max(refined):.5g}, "
                 f"{sum(o <= 1.05 * best for o in refined)} within 5 % of the best; best verified objective "
                 f"{best:.6g}; {total:.0f} s in all.",
                 f"starts = 8 against that best: {100 * gap:+.2f} % ({'within' if gap <= 0.05 else 'NOT within'} 5 %); "
                 f"with screen = 1: {100 * (plain8.objective - best) / best:+.2f} %.",
                 ""]
        if seeds > 1:
            rows += ["Other start seeds against it: " + ", ".join(
                f"seed {seed} {100 * (sol.objective - best) / best:+.1f} %" for seed, sol, _ in others), ""]
    return rows


def _double_integrator(method: str, tol: float | None) -> dict:
    return dict(name="di", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": [1.0], "qd": [0.0]}, horizon={"T_min": 0.5, "T_max": 10.0, "T_guess": 3.0},
                limits={"tau_max": [1.0]}, cost={"time": 1.0},
                transcription={"method": method, "N": 21, "tol": tol, "max_rounds": 10},
                solver={"tol": 1e-10}, output={"dt": 0.01})


def double_integrator_section() -> list[str]:
    rows = ["| scheme | fixed: T - 2 | time s | tol = 1e-4: T - 2 | rounds (N each) | time s | tol = 1e-6: T - 2 | "
            "rounds | time s |", "|---|---|---|---|---|---|---|---|---|"]
    for method in ("trapezoidal", "hermite_simpson", "radau"):
        fixed, t0 = _timed(_double_integrator(method, None))
        r4, t4 = _timed(_double_integrator(method, 1e-4))
        r6, t6 = _timed(_double_integrator(method, 1e-6))
        rows.append(f"| {method} | {fixed.final_time - 2:.2e} | {t0:.2f} | {r4.final_time - 2:.2e} | "
                    f"{len(r4.stats.rounds)} ({', '.join(str(r.intervals) for r in r4.stats.rounds)}) | {t4:.2f} | "
                    f"{r6.final_time - 2:.2e} | {len(r6.stats.rounds)} | {t6:.2f} |")
    return rows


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
    from scipy.integrate import solve_ivp  # heavy, only here
    from scipy.optimize import fsolve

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
    import casadi as ca  # heavy, only here
    from scipy.integrate import solve_bvp, solve_ivp
    from scipy.optimize import fsolve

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


def hp_section() -> list[str]:
    """h-only (max_degree = degree) against hp (max_degree null) on smooth and bang-bang problems."""
    rows = ["| problem | tol | run | rounds: N x degree (defect) | NLP variables | objective (error) | time s |",
            "|---|---|---|---|---|---|---|"]
    ratios = []

    def run(label, tol, make, truth):
        got = {}
        for name, cap in (("h", "own"), ("hp", None)):
            best = None
            for _ in range(2):  # the minimum of two runs (a shared machine)
                sol, dt = _timed(make(cap))
                best = (sol, dt) if best is None or dt < best[1] else best
            sol, dt = best
            got[name] = best
            err = f" ({sol.objective - truth(sol):+.1e})" if truth is not None else ""
            rows.append(f"| {label} | {tol:.0e} | {name} | {_rounds(sol, degree=True)} | {sol.stats.n_variables} | "
                        f"{sol.objective:.10g}{err} | {dt:.2f} |")
        (h, th), (hp, thp) = got["h"], got["hp"]
        ratios.append(f"{label}, tol {tol:.0e}: hp needs {h.stats.n_variables / hp.stats.n_variables:.1f}x fewer "
                      f"variables and {th / thp:.1f}x less time than h-only.")

    for tol in (1e-4, 1e-6):
        def smooth(cap, tol=tol):
            return pendulum_effort(10, tol, 3 if cap == "own" else cap)
        run("pendulum, int u^2, T = 3 (smooth), radau3 from N = 10", tol, smooth,
            lambda sol: pmp_minimum_effort(pendulum_effort(10, None), sol))
    for tol in (1e-5, 1e-6):
        def swing(cap, tol=tol):
            pr = load_problem(PROBLEMS / "pendulum_mintime.toml")
            pr.transcription.method, pr.transcription.degree, pr.transcription.N = "radau", 3, 100
            pr.transcription.tol, pr.transcription.max_degree = tol, 3 if cap == "own" else cap
            pr.solver.tol = 1e-10
            return pr
        run("pendulum_mintime (saturating), radau3 from N = 100", tol, swing, None)

    def di(cap):
        data = _double_integrator("radau", 1e-6)
        data["transcription"]["max_degree"] = 3 if cap == "own" else cap
        return data
    run("double integrator minimum time (bang-bang), radau3 N = 21", 1e-6, di, lambda sol: 2.0)

    def arm(cap):
        data = arm_bang_bang("radau", 30, 1e-4)
        data["transcription"]["max_degree"] = 3 if cap == "own" else cap
        return data
    run("bang-bang arm minimum time, radau3 from N = 30", 1e-4, arm, None)
    return rows + [""] + ratios + [""]


def arm_section() -> list[str]:
    sol, dt = _timed(arm_bang_bang("hermite_simpson", 30, 1e-4))
    z = shooting_minimum_time(arm_bang_bang("hermite_simpson", 30, None),
                              [*sorted(sol.stats.rounds[-1].switches), sol.final_time])
    T_exact = float(z[3])
    n_final = sol.stats.rounds[-1].intervals
    uniform, du = _timed(arm_bang_bang("hermite_simpson", n_final, None))
    start, ds = _timed(arm_bang_bang("hermite_simpson", 30, None))
    e_ref, e_uni = abs(sol.final_time - T_exact), abs(uniform.final_time - T_exact)
    return [f"Exact minimum time (shooting): T = {T_exact:.10f} s, switches at "
            f"{', '.join(f'{v:.6f}' for v in z[:3])} s.", "",
            "| mesh | N | T - T_exact | max defect | time s |", "|---|---|---|---|---|",
            f"| uniform (the refinement's start) | 30 | {start.final_time - T_exact:.2e} | "
            f"{start.verification.max_relative_defect:.1e} | {ds:.2f} |",
            f"| refined to tol = 1e-4 ({len(sol.stats.rounds)} rounds: {_rounds(sol)}) | {n_final} | "
            f"{sol.final_time - T_exact:.2e} | {sol.verification.max_relative_defect:.1e} | {dt:.2f} |",
            f"| uniform, same final N | {n_final} | {uniform.final_time - T_exact:.2e} | "
            f"{uniform.verification.max_relative_defect:.1e} | {du:.2f} |", "",
            f"Error ratio uniform / refined at N = {n_final}: {e_uni / e_ref:.0f}x.", ""]


def shipped_section() -> list[str]:
    rows = ["| problem | fixed: passed | defect | time s | tol = 1e-3: passed | defect | rounds: N (defect) | time s |",
            "|---|---|---|---|---|---|---|---|"]
    for path in sorted(PROBLEMS.glob("*.toml")):
        pr = load_problem(path)
        if pr.method != "collocation":
            continue
        fixed = pr.model_copy(deep=True)
        fixed.transcription.tol = None
        refined = pr.model_copy(deep=True)
        refined.transcription.tol = refined.transcription.tol or 1e-3
        a, ta = _timed(fixed)
        b, tb = _timed(refined)
        rows.append(f"| {path.stem} | {a.verification.passed} | {a.verification.max_relative_defect:.1e} | {ta:.1f} | "
                    f"{b.verification.passed} | {b.verification.max_relative_defect:.1e} | {_rounds(b)} | {tb:.1f} |")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--random", type=int, default=50, help="random starts of the acrobot (0: skip)")
    parser.add_argument("--seeds", type=int, default=1, help="also run starts = 8 with start seeds 1 .. SEEDS - 1")
    parser.add_argument("--quick", action="store_true", help="skip the shipped problems")
    parser.add_argument("--hp-only", action="store_true",
                        help="run only the hp section and replace it in the existing results file")
    args = parser.parse_args()
    if args.hp_only:
        old = (RESULTS / "refine.md").read_text() if (RESULTS / "refine.md").exists() else "# Mesh refinement\n"
        head = old.split(HP_HEADING)[0].rstrip("\n")
        text = "\n".join([head, "", HP_HEADING, "", "One run of `--hp-only` (each solve: the faster of two); "
                           "the sections above are from the earlier run.", "", *hp_section()])
        write_result("refine.md", text)
        print(text)
        return 0
    parts = ["# Mesh refinement and multi-start", "",
             f"{platform.processor() or platform.machine()}, Python {platform.python_version()}; "
             "COLLOCATE_COMPILE=off (in-memory NLPs); wall-clock seconds, one run.", "",
             "## Drake-benchmark acrobot (N = 100)", "", *acrobot_section(args.random, args.seeds),
             "## Double integrator minimum time, N = 21 (switch between knots)", "", *double_integrator_section(), "",
             "## Bang-bang minimum-time arm (arm2, |tau| <= 40 N m)", "", *arm_section(),
             HP_HEADING, "", *hp_section()]
    if not args.quick:
        parts += ["## Shipped collocation problems: fixed mesh against tol = 1e-3", "", *shipped_section(), ""]
    text = "\n".join(parts)
    write_result("refine.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
