"""Rest and straight-line starts, per problem class (``initial_guess.start``).

Run: ``python -m bench.bench_starts [--only NAME ...]``.  Writes bench/results/starts.md.

Every case is solved at its default settings (refinement to ``tol = 1e-3``, ``objective_tol =
1e-6``) twice in this process with ``COLLOCATE_COMPILE=off`` (NLPs built in memory, so the
iterations are deterministic and no background compile shares the cores): from the straight line
(the default) and from rest (``initial_guess.start = "rest"``).  The classes: swing-ups, whose
straight line the actuators cannot follow (an unactuated joint or an effort limit in the way),
and point-to-point motions, whose line they can.  Reported per start: verified, objective,
intervals, iterations per round, the first round's attempts, seconds (of a second solve: the first
builds every round's structure); and the rest start's objective relative to the line's.
"""

from __future__ import annotations

import argparse
import copy
import os
import platform
import time

os.environ.setdefault("COLLOCATE_COMPILE", "off")  # before planner is imported: in-memory builds only

from bench.bench_drake import problems as drake_problems
from bench.bench_verified import variant, extra_cases, shipped_cases
from bench.report import write_result
from planner import solve

SWING_UPS = ("pendulum_swingup", "pendulum_mintime", "cartpole_swingup", "acrobot_swingup", "pendubot_swingup",
             "acrobot_drake", "drake_pendulum", "drake_cartpole", "drake_acrobot")
POINT_TO_POINT = ("arm2_p2p_effort", "arm2_p2p_mintime", "arm2_jerk_waypoints", "arm_bang_bang", "three_link_prismatic",
                  "bryson_denham", "vanderpol")


def cases() -> dict[str, tuple[str, dict]]:
    """``name -> (class, problem data at default settings)``."""
    pool = {**shipped_cases(False), **extra_cases(False)}
    drake = drake_problems(None)
    # bench_drake's three problems as it poses them (refined from the default N = 50); acrobot_drake
    # is bench_verified's (the same acrobot refined from N = 100)
    pool["drake_pendulum"], pool["drake_cartpole"], pool["drake_acrobot"] = (drake["pendulum"], drake["cartpole"],
                                                                             drake["acrobot"])
    out = {}
    for cls, names in (("swing-up", SWING_UPS), ("point-to-point", POINT_TO_POINT)):
        for name in names:
            out[name] = (cls, variant(pool[name], fixed=False))
    return out


def with_start(data: dict, start: str) -> dict:
    out = copy.deepcopy(data)
    if start == "rest":
        out["initial_guess"] = {"start": "rest"}
    return out


def _attempts(message: str) -> str:
    i = message.find("(attempts: ")
    return message[i + 11:message.find(")", i)] if i >= 0 else "initial guess"


def run(data: dict) -> dict:
    started = time.perf_counter()
    sol = solve(data)
    seconds = time.perf_counter() - started
    return {"passed": bool(sol.verification and sol.verification.passed), "objective": sol.objective,
            "intervals": len(sol.trajectory.pieces.breaks) - 1 if sol.ok else None,
            "rounds": [r.iterations for r in sol.stats.rounds] or [sol.stats.iterations],
            "iterations": sol.stats.iterations, "attempts": _attempts(sol.message), "seconds": seconds}


def cell(r: dict) -> str:
    its = ", ".join(map(str, r["rounds"]))
    obj = "-" if r["objective"] is None else f"{r['objective']:.6g}"
    return (f"{'yes' if r['passed'] else 'NO'} | {obj} | {r['intervals']} | {r['iterations']} ({its}) | "
            f"{r['attempts']} | {r['seconds']:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="only these cases")
    args = parser.parse_args()
    todo = {k: v for k, v in cases().items() if not args.only or k in args.only}
    lines = ["# Rest and straight-line starts (bench/bench_starts.py)", "",
             f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at the start; "
             "COLLOCATE_COMPILE=off (in-memory builds), one process, default settings (refined), wall seconds.", "",
             "Per start: verified | objective | intervals | iterations (per round) | the first round's attempts | s", "",
             "| problem | class | line: verified | objective | intervals | iterations | attempts | s | "
             "rest: verified | objective | intervals | iterations | attempts | s | rest / line objective |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, (cls, data) in todo.items():
        for start in ("line", "rest"):  # build every round's structure first: the timed solves find them
            run(with_start(data, start))
        line, rest = run(with_start(data, "line")), run(with_start(data, "rest"))
        ratio = (f"{rest['objective'] / line['objective']:.3f}" if line["objective"] and rest["objective"] is not None
                 else "-")
        row = f"| {name} | {cls} | {cell(line)} | {cell(rest)} | {ratio} |"
        print(row, flush=True)
        lines.append(row)
    lines += ["", f"Load at the end: {os.getloadavg()[0]:.2f}."]
    path = write_result("starts.md", "\n".join(lines) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
