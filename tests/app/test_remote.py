"""``collocate batch --remote`` against a real service instance on a loopback port."""

import json
import re
import uuid

import pytest

from tests.support import FAST_PROBLEM_TOML, run_cli
from tests.service.instances import ServiceProcess

@pytest.fixture
def service():
    """One instance (the service tests' :class:`ServiceProcess`) under a prefix of its own."""
    prefix = f"collocate/clitest{uuid.uuid4().hex[:8]}"
    svc = ServiceProcess("clitest", workers=1, extra=("--prefix", prefix)).wait_ready()
    try:
        yield svc.endpoint, prefix
    finally:
        svc.stop()


def test_batch_remote_solves_on_the_service_and_reports_bad_requests(tmp_path, service):
    endpoint, prefix = service
    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    (tmp_path / "sweep.toml").write_text('sweep = { "transcription.N" = [10, 30] }\n' + FAST_PROBLEM_TOML)
    (tmp_path / "wrong.toml").write_text(FAST_PROBLEM_TOML.replace("q = [1.0]", "q = [1.0, 2.0]")
                                         .replace('name = "slide"', 'name = "wrong"'))
    report = tmp_path / "report.json"
    proc = run_cli("batch", str(tmp_path / "slide.toml"), str(tmp_path / "sweep.toml"), str(tmp_path / "wrong.toml"),
                   "--remote", "--connect", endpoint, "--prefix", prefix, "--timeout", "60",
                   "--out", str(tmp_path / "out"), "--report", str(report))
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stdout + proc.stderr
    rows = {r["name"]: r for r in json.loads(report.read_text())["results"]}
    assert rows["slide"]["ok"] and rows["slide[transcription.N=10]"]["ok"] and rows["slide[transcription.N=30]"]["ok"]
    assert rows["slide"]["objective"] == pytest.approx(12.0, abs=0.01)  # refined (the fixed N = 20: 12.12)
    assert [name for name, r in rows.items() if not r["ok"]] == ["wrong"]
    assert rows["wrong"]["status"] == "invalid" and "final.q" in rows["wrong"]["error"]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["slide.json", "sweep_0.json", "sweep_1.json"]


def test_batch_remote_without_a_service_fails_fast_and_clearly(tmp_path):
    from service.config import pick_free_port

    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    proc = run_cli("batch", str(tmp_path / "slide.toml"), "--remote", "--connect",
                   f"tcp/127.0.0.1:{pick_free_port()}", "--prefix", "collocate/nobody")
    assert proc.returncode == 3
    assert "no planning-service instance found under prefix collocate/nobody" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_remote_flags_without_remote_are_a_usage_error(tmp_path):
    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    proc = run_cli("batch", str(tmp_path / "slide.toml"), "--connect", "tcp/127.0.0.1:17447")
    assert proc.returncode == 2 and "add --remote" in proc.stderr


def test_the_service_commands_join_the_collocate_parser():
    proc = run_cli("--help")
    assert "\n    serve " in proc.stdout and "\n    query " in proc.stdout
    for cmd in ("serve", "query"):
        proc = run_cli(cmd, "--help")
        assert proc.returncode == 0 and proc.stdout.startswith(f"usage: collocate {cmd}")


def test_query_o_saves_a_reply_whose_function_equals_a_local_solve_at_1000_times(tmp_path, service):
    import numpy as np

    from planner import parse_problem, solve
    from planner.results.output import read_solution

    endpoint, prefix = service
    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    local = solve(parse_problem(__import__("tomllib").loads(FAST_PROBLEM_TOML)))
    times = np.random.default_rng(3).uniform(0.0, local.final_time, 1000)
    for encoding in ("json", "binary"):
        out = tmp_path / f"remote_{encoding}.json"
        proc = run_cli("query", str(tmp_path / "slide.toml"), "--connect", endpoint, "--prefix", prefix,
                       "--encoding", encoding, "-o", str(out))
        assert proc.returncode == 0, proc.stdout + proc.stderr
        remote = read_solution(out)
        assert remote.trajectory.joint_names == ["x"] and remote.trajectory.pieces is not None
        for a, b in zip(remote.at(times), local.at(times)):
            assert np.max(np.abs(a - b)) <= 1e-12


def test_query_names_its_request_and_a_re_plan_names_the_earlier_one(tmp_path, service):
    """``--request-id`` names an answer, ``--warm-start`` with its ``--warm-token`` starts the next query from it: the
    summary says ``warm start: used``; an id the instance does not hold says ``unknown`` and
    still answers.  Rules out flags that are parsed but never sent."""
    endpoint, prefix = service
    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    common = ("--connect", endpoint, "--prefix", prefix)
    first = run_cli("query", str(tmp_path / "slide.toml"), "--request-id", "slide-1", *common)
    assert first.returncode == 0 and "request id slide-1" in first.stdout, first.stdout + first.stderr
    token = re.search(r"warm token (\S+)", first.stdout).group(1)  # the answer's secret: warm starts are per caller
    again = run_cli("query", str(tmp_path / "slide.toml"), "--warm-start", "slide-1", "--warm-token", token, *common)
    assert again.returncode == 0 and "warm start: used" in again.stdout, again.stdout + again.stderr
    stray = run_cli("query", str(tmp_path / "slide.toml"), "--warm-start", "nobody", *common)
    assert stray.returncode == 0 and "warm start: unknown" in stray.stdout, stray.stdout + stray.stderr


# --- query: URDF files, formats, the ros encoding and exit codes (one instance for the module) -------

@pytest.fixture(scope="module")
def shared_service():
    prefix = f"collocate/clitest{uuid.uuid4().hex[:8]}"
    svc = ServiceProcess("clitestq", workers=1, extra=("--prefix", prefix)).wait_ready()
    try:
        yield svc.endpoint, prefix
    finally:
        svc.stop()


def test_query_of_a_problem_naming_a_urdf_file_is_answered_and_written_in_formats(tmp_path, shared_service):
    """The client sends the file's text (the service reads no files); -f writes csv and ros as solve does."""
    from tests.support import PENDULUM_URDF, URDF_PROBLEM_TOML

    endpoint, prefix = shared_service
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "pendulum.urdf").write_text(PENDULUM_URDF)
    (tmp_path / "swing.toml").write_text(URDF_PROBLEM_TOML)
    proc = run_cli("query", str(tmp_path / "swing.toml"), "--connect", endpoint, "--prefix", prefix,
                   "-o", str(tmp_path / "out" / "swing"), "-f", "csv,ros", cwd=tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["swing.csv", "swing.ros.json"]
    assert (tmp_path / "out" / "swing.csv").read_text().startswith("t,q_swing,qd_swing,qdd_swing,tau_swing")
    ros = json.loads((tmp_path / "out" / "swing.ros.json").read_text())
    assert ros["joint_names"] == ["swing"] and ros["points"][-1]["time_from_start"] == {"sec": 1, "nanosec": 0}
    proc = run_cli("query", str(tmp_path / "swing.toml"), "--connect", endpoint, "--prefix", prefix,
                   "-o", str(tmp_path / "swing.npz"))  # the suffix picks the format
    assert proc.returncode == 0 and (tmp_path / "swing.npz").is_file(), proc.stdout + proc.stderr


def test_query_with_the_ros_encoding_writes_the_joint_trajectory_it_got(tmp_path, shared_service):
    endpoint, prefix = shared_service
    (tmp_path / "slide.toml").write_text(FAST_PROBLEM_TOML)
    proc = run_cli("query", str(tmp_path / "slide.toml"), "--connect", endpoint, "--prefix", prefix,
                   "--encoding", "ros", "-o", str(tmp_path / "slide.ros.json"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "(ros reply): optimal" in proc.stdout and "carries no verification" in proc.stdout
    ros = json.loads((tmp_path / "slide.ros.json").read_text())
    assert ros["joint_names"] == ["x"] and set(ros["points"][0]) == {"positions", "velocities", "accelerations",
                                                                      "effort", "time_from_start"}
    bad = run_cli("query", str(tmp_path / "slide.toml"), "--connect", endpoint, "--prefix", prefix,
                  "--encoding", "ros", "-o", str(tmp_path / "slide.csv"))
    assert bad.returncode == 2 and "--encoding ros" in bad.stderr


def test_query_of_an_answer_that_fails_its_verification_exits_4_unless_allowed(tmp_path, shared_service):
    from tests.support import UNVERIFIED_PROBLEM_TOML

    endpoint, prefix = shared_service
    (tmp_path / "coarse.toml").write_text(UNVERIFIED_PROBLEM_TOML)
    common = ("--connect", endpoint, "--prefix", prefix)
    proc = run_cli("query", str(tmp_path / "coarse.toml"), *common)
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "hint:" in proc.stderr and "transcription.tol" in proc.stderr and "transcription.max_rounds" in proc.stderr
    allowed = run_cli("query", str(tmp_path / "coarse.toml"), "--allow-unverified", *common)
    assert allowed.returncode == 0, allowed.stdout + allowed.stderr
