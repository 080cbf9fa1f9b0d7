"""Interfaces that fit the ecosystem: names on every column, evaluation at any time, ROS-shaped exports."""

from __future__ import annotations

import csv
import io
import json

import numpy as np
import pytest

from planner import load_problem, parse_problem, solve
from planner.dynamics import build_model
from planner.results.output import csv_header, to_csv, to_ros
from planner.results.solution import Solution
from service.protocol import decode_solution, encode_solution
from tests.support import REPO


def _point_mass(method: str, **transcription) -> dict:
    return {"name": f"slide_{method}", "model": {"name": "point_mass"},
            "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T": 1.0},
            "cost": {"effort": 1.0}, "transcription": {"method": method, "N": 12, **transcription},
            "output": {"dt": 0.013}}


@pytest.fixture(scope="module")
def acrobot() -> Solution:
    sol = solve(load_problem(REPO / "problems" / "acrobot_swingup.toml"))
    assert sol.ok
    return sol


@pytest.mark.parametrize("name", ["pendulum", "arm2", "acrobot", "pendubot", "cartpole", "point_mass"])
def test_every_registered_model_names_its_joints_and_actuators(name):
    model = build_model(name)
    expected = {"pendulum": (["pivot"], ["pivot"]), "arm2": (["shoulder", "elbow"], ["shoulder", "elbow"]),
                "acrobot": (["shoulder", "elbow"], ["elbow"]), "pendubot": (["shoulder", "elbow"], ["shoulder"]),
                "cartpole": (["cart", "pole"], ["cart"]), "point_mass": (["x"], ["x"])}[name]
    assert (list(model.joint_names), list(model.actuator_names)) == expected
    for k, act in enumerate(model.actuator_names):  # the name is the joint the B column drives
        assert model.B[model.joint_names.index(act), k] == 1.0


def test_a_planar_chain_numbers_its_joints_and_units_follow_the_joint_type():
    chain = build_model("planar_chain", {"masses": [1, 1], "lengths": [1, 1], "coms": [0.5, 0.5],
                                         "inertias": [0.1, 0.1], "actuated": [1]})
    assert chain.joint_names == ("joint1", "joint2") and chain.actuator_names == ("joint2",)
    cart = build_model("cartpole")
    assert cart.joint_units == ("m", "rad") and cart.actuator_units == ("N",)


def test_the_acrobots_csv_json_and_ros_exports_name_the_elbow_as_the_actuator(acrobot):
    traj = acrobot.trajectory
    data = json.loads(acrobot.to_json())["trajectory"]
    assert data["joint_names"] == ["shoulder", "elbow"] and data["actuator_names"] == ["elbow"]
    assert data["units"] == {"t": "s", "q": ["rad", "rad"], "qd": ["rad/s", "rad/s"],
                             "qdd": ["rad/s^2", "rad/s^2"], "tau": ["N m"]}
    rows = list(csv.reader(io.StringIO(to_csv(acrobot))))
    assert rows[0] == csv_header(acrobot) and rows[0][-1] == "tau_elbow"
    assert [float(v) for v in rows[5][-1:]] == [traj.tau[4, 0]]
    ros = to_ros(acrobot)
    assert ros["joint_names"] == ["shoulder", "elbow"]
    assert [p["effort"] for p in ros["points"][:3]] == [[0.0, traj.tau[k, 0]] for k in range(3)]


def test_solution_at_equals_the_acrobots_samples(acrobot):
    traj = acrobot.trajectory
    assert traj.pieces is not None and "scheme's own" in traj.pieces.source
    for value, key in zip(acrobot.at(traj.t), ("q", "qd", "qdd", "tau")):
        sample = getattr(traj, key)
        assert np.max(np.abs(value - sample)) <= 1e-12 * max(1.0, np.max(np.abs(sample)))


@pytest.mark.parametrize("method, extra", [("trapezoidal", {}), ("hermite_simpson", {}), ("radau", {"degree": 3})])
def test_a_rebuild_from_json_and_binary_equals_the_server_side_function_at_1000_times(method, extra):
    sol = solve(parse_problem(_point_mass(method, **extra)))
    assert sol.ok
    times = np.random.default_rng(7).uniform(0.0, sol.final_time, 1000)
    here = sol.at(times)
    for payload in (encode_solution(sol, "json"), encode_solution(sol, "binary")):
        there = decode_solution(payload).at(times)
        for a, b in zip(here, there):
            assert np.max(np.abs(a - b)) <= 1e-12
    for value, key in zip(sol.at(sol.trajectory.t), ("q", "qd", "qdd", "tau")):
        assert np.max(np.abs(value - getattr(sol.trajectory, key))) <= 1e-12


def test_solution_at_a_scalar_time_gives_vectors_and_matches_the_double_integrator():
    sol = solve(parse_problem(_point_mass("hermite_simpson")))
    q, qd, qdd, tau = sol.at(0.5)
    assert q.shape == (1,) and tau.shape == (1,)
    # minimum effort rest-to-rest over 1 m in 1 s: q = 3 t^2 - 2 t^3, u = 6 - 12 t (HS is exact for cubics)
    assert q[0] == pytest.approx(0.5, abs=1e-6) and qd[0] == pytest.approx(1.5, abs=1e-6)
    assert tau[0] == pytest.approx(0.0, abs=1e-6)


def test_a_retimed_solution_has_pieces_through_its_samples():
    sol = solve(load_problem(REPO / "problems" / "arm2_ruckig.toml"))
    traj = sol.trajectory
    assert traj.pieces is not None and traj.pieces.source.startswith("samples")
    for value, key in zip(sol.at(traj.t), ("q", "qd", "qdd", "tau")):
        assert np.max(np.abs(value - getattr(traj, key))) <= 1e-12 * max(1.0, np.max(np.abs(getattr(traj, key))))


def _slide_mintime(**extra) -> dict:
    return {"name": "slide_mintime", "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
            "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T_min": 0.5, "T_max": 10.0},
            "limits": {"tau_max": [1.0], "qd_max": [0.8]}, "cost": {"time": 1.0},
            "transcription": {"method": "trapezoidal", "N": 40}, **extra}


def test_max_velocity_scaling_factor_half_keeps_peak_speed_within_half_the_limit():
    sol = solve(parse_problem(_slide_mintime(max_velocity_scaling_factor=0.5)))
    assert sol.ok and sol.verification.passed
    peak = float(np.max(np.abs(sol.trajectory.qd)))
    assert peak <= 0.4 * (1 + 1e-6)
    # bang-coast-bang at |u| = 1 with a 0.4 m/s cruise: 0.4 s up, 0.84 m / 0.4 m/s coasting, 0.4 s down
    assert sol.final_time == pytest.approx(2.9, rel=0.02)
    assert peak == pytest.approx(0.4, rel=1e-3)  # the scaled limit is active, not merely respected


def test_scaling_factors_scale_binds_limits_and_planning_time_caps_the_budget():
    from planner.problem import bind

    b = bind(_slide_mintime(max_velocity_scaling_factor=0.5, max_acceleration_scaling_factor=0.25,
                            limits={"qd_max": [2.0], "qdd_max": [8.0]}, allowed_planning_time=3.0))
    assert b.qd_max.tolist() == [1.0] and b.qdd_max.tolist() == [2.0]
    assert b.problem.solver.max_wall_time == 3.0
    assert bind(_slide_mintime(allowed_planning_time=500.0)).problem.solver.max_wall_time == 60.0


@pytest.mark.parametrize("field, value, message", [
    ("max_velocity_scaling_factor", 0.0, "greater than 0"), ("max_acceleration_scaling_factor", 1.5, "less than or equal to 1"),
    ("allowed_planning_time", -1.0, "greater than 0")])
def test_moveit_fields_out_of_range_are_refused_by_name(field, value, message):
    from planner.errors import ProblemError

    with pytest.raises(ProblemError, match=message) as err:
        parse_problem(_slide_mintime(**{field: value}))
    assert err.value.field == field


def test_infinite_limits_in_toml_mean_unbounded(tmp_path):
    from planner.problem import bind

    path = tmp_path / "p.toml"
    path.write_text('[model]\nname = "arm2"\n[horizon]\nT = 1.0\n[limits]\n'
                    'q_min = [-inf, -1.0]\nq_max = [+inf, 1.0]\ntau_max = [inf, 3.0]\nqd_max = [inf, 2.0]\n')
    b = bind(load_problem(path))
    assert b.q_min.tolist() == [-np.inf, -1.0] and b.q_max.tolist() == [np.inf, 1.0]
    assert b.tau_max.tolist() == [np.inf, 3.0] and b.tau_min.tolist() == [-np.inf, -3.0]
    assert b.qd_max.tolist() == [np.inf, 2.0]


@pytest.mark.parametrize("limits, field, hint", [
    ('q_min = [inf, 0.0]', "limits.q_min[0]", "write -inf"),
    ('tau_max = [-inf, 1.0]', "limits.tau_max[0]", "write +inf"),
    ('qd_max = [nan, 1.0]', "limits.qd_max[0]", "+inf/-inf"),
])
def test_a_non_finite_limit_that_cannot_mean_unbounded_names_the_entry_and_the_spelling(tmp_path, limits, field, hint):
    from planner.errors import ProblemError

    path = tmp_path / "p.toml"
    path.write_text(f'[model]\nname = "arm2"\n[horizon]\nT = 1.0\n[limits]\n{limits}\n')
    with pytest.raises(ProblemError) as err:
        load_problem(path)
    assert err.value.field == field and hint in str(err.value)
