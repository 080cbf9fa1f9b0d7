"""docs/first_problem.md, run as a newcomer runs it: its files written, its commands and Python
snippets run in order in a fresh folder, with the core install only (pin, its libraries and
example-robot-data cannot be imported), and what the page says they give checked."""

from __future__ import annotations

import json
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support import REPO

PAGE = REPO / "docs" / "first_problem.md"
NOT_IN_THE_CORE = ("pinocchio", "eigenpy", "coal", "hppfcl", "example_robot_data")
pytestmark = pytest.mark.timeout(600)


def steps() -> list[tuple[str, str, str]]:
    """``(kind, name, body)`` for every block the page marks: ``file NAME``, ``run``, ``python``."""
    text = PAGE.read_text(encoding="utf-8")
    found = re.findall(r"<!-- tutorial: (file (\S+)|run|python) -->\n```\w*\n(.*?)```", text, flags=re.S)
    return [(kind.split()[0], name, body) for kind, name, body in found]


@pytest.fixture(scope="module")
def walked(tmp_path_factory) -> tuple[Path, list[subprocess.CompletedProcess]]:
    """The folder the tutorial ran in, and each command's or snippet's completed process."""
    work = tmp_path_factory.mktemp("tutorial")
    blocked = work.parent / f"{work.name}-core-only"
    for name in NOT_IN_THE_CORE:
        (blocked / name).mkdir(parents=True)
        (blocked / name / "__init__.py").write_text(f"raise ImportError('{name} is not in the core install')\n")
    bin_dir = blocked / "bin"
    bin_dir.mkdir()
    (bin_dir / "collocate").write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m collocate \"$@\"\n")
    (bin_dir / "collocate").chmod(0o755)
    env = {"PATH": f"{bin_dir}{os.pathsep}/usr/bin{os.pathsep}/bin", "PYTHONPATH": f"{blocked}{os.pathsep}{REPO}",
           "NO_COLOR": "1", "COLUMNS": "200", "HOME": str(work), "COLLOCATE_CACHE_DIR": str(work / ".cache")}
    done = []
    for kind, name, body in steps():
        if kind == "file":
            (work / name).write_text(body)
            continue
        if kind == "python":
            body = ("import sys\n" + body + "\nassert not {" + ", ".join(map(repr, NOT_IN_THE_CORE))
                    + "} & set(sys.modules)\n")
            cmd = [sys.executable, "-c", body]
        else:
            cmd = ["sh", "-ec", body]
        proc = subprocess.run(cmd, cwd=work, env=env, capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, f"{kind} step failed:\n{body}\n{proc.stdout}\n{proc.stderr}"
        done.append(proc)
    return work, done


def test_the_page_marks_its_files_commands_and_snippets():
    kinds = [(kind, name) for kind, name, _ in steps()]
    assert kinds[:2] == [("file", "my_arm.urdf"), ("file", "reach.toml")]
    assert [k for k, _ in kinds].count("run") == 3 and [k for k, _ in kinds].count("python") == 2


def test_the_urdf_arm_is_solved_and_verified_with_the_core_install(walked):
    work, done = walked
    summary = done[0].stdout
    assert "my_arm_reach optimal" in summary and "verification           passed" in summary
    solution = json.loads((work / "reach.json").read_text())
    assert solution["trajectory"]["joint_names"] == ["shoulder", "elbow", "slide"]
    assert 0.4 < solution["final_time"] < 0.6  # "about 0.49 s"
    assert solution["verification"]["passed"]


def test_the_ros_shaped_file_holds_a_joint_trajectory_that_arrives(walked):
    work, done = walked
    ros = json.loads((work / "reach.ros.json").read_text())
    assert set(ros) == {"header", "joint_names", "points"} and ros["joint_names"] == ["shoulder", "elbow", "slide"]
    assert set(ros["points"][0]) == {"positions", "velocities", "accelerations", "effort", "time_from_start"}
    last = ros["points"][-1]
    assert last["positions"] == pytest.approx([-0.8, 0.6, 0.15], abs=1e-9)
    assert last["velocities"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert "['shoulder', 'elbow', 'slide']" in done[2].stdout and "arrives at" in done[2].stdout


def test_the_copied_solution_is_checked_and_plotted(walked):
    work, done = walked
    assert (work / "reach.png").stat().st_size > 10_000
    assert "passed" in done[3].stdout
    shared = (work / "shared" / "reach.json").read_text()
    assert "my_arm.urdf" not in shared and str(work) not in shared  # the URDF's text, no path


def test_the_python_snippet_gives_the_same_verified_motion(walked):
    _, done = walked
    line = done[4].stdout.splitlines()[0]
    assert line.startswith("optimal T = 0.4") and line.endswith("verified")
