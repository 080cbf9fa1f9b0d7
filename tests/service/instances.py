"""Shared helpers of the service tests that start instances: a ``python -m service serve``
subprocess on a free loopback port, raw Zenoh queries, waiting, and shipped problems as request data."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time

import pytest
import zenoh

from planner.problem import load_problem
from service.config import pick_free_port
from service.protocol import ReplyMeta, decode_solution
from tests.support import REPO as ROOT

PREFIX = "collocate/v1"


class ServiceProcess:
    """One ``python -m service serve`` subprocess on a free loopback port."""

    def __init__(self, instance: str, *, workers: int = 1, max_queue: int = 16, extra: tuple[str, ...] = (),
                 env: dict | None = None) -> None:
        self.instance = instance
        self.port = pick_free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.stderr = tempfile.TemporaryFile(mode="w+")
        self.lines: list[str] = []
        cmd = [sys.executable, "-m", "service", "serve", "--listen", self.endpoint, "--instance", instance,
               "--workers", str(workers), "--max-queue", str(max_queue), "--log-level", "WARNING", *extra]
        self.proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=self.stderr, text=True,
                                     env={**os.environ, **(env or {})})
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def log(self) -> str:
        self.stderr.seek(0)
        return self.stderr.read()

    def wait_ready(self, timeout: float = 90.0) -> "ServiceProcess":
        deadline = time.monotonic() + timeout
        while not any(line.startswith("collocate serve: ready") for line in self.lines):
            if self.proc.poll() is not None or time.monotonic() > deadline:
                self.stop()
                pytest.fail(f"service {self.instance} did not start (rc={self.proc.returncode}):\n{self.log()}")
            time.sleep(0.05)
        return self

    def stop(self, sig: int = signal.SIGTERM, timeout: float = 30.0) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(10)
        self._reader.join(5)
        return self.proc.returncode


ROUTER = """
import json, sys, zenoh
conf = zenoh.Config()
conf.insert_json5("mode", '"router"')
conf.insert_json5("listen/endpoints", json.dumps([sys.argv[1]]))
conf.insert_json5("scouting/multicast/enabled", "false")
session = zenoh.open(conf)
print("router ready", flush=True)
sys.stdin.read()  # until the test closes our stdin
session.close()
"""


def start_router(endpoint: str) -> subprocess.Popen:
    """A Zenoh router (a Python session in router mode) listening on ``endpoint``, once it is ready;
    :func:`stop_router` ends it."""
    router = subprocess.Popen([sys.executable, "-c", ROUTER, endpoint], cwd=ROOT, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
    assert router.stdout.readline().strip() == "router ready"
    return router


def stop_router(router: subprocess.Popen) -> None:
    router.stdin.close()
    router.wait(15)


def get_all(session: zenoh.Session, key: str, payload: bytes | None = None, timeout: float = 30.0) -> list:
    """Every reply to one Zenoh query of ``key`` (``payload`` the query's body; ``timeout`` s)."""
    kwargs = {"timeout": timeout}
    if payload is not None:
        kwargs["payload"] = payload
    return list(session.get(key, **kwargs))


def raw_plan(session: zenoh.Session, payload: bytes, key: str = f"{PREFIX}/plan", timeout: float = 60.0):
    """One query; exactly one reply: ``("ok", Solution, ReplyMeta)`` or ``("err", body, None)``."""
    replies = get_all(session, key, payload, timeout)
    assert len(replies) == 1, f"expected exactly one reply, got {len(replies)}"
    reply = replies[0]
    if reply.ok is not None:
        att = reply.ok.attachment
        return "ok", decode_solution(reply.ok.payload.to_bytes()), ReplyMeta.from_bytes(att.to_bytes() if att else None)
    return "err", json.loads(reply.err.payload.to_bytes()), None


def wait_for(predicate, timeout: float, what: str, step: float = 0.05):
    """``predicate()``'s first true value, polled every ``step`` s; fails the test naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(step)


def from_file(stem: str, name: str | None = None, **transcription) -> dict:
    """A shipped problem as request data, with its name and transcription fields replaced."""
    data = load_problem(ROOT / "problems" / f"{stem}.toml").model_dump(mode="json", exclude_none=True)
    data["transcription"].update(transcription)
    if name is not None:
        data["name"] = name
    return data


def acrobot(n: int | None = None, name: str | None = None) -> dict:
    """The shipped acrobot swing-up as request data, at ``N = n`` intervals if given."""
    return from_file("acrobot_swingup", name, **({"N": n} if n is not None else {}))
