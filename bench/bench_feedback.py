"""What the feedback gains and their closed-loop check cost per answer, against the solve.

Run: ``python -m bench.bench_feedback [--only NAME ...] [--no-robots] [--quick]``.  Writes
bench/results/feedback.md (``--quick``: one small run of each case, printed, nothing written).

For the acrobot and cart-pole swing-ups (the shipped problems) and a UR5 rest-to-rest motion from
``model.robot`` (the robots extra), in this process with ``COLLOCATE_COMPILE=off`` (in-memory
builds): the solve without ``[feedback]``, then on its answer the gains alone
(:func:`planner.feedback.lqr_gains`: the Riccati equation backward and the fit) and the closed-loop
check alone (:func:`planner.verify.closed_loop.closed_loop_check`: every start of
``feedback.starts = "each"``, the open loop beside it, and the 5 % mismatched model), each timed
on its first call (CasADi functions built) and as the median of repeats.  Reported beside the
solve: the intervals, the runs, both times and their shares of the solve's time, and the closed
loop's worst final-state error against the open loop's.
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import statistics
import time
from pathlib import Path

os.environ.setdefault("COLLOCATE_COMPILE", "off")  # before planner is imported: in-memory builds only

import numpy as np

from bench.report import write_result
from planner import load_problem, solve
from planner.feedback import lqr_gains
from planner.problem import bind
from planner.problem.methods import get_method
from planner.verify.closed_loop import closed_loop_check

ROOT = Path(__file__).resolve().parent.parent
UR5_Q0 = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
UR5_Q1 = [0.8, -1.0, 1.0, -1.2, -1.2, 0.5]


def cases(robots: bool, quick: bool) -> dict[str, tuple[dict, dict]]:
    """``name -> (problem data, [feedback])``; ``quick``: small fixed meshes."""
    out = {}
    acro = load_problem(ROOT / "problems" / "acrobot_swingup.toml").to_data()
    acro["cost"], acro["horizon"] = {"effort": 1.0}, {"T": 6.0}
    cart = load_problem(ROOT / "problems" / "cartpole_swingup.toml").to_data()
    if quick:
        for pr, n in ((acro, 40), (cart, 30)):
            pr["transcription"] = {"method": "hermite_simpson", "N": n, "tol": "off"}
    out["acrobot_swingup (T = 6 s, effort)"] = (acro, {"Q": [10.0, 10.0, 1.0, 1.0], "R": 0.1,
                                                        "mismatch": {"m2": 1.05}})
    out["cartpole_swingup"] = (cart, {"mismatch": {"m_pole": 1.05}})
    if robots:
        ur5 = {"name": "ur5_rest_to_rest", "model": {"robot": "ur5"},
               "initial": {"q": UR5_Q0, "qd": [0.0] * 6}, "final": {"q": UR5_Q1, "qd": [0.0] * 6},
               "horizon": {"T": 2.0}, "cost": {"effort": 1.0},
               "transcription": {"method": "hermite_simpson", "N": 8 if quick else 30, "tol": "off"}}
        out["ur5 rest-to-rest"] = (ur5, {"mismatch_link_mass": {"wrist_3_link": 1.05}})
    return out


def _timed(fn, repeats: int) -> tuple[object, float, float]:
    """``(result, first call s, median of the repeats s)``."""
    t0 = time.perf_counter()
    result = fn()
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return result, first, statistics.median(times) if times else first


def row(name: str, problem: dict, feedback: dict, repeats: int) -> str:
    sol = solve(copy.deepcopy(problem))
    if not sol.ok:
        return f"| {name} | {sol.status.value} | | | | | | | | |"
    bound = bind({**copy.deepcopy(problem), "feedback": feedback})
    fn = get_method(sol.method).rebuild(bound, sol)
    t = np.asarray(sol.trajectory.t, dtype=float)
    gains, g_first, g_med = _timed(lambda: lqr_gains(bound, fn, t), repeats)
    cl, c_first, c_med = _timed(lambda: closed_loop_check(bound, fn, gains), repeats)
    solve_s = sol.stats.total_time
    intervals = len(np.asarray(gains.breaks)) - 1
    return (f"| {name} | {intervals} | {len(cl.runs)} | {solve_s:.3g} | {g_first:.3g} / {g_med:.3g} | "
            f"{100 * g_med / solve_s:.1f} % | {c_first:.3g} / {c_med:.3g} | {100 * c_med / solve_s:.1f} % | "
            f"{cl.worst_final_state_error:.2g} | {cl.open_loop_worst_final_state_error:.3g} |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="only these cases (a name's first word)")
    parser.add_argument("--no-robots", action="store_true", help="leave out the UR5 (robots extra)")
    parser.add_argument("--quick", action="store_true", help="small meshes, no repeats, nothing written")
    args = parser.parse_args()
    repeats = 0 if args.quick else 5
    selected = cases(not args.no_robots, args.quick)
    if args.only:
        selected = {k: v for k, v in selected.items() if k.split()[0] in args.only}
    lines = ["# Feedback gains and closed-loop checks per answer (bench/bench_feedback.py)", "",
             f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at the start; "
             "COLLOCATE_COMPILE=off (in-memory builds), one process, wall seconds.", "",
             "Solve: the answer without `[feedback]` (build, solve, refinement, verification).  Gains: "
             "`lqr_gains` on that answer; closed loop: `closed_loop_check` with `feedback.starts = \"each\"` "
             "(2 nx + 2 starts) on the planned and the 5 % mismatched model, each beside its open loop; "
             f"first call / median of {repeats} repeats.", "",
             "| problem | intervals | runs | solve s | gains s (first / median) | gains / solve | "
             "closed loop s (first / median) | closed loop / solve | closed-loop worst error | open-loop worst |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, (problem, feedback) in selected.items():
        line = row(name, problem, feedback, repeats)
        print(line, flush=True)
        lines.append(line)
    lines += ["", f"Load at the end: {os.getloadavg()[0]:.2f}."]
    if args.quick:
        print("--quick: nothing written")
        return 0
    path = write_result("feedback.md", "\n".join(lines) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
