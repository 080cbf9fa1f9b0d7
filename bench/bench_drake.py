"""Time to a verified answer: collocate at its default settings against Drake's DirectCollocation.

Run: ``python -m bench.bench_drake [--repeats 2] [--only NAME ...]``.  Writes bench/results/drake.md.
Drake is an optional peer (the bench extra: ``.venv/bin/python -m pip install -e ".[bench]"`` in the
checkout); without it the Drake columns are skipped with a line saying so.

The problems (Drake's benchmark set; IPOPT tol 1e-8 everywhere):

- pendulum: Drake's PendulumPlant (m = 1 kg, l = 0.5 m, b = 0.1), swing-up, T free in [1, 10] s,
  |u| <= 3 N m, cost integral u^2 + T;
- cart-pole: Kelly 2017 (cart 1 kg, pole 0.3 kg at 0.5 m), T = 2 s, cart moves 1 m, |u| <= 20 N,
  |x| <= 2 m, cost integral u^2 (Drake: a SymbolicVectorSystem of the same equations);
- acrobot: Drake's AcrobotPlant (Spong's parameters, b1 = b2 = 0.1), swing-up, T free in [2, 6] s,
  |u| <= 8 N m, cost integral u^2 + T.

Every answer, of either tool, is judged by one function, :func:`bench.independent_check.check`
(its own numpy equations of motion: a dense defect and an RK4 one-interval error, both <= 1e-3).

1. **Time to a verified answer.**  Drake at N = 100, 200, 300, 400 (Hermite–Simpson, its only
   scheme), the smallest N that passes the check: its build + solve time.  collocate with the
   problem as a user writes it (no ``transcription`` or ``solver`` table: refinement to its default
   tolerance), build + solve + verify, in a fresh process, with an empty cache and once the cache
   holds every structure the solve uses (a ``sync`` prebuild child fills it).
2. **Fixed N = 100** (``transcription.tol = "off"``): the same table as before refinement was the
   default, each answer checked.
3. **Warm starts** in the cache-warm process: the same query again with ``warm_start=`` the first
   answer (repeat), and the initial angles moved by 0.05 rad (neighbour; the fastest of 3 once the
   warm solver exists), for the default and the fixed-mesh answers.

Drake, empty cache and cache warm run ``--repeats`` times, alternating, and each keeps its fastest
run (a machine's noise is one-sided); the other columns run once.  Imports are excluded.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.independent_check import check, collocate_interpolants, drake_interpolants
from bench.report import write_result

ROOT = Path(__file__).resolve().parent.parent
PI = math.pi
DRAKE_N = (100, 200, 300, 400)


def problems(N: int | None = 100, solver: str = "ipopt") -> dict[str, dict]:
    """The three problems as collocate problem data (angles: collocate's q = Drake's theta - pi/2).

    Args:
        N: a fixed Hermite–Simpson mesh of N intervals (``transcription.tol = "off"``); ``None``:
            the problem as a user writes it, every transcription and solver setting its default.
        solver: ``solver.name`` (bench/bench_fatrop.py runs both).
    """
    common = {"output": {"dt": 0.01}}
    if N is not None:
        common.update(transcription={"method": "hermite_simpson", "N": N, "tol": "off"}, solver={"tol": 1e-8})
    if solver != "ipopt":
        common["solver"] = dict(common.get("solver", {}), name=solver)
    return {
        "pendulum": dict(common, name="pendulum", model={"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
                         initial={"q": [-PI / 2], "qd": [0.0]}, final={"q": [PI / 2], "qd": [0.0]},
                         horizon={"T_min": 1.0, "T_max": 10.0, "T_guess": 5.0}, limits={"tau_max": [3.0]},
                         cost={"effort": 1.0, "time": 1.0}),
        "cartpole": dict(common, name="cartpole",
                         model={"name": "cartpole", "params": {"m_cart": 1.0, "m_pole": 0.3, "l": 0.5}},
                         initial={"q": [0.0, -PI / 2], "qd": [0.0, 0.0]}, final={"q": [1.0, PI / 2], "qd": [0.0, 0.0]},
                         horizon={"T": 2.0}, limits={"tau_max": [20.0], "q_min": [-2.0, "free"], "q_max": [2.0, "free"]},
                         cost={"effort": 1.0}),
        "acrobot": dict(common, name="acrobot", model={"name": "acrobot", "params": {"b1": 0.1, "b2": 0.1}},
                        initial={"q": [-PI / 2, 0.0], "qd": [0.0, 0.0]}, final={"q": [PI / 2, 0.0], "qd": [0.0, 0.0]},
                        horizon={"T_min": 2.0, "T_max": 6.0, "T_guess": 4.0}, limits={"tau_max": [8.0]},
                        cost={"effort": 1.0, "time": 1.0}),
    }


def neighbour(data: dict, dq: float = 0.05) -> dict:
    """The same problem with every initial angle moved by ``dq`` rad."""
    out = json.loads(json.dumps(data))
    out["initial"]["q"] = [q + dq for q in out["initial"]["q"]]
    return out


# --- Drake ------------------------------------------------------------------------------------

def _cartpole_system():
    """Kelly's cart-pole as a Drake SymbolicVectorSystem (x = [cart, theta, cart', theta'], theta = 0 down)."""
    from pydrake.symbolic import Variable, cos, sin
    from pydrake.systems.primitives import SymbolicVectorSystem
    m1, m2, l, g = 1.0, 0.3, 0.5, 9.81  # noqa: E741 - Kelly's symbols: l is the pole's length (m)
    x = [Variable(n) for n in ("x", "th", "xd", "thd")]
    u = Variable("u")
    th, thd = x[1], x[3]
    den = m1 + m2 * (1 - cos(th) ** 2)
    xdd = (l * m2 * sin(th) * thd ** 2 + u + m2 * g * cos(th) * sin(th)) / den
    thdd = -(l * m2 * cos(th) * sin(th) * thd ** 2 + u * cos(th) + (m1 + m2) * g * sin(th)) / (l * den)
    return SymbolicVectorSystem(state=x, input=[u], dynamics=[x[2], x[3], xdd, thdd], output=x)


def solve_drake(name: str, N: int, q_shift: float = 0.0) -> dict:
    """Build and solve one problem with pydrake.planning.DirectCollocation + IPOPT."""
    from pydrake.examples import AcrobotPlant, PendulumPlant
    from pydrake.planning import DirectCollocation
    from pydrake.solvers import IpoptSolver, SolverOptions
    from pydrake.trajectories import PiecewisePolynomial

    started = time.perf_counter()
    if name == "pendulum":
        plant, x0, xf, T_rng, umax, T_guess = PendulumPlant(), [0.0, 0.0], [PI, 0.0], (1.0, 10.0), 3.0, 5.0
    elif name == "acrobot":
        plant, x0, xf, T_rng, umax, T_guess = AcrobotPlant(), [0.0, 0.0, 0.0, 0.0], [PI, 0, 0, 0], (2.0, 6.0), 8.0, 4.0
    else:
        plant, x0, xf, T_rng, umax, T_guess = _cartpole_system(), [0, 0, 0, 0], [1.0, PI, 0, 0], (2.0, 2.0), 20.0, 2.0
    x0 = list(x0)
    nq = len(x0) // 2
    for i in range(nq):
        if name != "cartpole" or i == 1:
            x0[i] += q_shift
    context = plant.CreateDefaultContext()
    dircol = DirectCollocation(plant, context, N + 1, T_rng[0] / N, T_rng[1] / N)
    prog = dircol.prog()
    dircol.AddEqualTimeIntervalsConstraints()
    u = dircol.input()
    dircol.AddConstraintToAllKnotPoints(-umax <= u[0])
    dircol.AddConstraintToAllKnotPoints(u[0] <= umax)
    if name == "cartpole":
        dircol.AddConstraintToAllKnotPoints(dircol.state()[0] <= 2.0)
        dircol.AddConstraintToAllKnotPoints(-2.0 <= dircol.state()[0])
    prog.AddBoundingBoxConstraint(x0, x0, dircol.initial_state())
    prog.AddBoundingBoxConstraint(xf, xf, dircol.final_state())
    dircol.AddRunningCost(u[0] * u[0])
    if name != "cartpole":
        dircol.AddFinalCost(dircol.time())
    guess = PiecewisePolynomial.FirstOrderHold([0.0, T_guess], np.column_stack((x0, xf)))
    dircol.SetInitialTrajectory(PiecewisePolynomial(), guess)
    solver = IpoptSolver()
    opts = SolverOptions()
    opts.SetOption(solver.solver_id(), "tol", 1e-8)
    opts.SetOption(solver.solver_id(), "print_level", 0)
    built = time.perf_counter()
    result = solver.Solve(prog, None, opts)
    done = time.perf_counter()
    T = float(sum(result.GetSolution(dircol.time_step(i))[0] if hasattr(result.GetSolution(dircol.time_step(i)), "__len__")
                  else result.GetSolution(dircol.time_step(i)) for i in range(N)))
    verdict = check(name, *drake_interpolants(dircol, result)).as_dict() if result.is_success() else None
    return {"build": built - started, "solve": done - built, "total": done - started, "N": N,
            "ok": bool(result.is_success()), "objective": float(result.get_optimal_cost()), "T": T, "check": verdict}


def drake_verified(name: str, sizes=DRAKE_N) -> dict:
    """Drake at each N of ``sizes`` in turn until its answer passes the check: that solve, with
    ``tried`` listing every N's objective and check (``passed = False`` when none did)."""
    tried = []
    for N in sizes:
        run = solve_drake(name, N)
        tried.append(run)
        if run["check"] is not None and run["check"]["passed"]:
            return dict(run, passed=True, tried=tried)
    return dict(tried[-1], passed=False, tried=tried)


# --- collocate in a fresh process --------------------------------------------------------------

def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def child(name: str, N: int | None, solver: str = "ipopt") -> None:
    """Solve one problem in this (fresh) process and print the timings and checks as JSON."""
    import planner
    data = problems(N, solver)[name]
    first, t_first = _timed(lambda: planner.solve(data))
    again, t_again = _timed(lambda: planner.solve(data, warm_start=first))
    near, t_near = _timed(lambda: planner.solve(neighbour(data), warm_start=first))
    t_near2 = min(_timed(lambda: planner.solve(neighbour(data), warm_start=first))[1]
                  for _ in range(3))  # the warm solver exists now; the fastest of 3
    rounds = [{"intervals": r.intervals, "iterations": r.iterations} for r in first.stats.rounds]
    print(json.dumps({"total": t_first, "build": first.stats.build_time, "solve": first.stats.solve_time,
                      "verify": first.stats.verify_time, "status": first.status.value, "passed": bool(first.verification and first.verification.passed),
                      "objective": first.objective, "T": first.final_time, "iterations": first.stats.iterations,
                      "intervals": len(first.trajectory.pieces.breaks) - 1, "rounds": rounds,
                      "check": check(name, *collocate_interpolants(name, first)).as_dict(),
                      "repeat_iterations": again.stats.iterations, "repeat_time": t_again,
                      "repeat_objective": again.objective, "neighbour_iterations": near.stats.iterations,
                      "neighbour_time": t_near, "neighbour_time_reused": t_near2, "neighbour_status": near.status.value,
                      "neighbour_passed": bool(near.verification and near.verification.passed), "neighbour_objective": near.objective}))


def _n_arg(N: int | None) -> str:
    return "default" if N is None else str(N)


def run_child(name: str, N: int | None, cache: str, compile_mode: str, solver: str = "ipopt") -> dict:
    env = dict(os.environ, COLLOCATE_CACHE_DIR=cache, COLLOCATE_COMPILE=compile_mode, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-m", "bench.bench_drake", "--child", name, "--N", _n_arg(N),
                          "--solver", solver], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def wait_for_compiles(name: str, N: int | None, cache: str, timeout: float = 900.0) -> float:
    """Fill ``cache`` with every library a solve of ``name`` uses and wait for the compilers.

    The detached compilers an empty-cache solve starts write their generated source only once
    their graph is built, so waiting for no ``gen_*.c`` alone can return before they began (the
    warm child then builds in memory); a child in ``sync`` mode compiles what is still missing
    (every round's structure of a refined solve: :func:`planner.collocation.prebuild` solves once).
    """
    started = time.perf_counter()
    env = dict(os.environ, COLLOCATE_CACHE_DIR=cache, COLLOCATE_COMPILE="sync", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "bench.bench_drake", "--prebuild", name, "--N", _n_arg(N)], env=env,
                   check=True, cwd=ROOT, capture_output=True)
    while any(Path(cache).glob("gen_*.c")) and time.perf_counter() - started < timeout:
        time.sleep(0.2)
    return time.perf_counter() - started


def prebuild_child(name: str, N: int | None) -> None:
    """Compile (or find) every NLP a solve of ``name`` uses, in this process."""
    from planner.collocation import prebuild
    from planner.problem import Problem, bind
    prebuild(bind(Problem.model_validate(problems(N)[name])))


def collocate_run(name: str, N: int | None) -> tuple[dict, dict, float]:
    """One empty-cache fresh process, the compile wait, and one cache-warm fresh process."""
    cache = tempfile.mkdtemp(prefix="collocate-bench-cache-")
    empty = run_child(name, N, cache, "auto")
    waited = wait_for_compiles(name, N, cache)
    return empty, run_child(name, N, cache, "auto"), waited


def best_of(runs: list[tuple[dict, dict, float]]) -> tuple[dict, dict, float]:
    """The fastest empty-cache and cache-warm runs of ``runs`` and the longest compile wait."""
    return fastest([r[0] for r in runs]), fastest([r[1] for r in runs]), max(r[2] for r in runs)


def fastest(runs: list[dict]) -> dict:
    return min(runs, key=lambda r: r["total"])


def _check_cell(c: dict | None) -> str:
    if c is None:
        return "-"
    return f"{'pass' if c['passed'] else 'FAIL'} ({c['dense_defect']:.1e} / {c['interval_error']:.1e})"


def _num(run: dict | None, key: str, fmt: str) -> str:
    return "-" if run is None else format(run[key], fmt)


def _ratio(a: float | None, b: float) -> str:
    return "-" if a is None else f"{a / b:.1f}x"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="runs of Drake, empty cache and cache warm (fastest kept)")
    ap.add_argument("--only", nargs="*", help="problem names (default: all three)")
    ap.add_argument("--N", default="100", help=argparse.SUPPRESS)
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--prebuild", help=argparse.SUPPRESS)
    ap.add_argument("--solver", default="ipopt", help=argparse.SUPPRESS)
    args = ap.parse_args()
    n_arg = None if args.N == "default" else int(args.N)
    if args.child:
        child(args.child, n_arg, args.solver)
        return
    if args.prebuild:
        prebuild_child(args.prebuild, n_arg)
        return
    try:
        import pydrake  # noqa: F401 - only whether Drake is installed
        have_drake = True
    except ImportError:
        have_drake = False
        print("Drake is not installed (in the checkout: .venv/bin/python -m pip install -e '.[bench]'): "
              "the Drake columns are skipped")
    from bench.naive_opti import solve_naive
    from planner.problem import Problem, bind

    R = max(1, args.repeats)
    load_start = os.getloadavg()[0]
    rows = {}
    for name in args.only or list(problems()):
        row = {}
        # Drake and collocate alternate, R times; each column keeps its fastest run
        dv, d100, default_runs, fixed_runs = [], [], [], []
        for _ in range(R):
            if have_drake:
                dv.append(drake_verified(name))
                d100.append(next(r for r in dv[-1]["tried"] if r["N"] == 100))
            default_runs.append(collocate_run(name, None))
            fixed_runs.append(collocate_run(name, 100))
        row["default"], row["fixed"] = best_of(default_runs), best_of(fixed_runs)
        row["drake_verified"] = fastest(dv) if dv else None
        row["drake100"] = fastest(d100) if d100 else None
        row["drake_near"] = solve_drake(name, 100, 0.05) if have_drake else None
        row["naive"] = solve_naive(bind(Problem.model_validate(problems(100)[name])))
        rows[name] = row
        print(name, json.dumps(row, default=str), flush=True)

    load_end = os.getloadavg()[0]
    out = ["# Time to a verified answer: collocate (default settings) against Drake DirectCollocation", "",
           f"load average (1 min) at the start {load_start:.2f}, at the end {load_end:.2f} (2 cores); Drake, empty "
           f"cache and cache warm: the fastest of {R} alternating runs, the others once.  Check: "
           "bench/independent_check.py (dense defect / RK4 one-interval error, both <= 1e-3).", "",
           "## Time to a verified answer", "",
           f"Drake: the smallest N of {', '.join(map(str, DRAKE_N))} whose answer passes; collocate: the problem "
           "without a transcription or solver table (refined to its default tolerance).", "",
           "| problem | Drake N | Drake s | Drake objective | Drake check | collocate intervals (rounds) | "
           "empty cache s | cache warm s | collocate objective | collocate check | Drake / warm | Drake / empty |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in rows.items():
        dv, (empty, warm, _w) = row["drake_verified"], row["default"]
        dn = "-" if dv is None else (str(dv["N"]) if dv["passed"] else f"none <= {DRAKE_N[-1]}")
        dt = None if dv is None else dv["total"]
        out.append(f"| {name} | {dn} | {'-' if dt is None else f'{dt:.3f}'} | "
                   f"{_num(dv, 'objective', '.6g')} | {_check_cell(dv and dv['check'])} | "
                   f"{warm['intervals']} ({len(warm['rounds'])}) | {empty['total']:.3f} | {warm['total']:.3f} | "
                   f"{warm['objective']:.6g} | {_check_cell(warm['check'])} | "
                   f"{_ratio(dt if dv and dv['passed'] else None, warm['total'])} | "
                   f"{_ratio(dt if dv and dv['passed'] else None, empty['total'])} |")
    out += ["", "Drake at every N tried (build + solve s, objective, check):", ""]
    for name, row in rows.items():
        if row["drake_verified"]:
            out.append(f"- {name}: " + "; ".join(f"N = {r['N']}: {r['total']:.3f} s, {r['objective']:.6g}, "
                                                 f"{_check_cell(r['check'])}" for r in row["drake_verified"]["tried"]))
    out += ["", "## Fixed N = 100 (transcription.tol = \"off\")", "",
            "| problem | Drake s | naive s | collocate empty cache s | cache warm s | Drake / warm | Drake / empty | "
            "naive / warm | objective (Drake; naive; collocate) | check (Drake; collocate) | iterations cold |",
            "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in rows.items():
        d, naive, (empty, warm, _w) = row["drake100"], row["naive"], row["fixed"]
        dt = None if d is None else d["total"]
        out.append(f"| {name} | {'-' if d is None else f'{dt:.3f}'} | {naive['total']:.3f} | {empty['total']:.3f} | "
                   f"{warm['total']:.3f} | {_ratio(dt, warm['total'])} | {_ratio(dt, empty['total'])} | "
                   f"{naive['total'] / warm['total']:.1f}x | "
                   f"{_num(d, 'objective', '.6g')}; {naive['objective']:.6g}; {warm['objective']:.6g} | "
                   f"{_check_cell(d and d['check'])}; {_check_cell(warm['check'])} | {warm['iterations']} |")
    out += ["", "## Warm starts (cache-warm process; `warm_start=` the first answer)", "",
            "| problem | answer | cold iterations | cold s | repeat: iterations | repeat s | neighbour (+0.05 rad): "
            "iterations | neighbour s | neighbour, solver reused s | neighbour / cold | neighbour passed | "
            "Drake neighbour (N = 100, cold) s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, row in rows.items():
        dn = row["drake_near"]
        for label in ("default", "fixed"):
            warm = row[label][1]
            out.append(f"| {name} | {label} | {warm['iterations']} | {warm['total']:.3f} | {warm['repeat_iterations']} | "
                       f"{warm['repeat_time']:.3f} | {warm['neighbour_iterations']} | {warm['neighbour_time']:.3f} | "
                       f"{warm['neighbour_time_reused']:.3f} | {warm['neighbour_time_reused'] / warm['total']:.0%} | "
                       f"{warm['neighbour_passed']} | {_num(dn, 'total', '.3f')} |")
    out += ["", "## Rounds of the default answer (iterations per round; later rounds as a share of the first)", "",
            "| problem | intervals per round | iterations per round | largest later round / first |", "|---|---|---|---|"]
    for name, row in rows.items():
        rounds = row["default"][1]["rounds"]
        its = [r["iterations"] for r in rounds]
        share = f"{max(its[1:]) / max(1, its[0]):.0%}" if len(its) > 1 else "-"
        out.append(f"| {name} | {', '.join(str(r['intervals']) for r in rounds)} | {', '.join(map(str, its))} | {share} |")
    out += ["", "Split of the cache-warm first solve (s):", "", "| problem | answer | build | solve | verify | compile wait |",
            "|---|---|---|---|---|---|"]
    for name, row in rows.items():
        for label in ("default", "fixed"):
            warm, waited = row[label][1], row[label][2]
            out.append(f"| {name} | {label} | {warm['build']:.3f} | {warm['solve']:.3f} | {warm['verify']:.3f} | {waited:.1f} |")
    text = "\n".join(out) + "\n"
    print(text)
    print(f"written to {write_result('drake.md', text)}")


if __name__ == "__main__":
    main()
