"""A routed deployment on loopback: one Zenoh router, three instances and four client processes in
client mode connected to it; one instance is killed mid-run and every request is still answered."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import pytest

from planner.results.solution import Status
from service.client import PlannerClient
from service.config import pick_free_port
from tests.service.instances import ROOT, ServiceProcess, start_router, stop_router, wait_for
from tests.service.support import with_changes

pytestmark = pytest.mark.timeout(240)

# each client's requests from GATED_FROM on are sent only once the test has killed an instance
# (after KILL_AFTER answers, which the 4 x GATED_FROM ungated requests always reach)
CLIENTS, PER_CLIENT, KILL_AFTER, GATED_FROM = 4, 25, 30, 10


def _routed_client_main() -> None:
    """A client process: ``router tag count gate``; two requests at a time, one JSON line per
    answer; request ``i >= GATED_FROM`` is sent only once the file ``gate`` exists."""
    router, tag, count, gate = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    with PlannerClient(router, mode="client") as client:
        client.wait_for_instances(3, 30)

        def one(i: int) -> dict:
            target = 0.3 + 0.01 * i
            name = f"{tag}-{i}"
            if i >= GATED_FROM:
                end = time.monotonic() + 150
                while not os.path.exists(gate) and time.monotonic() < end:
                    time.sleep(0.01)
            try:
                r = client.plan_detailed(with_changes(name=name, final__q=[target]), 120, request_id=name)
            except Exception as exc:  # noqa: BLE001 - reported to the test
                return {"name": name, "error": f"{type(exc).__name__}: {exc}"}
            return {"name": name, "gated": i >= GATED_FROM, "problem": r.solution.problem, "status": r.solution.status.value,
                    "instance": r.instance, "attempts": r.attempts, "round_trip_s": r.round_trip_s,
                    "q_end": float(r.solution.trajectory.q[-1][0]), "target": target}

        with ThreadPoolExecutor(2) as pool:
            for row in pool.map(one, range(count)):
                print(json.dumps(row), flush=True)


@pytest.fixture(scope="module")
def deployment():
    router_endpoint = f"tcp/127.0.0.1:{pick_free_port()}"
    router = start_router(router_endpoint)
    instances = [ServiceProcess(f"routed-{i}", workers=1, extra=("--mode", "client", "--connect", router_endpoint))
                 for i in range(3)]
    try:
        for inst in instances:
            inst.wait_ready()
        yield router_endpoint, instances
    finally:
        for inst in instances:
            inst.stop()  # the killed one has exited already
        stop_router(router)


def test_independent_clients_do_not_all_start_on_the_same_instance(deployment):
    router, _ = deployment
    first = []
    for _ in range(12):
        with PlannerClient(router, mode="client") as client:
            assert len(client.wait_for_instances(3, 20)) == 3
            first.append(client.plan_detailed(with_changes(name="first"), 60).instance)
    assert len(set(first)) >= 2, first  # all 12 on one of 3 instances: probability 3 x 3^-12


def test_four_clients_through_a_router_get_every_answer_while_an_instance_is_killed(deployment, tmp_path):
    router, instances = deployment
    gate = tmp_path / "killed"
    code = "from tests.service.test_routed import _routed_client_main; _routed_client_main()"
    procs = [subprocess.Popen([sys.executable, "-c", code, router, f"rc{p}", str(PER_CLIENT), str(gate)], cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for p in range(CLIENTS)]
    rows: list[dict] = []
    lock = threading.Lock()
    killed_at: list[float] = []

    def read(p: subprocess.Popen) -> None:
        for line in p.stdout:
            if line.strip():
                with lock:
                    rows.append({**json.loads(line), "at": time.monotonic()})
                    if len(rows) >= KILL_AFTER and not killed_at:
                        instances[1].proc.send_signal(signal.SIGKILL)
                        killed_at.append(time.monotonic())
                        gate.touch()  # the gated requests are sent after the kill

    readers = [threading.Thread(target=read, args=(p,), daemon=True) for p in procs]
    for t in readers:
        t.start()
    try:
        for p in procs:
            p.wait(200)
            assert p.returncode == 0, p.stderr.read()
        for t in readers:
            t.join(10)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(5)
    assert killed_at, "the instance was never killed"
    errors = [r for r in rows if "error" in r]
    assert not errors, errors[:3]
    assert len(rows) == CLIENTS * PER_CLIENT and len({r["name"] for r in rows}) == CLIENTS * PER_CLIENT
    for r in rows:
        assert r["status"] == Status.OPTIMAL.value and r["problem"] == r["name"]
        assert abs(r["q_end"] - r["target"]) < 1e-6
    served = {r["instance"] for r in rows}
    assert served == {"routed-0", "routed-1", "routed-2"}  # spread over all three before the kill
    # the requests sent after the kill (each client's from GATED_FROM on: 60, on any machine): none
    # answered by the killed instance
    late = [r for r in rows if r["gated"]]
    assert len(late) == CLIENTS * (PER_CLIENT - GATED_FROM)
    assert all(r["instance"] != "routed-1" for r in late)
    wait_for(lambda: instances[1].proc.poll() is not None, 10, "the killed instance to exit")
    retried = [r for r in rows if r["attempts"] > 1]
    print(f"routed: {len(rows)} answered, {len(retried)} after a retry, slowest round trip "
          f"{max(r['round_trip_s'] for r in rows):.3f} s, slowest retried "
          f"{max((r['round_trip_s'] for r in retried), default=0.0):.3f} s")
