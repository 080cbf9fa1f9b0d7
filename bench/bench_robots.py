"""Robots benchmark: cost growth with the number of joints, and what obstacles add, in one run.

Run: ``python -m bench.bench_robots [--repeats 1]``.  Writes bench/results/robots.md.

- *arm2*: problems/arm2_p2p_mintime.toml switched to the Panda's transcription (Hermite–Simpson,
  N = 50): the baseline every ratio is against.
- *panda*: problems/panda_p2p_mintime.toml (7 joints, minimum time under the URDF limits, N = 50).
- *ur5 reach*: problems/ur5_reach_around_sphere.toml (6 joints, pose goal, a ball, N = 30), and
  the same without the ball (what the clearance rows cost).
- *cold*: the first solve of a structure in this process (URDF parse and compile, NLP build, solve,
  verification; every cache cleared before, the disk cache off); *warm*: the same problem again
  (cached structure: IPOPT and verification only).  Medians over the repeats.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

os.environ["COLLOCATE_COMPILE"] = "off"  # in-memory builds: the disk cache would make "cold" warm

# after the environment is set
from bench.report import write_result
import planner
from planner.terms.task_space import obstacles as _obstacles
from planner.verify import integrators as verify_integrators
from planner.dynamics import kinematics as _kinematics
from planner.dynamics import models as _models
from planner.dynamics import urdf as _urdf
from planner.nlp.compiled import CACHE

ROOT = Path(__file__).resolve().parent.parent


def clear_caches() -> None:
    """Forget every parsed URDF and compiled function, as in a fresh process (imports stay)."""
    CACHE.clear()
    _models._compile.cache_clear()
    verify_integrators._interval_integrator.cache_clear()
    with _urdf._CACHE_LOCK:
        _urdf._CACHE.clear()
    _kinematics._pose_function.cache_clear()
    _kinematics._stick_function.cache_clear()
    _obstacles._obstacle_function.cache_clear()
    _obstacles._ends_function.cache_clear()


def problems() -> list[tuple[str, planner.Problem]]:
    arm2 = planner.load_problem(ROOT / "problems" / "arm2_p2p_mintime.toml")
    arm2.transcription.method, arm2.transcription.N = "hermite_simpson", 50
    reach = planner.load_problem(ROOT / "problems" / "ur5_reach_around_sphere.toml")
    free = reach.model_copy(update={"obstacles": None})
    return [("arm2 (2 joints), HS N = 50", arm2),
            ("panda (7 joints), HS N = 50", planner.load_problem(ROOT / "problems" / "panda_p2p_mintime.toml")),
            ("ur5 reach, no ball (6 joints), HS N = 30", free),
            ("ur5 reach around the ball, HS N = 30", reach)]


def timed(problem) -> tuple[float, planner.Solution]:
    started = time.perf_counter()
    sol = planner.solve(problem)
    return time.perf_counter() - started, sol


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    rows = ["| problem | variables | constraints | iterations | status | passed | cold s | cold build s | warm s | "
            "cold / arm2 | warm / arm2 | per iteration / arm2 |", "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    base = None
    for name, problem in problems():
        cold, warm, builds, sols = [], [], [], []
        for _ in range(args.repeats):
            clear_caches()
            t, sol = timed(problem)
            cold.append(t)
            builds.append(sol.stats.build_time)
            sols.append(sol)
            warm.append(timed(problem)[0])
        sol = sols[-1]
        c, w, b = statistics.median(cold), statistics.median(warm), statistics.median(builds)
        it = sol.stats.iterations or 1
        if base is None:
            base = (c, w, w / it)
        rows.append(f"| {name} | {sol.stats.n_variables} | {sol.stats.n_constraints} | {sol.stats.iterations} | "
                    f"{sol.status.value} | {sol.verification.passed if sol.verification else None} | {c:.2f} | "
                    f"{b:.2f} | {w:.2f} | {c / base[0]:.1f}x | {w / base[1]:.1f}x | {(w / it) / base[2]:.1f}x |")
        print(rows[-1], flush=True)
    text = ("# Robots benchmark\n\n" + __doc__.split("\n\n", 1)[1].strip() + "\n\n"
            f"repeats: {args.repeats}; machine: {os.cpu_count()} cores (shared)\n\n" + "\n".join(rows) + "\n")
    print(f"wrote {write_result('robots.md', text)}")


if __name__ == "__main__":
    main()
