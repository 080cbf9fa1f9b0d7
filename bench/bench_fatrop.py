"""``solver.name = "fatrop"`` against ``"ipopt"``: time to a verified answer, and to a fixed-mesh one.

Run: ``python -m bench.bench_fatrop [--repeats 2] [--only pendulum cartpole acrobot]``.
Writes bench/results/fatrop.md.

bench/bench_drake.py's three problems, each at default settings (refined until verified) and on a
fixed Hermite–Simpson mesh of N = 100, solved in a fresh process (bench_drake's child):

- **ipopt**: collocate's default, cache warm (every library the solve uses compiled first:
  ``bench_drake.collocate_run``);
- **fatrop**: the same problem with ``solver.name = "fatrop"`` (planner.nlp.stagewise: the NLP
  lifted to fatrop's stage-wise form and built in memory; fatrop has no disk cache, so its fresh
  process always builds).

Per run: the first solve's wall time (build + solve + verify), iterations, rounds, objective and
bench/independent_check.py's verdict; the identical repeat and the +0.05 rad neighbour, both warm
started from the first answer, and the neighbour again once its solver exists.  ipopt and fatrop
alternate ``--repeats`` times; each keeps its fastest first solve.
"""

from __future__ import annotations

import argparse
import os
import tempfile

from bench.bench_drake import best_of, collocate_run, fastest, problems, run_child
from bench.report import write_result

VARIANTS = (("default", None), ("fixed N = 100", 100))


def fatrop_run(name: str, N: int | None) -> dict:
    """One fresh process solving with fatrop (its own empty cache directory: nothing to load)."""
    return run_child(name, N, tempfile.mkdtemp(prefix="collocate-bench-fatrop-"), "auto", solver="fatrop")


def _check(c: dict) -> str:
    return f"{'pass' if c['passed'] else 'FAIL'} ({c['dense_defect']:.1e} / {c['interval_error']:.1e})"


def _rounds(run: dict) -> str:
    return ", ".join(str(r["iterations"]) for r in run["rounds"]) or "-"


def report(rows: dict, load_start: float, load_end: float, repeats: int) -> str:
    out = ["# solver.name = \"fatrop\" against \"ipopt\" (bench/bench_fatrop.py)", "",
           f"load average (1 min) at the start {load_start:.2f}, at the end {load_end:.2f} (2 cores); "
           f"fresh processes, the fastest first solve of {repeats} alternating runs.  ipopt: cache warm (its "
           "libraries compiled first); fatrop: built in memory in its process (it has no disk cache).  "
           "Check: bench/independent_check.py (dense defect / RK4 one-interval error, both <= 1e-3).", "",
           "| problem | mesh | ipopt s | fatrop s | ipopt / fatrop | iterations (ipopt; fatrop) | "
           "iterations per round (ipopt; fatrop) | objective (ipopt; fatrop) | check (ipopt; fatrop) | "
           "fatrop build s |",
           "|---|---|---|---|---|---|---|---|---|---|"]
    for (name, variant), (ip, fa) in rows.items():
        out.append(f"| {name} | {variant} | {ip['total']:.3f} | {fa['total']:.3f} | {ip['total'] / fa['total']:.2f}x | "
                   f"{ip['iterations']}; {fa['iterations']} | {_rounds(ip)}; {_rounds(fa)} | "
                   f"{ip['objective']:.6g}; {fa['objective']:.6g} | {_check(ip['check'])}; {_check(fa['check'])} | "
                   f"{fa['build']:.3f} |")
    out += ["", "Warm starts from the first answer (same process):", "",
            "| problem | mesh | repeat iterations (ipopt; fatrop) | repeat s | neighbour (+0.05 rad) iterations | "
            "neighbour s | neighbour, solver reused s | neighbour passed |",
            "|---|---|---|---|---|---|---|---|"]
    for (name, variant), (ip, fa) in rows.items():
        out.append(f"| {name} | {variant} | {ip['repeat_iterations']}; {fa['repeat_iterations']} | "
                   f"{ip['repeat_time']:.3f}; {fa['repeat_time']:.3f} | "
                   f"{ip['neighbour_iterations']}; {fa['neighbour_iterations']} | "
                   f"{ip['neighbour_time']:.3f}; {fa['neighbour_time']:.3f} | "
                   f"{ip['neighbour_time_reused']:.3f}; {fa['neighbour_time_reused']:.3f} | "
                   f"{ip['neighbour_passed']}; {fa['neighbour_passed']} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=2, help="alternating runs of each solver (fastest kept)")
    ap.add_argument("--only", nargs="*", help="problem names (default: all three)")
    args = ap.parse_args()
    R = max(1, args.repeats)
    load_start = os.getloadavg()[0]
    rows = {}
    for name in args.only or list(problems()):
        for variant, N in VARIANTS:
            ipopt_runs, fatrop_runs = [], []
            for _ in range(R):
                ipopt_runs.append(collocate_run(name, N))
                fatrop_runs.append(fatrop_run(name, N))
            ip = best_of(ipopt_runs)[1]
            fa = fastest(fatrop_runs)
            rows[(name, variant)] = (ip, fa)
            print(f"{name} {variant}: ipopt {ip['total']:.3f} s ({ip['iterations']} its, {ip['objective']:.6g}), "
                  f"fatrop {fa['total']:.3f} s ({fa['iterations']} its, {fa['objective']:.6g})", flush=True)
    text = report(rows, load_start, os.getloadavg()[0], R)
    write_result("fatrop.md", text)
    print(text)


if __name__ == "__main__":
    main()
