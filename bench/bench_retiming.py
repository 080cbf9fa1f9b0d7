"""Retiming benchmark: toppra and ruckig against the collocation min-time solve of the same motion.

Run: ``python -m bench.bench_retiming [--repeats 5]``.  Writes bench/results/retiming.md and prints it.

The motion is problems/arm2_p2p_mintime.toml: the seed's two-link arm from hanging to
``(0, pi/2)`` at rest, |tau| <= 40 N m.

- *collocation*: that problem (min-time over a free path, Radau N = 40) with ``planner.solve``;
  cold = first solve of the structure in this process, warm = cached NLP.  The baseline.
- *toppra*: the straight joint-space line between the same states, 200 grid points, torque limits
  from the model's inverse dynamics: ``retime`` alone (toppra passes incl. the dense self-check)
  and ``planner.solve`` (plus sampling and verification with forward simulation).
- *stock toppra*: the same with toppra's own pipeline, per-point ``inv_dyn`` callbacks and the
  default ``compute_trajectory`` output (``ParametrizeSpline``); its torque overshoot is measured
  on a dense grid.
- *ruckig*: problems/arm2_ruckig.toml (kinematic limits chosen so |tau| <= 40): ruckig's
  ``calculate`` alone and ``planner.solve``.
Medians over the repeats, wall-clock seconds, all in one run; ratios against the warm
collocation solve of the same run.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import statistics
import time
from pathlib import Path

import numpy as np

from bench.report import write_result
import planner
from planner.nlp.compiled import CACHE
from planner.problem import bind
from planner.retiming.path import as_toppra_path, problem_path
from planner.retiming.ruckig_adapter import RESULTS as RUCKIG_RESULTS, WORKING, _calculate
from planner.retiming.timing import retime

ROOT = Path(__file__).resolve().parent.parent


def _median_time(fn, repeats: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - started)
    return statistics.median(times), out


def _line_problem(grid_points: int = 200) -> dict:
    base = planner.load_problem(ROOT / "problems" / "arm2_p2p_mintime.toml").model_dump(mode="json", exclude_none=True)
    for key in ("horizon", "transcription", "cost"):
        base.pop(key, None)
    base.update(name="arm2_line_toppra", method="toppra", path={"grid_points": grid_points})
    return base


def _stock_toppra(bound, grid_points: int):
    """toppra's own pipeline: per-point inverse dynamics, default spline parametrizer."""
    import toppra.algorithm as ta
    from toppra.constraint import DiscretizationType, JointTorqueConstraint

    path = problem_path(bound)
    lim = np.column_stack([bound.tau_min, bound.tau_max])
    con = JointTorqueConstraint(bound.model.inverse_dynamics, lim, np.zeros(bound.model.nu),
                                discretization_scheme=DiscretizationType.Interpolation)
    algo = ta.TOPPRA([con], as_toppra_path(path), gridpoints=np.linspace(0, path.length, grid_points),
                     solver_wrapper="seidel")
    return algo.compute_trajectory()


def _torque_overshoot(bound, traj, n: int = 20001) -> tuple[float, float]:
    """Max |tau| of a toppra output trajectory on a dense grid, and its excess over the limit (fraction)."""
    t = np.linspace(0.0, traj.duration, n)
    q, qd, qdd = traj(t, 0), traj(t, 1), traj(t, 2)
    tau = np.array([bound.model.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(n)])
    peak = float(np.max(np.abs(tau)))
    return peak, peak / float(np.max(bound.tau_max)) - 1.0


def run(repeats: int) -> list[str]:
    logging.getLogger("toppra").setLevel(logging.ERROR)
    mintime = planner.load_problem(ROOT / "problems" / "arm2_p2p_mintime.toml")
    ruck = planner.load_problem(ROOT / "problems" / "arm2_ruckig.toml")
    line = _line_problem(200)
    bound_line = bind(line)
    bound_ruck = bind(ruck)

    CACHE.clear()
    t_cold, sol_c = _median_time(lambda: planner.solve(mintime), 1)
    t_warm, sol_c = _median_time(lambda: planner.solve(mintime), repeats)
    planner.solve(line)  # imports toppra, compiles the vectorized inverse dynamics
    t_retime, res = _median_time(lambda: retime(bound_line, problem_path(bound_line)), repeats)
    t_tsolve, sol_t = _median_time(lambda: planner.solve(line), repeats)
    t_stock, stock = _median_time(lambda: _stock_toppra(bound_line, 200), repeats)
    peak, over = _torque_overshoot(bound_line, stock)
    planner.solve(ruck)
    t_calc, (code, traj, _, _) = _median_time(lambda: _calculate(bound_ruck), max(repeats, 20))
    assert code == WORKING
    t_rsolve, sol_r = _median_time(lambda: planner.solve(ruck), repeats)

    def row(label, seconds, duration, status, peak_tau, note=""):
        peak_text = "-" if peak_tau is None else f"{peak_tau:.2f}"
        return (f"| {label} | {seconds * 1e3:.2f} | {t_warm / seconds:.1f}x | {duration:.4f} | "
                f"{duration / sol_c.final_time:.3f} | {peak_text} | {status} | {note} |")

    peak_of = lambda sol: float(np.max(np.abs(sol.trajectory.tau)))
    rows = [
        "| run | wall ms | speed-up vs collocation (warm) | duration s | duration / collocation | max abs tau on samples N m | status | note |",
        "|---|---|---|---|---|---|---|---|",
        row("collocation min-time, cold (baseline structure build)", t_cold, sol_c.final_time, sol_c.status.value,
            peak_of(sol_c), "free path, Radau N = 40"),
        row("collocation min-time, warm (baseline)", t_warm, sol_c.final_time, sol_c.status.value, peak_of(sol_c),
            f"{sol_c.stats.iterations} IPOPT iterations"),
        row("toppra `retime` (200 grid points)", t_retime, res.fn.final_time, res.status.value,
            float(np.max(np.abs(res.fn.evaluate(np.linspace(0, res.fn.final_time, 2001))[3]))),
            f"straight line, {res.passes} toppra passes"),
        row("toppra `planner.solve` (+ sampling, verification)", t_tsolve, sol_t.final_time, sol_t.status.value,
            peak_of(sol_t), f"verification passed: {sol_t.verification.passed}"),
        row("stock toppra (per-point inv_dyn, ParametrizeSpline)", t_stock, stock.duration, "-", peak,
            f"dense-grid torque overshoot {over:+.1%}"),
        row("ruckig `calculate`", t_calc, traj.duration, RUCKIG_RESULTS[code][0], None, "kinematics only"),
        row("ruckig `planner.solve` (+ efforts, verification)", t_rsolve, sol_r.final_time, sol_r.status.value,
            peak_of(sol_r), f"verification passed: {sol_r.verification.passed}"),
    ]
    return rows


def grid_sweep(repeats: int) -> list[str]:

    rows = ["| grid points | retime ms | duration s | first-pass torque excess N m | passes |", "|---|---|---|---|---|"]
    for n in (50, 100, 200, 400, 800):
        bound = bind(_line_problem(n))
        path = problem_path(bound)
        t, res = _median_time(lambda: retime(bound, path), repeats)
        rows.append(f"| {n} | {t * 1e3:.2f} | {res.fn.final_time:.6f} | {res.first_pass_excess['tau_max']:.2e} | "
                    f"{res.passes} |")
    return rows


def deadline_overshoot() -> list[str]:
    """Wall time of solves given deadlines of 0.2, 0.5 and 1.0 s (``deadline_at``), and the overshoot."""
    toppra = planner.load_problem(ROOT / "problems" / "arm2_toppra.toml").model_dump(mode="json", exclude_none=True)
    cases = []
    for n in (200, 2000, 20000):
        data = json.loads(json.dumps(toppra))
        data["path"]["grid_points"] = n
        cases.append((f"toppra, arm2_toppra, {n} grid points", data))
    cases.append(("ruckig, arm2_ruckig", planner.load_problem(ROOT / "problems" / "arm2_ruckig.toml")))
    cases.append(("collocation+toppra, arm2_collocation_toppra",
                  planner.load_problem(ROOT / "problems" / "arm2_collocation_toppra.toml")))
    rows = ["| problem | deadline s | wall s | overshoot ms | overshoot / deadline | status | stopped during |",
            "|---|---|---|---|---|---|---|"]
    for label, data in cases:
        planner.solve(data)  # warm: imports, compiled functions, the collocation NLP
        for budget in (0.2, 0.5, 1.0):
            started = time.monotonic()
            sol = planner.solve(data, deadline_at=started + budget)
            wall = time.monotonic() - started
            during = sol.message.split(" ran out during ")[-1].split(",")[0].split(":")[0] \
                if sol.status.value == "timeout" else "-"
            rows.append(f"| {label} | {budget:g} | {wall:.3f} | {(wall - budget) * 1e3:+.0f} | "
                        f"{wall / budget - 1:+.1%} | {sol.status.value} | {during} |")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="repeats per measurement (median)")
    args = parser.parse_args()
    main_rows = run(args.repeats)
    sweep = grid_sweep(args.repeats)
    deadlines = deadline_overshoot()
    text = "\n".join([
        "# Retiming benchmark", "",
        f"arm2 point-to-point (problems/arm2_p2p_mintime.toml), |tau| <= 40 N m; median of {args.repeats} "
        f"repeats; {platform.processor() or platform.machine()}, Python {platform.python_version()}.", "",
        "## toppra and ruckig against the collocation min-time solve (same run)", "",
        *main_rows, "",
        "Speed-up = warm collocation wall time / this row's wall time.  Durations: collocation optimizes the path "
        "too, so it is the fastest motion; toppra is time-optimal on the straight line; ruckig's kinematic limits "
        "were chosen so its inverse-dynamics torques stay within 40 N m.", "",
        "## toppra grid size (straight line)", "",
        *sweep, "",
        "## Deadlines (`deadline_at`), one solve each after a warm-up", "",
        *deadlines, "",
        "toppra looks at the clock every 256 stage problems, between chunks of its constraint setup and self-check "
        "and between passes; sampling and verification (not interruptible) start only when their estimated cost "
        "fits in the time left.  Overshoot = wall time - deadline.", "",
    ])
    write_result("retiming.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
