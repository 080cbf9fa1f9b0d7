"""The main job: start the planning service, solve the acrobot swing-up from a separate client
process over Zenoh, print the summary, write the solution, stop the service.

Run: ``make demo`` (or ``.venv/bin/python examples/demo.py [--out DIR]``).  The service listens
on a free loopback port (the embedded default, ``tcp/127.0.0.1:17447``, may already be taken by a
``collocate serve`` you left running) with multicast scouting off, so nothing leaves the machine.
"""

from __future__ import annotations

import argparse
import shlex
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
COLLOCATE = [sys.executable, "-m", "collocate"]  # the `collocate` command of this checkout


def free_port() -> int:
    """A loopback TCP port that was free a moment ago."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def show(cmd: list[str]) -> None:
    print("$ collocate " + shlex.join(cmd[len(COLLOCATE):]), flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "out" / "demo", help="where the solution is written")
    args = parser.parse_args()
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = args.out / "acrobot_swingup.json"

    serve = COLLOCATE + ["serve", "--listen", endpoint, "--workers", "1", "--instance", "demo",
                         "--log-level", "WARNING"]
    show(serve)
    server = subprocess.Popen(serve, cwd=ROOT, stdout=subprocess.PIPE, text=True)
    ready = threading.Event()

    def relay() -> None:  # print the service's lines as they come; notice the ready line
        for line in server.stdout:
            print("  [service] " + line.rstrip(), flush=True)
            if line.startswith("collocate serve: ready"):
                ready.set()

    reader = threading.Thread(target=relay, daemon=True)
    reader.start()
    try:
        while not ready.wait(0.2):
            if server.poll() is not None:
                print("the service did not start", file=sys.stderr)
                return 1
        query = COLLOCATE + ["query", "problems/acrobot_swingup.toml", "--connect", endpoint, "--out", str(out)]
        show(query)
        client = subprocess.run(query, cwd=ROOT, timeout=300)
        print("stopping the service (SIGINT)", flush=True)
        server.send_signal(signal.SIGINT)
        code = server.wait(60)
        reader.join(5)
        if client.returncode != 0 or code != 0:
            print(f"demo failed: query exit code {client.returncode}, service exit code {code}", file=sys.stderr)
            return 1
        return 0
    finally:
        if server.poll() is None:
            server.kill()
            server.wait(10)


if __name__ == "__main__":
    sys.exit(main())
