"""The ``collocate`` command line, driven as a user drives it: a subprocess per command."""

import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from planner.results.output import read_solution
from tests.support import FAST_PROBLEM_TOML, REPO, UNVERIFIED_PROBLEM_TOML, make_solution, run_cli

COMMANDS = ["solve", "batch", "plot", "check", "problems", "schema", "models"]
SHIPPED = sorted(p.stem for p in (REPO / "problems").glob("*.toml"))


def _no_traceback(proc) -> None:
    assert "Traceback" not in proc.stderr and "Traceback" not in proc.stdout, proc.stderr


@pytest.fixture
def fast(tmp_path):
    path = tmp_path / "slide.toml"
    path.write_text(FAST_PROBLEM_TOML)
    return path


# --- help and usage -----------------------------------------------------------------------------

def test_top_level_help_lists_every_command():
    proc = run_cli("--help")
    assert proc.returncode == 0
    for cmd in COMMANDS:
        assert f"\n    {cmd} " in proc.stdout, cmd


@pytest.mark.parametrize("cmd,expected", [
    ("solve", ["PROBLEM", "--out", "--format", "--allow-unverified", "csv, npz, or ros", "JointTrajectory", "sweep"]),
    ("batch", ["PATH", "--jobs", "--out", "--format", "--report", "--remote", "--connect", "--prefix",
               "--timeout", "tcp/127.0.0.1:17447", "--allow-unverified"]),
    ("plot", ["SOLUTION", "--out", "--animate", "--size", "--fps", "--max-frames"]),
    ("check", ["SOLUTION", "verification"]),
    ("problems", ["--dir"]),
    ("schema", ["--out", "--solution", "JSON Schema"]),
    ("models", ["NAME", "parameters"]),
])
def test_each_command_help_describes_its_arguments(cmd, expected):
    proc = run_cli(cmd, "--help")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.startswith(f"usage: collocate {cmd}")
    for word in expected:
        assert word in proc.stdout, (cmd, word)


@pytest.mark.parametrize("args,message", [
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    ([], "required: COMMAND"),
    (["solve"], "the following arguments are required: PROBLEM"),
    (["solve", "x.toml", "--bogus"], "unrecognized arguments: --bogus"),
    (["batch", "problems", "--jobs", "0"], "expected a positive integer, got 0"),
    (["batch", "problems", "--jobs", "many"], "expected a positive integer, got 'many'"),
    (["batch", "problems", "--format", "json,xml"], "unknown format 'xml'"),
    (["plot", "s.json", "--size", "big"], "expected WIDTHxHEIGHT"),
    (["plot", "s.json", "--fps", "-3"], "expected a positive number"),
])
def test_bad_flags_are_usage_errors_not_tracebacks(args, message):
    proc = run_cli(*args)
    assert proc.returncode == 2
    assert "usage: collocate" in proc.stderr and message in proc.stderr
    _no_traceback(proc)


# --- solve --------------------------------------------------------------------------------------

def test_solve_prints_the_summary_and_writes_the_solution(fast, tmp_path):
    out = tmp_path / "res" / "slide.json"
    proc = run_cli("solve", str(fast), "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for word in ("slide", "optimal", "objective", "T ", "iterations", "build / solve", "verification", "passed",
                 "relative defect", "open-loop drift", "(reported, not judged)", "max defect", "max limit violation",
                 str(out)):
        assert word in proc.stdout, word
    sol = read_solution(out)
    assert sol.ok and sol.spec["model"]["name"] == "point_mass"
    # trapezoidal N = 20 is close to the exact optimum 12 of the double integrator
    assert abs(sol.objective - 12.0) < 0.3


def test_solve_writes_several_formats_and_defaults_its_file_name(fast, tmp_path):
    proc = run_cli("solve", str(fast), "--format", "json,csv", "-f", "npz", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    for suffix in ("json", "csv", "npz"):
        assert (tmp_path / f"slide.solution.{suffix}").is_file()
    header = (tmp_path / "slide.solution.csv").read_text().splitlines()[0]
    assert header == "t,q_x,qd_x,qdd_x,tau_x"  # the point mass names its one joint x
    with np.load(tmp_path / "slide.solution.npz") as d:
        assert str(d["status"]) == "optimal" and d["q"].shape[1] == 1


def test_solve_out_dash_writes_json_to_stdout_and_the_summary_to_stderr(fast):
    proc = run_cli("solve", str(fast), "--out", "-")
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["status"] == "optimal"
    assert "verification" in proc.stderr


@pytest.mark.parametrize("edit,field", [
    (("T = 1.0", "T = -1.0"), "horizon.T"),
    (('name = "point_mass"', 'name = "point_mas"'), "model.name"),
    (("q = [1.0]", "q = [1.0, 2.0]"), "final.q"),
    (("effort = 1.0", "effort = 1.0\nspeed = 2.0"), "cost.speed"),
    (('name = "slide"', 'name = "slide'), "invalid TOML"),
])
def test_solve_of_a_bad_file_names_the_file_and_the_field(tmp_path, edit, field):
    path = tmp_path / "broken.toml"
    path.write_text(FAST_PROBLEM_TOML.replace(*edit))
    proc = run_cli("solve", str(path), cwd=tmp_path)
    assert proc.returncode == 2
    assert proc.stderr.startswith(f"collocate: error: {path}: ")
    assert field in proc.stderr
    _no_traceback(proc)


def test_solve_of_a_missing_file_is_a_clear_error(tmp_path):
    proc = run_cli("solve", str(tmp_path / "nope.toml"))
    assert proc.returncode == 2 and "nope.toml" in proc.stderr and "No such file" in proc.stderr
    _no_traceback(proc)


def test_solve_exits_non_zero_when_the_solve_fails(tmp_path):
    path = tmp_path / "impossible.toml"
    # 1 m in 0.5 s from rest to rest needs |u| >= 16; allow 1
    path.write_text(FAST_PROBLEM_TOML.replace("T = 1.0", "T = 0.5") + "[limits]\ntau_max = [1.0]\n")
    proc = run_cli("solve", str(path), cwd=tmp_path)
    assert proc.returncode == 1, proc.stdout
    assert "infeasible" in proc.stdout
    assert read_solution(tmp_path / "impossible.solution.json").status.value == "infeasible"


def test_an_answer_that_fails_its_verification_exits_4_with_a_hint_naming_transcription_tol(tmp_path):
    """Rules out exit 0 for an unverified answer (the old default), a code shared with a failed
    solve (1), and a hint that blames N instead of naming the field and the limit that stopped."""
    path = tmp_path / "coarse.toml"
    path.write_text(UNVERIFIED_PROBLEM_TOML)
    proc = run_cli("solve", str(path), "-o", str(tmp_path / "coarse.json"))
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "verification           FAILED" in proc.stdout or "FAILED" in proc.stdout
    hint = next(line for line in proc.stdout.splitlines() if "hint:" in line)
    assert "transcription.tol" in hint and "transcription.max_rounds" in hint
    assert read_solution(tmp_path / "coarse.json").status.value == "optimal"  # still written
    allowed = run_cli("solve", str(path), "-o", str(tmp_path / "coarse.json"), "--allow-unverified")
    assert allowed.returncode == 0 and "--allow-unverified: exit status 0" in allowed.stdout
    assert run_cli("solve", str(path), "-o", "-").returncode == 4  # the summary on stderr, the same code
    _no_traceback(proc)


def test_batch_exits_4_when_every_solve_converged_but_one_failed_verification(tmp_path, fast):
    (tmp_path / "coarse.toml").write_text(UNVERIFIED_PROBLEM_TOML)
    report = tmp_path / "report.json"
    proc = run_cli("batch", str(fast), str(tmp_path / "coarse.toml"), "--jobs", "1", "--out", str(tmp_path / "out"),
                   "--report", str(report))
    assert proc.returncode == 4, proc.stdout + proc.stderr
    assert "coarse_swing: hint:" in proc.stdout and "transcription.tol" in proc.stdout
    assert json.loads(report.read_text())["unverified"] == 1
    assert run_cli("batch", str(fast), str(tmp_path / "coarse.toml"), "--jobs", "1", "--out", str(tmp_path / "out"),
                   "--allow-unverified").returncode == 0
    broken = tmp_path / "impossible.toml"  # a failed solve outranks an unverified answer: 1
    broken.write_text(FAST_PROBLEM_TOML.replace("T = 1.0", "T = 0.5").replace('name = "slide"', 'name = "nope"')
                      + "[limits]\ntau_max = [1.0]\n")
    assert run_cli("batch", str(broken), str(tmp_path / "coarse.toml"), "--jobs", "1",
                   "--out", str(tmp_path / "out")).returncode == 1


def test_a_sweep_of_five_torque_limits_solves_with_warm_starts(tmp_path):
    src = (REPO / "problems" / "double_integrator_mintime.toml").read_text()
    path = tmp_path / "sweep.toml"
    path.write_text('sweep = { "limits.tau_max" = [[1.0], [2.0], [3.0], [4.0], [5.0]] }\n' + src)
    report = tmp_path / "report.json"
    proc = run_cli("batch", str(path), "--out", str(tmp_path / "out"), "--report", str(report))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    rows = json.loads(report.read_text())["results"]
    assert len(rows) == 5 and all(r["ok"] for r in rows)
    assert [r["warm_start"] for r in rows] == [False, True, True, True, True]
    name = tomllib.loads(src)["name"]
    for k, (row, u) in enumerate(zip(rows, [1, 2, 3, 4, 5])):
        assert row["name"] == f"{name}[limits.tau_max=[{u:.1f}]]"
        assert row["name"] in proc.stdout
        # rest to rest over 1 m in minimum time with |u| <= u_max: T = 2 / sqrt(u_max)
        assert row["final_time"] == pytest.approx(2 / np.sqrt(u), rel=1e-4)
        assert (tmp_path / "out" / f"sweep_{k}.json").is_file()
    assert proc.stdout.count("warm") == 4


def test_solve_runs_a_sweep_too(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('sweep = { "transcription.N" = [10, 20] }\n' + FAST_PROBLEM_TOML)
    proc = run_cli("solve", str(path), "--out", str(tmp_path / "s.json"))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "slide[transcription.N=10]" in proc.stdout and "slide[transcription.N=20]" in proc.stdout
    assert read_solution(tmp_path / "s_1.json").spec["transcription"]["N"] == 20


def test_a_sweep_with_mismatched_lists_names_the_sweep_field(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('sweep = { "transcription.N" = [10, 20], "cost.effort" = [1.0] }\n' + FAST_PROBLEM_TOML)
    proc = run_cli("solve", str(path))
    assert proc.returncode == 2 and "sweep.cost.effort" in proc.stderr
    _no_traceback(proc)


# --- batch --------------------------------------------------------------------------------------

def test_batch_over_the_shipped_problems_in_every_format(tmp_path):
    out = tmp_path / "out"
    report = tmp_path / "report.json"
    proc = run_cli("batch", str(REPO / "problems"), "--jobs", "2", "--out", str(out), "--format", "json,csv,npz",
                   "--report", str(report))
    rows = json.loads(report.read_text())["results"]
    assert sorted(r["name"] for r in rows) == SHIPPED
    for stem in SHIPPED:
        assert stem in proc.stdout  # the summary table lists every problem
        for suffix in ("json", "csv", "npz"):
            assert (out / f"{stem}.{suffix}").is_file(), (stem, suffix)
    assert "solving" in proc.stderr  # the progress bar
    failed = [r["name"] + ": " + r["error"] for r in rows if not r["ok"]]
    assert proc.returncode == 0 and not failed, "\n".join(failed)


def test_batch_reports_a_broken_file_and_solves_the_rest(tmp_path):
    folder = tmp_path / "probs"
    folder.mkdir()
    (folder / "a_good.toml").write_text(FAST_PROBLEM_TOML)
    (folder / "b_broken.toml").write_text(FAST_PROBLEM_TOML.replace("[horizon]\nT = 1.0\n", ""))
    (folder / "c_good.toml").write_text(FAST_PROBLEM_TOML.replace("N = 20", "N = 10"))
    out = tmp_path / "out"
    proc = run_cli("batch", str(folder), str(tmp_path / "missing.toml"), "--jobs", "2", "--out", str(out))
    assert proc.returncode == 1
    _no_traceback(proc)
    assert "2 of 4 failed" in proc.stdout
    assert f"{folder / 'b_broken.toml'}: horizon: collocation needs a horizon" in proc.stdout
    assert "missing.toml: no such file or directory" in proc.stdout
    assert sorted(p.name for p in out.iterdir()) == ["a_good.json", "c_good.json"]


def test_batch_with_nothing_to_solve_is_a_usage_error(tmp_path):
    proc = run_cli("batch", str(tmp_path / "*.toml"))
    assert proc.returncode == 2 and "no problem files to solve" in proc.stderr
    _no_traceback(proc)


# --- plot and check ------------------------------------------------------------------------------

def test_plot_writes_a_png_of_the_requested_size(tmp_path):
    sol = tmp_path / "arm.json"
    sol.write_text(make_solution("arm2").to_json())
    proc = run_cli("plot", str(sol), "--size", "900x700")
    assert proc.returncode == 0, proc.stderr
    with Image.open(tmp_path / "arm.png") as img:
        assert img.size == (900, 700)
        assert np.asarray(img.convert("L"), dtype=float).std() > 10


def test_plot_animate_writes_a_gif_with_several_frames(tmp_path):
    sol = tmp_path / "cp.json"
    sol.write_text(make_solution("cartpole").to_json())
    gif = tmp_path / "anim" / "cp.gif"
    proc = run_cli("plot", str(sol), "--animate", "--out", str(gif), "--max-frames", "15", "--size", "320x240")
    assert proc.returncode == 0, proc.stderr
    with Image.open(gif) as img:
        assert img.format == "GIF" and img.n_frames > 1 and img.size == (320, 240)


def test_plot_of_a_bad_file_or_a_failed_solve_says_why(tmp_path):
    junk = tmp_path / "junk.json"
    junk.write_text("[1, 2")
    proc = run_cli("plot", str(junk))
    assert proc.returncode == 2 and f"{junk}: not valid JSON" in proc.stderr
    _no_traceback(proc)
    from planner.results.solution import Status
    failed = tmp_path / "failed.json"
    failed.write_text(make_solution("pendulum", status=Status.INFEASIBLE).to_json())
    proc = run_cli("plot", str(failed))
    assert proc.returncode == 1 and "no trajectory" in proc.stderr
    _no_traceback(proc)


def test_check_passes_on_a_fresh_solution_and_fails_on_a_tampered_one(fast, tmp_path):
    out = tmp_path / "s.json"
    assert run_cli("solve", str(fast), "--out", str(out)).returncode == 0
    proc = run_cli("check", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "passed" in proc.stdout and "max defect" in proc.stdout
    data = json.loads(out.read_text())
    data["spec"]["limits"] = {"tau_max": [0.5]}  # the saved torques (|u| up to 6) now break a limit
    tampered = tmp_path / "t.json"
    tampered.write_text(json.dumps(data))
    proc = run_cli("check", str(tampered))
    assert proc.returncode == 1 and "FAILED" in proc.stdout
    _no_traceback(proc)


# --- listings ------------------------------------------------------------------------------------

def test_problems_lists_every_shipped_problem_with_its_description():
    proc = run_cli("problems")
    assert proc.returncode == 0, proc.stderr
    for stem in SHIPPED:
        data = tomllib.loads((REPO / "problems" / f"{stem}.toml").read_text())
        assert f"{stem}.toml" in proc.stdout
        assert data["description"][:40] in proc.stdout


def test_schema_is_the_problem_json_schema():
    proc = run_cli("schema")
    assert proc.returncode == 0
    schema = json.loads(proc.stdout)
    assert schema["$id"].startswith("urn:collocate:problem:")
    assert {"model", "horizon", "limits", "sweep"} <= schema["properties"].keys()


def test_models_lists_parameters_with_defaults_and_docs():
    proc = run_cli("models")
    assert proc.returncode == 0
    for name in ("pendulum", "arm2", "acrobot", "pendubot", "cartpole", "point_mass", "planar_chain"):
        assert f"{name}  (" in proc.stdout
    assert "link-1 mass, kg" in proc.stdout and "9.81" in proc.stdout
    assert "joints cart, pole" in proc.stdout and "joints shoulder, elbow" in proc.stdout
    proc = run_cli("models", "cartpol")
    assert proc.returncode == 2 and "unknown model 'cartpol'" in proc.stderr


def test_models_lists_the_shipped_robots_with_their_chain_and_urdf_limits():
    proc = run_cli("models", "ur5", "panda")
    assert proc.returncode == 0, proc.stderr
    text = " ".join(proc.stdout.split())  # rich wraps long lines
    assert "ur5 (robot)" in text and "panda (robot)" in text
    assert "chain world -> tool0; URDF tau_max 150, 150, 150, 28, 28, 28" in text
    assert "q_min..q_max [-6.28319, 6.28319], [-6.28319, 6.28319], [-3.14159, 3.14159]" in text  # position limits
    assert "chain panda_link0 -> panda_hand_tcp" in text and "shoulder_pan_joint" in text


@pytest.mark.parametrize("args", [["--help"], ["solve", "--help"], ["models"], ["models", "acrobot"], ["problems"],
                                  ["schema"], ["cache", "info"], ["solve", "FAST", "-o", "-"], ["check", "SOLVED"],
                                  ["query", "--help"], ["--version"]])
def test_every_command_exits_141_when_its_reader_went_away(args, fast, tmp_path):
    """stdout is a pipe whose reader closed before the command wrote (``| head`` that already
    quit): 141 for every command, never rich's exit 1 nor a traceback."""
    solved = tmp_path / "solved.json"
    if "SOLVED" in args:
        assert run_cli("solve", str(fast), "-o", str(solved)).returncode == 0
    args = [str(fast) if a == "FAST" else str(solved) if a == "SOLVED" else a for a in args]
    read, write = os.pipe()
    os.close(read)
    env = {**os.environ, "PYTHONPATH": str(REPO), "NO_COLOR": "1"}
    try:
        proc = subprocess.run([sys.executable, "-m", "collocate", *args], stdout=write, stderr=subprocess.PIPE,
                              text=True, cwd=tmp_path, env=env, timeout=240)
    finally:
        os.close(write)
    assert proc.returncode == 141, (args, proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr


def test_the_console_script_runs_the_same_program():
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    script = Path(sys.executable).with_name("collocate")
    if not script.exists():
        script = shutil.which("collocate")
    assert script is not None, "no collocate console script: make test installs the package (pip install -e .)"
    proc = subprocess.run([str(script), "--version"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and proc.stdout.startswith("collocate ")


def test_an_internal_error_is_one_line_unless_debug(fast, tmp_path, monkeypatch, capsys):
    import collocate.batch
    from collocate.cli import main

    def broken(problem, **_):
        raise RuntimeError("the solver exploded")

    monkeypatch.setattr(collocate.batch, "planner_solve", broken)  # the solve the batch runner calls
    monkeypatch.chdir(tmp_path)
    assert main(["solve", str(fast)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"collocate: error: {fast}: internal error: RuntimeError: the solver exploded")
    assert "Traceback" not in err and "--debug" in err
    assert main(["--debug", "solve", str(fast)]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_ipopt_log_goes_to_stderr_so_the_acrobots_json_on_stdout_parses(tmp_path):
    problem = tmp_path / "acrobot_print5.toml"
    problem.write_text((REPO / "problems" / "acrobot_swingup.toml").read_text() + "[solver]\nprint_level = 5\n")
    proc = run_cli("solve", str(problem), "-o", "-")
    assert proc.returncode == 0, proc.stderr
    solution = json.loads(proc.stdout)  # what `| python -m json.tool` needs
    assert solution["status"] == "optimal" and solution["trajectory"]["actuator_names"] == ["elbow"]
    assert "Ipopt" in proc.stderr and "iter" in proc.stderr  # the log is still there, on stderr


def test_verbose_logs_each_solve_to_stderr_and_leaves_stdout_alone(fast):
    proc = run_cli("-v", "solve", str(fast), "-o", "-")
    assert proc.returncode == 0
    assert json.loads(proc.stdout)["status"] == "optimal"
    assert "INFO collocate.batch: slide: optimal in" in proc.stderr
    quiet = run_cli("solve", str(fast), "-o", "-")
    assert "INFO" not in quiet.stderr


def test_ros_and_csv_can_go_to_stdout_but_not_npz(fast):
    proc = run_cli("solve", str(fast), "-o", "-", "--format", "ros")
    assert proc.returncode == 0
    assert json.loads(proc.stdout)["joint_names"] == ["x"]
    csv_out = run_cli("solve", str(fast), "-o", "-", "-f", "csv")
    assert csv_out.stdout.splitlines()[0] == "t,q_x,qd_x,qdd_x,tau_x"
    bad = run_cli("solve", str(fast), "-o", "-", "-f", "npz")
    assert bad.returncode == 2 and "one text format" in bad.stderr


def test_a_ros_out_suffix_writes_the_ros_export(fast, tmp_path):
    out = tmp_path / "slide.ros.json"
    assert run_cli("solve", str(fast), "--out", str(out)).returncode == 0
    assert json.loads(out.read_text())["points"][0]["time_from_start"] == {"sec": 0, "nanosec": 0}


def test_a_closed_pipe_is_not_a_failed_solve(fast, monkeypatch, capsys):
    from collocate.cli import main

    class ClosedPipe:
        """stdout whose reader went away, as after `| head -1`."""

        def write(self, text):
            raise BrokenPipeError(32, "Broken pipe")

        def flush(self):
            pass

    monkeypatch.setattr(sys, "stdout", ClosedPipe())
    assert main(["solve", str(fast), "-o", "-", "-f", "csv"]) == 141  # 128 + SIGPIPE, not 1 (a failed solve)
    err = capsys.readouterr().err
    assert "Traceback" not in err and "error" not in err


def _plugin_and_problem(tmp_path, module: str, model: str) -> tuple[Path, dict]:
    """A plugin module registering ODE model ``model``, a problem file of it, and the env to find both."""
    (tmp_path / f"{module}.py").write_text("from planner.dynamics import register_ode_model\n"
                                          f"register_ode_model({model!r}, lambda x, u, p: u, nx=1, nu=1)\n")
    problem = tmp_path / "p.toml"
    problem.write_text(f'[model]\nname = "{model}"\n[initial]\nq = [0.0]\n[final]\nq = [1.0]\n'
                       '[horizon]\nT = 1.0\n[cost]\neffort = 1.0\n[transcription]\nmethod = "trapezoidal"\nN = 10\n')
    return problem, {"PYTHONPATH": f"{REPO}{os.pathsep}{tmp_path}"}


def test_plugin_lets_check_find_a_python_registered_model(tmp_path):
    problem, env = _plugin_and_problem(tmp_path, "my_models", "plugin_integrator")
    assert run_cli("--plugin", "my_models", "solve", str(problem), "--out", str(tmp_path / "s.json"),
                   env=env).returncode == 0
    without = run_cli("check", str(tmp_path / "s.json"), env=env)
    assert without.returncode == 1 and "unknown model" in without.stderr
    proc = run_cli("--plugin", "my_models", "check", str(tmp_path / "s.json"), env=env)
    assert proc.returncode == 0, proc.stderr
    missing = run_cli("--plugin", "no_such_module_here", "models")
    assert missing.returncode == 2 and "--plugin: cannot import 'no_such_module_here'" in missing.stderr


def test_batch_workers_import_the_plugins_too(tmp_path):
    problem, env = _plugin_and_problem(tmp_path, "my_models2", "plugin_integrator2")
    proc = run_cli("--plugin", "my_models2", "batch", str(problem), "--out", str(tmp_path / "out"), env=env)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert (tmp_path / "out" / "p.json").is_file()


def test_plugin_takes_a_file_path_or_a_module_in_the_current_directory_without_pythonpath(tmp_path):
    """``--plugin ./lib/my_models.py`` (a TypeError once) and ``--plugin my_models`` from the folder
    it is in (once: PYTHONPATH needed), for the command and for batch's workers."""
    (tmp_path / "lib").mkdir()
    problem, _ = _plugin_and_problem(tmp_path / "lib", "my_models3", "plugin_integrator3")
    no_path = {"PYTHONPATH": str(REPO)}
    by_path = run_cli("--plugin", "./lib/my_models3.py", "solve", str(problem), "--out", str(tmp_path / "s.json"),
                      cwd=tmp_path, env=no_path)
    assert by_path.returncode == 0, by_path.stderr
    by_name = run_cli("--plugin", "my_models3", "check", str(tmp_path / "s.json"), cwd=tmp_path / "lib", env=no_path)
    assert by_name.returncode == 0, by_name.stderr
    batch = run_cli("--plugin", "lib/my_models3.py", "batch", str(problem), "--out", str(tmp_path / "out"),
                    "--jobs", "1", cwd=tmp_path, env=no_path)
    assert batch.returncode == 0 and (tmp_path / "out" / "p.json").is_file(), batch.stdout + batch.stderr
    missing = run_cli("--plugin", "./nowhere.py", "models", cwd=tmp_path, env=no_path)
    assert missing.returncode == 2 and "--plugin: cannot import" in missing.stderr and "no such file" in missing.stderr


def test_schemas_declare_their_dialect_and_a_uri_id_and_ship_as_files():
    problem = json.loads(run_cli("schema").stdout)
    solution = json.loads(run_cli("schema", "--solution").stdout)
    for schema, name in ((problem, "problem"), (solution, "solution")):
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
        assert schema["$id"] == f"urn:collocate:{name}:v1"
        shipped = json.loads((REPO / "planner" / "schemas" / f"{name}.schema.json").read_text())
        assert shipped == schema, f"planner/schemas/{name}.schema.json is stale: regenerate it with collocate schema"
    assert "joint_names" in solution["$defs"]["Trajectory"]["properties"]


def test_make_robots_adds_the_robots_extra_and_a_panda_problem_solves(tmp_path):
    """``make robots`` installs the checkout's robots extra (example-robot-data, no pin: the URDF
    reader is the core's), which the test environment has; then ``robot = "panda"`` solves (one
    coarse round: the point is the install, not the accuracy)."""
    import tomllib

    robots = subprocess.run(["make", "-n", "-B", "robots"], cwd=REPO, capture_output=True, text=True,
                            check=True).stdout
    assert '-e ".[robots]"' in robots and "[test]" not in robots
    extra = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]["robots"]
    assert [e.split(">")[0] for e in extra] == ["example-robot-data"]
    (tmp_path / "panda.toml").write_text(
        '[model]\nrobot = "panda"\n[initial]\nq = [0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398]\n'
        'qd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n[final]\nq = [0.4, -0.6, 0.2, -2.0, 0.1, 1.7, 1.0]\n'
        'qd = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n[horizon]\nT = 1.5\n[cost]\neffort = 1.0\n'
        '[transcription]\nmethod = "trapezoidal"\nN = 8\ntol = 1e-3\nmax_rounds = 1\n')
    proc = run_cli("solve", str(tmp_path / "panda.toml"), "-o", str(tmp_path / "panda.json"), "--allow-unverified",
                   env={"COLLOCATE_COMPILE": "off"})
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert read_solution(tmp_path / "panda.json").status.value == "optimal"


def test_make_demo_installs_the_package_without_the_test_extras():
    demo = subprocess.run(["make", "-n", "-B", "demo"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert "pip install --quiet -e ." in demo and "[test]" not in demo
    test = subprocess.run(["make", "-n", "-B", "test"], cwd=REPO, capture_output=True, text=True, check=True).stdout
    assert '-e ".[test]"' in test
