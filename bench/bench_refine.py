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

# after the compile mode is set
from bench.report import RESULTS, write_result
from planner import load_problem, solve
from tests.planner.collocation.references import (
    arm_bang_bang, double_integrator, pendulum_effort, pmp_minimum_effort, shooting_minimum_time)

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


def double_integrator_section() -> list[str]:
    rows = ["| scheme | fixed: T - 2 | time s | tol = 1e-4: T - 2 | rounds (N each) | time s | tol = 1e-6: T - 2 | "
            "rounds | time s |", "|---|---|---|---|---|---|---|---|---|"]
    for method in ("trapezoidal", "hermite_simpson", "radau"):
        fixed, t0 = _timed(double_integrator(method, 21, None))
        r4, t4 = _timed(double_integrator(method, 21, 1e-4))
        r6, t6 = _timed(double_integrator(method, 21, 1e-6))
        rows.append(f"| {method} | {fixed.final_time - 2:.2e} | {t0:.2f} | {r4.final_time - 2:.2e} | "
                    f"{len(r4.stats.rounds)} ({', '.join(str(r.intervals) for r in r4.stats.rounds)}) | {t4:.2f} | "
                    f"{r6.final_time - 2:.2e} | {len(r6.stats.rounds)} | {t6:.2f} |")
    return rows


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
        data = double_integrator("radau", 21, 1e-6)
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
