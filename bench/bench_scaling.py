"""How build and iteration costs grow with N: the first-ever build and the time per iteration.

Run: ``python -m bench.bench_scaling [--N 50 100 200 400 800 1600] [--problems cartpole pendulum acrobot]``.
Writes bench/results/scaling.md.

The claim checked (issue 10): time per iteration grows at most like N^1.1 and the first-ever build
at most like N^0.5.  For each problem (bench/bench_drake.py's pendulum and acrobot, free T, and cart-pole;
Hermite–Simpson, coarse start off so one NLP is built and solved) and each N:

- *first-ever build*: an empty ``COLLOCATE_CACHE_DIR``, ``planner.collocation.prebuild`` (it waits
  for the compiler: graph, generated C, gcc, load), CPU seconds of this process and its compiler
  children, and wall seconds;
- *in-memory build*: ``COLLOCATE_COMPILE=off``, ``prebuild`` again (the SX build a first process
  uses while the library compiles in the background);
- *per iteration*: ``planner.solve`` on the compiled structure (cache hit), IPOPT's time
  (``stats.solve_time``, wall) over its iterations (the claim's measure), and the CPU seconds of
  the whole call (verification included) over the iterations; the fastest of ``--repeats`` solves.

The exponents are least-squares slopes of log(time) against log(N).  The machine is shared
(2 cores): CPU seconds are the less noisy of the two clocks.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.bench_drake import problems
from bench.report import write_result
from planner.nlp.store import COMPILER, compiler_available
from planner.collocation import prebuild
from planner.nlp.compiled import CACHE
from planner.problem import Problem, bind
from planner.solve import solve

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_NS = (50, 100, 200, 400, 800, 1600)
LIMIT_ITERATION = 1.1  # the bounds on the exponents
LIMIT_BUILD = 0.5


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the compiler)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def _with_env(**env: str):
    """Set environment variables; returns the previous values for :func:`_restore`."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    return saved


def _restore(saved: dict) -> None:
    for k, v in saved.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v


def measure(name: str, N: int, memory: bool = True, repeats: int = 2) -> dict:
    """One problem at one N: first-ever build (compiled), in-memory build, per-iteration times (best of ``repeats``)."""
    data = problems(N)[name]
    data["transcription"]["coarse_start"] = "off"
    data["solver"]["max_wall_time"] = 3600.0
    problem = Problem.model_validate(data)
    bound = bind(problem)
    bound.model.f_inverse_dynamics  # the model's own compile is not the NLP's build
    out: dict = {"N": N}
    saved = _with_env(COLLOCATE_COMPILE="sync", COLLOCATE_CACHE_DIR=tempfile.mkdtemp(prefix="collocate-scaling-"))
    try:
        cpu, wall = _cpu(), time.perf_counter()
        prebuild(bound)
        out["build_cpu"], out["build_wall"] = _cpu() - cpu, time.perf_counter() - wall
        walls, cpus = [], []
        for _ in range(repeats):  # the same cold solve again: the fastest is the least disturbed
            cpu = _cpu()
            sol = solve(problem)
            cpus.append(_cpu() - cpu)
            walls.append(sol.stats.solve_time)
        out["solve_cpu"], out["solve_wall"] = min(cpus), min(walls)
        out["iterations"] = max(1, sol.stats.iterations or 1)
        out["status"] = sol.status.value
        out["objective"] = sol.objective
        out["cache_hit"] = sol.stats.cache_hit
        if memory:
            os.environ["COLLOCATE_COMPILE"] = "off"
            cpu, wall = _cpu(), time.perf_counter()
            CACHE.clear()  # the same structure key: forget the compiled one so it is built again
            prebuild(bound)
            out["memory_cpu"], out["memory_wall"] = _cpu() - cpu, time.perf_counter() - wall
    finally:
        _restore(saved)
    out["iter_wall_ms"] = 1e3 * out["solve_wall"] / out["iterations"]
    out["iter_cpu_ms"] = 1e3 * out["solve_cpu"] / out["iterations"]
    return out


def slope(Ns, ts) -> float:
    """Least-squares slope of log(t) against log(N)."""
    return float(np.polyfit(np.log(np.asarray(Ns, float)), np.log(np.asarray(ts, float)), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--N", type=int, nargs="+", default=list(DEFAULT_NS))
    ap.add_argument("--problems", nargs="+", default=["cartpole", "pendulum", "acrobot"])
    ap.add_argument("--repeats", type=int, default=2, help="solves per N (the fastest counts)")
    ap.add_argument("--no-memory", action="store_true", help="skip the in-memory (SX) build column")
    args = ap.parse_args()
    if not compiler_available():
        print(f"no C compiler ({COMPILER!r}, set $COLLOCATE_CC): the first-ever build column is the in-memory build")
    out = ["# Build and iteration cost against N (Hermite–Simpson, coarse start off)", "",
           f"load average at the start: {', '.join(f'{v:.1f}' for v in os.getloadavg())} (2 cores)", ""]
    summary = []
    for name in args.problems:
        rows = []
        for N in args.N:
            r = measure(name, N, memory=not args.no_memory, repeats=args.repeats)
            rows.append(r)
            print(name, json.dumps(r), flush=True)
        Ns = [r["N"] for r in rows]
        fits = {"build_cpu": slope(Ns, [r["build_cpu"] for r in rows]),
                "build_wall": slope(Ns, [r["build_wall"] for r in rows]),
                "iter_cpu_ms": slope(Ns, [r["iter_cpu_ms"] for r in rows]),
                "iter_wall_ms": slope(Ns, [r["iter_wall_ms"] for r in rows])}
        if not args.no_memory:
            fits["memory_cpu"] = slope(Ns, [r["memory_cpu"] for r in rows])
        out += [f"## {name}", "",
                "| N | first-ever build CPU s | wall s | in-memory build CPU s | iterations | per iteration IPOPT wall ms "
                "| per iteration, solve + verify CPU ms | status, objective |", "|---|---|---|---|---|---|---|---|"]
        for r in rows:
            mem = f"{r['memory_cpu']:.3f}" if "memory_cpu" in r else "-"
            out.append(f"| {r['N']} | {r['build_cpu']:.3f} | {r['build_wall']:.3f} | {mem} | {r['iterations']} | "
                       f"{r['iter_wall_ms']:.2f} | {r['iter_cpu_ms']:.2f} | {r['status']}, {r['objective']:.6g} |")
        out += ["", "Fitted exponents (time ~ N^k, least squares over the rows above):", ""]
        for key, k in fits.items():
            limit = LIMIT_BUILD if key.startswith("build") else LIMIT_ITERATION if key.startswith("iter") else None
            verdict = "" if limit is None else f" (issue's bound {limit}: {'met' if k <= limit else 'NOT met'})"
            out.append(f"- {key}: k = {k:.2f}{verdict}")
            summary.append(f"{name} {key}: k = {k:.2f}{verdict}")
        out.append("")
    text = "\n".join(out) + "\n"
    print(text)
    print("\n".join(summary))
    print(f"written to {write_result('scaling.md', text)}")


if __name__ == "__main__":
    main()
