"""The wall-time and memory figures of the service's hardening round 2 (issue 27), on loopback.

Not a test (the figures depend on the machine): run by hand, ``python -m bench.bench_hardening``,
and read the load average it prints beside them.  Each scenario starts its own ``collocate serve``
(2 workers, loopback only), sends bounded traffic and stops it:

* **heavy**: 8 heavy requests in flight (a toppra path of 19,000 waypoints of 7 joints, within the
  limits, read in full by the parse pool and then refused for its 6-value ``initial.q``: all parsing,
  no solve, as the finding's), then another client's point-mass plan: its round trip.
* **starts**: ``solver.starts = 64`` on the long pendulum answer: refused at once (the time to the
  refusal), and the server's RSS before and after.
* **refusals**: a 500-joint URDF and 20,000 spheres: the time to the refusal and its field.
* **sigterm**: four senders keep queries going while the server gets SIGTERM; every query they
  sent before the process exited must have exactly one reply (counted: answers, BUSY, none).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import zenoh

from service.config import pick_free_port, zenoh_config
from service.protocol import DEFAULT_PREFIX, ServiceError, make_request

POINT_MASS = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
              "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "transcription": {"method": "trapezoidal", "N": 20}}


def _serve(port: int, log: bool = False) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "service", "serve", "--listen", f"tcp/127.0.0.1:{port}",
                             "--workers", "2", "--instance", "bench-hardening", "--log-level",
                             "INFO" if log else "WARNING"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE if log else subprocess.DEVNULL, text=True)
    line = proc.stdout.readline()
    if "ready" not in line:
        proc.kill()
        raise RuntimeError(f"the server did not start: {line!r}")
    return proc


def _session(port: int) -> zenoh.Session:
    return zenoh.open(zenoh_config(role="client", connect=[f"tcp/127.0.0.1:{port}"]))


def _ask(session: zenoh.Session, payload: bytes, timeout: float = 60.0) -> list[tuple[str, bytes]]:
    """Every reply of one plan query: ``("ok" | "err", payload)``."""
    out = []
    for reply in session.get(f"{DEFAULT_PREFIX}/bench-hardening/plan", payload=payload, timeout=timeout):
        out.append(("ok", reply.ok.payload.to_bytes()) if reply.ok is not None else ("err", reply.err.payload.to_bytes()))
    return out


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS")) / 1024


def heavy(session: zenoh.Session) -> dict:
    waypoints = [[round(0.001 * k + 0.0001 * j, 6) for j in range(7)] for k in range(19_000)]
    data = {"method": "toppra", "model": {"name": "planar_chain", "params": {
        "masses": [1.0] * 7, "lengths": [0.3] * 7, "coms": [0.15] * 7, "inertias": [0.01] * 7}},
        "initial": {"q": waypoints[0][:6]}, "final": {"q": waypoints[-1]}, "limits": {"tau_max": [50.0] * 7,
                                                                                   "qd_max": [2.0] * 7},
        "path": {"waypoints": waypoints}}
    payload = make_request(data, request_id="heavy")
    threads = [threading.Thread(target=_ask, args=(session, payload, 120.0)) for _ in range(8)]
    for t in threads:
        t.start()
    time.sleep(0.3)  # the heavy ones are in flight
    started = time.monotonic()
    replies = _ask(session, make_request(POINT_MASS, request_id="small"))
    small = time.monotonic() - started
    for t in threads:
        t.join()
    return {"payload_bytes": len(payload), "small_round_trip_s": round(small, 3), "small_reply": replies[0][0]}


def starts(session: zenoh.Session, pid: int) -> dict:
    data = {"model": {"name": "pendulum"}, "initial": {"q": [-1.5707963267948966], "qd": [0.0]},
            "final": {"q": [1.5707963267948966], "qd": [0.0]}, "horizon": {"T": 600.0}, "limits": {"tau_max": [3.0]},
            "cost": {"effort": 1.0}, "solver": {"starts": 64},
            "transcription": {"method": "hermite_simpson", "N": 200}, "output": {"dt": 0.0031}}
    before = _rss_mib(pid)
    started = time.monotonic()
    ((kind, body),) = _ask(session, make_request(data, request_id="starts64"))
    took = time.monotonic() - started
    err = ServiceError.from_bytes(body) if kind == "err" else None
    return {"answer": err.code if err else kind, "field": err.field if err else None, "answer_s": round(took, 3),
            "server_rss_before_mib": round(before, 1), "server_rss_after_mib": round(_rss_mib(pid), 1)}


def refusals(session: zenoh.Session) -> dict:
    links = "".join(f'<link name="l{k}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" '
                    f'iyz="0" izz="0.01"/></inertial></link><joint name="j{k}" type="revolute"><parent '
                    f'link="{"base" if k == 0 else f"l{k - 1}"}"/><child link="l{k}"/><axis xyz="0 0 1"/>'
                    '<limit lower="-3" upper="3" effort="10" velocity="5"/></joint>' for k in range(500))
    urdf = {"model": {"urdf_text": f'<robot name="long"><link name="base"/>{links}</robot>'}, "horizon": {"T": 1.0},
            "cost": {"effort": 1.0}}
    spheres = dict(POINT_MASS, obstacles={"spheres": [{"center": [1, 1, 1], "radius": 0.1}] * 20_000})
    out = {}
    for name, data in (("urdf_500_links", urdf), ("spheres_20000", spheres)):
        started = time.monotonic()
        ((kind, body),) = _ask(session, make_request(data, request_id=name))
        err = ServiceError.from_bytes(body)
        out[name] = {"code": err.code, "field": err.field, "answer_s": round(time.monotonic() - started, 3)}
    return out


def sigterm(port: int) -> dict:
    """Senders keep queries going; SIGTERM; each query is classed by its replies and by whether it
    was sent before the server began closing its session (its log line right before
    ``session.close()``): a query sent after that races the close and may find no queryable."""
    proc = _serve(port, log=True)
    closed = threading.Event()

    def watch() -> None:
        for line in proc.stderr:
            if "closing its Zenoh session" in line:
                closed.set()

    threading.Thread(target=watch, daemon=True).start()
    sessions = [_session(port) for _ in range(4)]
    stop = threading.Event()
    counts = {"sent_before_close": 0, "one_answer": 0, "one_busy": 0, "none_before_close": 0, "more": 0,
              "sent_after_close": 0}
    lock = threading.Lock()

    def sender(session: zenoh.Session) -> None:
        while not stop.is_set() and proc.poll() is None:
            before = not closed.is_set()
            replies = _ask(session, make_request(POINT_MASS), timeout=10.0)
            with lock:
                if not before:
                    counts["sent_after_close"] += 1
                    continue
                counts["sent_before_close"] += 1
                if len(replies) > 1:
                    counts["more"] += 1
                elif not replies:
                    counts["none_before_close"] += 1
                elif replies[0][0] == "ok":
                    counts["one_answer"] += 1
                else:
                    counts["one_busy"] += 1

    threads = [threading.Thread(target=sender, args=(s,)) for s in sessions]
    for t in threads:
        t.start()
    time.sleep(3.0)
    signalled = time.monotonic()
    proc.send_signal(signal.SIGTERM)
    closed.wait(60)
    counts["sigterm_to_session_closed_s"] = round(time.monotonic() - signalled, 3)
    proc.wait(60)
    stop.set()
    for t in threads:
        t.join(30)
    for s in sessions:
        s.close()
    return counts


def main() -> int:
    load = os.getloadavg()
    port = pick_free_port()
    proc = _serve(port)
    session = _session(port)
    try:
        results = {"load_before": [round(v, 2) for v in load], "heavy": heavy(session),
                   "starts": starts(session, proc.pid), "refusals": refusals(session)}
    finally:
        session.close()
        proc.send_signal(signal.SIGTERM)
        proc.wait(60)
    results["sigterm"] = sigterm(pick_free_port())
    results["load_after"] = [round(v, 2) for v in os.getloadavg()]
    print(json.dumps(results, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
