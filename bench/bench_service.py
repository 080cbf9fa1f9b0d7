"""Service benchmark: what the Zenoh service costs and gains against solving in-process, in one run.

Run: ``python -m bench.bench_service [--repeats 30] [--quick]``.  Writes bench/results/service.md.

- *round trip*: a tiny problem (point mass, N = 20, trapezoidal) solved by ``PlannerClient.plan``
  against a local ``collocate serve`` (loopback, 1 worker, warm), versus ``planner.solve`` of the
  same problem in this process (warm).  The difference is the service's overhead per request.
- *throughput*: a batch of requests kept 4 in flight, against 1 and then 2 workers, versus the
  same batch solved one after another in this process.
- *encoding*: a 10 000-sample trajectory of 10 values per sample, JSON against the binary
  encoding, encode + decode.
Every ratio is against the in-process baseline measured in the same run.
"""

from __future__ import annotations

import argparse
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

import planner
from planner.solution import Solution, Status, Trajectory
from service.client import PlannerClient
from service.config import pick_free_port
from service.protocol import decode_solution, encode_solution

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "bench" / "results"
TINY = {"name": "tiny", "model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]},
        "final": {"q": [1], "qd": [0]}, "horizon": {"T": 1}, "cost": {"effort": 1},
        "transcription": {"method": "trapezoidal", "N": 20}}


class Server:
    """A ``python -m service serve`` subprocess on a free loopback port."""

    def __init__(self, workers: int) -> None:
        self.endpoint = f"tcp/127.0.0.1:{pick_free_port()}"
        self.proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--listen", self.endpoint,
                                      "--workers", str(workers), "--instance", f"bench-{workers}w",
                                      "--max-queue", "64", "--log-level", "WARNING"],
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="round trips per measurement (default: 30)")
    parser.add_argument("--batch", type=int, default=16, help="requests per throughput batch (default: 16)")
    parser.add_argument("--quick", action="store_true", help="fewer repeats (a smoke run)")
    args = parser.parse_args(argv)
    repeats, batch = (5, 6) if args.quick else (args.repeats, args.batch)
    load_before = os.getloadavg()[0]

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
    ]
    text = "\n".join(lines)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "service.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
