"""Solutions that travel: a URDF read from a file is recorded as its text (no machine path), a
shipped robot with the SHA-256 of its URDF, and a client sends the text of the file it read."""

import json
import shutil

import pytest

from planner.errors import CollocateError
from planner.problem import Problem, bind, load_problem
from planner.results.output import read_solution
from service.client import as_problem
from tests.support import PENDULUM_URDF, URDF_PROBLEM_TOML, run_cli

@pytest.fixture
def urdf_problem(tmp_path):
    (tmp_path / "robots").mkdir()
    (tmp_path / "robots" / "pendulum.urdf").write_text(PENDULUM_URDF)
    (tmp_path / "swing.toml").write_text(URDF_PROBLEM_TOML)
    return tmp_path / "swing.toml"


def test_a_solution_moved_elsewhere_passes_check_and_names_no_path(tmp_path, urdf_problem):
    """Rules out a spec that keeps the URDF's path: the file is gone and the JSON holds no folder
    of the machine, yet ``collocate check`` rebuilds the model from the recorded text."""
    out = tmp_path / "swing.json"
    proc = run_cli("solve", str(urdf_problem), "-o", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    moved = tmp_path / "elsewhere" / "copy.json"
    moved.parent.mkdir()
    shutil.move(out, moved)
    shutil.rmtree(tmp_path / "robots")
    text = moved.read_text()
    assert str(tmp_path) not in text and "pendulum.urdf" not in text
    spec = json.loads(text)["spec"]["model"]
    assert spec["urdf"] is None and spec["urdf_text"] == PENDULUM_URDF and spec["name"] == "pendulum"
    check = run_cli("check", str(moved), cwd=moved.parent)
    assert check.returncode == 0 and "passed" in check.stdout, check.stdout + check.stderr
    assert read_solution(moved).model == "pendulum"


def test_a_shipped_robot_is_recorded_by_name_and_the_sha256_of_its_urdf():
    import hashlib

    from planner.dynamics.urdf import shipped_robot_text

    bound = bind({"model": {"robot": "double_pendulum"}, "horizon": {"T": 1.0}})
    spec = bound.problem.model
    digest = hashlib.sha256(shipped_robot_text("double_pendulum").encode()).hexdigest()
    assert spec.robot == "double_pendulum" and spec.urdf_text is None and spec.urdf_sha256 == digest
    again = bind({"model": spec.model_dump(), "horizon": {"T": 1.0}})  # the same file here: accepted
    assert again.model.joint_names == bound.model.joint_names
    with pytest.raises(CollocateError) as err:  # another file (another example-robot-data) is refused
        bind({"model": {"robot": "double_pendulum", "urdf_sha256": "0" * 64}, "horizon": {"T": 1.0}})
    assert err.value.field == "model.urdf_sha256" and "as recorded" in err.value.reason


def test_a_sha256_on_a_registered_model_or_not_hex_is_refused():
    with pytest.raises(CollocateError) as err:
        bind({"model": {"name": "pendulum", "urdf_sha256": "0" * 64}, "horizon": {"T": 1.0}})
    assert "urdf_sha256" in str(err.value)
    with pytest.raises(CollocateError) as err:
        bind({"model": {"robot": "double_pendulum", "urdf_sha256": "xyz"}, "horizon": {"T": 1.0}})
    assert err.value.field == "model.urdf_sha256"


def test_the_client_sends_the_text_of_the_urdf_file_it_read(urdf_problem):
    """``PlannerClient.plan(path)`` and ``plan(load_problem(path))``: the service reads no files."""
    for given in (urdf_problem, str(urdf_problem), load_problem(urdf_problem)):
        sent = as_problem(given)
        assert isinstance(sent, Problem)
        assert sent.model.urdf is None and sent.model.urdf_text == PENDULUM_URDF and sent.model.name == "pendulum"
        bind(sent, allow_files=False)  # what the service accepts


# --- no silently wrong outputs --------------------------------------------------------------------

@pytest.mark.parametrize("horizon, dt, words", [({"T": 6.0}, 10.0, "10 s gives 2 samples over T = 6 s"),
                                                ({"T_min": 1.0, "T_max": 6.0}, 1.0, "over T <= T_max = 6 s")])
def test_an_output_period_in_the_wrong_unit_is_refused_naming_the_field(horizon, dt, words):
    """``output.dt = 10`` with T = 6 s (a user thinking in ms) gave a 2-sample trajectory."""
    with pytest.raises(CollocateError) as err:
        bind({"model": {"name": "pendulum"}, "horizon": horizon, "output": {"dt": dt}})
    assert err.value.field == "output.dt" and words in err.value.reason and "10 ms is 0.01" in err.value.reason
    bind({"model": {"name": "pendulum"}, "horizon": horizon, "output": {"dt": 0.6}})  # 10 intervals: kept


def test_a_file_is_read_as_strictly_as_a_request(tmp_path):
    """``N = "100"`` in a file was accepted while the same value over the wire was refused."""
    from planner.problem import parse_problem

    text = '[model]\nname = "pendulum"\n[horizon]\nT = 1.0\n[transcription]\nN = "100"\n'
    (tmp_path / "p.toml").write_text(text)
    (tmp_path / "p.json").write_text('{"model": {"name": "pendulum"}, "horizon": {"T": 1.0}, '
                                     '"transcription": {"N": "100"}}')
    for name in ("p.toml", "p.json"):
        with pytest.raises(CollocateError) as err:
            load_problem(tmp_path / name)
        assert err.value.field == "transcription.N" and "got a string" in err.value.reason
    ints = '[model]\nname = "pendulum"\n[horizon]\nT = 1\n[limits]\ntau_max = [3]\n'  # an integer is a number
    (tmp_path / "ints.toml").write_text(ints)
    assert load_problem(tmp_path / "ints.toml").horizon.T == 1.0
    assert parse_problem({"model": {"name": "pendulum"}, "horizon": {"T": 1.0},
                          "transcription": {"N": "100"}}).transcription.N == 100  # Python callers: coerced
