"""Solution writers: JSON round trip, CSV layout and precision, NPZ arrays and metadata."""

import csv
import json

import numpy as np
import pytest

from planner.results.output import (OutputError, csv_header, format_of, parse_formats, read_solution, to_ros, to_text, with_format,
                            write_formats, write_solution)
from planner.results.solution import Status
from tests.support import make_solution


def test_json_round_trip_keeps_every_array_and_the_spec(tmp_path):
    sol = make_solution("acrobot")
    path = write_solution(sol, tmp_path / "a.json")
    back = read_solution(path)
    assert back.status is Status.OPTIMAL
    assert back.spec == sol.spec
    for key in ("t", "q", "qd", "qdd", "tau"):
        np.testing.assert_array_equal(getattr(back.trajectory, key), getattr(sol.trajectory, key))
    np.testing.assert_array_equal(back.knots.q, sol.knots.q)
    assert back.stats.iterations == 17 and back.verification.dense_points == 400


def test_csv_has_one_row_per_sample_and_reads_back_exactly(tmp_path):
    sol = make_solution("arm2")  # nq = 2, nu = 2
    path = write_solution(sol, tmp_path / "a.csv")
    with path.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "q_shoulder", "q_elbow", "qd_shoulder", "qd_elbow", "qdd_shoulder", "qdd_elbow",
                       "tau_shoulder", "tau_elbow"]
    assert rows[0] == csv_header(sol)
    data = np.array(rows[1:], dtype=float)
    assert data.shape == (len(sol.trajectory), 9)
    np.testing.assert_array_equal(data[:, 0], sol.trajectory.t)          # full float64 precision
    np.testing.assert_array_equal(data[:, 1:3], sol.trajectory.q)
    np.testing.assert_array_equal(data[:, 3:5], sol.trajectory.qd)
    np.testing.assert_array_equal(data[:, 5:7], sol.trajectory.qdd)
    np.testing.assert_array_equal(data[:, 7:9], sol.trajectory.tau)


def test_csv_header_of_the_acrobot_puts_its_one_effort_under_the_elbow():
    assert csv_header(make_solution("acrobot")) == ["t", "q_shoulder", "q_elbow", "qd_shoulder", "qd_elbow",
                                                    "qdd_shoulder", "qdd_elbow", "tau_elbow"]


def test_csv_header_of_a_trajectory_saved_without_names_is_numbered():
    sol = make_solution("acrobot")
    sol.trajectory.joint_names, sol.trajectory.actuator_names = [], []
    assert csv_header(sol) == ["t", "q1", "q2", "qd1", "qd2", "qdd1", "qdd2", "tau1"]


def test_ros_export_of_the_acrobot_is_a_joint_trajectory_with_effort_on_the_elbow(tmp_path):
    sol = make_solution("acrobot")
    path = write_solution(sol, tmp_path / "a.ros.json")
    assert format_of(path) == "ros"
    ros = json.loads(path.read_text())
    assert ros["joint_names"] == ["shoulder", "elbow"]
    traj = sol.trajectory
    assert len(ros["points"]) == len(traj)
    for k in (0, 7, len(traj) - 1):
        p = ros["points"][k]
        assert p["positions"] == traj.q[k].tolist() and p["velocities"] == traj.qd[k].tolist()
        assert p["accelerations"] == traj.qdd[k].tolist()
        assert p["effort"] == [0.0, traj.tau[k, 0]]  # the shoulder is unactuated
        stamp = p["time_from_start"]
        assert 0 <= stamp["nanosec"] < 10**9
        assert abs(stamp["sec"] + 1e-9 * stamp["nanosec"] - traj.t[k]) <= 1e-9


def test_ros_time_from_start_carries_over_into_whole_seconds():
    sol = make_solution("pendulum", T=2.0, dt=0.02)
    stamps = [p["time_from_start"] for p in to_ros(sol)["points"]]
    assert stamps[50] == {"sec": 1, "nanosec": 0} and stamps[-1] == {"sec": 2, "nanosec": 0}
    assert stamps[49] == {"sec": 0, "nanosec": 980_000_000}


def test_ros_text_is_the_json_of_the_joint_trajectory_with_the_solution_s_numbers():
    """Rules out a serializer that rounds floats, drops points or reorders a point's fields."""
    sol = make_solution("acrobot")
    text = to_text(sol, "ros")
    assert json.loads(text) == json.loads(json.dumps(to_ros(sol)))
    first = json.loads(text)["points"][3]
    assert first["positions"] == sol.trajectory.q[3].tolist()  # bit-exact round trip of every float


def test_npz_carries_the_joint_and_actuator_names(tmp_path):
    path = write_solution(make_solution("cartpole"), tmp_path / "c.npz")
    with np.load(path, allow_pickle=False) as data:
        assert data["joint_names"].tolist() == ["cart", "pole"] and data["actuator_names"].tolist() == ["cart"]


def test_npz_holds_arrays_knots_and_metadata_without_pickle(tmp_path):
    sol = make_solution("cartpole")
    path = write_solution(sol, tmp_path / "c.npz")
    assert path == tmp_path / "c.npz"  # numpy must not add its own suffix
    with np.load(path, allow_pickle=False) as d:
        np.testing.assert_array_equal(d["t"], sol.trajectory.t)
        np.testing.assert_array_equal(d["q"], sol.trajectory.q)
        np.testing.assert_array_equal(d["tau"], sol.trajectory.tau)
        np.testing.assert_array_equal(d["knots_t"], sol.knots.t)
        np.testing.assert_array_equal(d["knots_interval_starts"], sol.knots.interval_starts)
        assert d["q"].shape == (len(sol.trajectory), 2) and d["tau"].shape == (len(sol.trajectory), 1)
        assert str(d["status"]) == "optimal" and str(d["model"]) == "cartpole"
        assert float(d["objective"]) == 12.5 and float(d["final_time"]) == 2.0
        assert int(d["iterations"]) == 17 and bool(d["verification_passed"])
        assert json.loads(str(d["spec"])) == sol.spec


def test_a_failed_solution_still_writes_all_formats(tmp_path):
    sol = make_solution("pendulum", status=Status.INFEASIBLE)
    paths = write_formats(sol, tmp_path / "f", ["json", "csv", "npz"])
    assert [p.name for p in paths] == ["f.json", "f.csv", "f.npz"]
    assert read_solution(paths[0]).status is Status.INFEASIBLE
    assert paths[1].read_text() == "t\n"
    with np.load(paths[2]) as d:
        assert d["t"].shape == (0,) and str(d["status"]) == "infeasible" and np.isnan(d["objective"])


def test_read_solution_names_the_file_and_the_problem(tmp_path):
    with pytest.raises(OutputError, match="cannot read"):
        read_solution(tmp_path / "missing.json")
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(OutputError, match="not valid JSON") as err:
        read_solution(bad)
    assert err.value.field == str(bad)
    other = tmp_path / "other.json"
    other.write_text(json.dumps({"status": "wonderful"}))
    with pytest.raises(OutputError, match="status"):
        read_solution(other)
    with pytest.raises(OutputError, match="Solution JSON"):
        read_solution(write_solution(make_solution(), tmp_path / "x.csv"))


def test_format_choices():
    assert parse_formats(None) == ["json"]
    assert parse_formats(["json,csv", "npz", "csv"]) == ["json", "csv", "npz"]
    assert parse_formats("NPZ") == ["npz"]
    with pytest.raises(ValueError, match="unknown format 'xml'"):
        parse_formats("json,xml")
    assert format_of("a/b.npz") == "npz" and format_of("a/b.txt") == "json"
    assert with_format("s.json", "csv").name == "s.csv" and with_format("s", "npz").name == "s.npz"
    assert with_format("s.ros.json", "csv").name == "s.csv" and with_format("s.csv", "ros").name == "s.ros.json"
