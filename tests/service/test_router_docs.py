"""docs/service.md's "Joining an existing Zenoh router", run as written against a Zenoh router on a
loopback port (the docs' 7447, rmw_zenohd's port, replaced by a free one): the instance joins it
in client mode with no listener of its own, and the CLI query and the Python snippet are answered
through the router."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys

import pytest

from service.config import pick_free_port
from tests.service.instances import ROOT, start_router, stop_router, wait_for

pytestmark = pytest.mark.timeout(240)
HEADING = "### Joining an existing Zenoh router"


def section_blocks() -> dict[str, list[str]]:
    """The section's code blocks by language (``sh``, ``python``)."""
    text = (ROOT / "docs" / "service.md").read_text(encoding="utf-8")
    section = text[text.index(HEADING):]
    section = section[:section.index("\n### ", len(HEADING))]
    blocks: dict[str, list[str]] = {}
    for lang, body in re.findall(r"```(\w+)\n(.*?)```", section, flags=re.S):
        blocks.setdefault(lang, []).append(body)
    return blocks


def test_the_section_is_where_other_docs_link_and_joins_rmw_zenohds_port():
    blocks = section_blocks()
    commands = [line for line in blocks["sh"][0].splitlines() if line.strip()]
    assert [shlex.split(c)[:2] for c in commands] == [["collocate", "serve"], ["collocate", "query"]]
    assert all("--mode client --connect tcp/127.0.0.1:7447" in c for c in commands)
    assert "tcp/127.0.0.1:7447" in blocks["python"][0]


def test_the_documented_commands_are_answered_through_a_router():
    port = pick_free_port()
    router = start_router(f"tcp/127.0.0.1:{port}")
    blocks = section_blocks()
    serve_line, query_line = (line.replace("127.0.0.1:7447", f"127.0.0.1:{port}")
                              for line in blocks["sh"][0].splitlines() if line.strip())
    collocate = [sys.executable, "-m", "collocate"]
    serve = subprocess.Popen(collocate + shlex.split(serve_line)[1:] + ["--workers", "1", "--log-level", "WARNING"],
                             cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = serve.stdout.readline()
        assert ready.startswith("collocate serve: ready"), ready + serve.stderr.read()
        assert " listen=- " in ready  # a client of the router opens no listener of its own
        query = subprocess.run(collocate + shlex.split(query_line)[1:], cwd=ROOT, capture_output=True, text=True,
                               timeout=180)
        assert query.returncode == 0, query.stdout + query.stderr
        assert "optimal" in query.stdout
        snippet = blocks["python"][0].replace("127.0.0.1:7447", f"127.0.0.1:{port}") + \
            "\nprint('status', solution.status.value, solution.verification.passed)\n"
        run = subprocess.run([sys.executable, "-c", snippet], cwd=ROOT, capture_output=True, text=True, timeout=180)
        assert run.returncode == 0 and "status optimal True" in run.stdout, run.stdout + run.stderr
    finally:
        serve.terminate()
        wait_for(lambda: serve.poll() is not None, 30, "serve to stop")
        stop_router(router)
