"""Verified by default: what the default settings give and cost against the fixed mesh.

Run: ``python -m bench.bench_verified [--only NAME ...] [--no-robots]``.  Writes bench/results/verified.md.

For every shipped collocation problem and the issue's extra cases (the Drake-benchmark acrobot,
UR5 and Panda point-to-point motions from ``model.robot``, a hand-written 3-link URDF with a
prismatic joint, the bang-bang arm), each solved twice in this process with
``COLLOCATE_COMPILE=off`` (NLPs built in memory, no background compiles): with the problem's own
settings and ``transcription.tol = "off"`` (its fixed mesh), and at the default settings
(refinement to ``tol = 1e-3``, ``objective_tol = 1e-6``).  Reported: passed, objective (and its
error against a known optimum), intervals, rounds, the objective error estimate, seconds, and the
default's time as a multiple of the fixed mesh's.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import platform
import time
from pathlib import Path

os.environ.setdefault("COLLOCATE_COMPILE", "off")  # before planner is imported: in-memory builds only

from bench.bench_drake import problems as drake_problems
from bench.report import write_result
from planner import load_problem, solve
from tests.planner.collocation.references import arm_bang_bang

ROOT = Path(__file__).resolve().parent.parent
PI = math.pi

# Known optima (objective values) and where they come from.
OPTIMA = {
    "bryson_denham": (4.0, "4 / (9 l), l = 1/9 (Bryson and Ho)"),
    "double_integrator_mintime": (2.0, "T = 2 (bang-bang)"),
    "di_mintime_even": (2.0, "T = 2, the switch on a knot"),
    "di_mintime_odd": (2.0, "T = 2, the switch between knots"),
    "goddard": (-1.01284, "COPS 3.0: h(T) = 1.01284"),
    "catalyst_mixing": (1.0 - 0.048055, "COPS 3.0: conversion 0.048055"),
    "arm_bang_bang": (0.40872385, "shooting of the switching structure (tests/planner/collocation/references.py)"),
    "block_move": (12.0, "12 (analytic)"),
    "point_mass_max_reach": (-0.25, "-1/4 (analytic)"),
}

THREE_LINK_URDF = """<robot name="three_link_prismatic">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.05" iyz="0" izz="0.05"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.2 0 0"/><mass value="1.0"/>
      <inertia ixx="0.005" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <link name="link3">
    <inertial><origin xyz="0.15 0 0"/><mass value="0.5"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/><axis xyz="0 1 0"/>
    <limit lower="-3.0" upper="3.0" effort="60" velocity="4"/>
  </joint>
  <joint name="slide" type="prismatic">
    <parent link="link1"/><child link="link2"/><origin xyz="0.5 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.4" effort="80" velocity="1.0"/>
  </joint>
  <joint name="wrist" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0.4 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-2.5" upper="2.5" effort="15" velocity="5"/>
  </joint>
</robot>
"""


def extra_cases(robots: bool) -> dict[str, dict]:
    """The issue's cases besides the shipped problems, as problem data (their own settings)."""
    acrobot = drake_problems(100)["acrobot"]
    acrobot["name"] = "acrobot_drake"
    out = {"acrobot_drake": acrobot}
    for name, N in (("di_mintime_even", 100), ("di_mintime_odd", 101)):
        out[name] = dict(name=name, model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                         final={"q": [1.0], "qd": [0.0]}, horizon={"T_min": 0.5, "T_max": 10.0, "T_guess": 2.0},
                         limits={"tau_max": [1.0]}, cost={"time": 1.0}, transcription={"N": N})
    arm = arm_bang_bang("hermite_simpson", 30, None)
    arm["transcription"].pop("tol", None)
    out["arm_bang_bang"] = arm
    out["three_link_prismatic"] = dict(
        name="three_link_prismatic", model={"urdf_text": THREE_LINK_URDF},
        initial={"q": [-1.2, 0.05, 0.0], "qd": [0.0, 0.0, 0.0]}, final={"q": [1.0, 0.35, -0.8], "qd": [0.0, 0.0, 0.0]},
        horizon={"T_min": 0.3, "T_max": 4.0, "T_guess": 1.5}, cost={"effort": 0.01, "time": 1.0},
        transcription={"N": 40})
    if robots:
        out["ur5_p2p"] = dict(name="ur5_p2p", model={"robot": "ur5"},
                              initial={"q": [0.0, -1.2, 1.2, 0.0, 0.0, 0.0], "qd": [0.0] * 6},
                              final={"q": [1.0, -0.6, 0.6, 0.5, 0.5, 0.5], "qd": [0.0] * 6},
                              horizon={"T_min": 0.5, "T_max": 5.0, "T_guess": 2.0}, cost={"effort": 0.01, "time": 1.0},
                              transcription={"N": 40})
    return out


def shipped_cases(robots: bool) -> dict[str, dict]:
    """The shipped collocation problems, as problem data."""
    out = {}
    for path in sorted((ROOT / "problems").glob("*.toml")):
        problem = load_problem(path)
        if problem.method != "collocation" or (not robots and problem.model.robot is not None):
            continue
        out[path.stem] = problem.model_dump(mode="json", exclude_none=True)
    return out


def variant(data: dict, fixed: bool) -> dict:
    """The problem with a fixed mesh (its own settings, ``tol = "off"``) or at the default settings
    (its own ``tol``, ``objective_tol`` and ``max_intervals`` removed)."""
    out = copy.deepcopy(data)
    tr = out.setdefault("transcription", {})
    for key in ("tol", "objective_tol", "max_intervals"):
        tr.pop(key, None)
    if fixed:
        tr["tol"] = "off"
    return out


def _run(data: dict) -> tuple:
    started = time.perf_counter()
    sol = solve(data)
    return sol, time.perf_counter() - started


def row(name: str, data: dict) -> str:
    fixed, t_fixed = _run(variant(data, fixed=True))
    default, t_default = _run(variant(data, fixed=False))
    ref = OPTIMA.get(name)

    def err(sol) -> str:
        if ref is None or sol.objective is None:
            return ""
        return f" ({abs(sol.objective - ref[0]) / max(1.0, abs(ref[0])):.1e})"

    def n_of(sol) -> int:
        v = sol.verification
        return len(v.interval_defects) if v and v.interval_defects else 0

    fv, dv = fixed.verification, default.verification
    oe = default.stats.objective_error
    its = [r.iterations for r in default.stats.rounds]
    later = f"{max(its[1:]) / max(1, its[0]):.0%}" if len(its) > 1 else "-"
    return (f"| {name} | {'yes' if fv.passed else 'NO'} | {fixed.objective:.8g}{err(fixed)} | {n_of(fixed)} | "
            f"{t_fixed:.2f} | {'yes' if dv.passed else 'NO'} | {default.objective:.8g}{err(default)} | {n_of(default)} | "
            f"{len(default.stats.rounds)} | {', '.join(map(str, its))} | {later} | {'-' if oe is None else f'{oe:.1e}'} | {default.stats.stopped_by or '-'} | "
            f"{t_default:.2f} | {t_default / max(t_fixed, 1e-9):.1f}x |")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", default=None, help="only these cases")
    parser.add_argument("--no-robots", action="store_true", help="leave out the model.robot cases (robots extra)")
    args = parser.parse_args()
    robots = not args.no_robots
    cases = {**shipped_cases(robots), **extra_cases(robots)}
    if args.only:
        cases = {k: v for k, v in cases.items() if k in args.only}
    lines = ["# Verified by default (bench/bench_verified.py)", "",
             f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f} at the start; "
             "COLLOCATE_COMPILE=off (in-memory builds), one process, wall seconds.", "",
             "Fixed mesh: the problem's own N with `transcription.tol = \"off\"`; default: refinement on "
             "(`tol = 1e-3`, `objective_tol = 1e-6`).  In parentheses: the error against the known optimum "
             "(relative to max(1, |J*|)).", "",
             "| problem | fixed: passed | objective | N | s | default: passed | objective | intervals | rounds | "
             "iterations per round | largest later round / first | objective error est. | stopped by | s | "
             "default / fixed |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name, data in cases.items():
        line = row(name, data)
        print(line, flush=True)
        lines.append(line)
    lines += ["", "Known optima: " + "; ".join(f"{k}: {v[1]}" for k, v in OPTIMA.items()),
              f"Load at the end: {os.getloadavg()[0]:.2f}."]
    path = write_result("verified.md", "\n".join(lines) + "\n")
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
