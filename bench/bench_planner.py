"""Planner benchmark: collocate against a naive CasADi Opti transcription, in one run.

Run: ``python -m bench.bench_planner [--repeats 3] [--quick]``.  Writes bench/results/planner.md.

- *naive*: bench/naive_opti.py (Opti, Python loop, one subject_to per defect, explicit ODE,
  Hermite–Simpson), build + solve, same N, bounds, costs and tolerance.
- *cold*: collocate's first solve of a structure in this process (model compilation, NLP build,
  solve, verification; every cache cleared before).
- *warm*: the same problem again (cached structure: only IPOPT and verification run).
Medians over the repeats; ratios are against the naive baseline of the same run.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import planner
from bench.naive_opti import solve_naive
from bench.report import write_result
from planner.dynamics import models as _models
from planner.nlp.compiled import CACHE
from planner.problem import bind
from planner.verify import integrators as verify_integrators
ROOT = Path(__file__).resolve().parent.parent
N_COMPARE = 100  # every comparison runs at N = 100, the baseline's published setting


def clear_caches() -> None:
    """Forget every compiled function, as in a fresh process (imports stay)."""
    CACHE.clear()
    _models._compile.cache_clear()
    verify_integrators._interval_integrator.cache_clear()


def timed_solve(problem) -> tuple[float, planner.Solution]:
    started = time.perf_counter()
    sol = planner.solve(problem)
    return time.perf_counter() - started, sol


def cold_and_warm(problem, repeats: int) -> tuple[list[float], list[float], list[planner.Solution]]:
    """``repeats`` pairs of a cold solve (every cache cleared) and a warm repeat of it."""
    cold, warm, cold_solutions = [], [], []
    for _ in range(repeats):
        clear_caches()
        t_cold, sol = timed_solve(problem)
        cold.append(t_cold)
        cold_solutions.append(sol)
        warm.append(timed_solve(problem)[0])
    return cold, warm, cold_solutions


def compare(names: list[str], repeats: int) -> list[str]:
    rows = ["| problem | naive build+solve s | naive status | collocate cold s | cold build s | cold solve s | "
            "warm s | naive/cold | warm/cold | iterations (naive, collocate) | objective (naive, collocate) |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in names:
        problem = planner.load_problem(ROOT / "problems" / f"{name}.toml")
        problem.transcription.N = N_COMPARE
        naive = [solve_naive(bind(problem)) for _ in range(repeats)]
        cold, warm, sols = cold_and_warm(problem, repeats)
        builds = [s.stats.build_time for s in sols]
        solves = [s.stats.solve_time for s in sols]
        sol = sols[-1]
        n_tot = statistics.median(r["total"] for r in naive)
        c, w = statistics.median(cold), statistics.median(warm)
        rows.append(f"| {name} | {n_tot:.3f} | {naive[-1]['status']} | {c:.3f} | {statistics.median(builds):.3f} | "
                    f"{statistics.median(solves):.3f} | {w:.3f} | {n_tot / c:.1f}x | {w / c:.0%} | "
                    f"{naive[-1]['iterations']}, {sol.stats.iterations} | {naive[-1]['objective']:.6g}, {sol.objective:.6g} |")
        print(rows[-1], flush=True)
    return rows


def dynamics_forms(names: list[str], repeats: int) -> list[str]:
    rows = ["| problem | implicit cold s | explicit cold s | implicit warm s | explicit warm s | explicit/implicit (warm) "
            "| status, objective (implicit; explicit) |",
            "|---|---|---|---|---|---|---|"]
    for name in names:
        base = planner.load_problem(ROOT / "problems" / f"{name}.toml")
        base.transcription.N = N_COMPARE
        res = {}
        for form in ("implicit", "explicit"):
            p = base.model_copy(deep=True)
            p.transcription.dynamics = form
            colds, warms, sols = cold_and_warm(p, repeats)
            sol = sols[-1]
            res[form] = (statistics.median(colds), statistics.median(warms), f"{sol.status.value} {sol.objective:.6g}")
        rows.append(f"| {name} | {res['implicit'][0]:.3f} | {res['explicit'][0]:.3f} | {res['implicit'][1]:.3f} | "
                    f"{res['explicit'][1]:.3f} | {res['explicit'][1] / res['implicit'][1]:.2f} | "
                    f"{res['implicit'][2]}; {res['explicit'][2]} |")
        print(rows[-1], flush=True)
    return rows


def scaling(name: str, Ns: list[int]) -> list[str]:
    rows = ["| N | build s | solve s | iterations | solve s / iteration | per-iteration ratio to N=first |",
            "|---|---|---|---|---|---|"]
    base = planner.load_problem(ROOT / "problems" / f"{name}.toml")
    first = None
    for N in Ns:
        p = base.model_copy(deep=True)
        p.transcription.N = N
        p.output.dt = max(p.output.dt, 0.001)
        clear_caches()
        _, sol = timed_solve(p)
        per = sol.stats.solve_time / max(1, sol.stats.iterations)
        first = first or per
        rows.append(f"| {N} | {sol.stats.build_time:.3f} | {sol.stats.solve_time:.3f} | {sol.stats.iterations} | "
                    f"{per * 1e3:.2f} ms | {per / first:.1f}x ({N / Ns[0]:.0f}x N) |")
        print(rows[-1], flush=True)
    return rows


def compiled_scaling(name: str, Ns: list[int]) -> list[str]:
    """First-ever build (empty disk cache, compiled now) and time per iteration against N.

    Each N: a fresh cache directory, ``COLLOCATE_COMPILE=sync`` (graph, C code, compiler, load),
    then the same structure built in memory (``off``, the SX graph); both solve from the same
    straight line without a coarse start, so the per-iteration times compare one NLP.  Times are
    CPU seconds (this process and its compiler children): on a shared machine the wall clock
    mostly measures the other processes.
    """
    import os
    import tempfile

    import numpy as np

    from planner.collocation.setup import make_setup
    from planner.collocation.guess import linear_guess

    rows = ["| N | first build, compiled CPU s | build in memory (SX) CPU s | iterations | per iteration compiled CPU ms | "
            "per iteration in memory CPU ms | build ratio to N=first | per-iteration ratio to N=first |",
            "|---|---|---|---|---|---|---|---|"]
    base = planner.load_problem(ROOT / "problems" / f"{name}.toml")
    first = None
    saved = {k: os.environ.get(k) for k in ("COLLOCATE_COMPILE", "COLLOCATE_CACHE_DIR")}
    try:
        for N in Ns:
            p = base.model_copy(deep=True)
            p.transcription.N = N
            p.transcription.coarse_start = "off"
            res = {}
            for mode in ("sync", "off"):
                os.environ["COLLOCATE_COMPILE"] = mode
                os.environ["COLLOCATE_CACHE_DIR"] = tempfile.mkdtemp(prefix="collocate-scaling-")
                clear_caches()
                bound = bind(p)
                bound.model.f_inverse_dynamics  # the model's own compile is not the NLP's build
                cpu0, kids0 = time.process_time(), os.times().children_user + os.times().children_system
                setup = make_setup(bound)
                built = time.process_time() - cpu0 + os.times().children_user + os.times().children_system - kids0
                w0 = linear_guess(bound, setup.nlp, p.horizon.guess())
                t = time.process_time()
                setup.nlp.solver(x0=np.clip(w0, setup.lo, setup.hi), lbx=setup.lo, ubx=setup.hi, lbg=setup.lbg,
                                 ubg=setup.ubg, p=setup.params)
                solve = time.process_time() - t
                iters = max(1, int(setup.nlp.solver.stats()["iter_count"]))
                res[mode] = (built, solve / iters, iters, setup.nlp.source)
            first = first or res
            rows.append(f"| {N} | {res['sync'][0]:.3f} ({res['sync'][3]}) | {res['off'][0]:.3f} | {res['sync'][2]} | "
                        f"{res['sync'][1] * 1e3:.2f} | {res['off'][1] * 1e3:.2f} | "
                        f"{res['sync'][0] / first['sync'][0]:.2f}x ({N / Ns[0]:.0f}x N) | "
                        f"{res['sync'][1] / first['sync'][1]:.2f}x |")
            print(rows[-1], flush=True)
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--quick", action="store_true", help="one repeat, N up to 400")
    ap.add_argument("--compiled-scaling", action="store_true",
                    help="only the compiled-NLP scaling table (bench/results/planner_compiled.md)")
    args = ap.parse_args()
    if args.compiled_scaling:
        Ns = [50, 100, 200, 400] if args.quick else [50, 100, 200, 400, 800, 1600]
        out = ["# Compiled NLP: first-ever build and time per iteration against N (cart-pole swing-up)", "",
               f"load average before: {', '.join(f'{v:.1f}' for v in __import__('os').getloadavg())} (2 cores)", ""]
        out += compiled_scaling("cartpole_swingup", Ns)
        write_result("planner_compiled.md", "\n".join(out) + "\n")
        return
    repeats = 1 if args.quick else args.repeats
    names = ["pendulum_mintime", "cartpole_swingup", "acrobot_swingup"]
    out = ["# Planner benchmark", "", f"repeats: {repeats}; Hermite–Simpson, N = 100; medians.", "",
           "## collocate vs naive Opti", ""]
    out += compare(names, repeats)
    out += ["", "## implicit (inverse dynamics) vs explicit (forward dynamics) form", ""]
    out += dynamics_forms(names, repeats)
    out += ["", "## solve time against N (cart-pole swing-up)", ""]
    out += scaling("cartpole_swingup", [50, 100, 200, 400] if args.quick else [50, 100, 200, 400, 800, 1600])
    path = write_result("planner.md", "\n".join(out) + "\n")
    print(f"\nwritten to {path}")


if __name__ == "__main__":
    main()
