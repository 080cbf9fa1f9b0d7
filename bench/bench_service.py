"""Service benchmark: what the Zenoh service costs and gains against solving in-process, in one run.

Run: ``python -m bench.bench_service [--repeats 30] [--quick]``.  Writes bench/results/service.md.

- *round trip*: a tiny problem (point mass, N = 20, trapezoidal) solved by ``PlannerClient.plan``
  against a local ``collocate serve`` (loopback, 1 worker, warm), versus ``planner.solve`` of the
  same problem in this process (warm).  The difference is the service's overhead per request.
- *throughput*: a batch of requests kept 4 in flight, against 1 and then 2 workers, versus the
  same batch solved one after another in this process.
- *encoding*: a 10 000-sample trajectory of 10 values per sample, JSON against the binary
  encoding, encode + decode.
- *deadlines*: collocation requests with a deadline of 0.2, 0.5 and 1.0 s, cold (a structure
  never built: the acrobot on a fresh N, whose build alone takes seconds) and warm (the pendulum
  swing-up on N = 400, built before, whose full solve takes seconds); the answer's arrival
  against the promise of deadline + 10 % + 50 ms.
- *recovery*: a worker killed in the middle of a solve, the time from the kill to the error
  answer of its request and to a replacement worker being ready.
- *starts*: one ``solver.starts = K`` query (the acrobot swing-up on N = 100, fixed mesh), its
  wall time solved in-process (the K starts one after the other), through a 1-worker service
  (the same, in the worker) and through a 2-worker service (the starts fanned out, one part per
  worker at a time, then a gather part); the minimum of the repeats, and the objectives, which
  must agree.  ``--only starts`` runs this section alone.
- *re-plans*: the Drake-benchmark problems (bench/bench_drake.py, N = 100), through a 1-worker
  service whose structures are built: the neighbour (initial angles + 0.05 rad) sent cold, sent
  naming the first answer (``warm_start``), and solved in-process with ``warm_start=`` the
  in-process first answer; then a controller's chain of re-plans, each from the last answer with
  the angles moved 0.02 rad further.  Medians of the repeats.  ``--only replan`` runs this
  section alone (written to service_replan.md).
Every ratio is against the in-process baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import statistics
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import zenoh

from bench.report import write_result
import planner
from planner.collocation import prebuild
from planner.results.solution import Solution, Status, Trajectory
from service.client import PlannerClient
from service.config import pick_free_port, zenoh_config
from service.protocol import DEFAULT_PREFIX, decode_solution, encode_solution, make_request

ROOT = Path(__file__).resolve().parent.parent
TINY = {"name": "tiny", "model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]},
        "final": {"q": [1], "qd": [0]}, "horizon": {"T": 1}, "cost": {"effort": 1},
        "transcription": {"method": "trapezoidal", "N": 20}}


class Server:
    """A ``python -m service serve`` subprocess on a free loopback port."""

    def __init__(self, workers: int, *extra: str) -> None:
        self.endpoint = f"tcp/127.0.0.1:{pick_free_port()}"
        self.instance = f"bench-{workers}w"
        self.proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--listen", self.endpoint,
                                      "--workers", str(workers), "--instance", self.instance,
                                      "--max-queue", "64", "--log-level", "WARNING", *extra],
                                     cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        ready = threading.Event()

        def read() -> None:
            for line in self.proc.stdout:
                if line.startswith("collocate serve: ready"):
                    ready.set()

        threading.Thread(target=read, daemon=True).start()
        if not ready.wait(120):
            self.close()
            raise RuntimeError("the service did not start")

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


def median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples)


def in_process(problem, repeats: int) -> list[float]:
    for _ in range(2):
        planner.solve(problem)
    out = []
    for _ in range(repeats):
        started = time.perf_counter()
        sol = planner.solve(problem)
        out.append(time.perf_counter() - started)
        assert sol.ok, sol.message
    return out


def round_trips(client: PlannerClient, problem, repeats: int, encoding: str = "json") -> tuple[list, list]:
    for _ in range(3):
        client.plan(problem, 60, encoding=encoding)
    rt, worker = [], []
    for _ in range(repeats):
        result = client.plan_detailed(problem, 60, encoding=encoding)
        assert result.solution.ok, result.solution.message
        rt.append(result.round_trip_s)
        worker.append(result.meta.solve_s)
    return rt, worker


def throughput(client: PlannerClient, problems: list, in_flight: int = 4) -> float:
    """Solves per second with ``in_flight`` requests outstanding."""
    client.plan(problems[0], 120)  # warm every worker's cache a little
    started = time.perf_counter()
    with ThreadPoolExecutor(in_flight) as pool:
        sols = list(pool.map(lambda p: client.plan(p, 300), problems))
    elapsed = time.perf_counter() - started
    assert all(s.ok for s in sols)
    return len(problems) / elapsed


def encoding_costs(repeats: int) -> dict:
    m = 10_000
    rng = np.random.default_rng(0)
    traj = Trajectory(t=np.linspace(0, 10, m), q=rng.normal(size=(m, 3)), qd=rng.normal(size=(m, 3)),
                      qdd=rng.normal(size=(m, 2)), tau=rng.normal(size=(m, 1)))
    sol = Solution(status=Status.OPTIMAL, trajectory=traj)  # 10 values per sample
    out = {}
    for enc in ("json", "binary"):
        times = []
        for _ in range(repeats):
            started = time.perf_counter()
            payload = encode_solution(sol, enc)
            decode_solution(payload)
            times.append(time.perf_counter() - started)
        out[enc] = (statistics.median(times), len(payload))
    return out


def _timed_query(session: zenoh.Session, payload: bytes, timeout: float = 120.0) -> tuple[float, str]:
    """Seconds from sending one plan query to its reply, and what came back (a status or an error code)."""
    started = time.perf_counter()
    replies = list(session.get(f"{DEFAULT_PREFIX}/plan", payload=payload, timeout=timeout))
    elapsed = time.perf_counter() - started
    reply = replies[0]
    if reply.ok is not None:
        return elapsed, decode_solution(reply.ok.payload.to_bytes()).status.value
    return elapsed, json.loads(reply.err.payload.to_bytes())["code"]


def _workers_ready(client: PlannerClient, instance: str, count: int, timeout: float = 120.0) -> float:
    started = time.perf_counter()
    while time.perf_counter() - started < timeout:
        if client.health(instance)[0]["workers_ready"] >= count:
            return time.perf_counter() - started
        time.sleep(0.02)
    raise RuntimeError("the workers did not come back")


def deadlines(quick: bool) -> tuple[list, list]:
    """Deadline rows ``(kind, deadline, seconds to the answer, answer)`` and recovery times."""
    server = Server(1, "--hard-timeout-grace", "1")
    rows, recovery = [], []
    try:
        with PlannerClient(server.endpoint) as client:
            client.wait_for_instances(1, 10)
            session = zenoh.open(zenoh_config(role="client", connect=[server.endpoint]))
            warm = planner.load_problem(ROOT / "problems" / "pendulum_swingup.toml").model_dump(mode="json")
            warm["transcription"].update(N=400, coarse_start="off")
            client.plan(warm, 300)  # builds the structure (and measures nothing)
            for n, deadline in enumerate((0.2, 0.5, 1.0) * (1 if quick else 2)):
                elapsed, what = _timed_query(session, make_request(warm, deadline=deadline))
                rows.append(("warm", deadline, elapsed, what))
                cold = planner.load_problem(ROOT / "problems" / "acrobot_swingup.toml").model_dump(mode="json")
                cold["transcription"]["N"] = 1700 + n  # a structure this worker never built
                elapsed, what = _timed_query(session, make_request(cold, deadline=deadline))
                rows.append(("cold", deadline, elapsed, what))
                _workers_ready(client, server.instance, 1)
                time.sleep(1.5)  # the overrunning build is killed 1 s after its budget: wait for its replacement
                _workers_ready(client, server.instance, 1)
            for _ in range(1 if quick else 3):
                slow = dict(warm, name="killed")
                result: dict = {}
                thread = threading.Thread(target=lambda: result.update(r=_timed_query(session, make_request(slow))))
                thread.start()
                while True:
                    busy = [w for w in client.health(server.instance)[0]["worker_processes"] if w["state"] == "busy"]
                    if busy:
                        break
                    time.sleep(0.01)
                time.sleep(0.2)
                killed = time.perf_counter()
                os.kill(busy[0]["pid"], signal.SIGKILL)
                thread.join(60)
                answered = time.perf_counter() - killed
                replaced = _workers_ready(client, server.instance, 1) + answered
                recovery.append((answered, replaced, result["r"][1]))
            session.close()
    finally:
        server.close()
    return rows, recovery


def starts_problem(K: int):
    """The acrobot swing-up of problems/ on a fixed mesh of N = 100, with ``solver.starts = K``."""
    data = planner.load_problem(ROOT / "problems" / "acrobot_swingup.toml").to_data()
    data["transcription"].update(N=100, tol=None)
    data["solver"]["starts"] = K  # in the data: the client sends a Problem's fields that were set
    return planner.parse_problem(data)


def starts_case(K: int, repeats: int) -> list[tuple[str, float, float, float]]:
    """``(path, min wall s, objective, concurrency)`` of one starts = K query: 1 and 2 workers, then
    in-process.  Concurrency: the sum of the starts' solve times over the wall time of that run
    (about 1 when the starts run one after the other, up to the workers when they overlap).

    The NLPs are compiled into the disk cache first (as ``--prewarm`` does), so every path runs
    the same compiled code; the in-process run comes last.
    """
    problem = starts_problem(K)
    prebuild(planner.bind(problem))
    rows = []
    for workers in (1, 2):
        server = Server(workers)
        try:
            with PlannerClient(server.endpoint) as client:
                client.wait_for_instances(1, 10)
                client.plan(problem, 600)  # every worker that takes a part loads its NLPs
                client.plan(problem, 600)
                runs = []
                for _ in range(repeats):
                    result = client.plan_detailed(problem, 600)
                    sol = result.solution
                    assert len(sol.stats.starts) == K, sol.message
                    runs.append((result.round_trip_s, sol.objective, sol.stats.solve_time / result.round_trip_s))
                name = "1 worker (the starts in turn in it)" if workers == 1 else "2 workers (the starts fanned out)"
                rows.append((f"service, {name}", *min(runs)))
        finally:
            server.close()
    planner.solve(problem)
    runs = []
    for _ in range(repeats):
        started = time.perf_counter()
        sol = planner.solve(problem)
        wall = time.perf_counter() - started
        runs.append((wall, sol.objective, sol.stats.solve_time / wall))
    return [("in-process, one start after the other", *min(runs))] + rows


def starts_lines(K: int, rows: list) -> list[str]:
    base, one = rows[0][1], rows[1][1]
    lines = ["", f"## solver.starts = {K} (acrobot swing-up, N = 100, fixed mesh): wall time against in-process",
             "", "Concurrency: the starts' summed solve time over the wall time. On a machine whose cores are "
             "taken by other work it rises while the wall time does not fall: the starts overlap but share the "
             "CPU this run gets.", "",
             "| path | min wall s | ratio to in-process | ratio to 1 worker | concurrency | objective |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {name} | {wall:.2f} | {wall / base:.2f} | {wall / one:.2f} | {conc:.2f} | {obj:.6g} |"
              for name, wall, obj, conc in rows]
    return lines


def replan_case(repeats: int, chain: int = 10) -> list[dict]:
    """Re-plans through a 1-worker service against cold requests and in-process warm starts."""
    from bench.bench_drake import neighbour, problems

    rows = []
    for data in problems(100).values():  # compiled into the disk cache first, as --prewarm does
        prebuild(planner.bind(planner.parse_problem(data)))
    server = Server(1)
    try:
        with PlannerClient(server.endpoint) as client:
            client.wait_for_instances(1, 10)
            for name, data in problems(100).items():
                near = neighbour(data)
                client.plan(data, 300)  # builds the structure in the worker
                first = client.plan_detailed(data, 300)
                cold, warm, it_cold, it_warm = [], [], [], []
                for _ in range(repeats):
                    c = client.plan_detailed(near, 300)
                    w = client.plan_detailed(near, 300, warm_start=first)
                    assert w.meta.extra.get("warm_start") == "used", w.meta.extra
                    cold.append(c.round_trip_s)
                    warm.append(w.round_trip_s)
                    it_cold.append(c.solution.stats.iterations)
                    it_warm.append(w.solution.stats.iterations)
                local_first = planner.solve(data)
                local = []
                for _ in range(repeats):
                    started = time.perf_counter()
                    sol = planner.solve(near, warm_start=local_first)
                    local.append(time.perf_counter() - started)
                steps, step_its, last = [], [], first
                for k in range(1, chain + 1):
                    step = client.plan_detailed(neighbour(data, 0.02 * k), 300, warm_start=last)
                    assert step.meta.extra.get("warm_start") == "used", step.meta.extra
                    steps.append(step.round_trip_s)
                    step_its.append(step.solution.stats.iterations)
                    last = step
                rows.append({"name": name, "cold": statistics.median(cold), "warm": statistics.median(warm),
                             "local": statistics.median(local), "it_cold": int(np.median(it_cold)),
                             "it_warm": int(np.median(it_warm)), "it_local": sol.stats.iterations,
                             "chain": statistics.median(steps), "chain_its": step_its,
                             "obj_warm": w.solution.objective, "obj_cold": c.solution.objective,
                             "obj_local": sol.objective, "passed": w.solution.verification.passed,
                             "passed_cold": c.solution.verification.passed})
    finally:
        server.close()
    return rows


def replan_lines(rows: list[dict], repeats: int, chain: int) -> list[str]:
    lines = ["", "## Re-plans (`warm_start` = an earlier answer's request id), 1 worker, N = 100",
             "", f"Neighbour = initial angles + 0.05 rad, median of {repeats} round trips; chain = {chain} re-plans in "
             "a row, each from the last answer with the angles 0.02 rad further (median round trip, and each "
             "step's iterations).", "",
             "| problem | cold round trip s (its.) | re-plan round trip s (its.) | **re-plan / cold** | in-process "
             "warm start s (its.) | re-plan / in-process | chain s | chain iterations | objective cold; re-plan; "
             "in-process | verified: cold; re-plan |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['cold']:.3f} ({r['it_cold']}) | {r['warm']:.3f} ({r['it_warm']}) | "
                     f"{r['warm'] / r['cold']:.2f} | {r['local']:.3f} ({r['it_local']}) | {r['warm'] / r['local']:.2f} | "
                     f"{r['chain']:.3f} | {', '.join(map(str, r['chain_its']))} | {r['obj_cold']:.6g}; "
                     f"{r['obj_warm']:.6g}; {r['obj_local']:.6g} | {'yes' if r['passed_cold'] else 'no'}; "
                     f"{'yes' if r['passed'] else 'no'} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="round trips per measurement (default: 30)")
    parser.add_argument("--batch", type=int, default=16, help="requests per throughput batch (default: 16)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    parser.add_argument("--starts", type=int, default=4, help="solver.starts of the starts case (default: 4)")
    parser.add_argument("--starts-repeats", type=int, default=2, help="repeats of the starts case (default: 2)")
    parser.add_argument("--only", choices=["starts", "replan"],
                        help="run only this section (written to service_starts.md or service_replan.md)")
    args = parser.parse_args(argv)
    repeats, batch = (5, 6) if args.quick else (args.repeats, args.batch)
    load_before = os.getloadavg()[0]
    replan_repeats, chain = (2, 4) if args.quick else (5, 10)
    if args.only == "replan":
        rows = replan_case(replan_repeats, chain)
        text = "\n".join(["# Service benchmark: re-plans", "",
                          f"`python -m bench.bench_service --only replan` on {platform.machine()}, {os.cpu_count()} "
                          f"cores, {time.strftime('%Y-%m-%d')}; 1-minute load average {load_before:.2f} before, "
                          f"{os.getloadavg()[0]:.2f} after."] + replan_lines(rows, replan_repeats, chain) + [""])
        write_result("service_replan.md", text)
        print(text)
        return 0
    if args.only == "starts":
        rows = starts_case(args.starts, args.starts_repeats)
        text = "\n".join(["# Service benchmark: solver.starts", "",
                          f"`python -m bench.bench_service --only starts --starts {args.starts}` on "
                          f"{platform.machine()}, {os.cpu_count()} cores, {time.strftime('%Y-%m-%d')}; 1-minute load "
                          f"average {load_before:.2f} before, {os.getloadavg()[0]:.2f} after."]
                         + starts_lines(args.starts, rows) + [""])
        write_result("service_starts.md", text)
        print(text)
        return 0

    medium = planner.load_problem(ROOT / "problems" / "acrobot_swingup.toml")
    tiny = planner.parse_problem(TINY)
    base_tiny = in_process(tiny, repeats)
    base_medium = in_process(medium, max(3, repeats // 6))
    seq_rate_medium = 1.0 / statistics.median(base_medium)
    seq_rate_tiny = 1.0 / statistics.median(base_tiny)

    rows_rt, rows_tp = [], []
    for workers in (1, 2):
        server = Server(workers)
        try:
            with PlannerClient(server.endpoint) as client:
                client.wait_for_instances(1, 10)
                if workers == 1:
                    for enc in ("json", "binary"):
                        rt, worker = round_trips(client, tiny, repeats, enc)
                        rows_rt.append((enc, median_ms(rt), median_ms(worker)))
                tp_medium = throughput(client, [medium] * batch)
                tp_tiny = throughput(client, [tiny] * (batch * 8))
                rows_tp.append((workers, tp_medium, tp_tiny))
        finally:
            server.close()
    enc = encoding_costs(max(3, repeats // 5))
    rows_deadline, recovery = deadlines(args.quick)
    rows_starts = starts_case(args.starts, 1 if args.quick else args.starts_repeats)
    rows_replan = replan_case(replan_repeats, chain)
    load_after = os.getloadavg()[0]

    inproc_ms = median_ms(base_tiny)
    lines = [
        "# Service benchmark",
        "",
        f"`python -m bench.bench_service{' --quick' if args.quick else ''}` on {platform.machine()}, "
        f"{os.cpu_count()} cores, Python {platform.python_version()}, {time.strftime('%Y-%m-%d')}; "
        f"loopback peer, medians; 1-minute load average {load_before:.2f} before, {load_after:.2f} after "
        "(other work on the machine shows up as a smaller 2-worker gain).",
        "",
        "## Round trip of a tiny problem (point mass, N = 20) against solving it in-process",
        "",
        "| path | median ms | overhead vs in-process ms | ratio to in-process |",
        "|---|---|---|---|",
        f"| in-process `planner.solve` (warm) | {inproc_ms:.2f} | - | 1.00 |",
    ]
    for name, rt_ms, worker_ms in rows_rt:
        lines.append(f"| service round trip, {name} reply (worker time {worker_ms:.2f} ms) | {rt_ms:.2f} | "
                     f"{rt_ms - inproc_ms:+.2f} | {rt_ms / inproc_ms:.2f} |")
    lines += [
        "",
        "## Throughput, 4 requests in flight, against one-after-another in-process solves",
        "",
        f"acrobot swing-up (N = 100, {batch} requests; in-process {seq_rate_medium:.2f} solves/s) and the tiny "
        f"problem ({batch * 8} requests; in-process {seq_rate_tiny:.1f} solves/s).",
        "",
        "| workers | acrobot solves/s | ratio to in-process | tiny solves/s | ratio to in-process |",
        "|---|---|---|---|---|",
    ]
    for workers, tp_medium, tp_tiny in rows_tp:
        lines.append(f"| {workers} | {tp_medium:.2f} | {tp_medium / seq_rate_medium:.2f} | {tp_tiny:.1f} | "
                     f"{tp_tiny / seq_rate_tiny:.2f} |")
    (t_json, n_json), (t_bin, n_bin) = enc["json"], enc["binary"]
    lines += [
        "",
        "## Reply encoding of a 10 000 x 10 trajectory (encode + decode)",
        "",
        "| encoding | ms | bytes | ratio to json (time) |",
        "|---|---|---|---|",
        f"| json | {1e3 * t_json:.1f} | {n_json} | 1.00 |",
        f"| binary | {1e3 * t_bin:.2f} | {n_bin} | {t_bin / t_json:.3f} |",
        "",
        "## Deadlines (collocation, 1 worker): the answer's arrival against deadline + 10 % + 50 ms",
        "",
        "| start | deadline s | answered after s | overshoot ms | promise s | ratio to promise | answer |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, deadline, elapsed, what in rows_deadline:
        promise = 1.1 * deadline + 0.05
        lines.append(f"| {kind} | {deadline:g} | {elapsed:.3f} | {1e3 * (elapsed - deadline):+.0f} | {promise:.3f} | "
                     f"{elapsed / promise:.2f} | {what} |")
    lines += [
        "",
        "## Recovery from a worker killed mid-solve (SIGKILL)",
        "",
        "| kill to error answer s | kill to replacement ready s | answer |",
        "|---|---|---|",
    ]
    for answered, replaced, what in recovery:
        lines.append(f"| {answered:.3f} | {replaced:.2f} | {what} |")
    lines += starts_lines(args.starts, rows_starts)
    lines += replan_lines(rows_replan, replan_repeats, chain)
    lines.append("")
    text = "\n".join(lines)
    write_result("service.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
