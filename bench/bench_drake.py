"""collocate against Drake's DirectCollocation and the naive Opti baseline, same problems, one run.

Run: ``python -m bench.bench_drake [--N 100] [--repeats 2]``.  Writes bench/results/drake.md.  Drake is an
optional peer (the bench extra: ``.venv/bin/python -m pip install -e ".[bench]"`` in the
checkout); without it the Drake columns are skipped with
a line saying so.

The problems (Drake's benchmark set; Hermite–Simpson, N intervals, IPOPT tol 1e-8 everywhere):

- pendulum: Drake's PendulumPlant (m = 1 kg, l = 0.5 m, b = 0.1), swing-up, T free in [1, 10] s,
  |u| <= 3 N m, cost integral u^2 + T;
- cart-pole: Kelly 2017 (cart 1 kg, pole 0.3 kg at 0.5 m), T = 2 s, cart moves 1 m, |u| <= 20 N,
  |x| <= 2 m, cost integral u^2 (Drake: a SymbolicVectorSystem of the same equations);
- acrobot: Drake's AcrobotPlant (Spong's parameters, b1 = b2 = 0.1), swing-up, T free in [2, 6] s,
  |u| <= 8 N m, cost integral u^2 + T.

Columns (collocate runs each in a fresh process; build + solve + verify, imports excluded):

- *Drake*: DirectCollocation construction + IPOPT solve, in this process;
- *naive*: bench/naive_opti.py, build + solve;
- *empty cache*: a fresh process with an empty ``COLLOCATE_CACHE_DIR`` (the structure is built in
  memory and solved; its library compiles in the background);
- *cache warm*: a fresh process once the libraries exist (a ``sync`` prebuild child fills the
  cache after the empty-cache run);
- *in memory*: ``COLLOCATE_COMPILE=off`` (the SX build of every earlier release);
- *repeat* / *neighbour*: in the warm process, the same query again with ``warm_start=`` the first
  answer, and the initial angles moved by 0.05 rad, warm-started: iterations and time (the
  neighbour once more, its warm solver made: the fastest of 3).

Drake, empty cache and cache warm run ``--repeats`` times, alternating, and each keeps its fastest
run (a shared machine's noise is one-sided); the other columns run once.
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

from bench.report import write_result

ROOT = Path(__file__).resolve().parent.parent
PI = math.pi


def problems(N: int) -> dict[str, dict]:
    """The three problems as collocate problem data (angles: collocate's q = Drake's theta - pi/2)."""
    common = {"transcription": {"method": "hermite_simpson", "N": N}, "output": {"dt": 0.01},
              "solver": {"tol": 1e-8}}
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
    return {"build": built - started, "solve": done - built, "total": done - started,
            "ok": bool(result.is_success()), "objective": float(result.get_optimal_cost()), "T": T}


# --- collocate in a fresh process --------------------------------------------------------------

def child(name: str, N: int) -> None:
    """Solve one problem in this (fresh) process and print the timings as JSON."""
    import planner
    data = problems(N)[name]
    t = time.perf_counter()
    first = planner.solve(data)
    t_first = time.perf_counter() - t
    t = time.perf_counter()
    again = planner.solve(data, warm_start=first)
    t_again = time.perf_counter() - t
    t = time.perf_counter()
    near = planner.solve(neighbour(data), warm_start=first)
    t_near = time.perf_counter() - t
    t_near2 = math.inf
    for _ in range(3):  # the warm solver exists now; the fastest of 3 (a shared machine's noise is one-sided)
        t = time.perf_counter()
        planner.solve(neighbour(data), warm_start=first)
        t_near2 = min(t_near2, time.perf_counter() - t)
    print(json.dumps({"total": t_first, "build": first.stats.build_time, "solve": first.stats.solve_time,
                      "verify": first.stats.verify_time, "status": first.status.value, "objective": first.objective,
                      "T": first.final_time, "iterations": first.stats.iterations,
                      "repeat_iterations": again.stats.iterations, "repeat_time": t_again,
                      "repeat_objective": again.objective, "neighbour_iterations": near.stats.iterations,
                      "neighbour_time": t_near, "neighbour_time_reused": t_near2, "neighbour_status": near.status.value,
                      "neighbour_objective": near.objective}))


def run_child(name: str, N: int, cache: str, compile_mode: str) -> dict:
    env = dict(os.environ, COLLOCATE_CACHE_DIR=cache, COLLOCATE_COMPILE=compile_mode, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-m", "bench.bench_drake", "--child", name, "--N", str(N)], env=env,
                         capture_output=True, text=True, check=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def wait_for_compiles(name: str, N: int, cache: str, timeout: float = 600.0) -> float:
    """Fill ``cache`` with every library a solve of ``name`` uses and wait for the compilers.

    The detached compilers an empty-cache solve starts write their generated source only once
    their graph is built, so waiting for no ``gen_*.c`` alone can return before they began (the
    warm child then builds in memory); a child in ``sync`` mode compiles what is still missing.
    """
    started = time.perf_counter()
    env = dict(os.environ, COLLOCATE_CACHE_DIR=cache, COLLOCATE_COMPILE="sync", PYTHONPATH=str(ROOT))
    subprocess.run([sys.executable, "-m", "bench.bench_drake", "--prebuild", name, "--N", str(N)], env=env,
                   check=True, cwd=ROOT, capture_output=True)
    while any(Path(cache).glob("gen_*.c")) and time.perf_counter() - started < timeout:
        time.sleep(0.2)
    return time.perf_counter() - started


def prebuild_child(name: str, N: int) -> None:
    """Compile (or find) every NLP a solve of ``name`` uses, in this process."""
    from planner.collocation import prebuild
    from planner.problem import Problem, bind
    prebuild(bind(Problem.model_validate(problems(N)[name])))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=2, help="runs of Drake, empty cache and cache warm (fastest kept)")
    ap.add_argument("--child", help=argparse.SUPPRESS)
    ap.add_argument("--prebuild", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child, args.N)
        return
    if args.prebuild:
        prebuild_child(args.prebuild, args.N)
        return
    N = args.N
    try:
        import pydrake  # noqa: F401 - only whether Drake is installed
        have_drake = True
    except ImportError:
        have_drake = False
        print("Drake is not installed (in the checkout: .venv/bin/python -m pip install -e '.[bench]'): "
              "the Drake columns are skipped")
    from bench.naive_opti import solve_naive
    from planner.problem import Problem, bind

    rows = []
    R = max(1, args.repeats)

    def fastest(runs: list[dict]) -> dict:
        return min(runs, key=lambda r: r["total"])

    for name, data in problems(N).items():
        # Drake and collocate alternate, R times; each column keeps its fastest run
        drakes, empties, warms, waits = [], [], [], []
        for _ in range(R):
            if have_drake:
                drakes.append(solve_drake(name, N))
            cache = tempfile.mkdtemp(prefix="collocate-bench-cache-")
            empties.append(run_child(name, N, cache, "auto"))
            waits.append(wait_for_compiles(name, N, cache))
            warms.append(run_child(name, N, cache, "auto"))
        drake = fastest(drakes) if have_drake else None
        empty, warm, waited = fastest(empties), fastest(warms), max(waits)
        drake_near = solve_drake(name, N, 0.05) if have_drake else None
        naive = solve_naive(bind(Problem.model_validate(data)))
        memory = run_child(name, N, tempfile.mkdtemp(prefix="collocate-bench-off-"), "off")
        rows.append((name, drake, drake_near, naive, empty, warm, memory, waited))
        print(name, json.dumps({"drake": drake, "naive": naive, "empty": empty, "warm": warm, "memory": memory,
                                "compile_wait": waited}), flush=True)
    out = [f"# collocate vs Drake DirectCollocation (N = {N}, Hermite–Simpson, IPOPT tol 1e-8)", "",
           f"load average at the end: {', '.join(f'{v:.1f}' for v in os.getloadavg())} (2 cores); "
           f"Drake, empty cache and cache warm: the fastest of {R} alternating runs, the others once", "",
           "| problem | Drake build+solve s | naive s | collocate empty cache s | cache warm s | in memory s | "
           "Drake / warm | Drake / empty | naive / warm | objective (Drake; naive; collocate) | iterations cold |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, drake, _, naive, empty, warm, memory, _w in rows:
        d = drake["total"] if drake else float("nan")
        dobj = f"{drake['objective']:.6g}" if drake else "-"
        out.append(f"| {name} | {d:.3f} | {naive['total']:.3f} | {empty['total']:.3f} | {warm['total']:.3f} | "
                   f"{memory['total']:.3f} | {d / warm['total']:.1f}x | {d / empty['total']:.1f}x | "
                   f"{naive['total'] / warm['total']:.1f}x | {dobj}; {naive['objective']:.6g}; {warm['objective']:.6g} | "
                   f"{warm['iterations']} |")
    out += ["", "Warm starts (in the cache-warm process; `warm_start=` the first answer):", "",
            "| problem | repeat: iterations | repeat s | neighbour (+0.05 rad): iterations | neighbour s | "
            "neighbour, solver reused s | neighbour / cold | Drake neighbour (cold) s |",
            "|---|---|---|---|---|---|---|---|"]
    for name, drake, drake_near, naive, empty, warm, memory, _w in rows:
        dn = f"{drake_near['total']:.3f}" if drake_near else "-"
        out.append(f"| {name} | {warm['repeat_iterations']} | {warm['repeat_time']:.3f} | {warm['neighbour_iterations']} | "
                   f"{warm['neighbour_time']:.3f} | {warm['neighbour_time_reused']:.3f} | "
                   f"{warm['neighbour_time_reused'] / warm['total']:.0%} | {dn} |")
    out += ["", "Split of the cache-warm first solve (s):", "", "| problem | build | solve | verify |", "|---|---|---|---|"]
    for name, *_rest in rows:
        warm = _rest[4]
        out.append(f"| {name} | {warm['build']:.3f} | {warm['solve']:.3f} | {warm['verify']:.3f} |")
    text = "\n".join(out) + "\n"
    print(text)
    print(f"written to {write_result('drake.md', text)}")


if __name__ == "__main__":
    main()
