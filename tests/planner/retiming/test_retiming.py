"""Retiming with toppra and ruckig: limits on dense grids, known durations, honest failures."""

from __future__ import annotations

import contextlib
import json
import logging
import math

import numpy as np
import pytest

import planner
from planner.verify.saved import check_saved, rebuilt_time_function
from planner.collocation import solve_collocation, trajectory_from_knots
from planner.errors import ProblemError
from planner.problem import bind
from planner.retiming import rebuild_toppra
from planner.retiming.constraints import torque_coefficients
from planner.retiming.path import JointPath, as_toppra_path, problem_path
from planner.retiming.ruckig_adapter import _calculate, _field_of, _time_function, phase_boundaries, position_extrema
from planner.retiming.timing import ConstAccelTiming, retime
from planner.results.solution import Solution, Status
from planner.verify import verify
from tests.support import REPO, run_cli

HALF_PI = math.pi / 2
ARM2_P2P = {
    "name": "arm2_line", "model": {"name": "arm2"},
    "initial": {"q": [-HALF_PI, 0.0], "qd": [0.0, 0.0]},
    "final": {"q": [0.0, HALF_PI], "qd": [0.0, 0.0]},
    "limits": {"tau_max": [40.0, 40.0], "q_min": ["free", -2.5], "q_max": ["free", 2.5]},
}
MINE = ["arm2_toppra", "arm2_ruckig", "arm2_collocation_toppra"]


@contextlib.contextmanager
def _quiet_toppra():
    """Silence toppra's logger while calling it directly (its failures are expected here)."""
    logger = logging.getLogger("toppra")
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(logging.NOTSET)


def arm2(method: str = "toppra", **changes) -> dict:
    """The arm2 point-to-point of problems/arm2_p2p_mintime.toml as a retiming problem."""
    data = json.loads(json.dumps(ARM2_P2P))
    data["method"] = method
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return data


def point_mass(distance: float, v: float, a: float, j: float, **changes) -> dict:
    data = {"name": "slide", "method": "ruckig", "model": {"name": "point_mass"},
            "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [distance], "qd": [0.0]},
            "limits": {"qd_max": [v], "qdd_max": [a], "jerk_max": [j]}, "output": {"dt": 1e-3}}
    data.update(changes)
    return data


def dense_efforts(bound, fn, n: int = 20001):
    """Efforts recomputed here from the returned kinematics with the model's own inverse dynamics."""
    t = np.linspace(0.0, fn.final_time, n)
    q, qd, qdd, _ = fn.evaluate(t)
    Q = np.array([bound.model.inverse_dynamics(q[k], qd[k], qdd[k]) for k in range(n)])
    return np.linalg.lstsq(bound.model.B, Q.T, rcond=None)[0].T


# --- toppra: the pieces against toppra's own implementations --------------------------------------

def test_vectorized_torque_coefficients_match_toppras_joint_torque_constraint():
    import toppra.constraint as tc

    bound = bind(arm2(path={"waypoints": [[-1.1, 1.0]]}))
    path = problem_path(bound)
    grid = np.linspace(0.0, path.length, 50)
    stock = tc.JointTorqueConstraint(bound.model.inverse_dynamics, np.array([[-40.0, 40.0]] * 2), np.zeros(2),
                                     discretization_scheme=tc.DiscretizationType.Collocation)
    a0, b0, c0, *_ = stock.compute_constraint_params(as_toppra_path(path), grid)
    a, b, c = torque_coefficients(bound, path, grid)
    for mine, theirs in ((a, a0), (b, b0), (c, c0)):
        np.testing.assert_allclose(mine, theirs, rtol=1e-12, atol=1e-10)


def test_const_accel_timing_matches_toppras_parametrizer():
    from toppra.parametrizer import ParametrizeConstAccel

    bound = bind(arm2())
    res = retime(bound, problem_path(bound), grid_points=60)
    timing = res.timing
    theirs = ParametrizeConstAccel(as_toppra_path(problem_path(bound)), timing.grid, timing.sd)
    assert theirs.duration == pytest.approx(res.fn.final_time, rel=1e-12)
    t = np.linspace(0.0, res.fn.final_time * (1 - 1e-9), 333)
    q, qd, qdd, _ = res.fn.evaluate(t)
    np.testing.assert_allclose(q, theirs(t, 0), atol=1e-10)
    np.testing.assert_allclose(qd, theirs(t, 1), atol=1e-9)
    np.testing.assert_allclose(qdd, theirs(t, 2), atol=1e-7)


def test_path_is_the_line_or_the_waypoint_spline_through_the_boundary_states():
    line = problem_path(bind(arm2()))
    assert line.kind == "line" and line.length == pytest.approx(math.sqrt(2) * HALF_PI)
    s = np.linspace(0.0, line.length, 7)
    np.testing.assert_allclose(line(s, 2), 0.0, atol=1e-12)  # a straight line
    spline = problem_path(bind(arm2(path={"waypoints": [[-1.1, 1.0]]})))
    np.testing.assert_allclose(spline.q_knots, [[-HALF_PI, 0.0], [-1.1, 1.0], [0.0, HALF_PI]])


# --- toppra: results -----------------------------------------------------------------------------

def test_toppra_torques_from_inverse_dynamics_hold_the_limits_on_a_dense_grid():
    bound = bind(arm2())
    sol = planner.solve(arm2())
    res = retime(bound, problem_path(bound))
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert sol.final_time == pytest.approx(res.fn.final_time, rel=1e-12)
    tau = dense_efforts(bound, res.fn)
    assert np.max(np.abs(tau)) <= 40.0 * (1 + 1e-6)  # the issue asks 0.5 %; retiming holds them to 1e-6
    assert np.max(np.abs(tau)) >= 40.0 * (1 - 1e-3)  # and a time-optimal timing saturates one of them
    # what the first toppra pass overshot between its grid points, before tightening, is reported
    assert 0.0 <= sol.extra["toppra"]["first_pass_excess"]["tau_max"] <= 0.005 * 40.0
    assert sol.extra["unactuated_residual"] == 0.0
    assert sol.verification.final_state_error < 1e-6


def test_toppra_holds_the_limits_on_random_waypoint_paths():
    rng = np.random.default_rng(3)
    solved = 0
    for _ in range(8):
        lim = float(rng.uniform(25.0, 80.0))
        waypoints = rng.uniform([-2.5, -1.5], [0.5, 2.0], size=(int(rng.integers(1, 3)), 2)).tolist()
        data = arm2(path={"waypoints": waypoints, "grid_points": 100},
                    limits={"tau_max": [lim, lim], "qd_max": [float(rng.uniform(2, 8))] * 2})
        sol = planner.solve(data)
        if sol.status == Status.INFEASIBLE:  # gravity beyond the limits somewhere on the path
            assert "not controllable" in sol.message or "joint limits" in sol.message
            continue
        assert sol.status == Status.OPTIMAL and sol.verification.passed, sol.verification.notes
        bound = bind(data)
        fn = rebuild_toppra(bound, sol)
        assert np.max(np.abs(dense_efforts(bound, fn, 5001))) <= lim * (1 + 1e-6)
        solved += 1
    assert solved >= 4


def test_toppra_duration_decreases_as_the_limits_grow():
    durations = [planner.solve(arm2(limits={"tau_max": [lim, lim]})).final_time for lim in (20.0, 40.0, 80.0, 160.0)]
    assert all(b < a for a, b in zip(durations, durations[1:])), durations
    slower = planner.solve(arm2(limits={"qd_max": [3.0, 3.0], "qdd_max": [30.0, 30.0]}))
    assert slower.ok and slower.verification.passed and slower.final_time > durations[1]
    assert np.max(np.abs(slower.trajectory.qd)) <= 3.0 * (1 + 1e-6)


def test_uncontrollable_path_is_an_infeasible_status_not_none():
    import toppra.algorithm as ta

    data = arm2(limits={"tau_max": [10.0, 10.0]})  # gravity on link 1 needs more than 10 N m
    bound = bind(data)
    path = problem_path(bound)
    sol = planner.solve(data)
    assert isinstance(sol, Solution) and sol.status == Status.INFEASIBLE and sol.trajectory is None
    assert "not controllable" in sol.message and "gravity" in sol.message
    # the pitfall mapped here: toppra itself answers None
    from toppra.constraint import DiscretizationType, JointTorqueConstraint

    con = JointTorqueConstraint(bound.model.inverse_dynamics, np.array([[-10.0, 10.0]] * 2), np.zeros(2),
                                discretization_scheme=DiscretizationType.Interpolation)
    with _quiet_toppra():
        algo = ta.TOPPRA([con], as_toppra_path(path), gridpoints=np.linspace(0, path.length, 50),
                         solver_wrapper="seidel")
        assert algo.compute_trajectory() is None


@pytest.mark.filterwarnings("ignore::DeprecationWarning")  # toppra's logger.warn
def test_fixed_duration_is_exact_and_shorter_than_optimal_is_infeasible():
    import toppra.algorithm as ta

    optimal = planner.solve(arm2()).final_time
    fixed = planner.solve(arm2(horizon={"T": 0.8}))
    assert fixed.status == Status.OPTIMAL and fixed.verification.passed
    assert fixed.final_time == pytest.approx(0.8, abs=1e-12)
    ranged = planner.solve(arm2(horizon={"T_min": 0.1, "T_max": 2.0}))
    assert ranged.final_time == pytest.approx(optimal, rel=1e-9)
    short = planner.solve(arm2(horizon={"T": 0.5}))
    assert short.status == Status.INFEASIBLE and short.trajectory is None
    assert "shorter than the time-optimal" in short.message and f"{optimal:.6g}" in short.message
    # the pitfall mapped here: TOPPRAsd asked for less than the optimum returns the optimum silently
    bound = bind(arm2())
    path = problem_path(bound)
    from toppra.constraint import DiscretizationType, JointTorqueConstraint

    con = JointTorqueConstraint(bound.model.inverse_dynamics, np.array([[-40.0, 40.0]] * 2), np.zeros(2),
                                discretization_scheme=DiscretizationType.Interpolation)
    with _quiet_toppra():
        sd_algo = ta.TOPPRAsd([con], as_toppra_path(path), gridpoints=np.linspace(0, path.length, 200),
                              solver_wrapper="seidel")
        sd_algo.set_desired_duration(0.5)
        sd_algo.compute_parameterization(0.0, 0.0)
    assert sd_algo.problem_data.return_code == ta.ParameterizationReturnCode.Ok
    sd = sd_algo.problem_data.sd_vec
    assert float(np.sum(2 * np.diff(sd_algo.gridpoints) / (sd[:-1] + sd[1:]))) > 0.6


def test_path_outside_the_joint_limits_is_infeasible():
    sol = planner.solve(arm2(path={"waypoints": [[-1.0, 3.0]]}))
    assert sol.status == Status.INFEASIBLE and "leaves the joint limits" in sol.message and "q[1]" in sol.message


def test_boundary_velocity_along_the_path_is_kept_and_off_the_path_is_an_error():
    direction = np.array([HALF_PI, HALF_PI]) / (math.sqrt(2) * HALF_PI)
    qd0 = (0.5 * direction).tolist()
    sol = planner.solve(arm2(initial={"q": [-HALF_PI, 0.0], "qd": qd0}))
    assert sol.ok and sol.verification.passed
    np.testing.assert_allclose(sol.trajectory.qd[0], qd0, atol=1e-9)
    with pytest.raises(ProblemError) as err:
        planner.solve(arm2(initial={"q": [-HALF_PI, 0.0], "qd": [0.5, 0.0]}))
    assert err.value.field == "initial.qd" and "tangent" in err.value.reason


@pytest.mark.parametrize("method", ["toppra", "collocation+toppra"])
@pytest.mark.parametrize("model,tau", [("acrobot", [10.0]), ("pendubot", [10.0]), ("cartpole", [20.0])])
def test_toppra_rejects_underactuated_models_naming_the_method_field(method, model, tau):
    data = arm2(method, model={"name": model}, limits={"tau_max": tau}, horizon={"T": 2.0})
    with pytest.raises(ProblemError) as err:
        planner.solve(data)
    assert err.value.field == "method" and "actuates 1 of 2" in err.value.reason


@pytest.mark.parametrize("changes,field", [
    ({"limits": {"tau_max": [40.0, 40.0], "jerk_max": [100.0, 100.0]}}, "limits.jerk_max"),
    ({"cost": {"effort": 1.0}}, "cost.effort"),
    ({"model": {"name": "arm2", "params": {"b1": 0.1}}}, "model.params"),
    ({"final": {"q": [-HALF_PI, 0.0]}}, "final.q"),              # a zero-length line
    ({"final": {"q": [0.0, "free"]}}, "final.q[1]"),             # no line without both ends
    ({"limits": {"q_min": ["free", -2.5]}}, "limits"),            # nothing limits the speed
])
def test_toppra_problem_errors_name_the_field(changes, field):
    data = arm2()
    data.update(changes)
    with pytest.raises(ProblemError) as err:
        planner.solve(data)
    assert err.value.field == field


# --- ruckig --------------------------------------------------------------------------------------

def analytic_rest_to_rest(d: float, v: float, a: float, j: float) -> float:
    """Duration of the time-optimal jerk-limited rest-to-rest motion over distance d > 0."""
    if v * j >= a * a:  # the acceleration limit is reached before the velocity limit
        if d >= v * (v / a + a / j):
            return d / v + v / a + a / j
        vp = 0.5 * a * (-a / j + math.sqrt((a / j) ** 2 + 4 * d / a))
        if vp >= a * a / j:
            return 2 * (vp / a + a / j)
        return 4 * (d / (2 * j)) ** (1 / 3)
    if d >= 2 * v * math.sqrt(v / j):
        return d / v + 2 * math.sqrt(v / j)
    return 4 * (d / (2 * j)) ** (1 / 3)


@pytest.mark.parametrize("d,v,a,j", [
    (1.0, 1.0, 2.0, 10.0),     # seven phases: jerk, acceleration and velocity limits reached
    (1.0, 2.0, 1.0, 10.0),     # acceleration limit reached, velocity limit not
    (2.0, 0.5, 10.0, 10.0),    # velocity limit reached, acceleration limit not
    (0.1, 1.0, 10.0, 1.0),     # neither: pure jerk profile
    (3.7, 1.3, 2.9, 41.0),
])
def test_ruckig_one_dof_rest_to_rest_equals_the_analytic_jerk_limited_time(d, v, a, j):
    sol = planner.solve(point_mass(d, v, a, j))
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert abs(sol.final_time - analytic_rest_to_rest(d, v, a, j)) <= 1e-9
    assert sol.trajectory.q[-1, 0] == pytest.approx(d, abs=1e-12)


def test_ruckig_velocity_acceleration_and_jerk_limits_hold_on_a_dense_grid():
    vmax, amax, jmax = np.array([2.0, 3.0]), np.array([8.0, 12.0]), np.array([60.0, 150.0])
    data = arm2("ruckig", initial={"q": [-HALF_PI, 0.0], "qd": [0.5, -1.0]},
                final={"q": [0.0, HALF_PI], "qd": [0.0, 1.0]},
                limits={"qd_max": vmax.tolist(), "qdd_max": amax.tolist(), "jerk_max": jmax.tolist(),
                        "tau_max": [200.0, 200.0]},
                output={"dt": 1e-4})
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL and sol.verification.passed, sol.verification.notes
    tr = sol.trajectory
    assert np.all(np.abs(tr.qd) <= vmax * (1 + 1e-9))
    assert np.all(np.abs(tr.qdd) <= amax * (1 + 1e-9))
    jerk = np.diff(tr.qdd, axis=0) / np.diff(tr.t)[:, None]  # chords of a piecewise linear qdd
    assert np.all(np.abs(jerk) <= jmax * (1 + 1e-6))
    assert np.max(np.abs(jerk) / jmax) > 0.99  # the jerk limit is active
    np.testing.assert_allclose(tr.qd[-1], [0.0, 1.0], atol=1e-9)
    assert sol.verification.limit_violations["jerk_max"] == 0.0
    assert sol.knots.scheme == "ruckig" and sol.knots.t[0] == 0.0 and sol.knots.t[-1] == sol.final_time


def test_ruckig_position_limits_are_checked_and_reported():
    from ruckig import InputParameter, Result, Ruckig, Trajectory

    # starting away from the goal, the braking overshoots below q_min = -0.1
    data = point_mass(1.0, 1.0, 1.0, 10.0, initial={"q": [0.0], "qd": [-1.0]},
                      limits={"qd_max": [1.0], "qdd_max": [1.0], "jerk_max": [10.0], "q_min": [-0.1]})
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL  # ruckig solved its (kinematic) problem ...
    assert not sol.verification.passed   # ... whose answer leaves the joint limits: reported
    lowest = sol.extra["ruckig"]["position_extrema"][0]["min"]
    assert lowest < -0.1
    assert sol.verification.limit_violations["q_min"] == pytest.approx(-0.1 - lowest, abs=1e-5)
    assert "joint limits" in sol.message
    assert any("q_min" in note for note in sol.verification.notes)
    # the exact extremum: braking from 1 m/s, jerk 10 m/s^3 for 0.1 s, then 1 m/s^2 until standstill
    assert lowest == pytest.approx(-(0.1 - 10 * 0.1**3 / 6 + 0.95**2 / 2), abs=1e-12)
    dense = np.min(sol.trajectory.q)
    assert lowest <= dense <= lowest + 1e-6
    # the pitfalls this guards against: ruckig ignores min_position and still reports success,
    # and its own position_extrema misses this interior minimum
    inp = InputParameter(1)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [-1.0], [0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0], [0.0], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0], [1.0], [10.0]
    inp.min_position = [-0.1]
    traj = Trajectory(1)
    assert Ruckig(1).calculate(inp, traj) == Result.Working and int(Result.Working) == 0
    assert min(traj.at_time(t)[0][0] for t in np.linspace(0, traj.duration, 2001)) < -0.5
    assert traj.position_extrema[0].min > -0.1  # wrong: -0.0983 at the end of the first phase
    assert sol.extra["ruckig"]["position_extrema_reported_by_ruckig"][0]["min"] > -0.1


def test_exact_position_extrema_bound_a_dense_sampling_on_random_motions():
    rng = np.random.default_rng(7)
    missed_by_ruckig = 0
    for _ in range(60):
        v = float(rng.uniform(0.5, 2.0))
        data = point_mass(float(rng.uniform(-2, 2)), v, float(rng.uniform(0.5, 3.0)), float(rng.uniform(2.0, 50.0)),
                          initial={"q": [0.0], "qd": [float(rng.uniform(-v, v))]},
                          final={"q": [float(rng.uniform(-2, 2))], "qd": [float(rng.uniform(-v, v))]})
        bound = bind(data)
        _, traj, nq, _ = _calculate(bound)
        fn = _time_function(bound, traj, nq, phase_boundaries(traj))
        (lo, hi, t_lo, t_hi), = position_extrema(fn)
        q = fn.kinematics(np.linspace(0.0, fn.final_time, 20001))[0][:, 0]
        assert lo <= q.min() + 1e-12 and hi >= q.max() - 1e-12
        assert q.min() - lo < 1e-5 and hi - q.max() < 1e-5
        assert fn.kinematics(np.array([t_lo]))[0][0, 0] == pytest.approx(lo, abs=1e-12)
        e = traj.position_extrema[0]
        missed_by_ruckig += e.min > lo + 1e-9 or e.max < hi - 1e-9
    assert missed_by_ruckig > 0  # ruckig 0.19.4's own extrema are not to be trusted


def test_ruckig_fixed_duration_and_too_short_a_horizon():
    free = planner.solve(point_mass(1.0, 1.0, 2.0, 10.0)).final_time
    fixed = planner.solve(point_mass(1.0, 1.0, 2.0, 10.0, horizon={"T": 3.0}))
    assert fixed.status == Status.OPTIMAL and fixed.final_time == pytest.approx(3.0, abs=1e-12)
    assert fixed.verification.passed
    short = planner.solve(point_mass(1.0, 1.0, 2.0, 10.0, horizon={"T": 1.0}))
    assert short.status == Status.INFEASIBLE and f"{free:.6g}" in short.message


def test_ruckig_on_an_underactuated_model_reports_the_unactuated_forces():
    data = {"name": "cart", "method": "ruckig", "model": {"name": "cartpole"},
            "initial": {"q": [0.0, -HALF_PI]}, "final": {"q": [0.5, -HALF_PI]},
            "limits": {"qd_max": [1.0, 1.0], "qdd_max": [2.0, 2.0], "jerk_max": [20.0, 20.0]}}
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL and not sol.verification.passed
    assert sol.extra["unactuated_residual"] > 0.01
    assert any("unactuated" in note for note in sol.verification.notes)


@pytest.mark.parametrize("changes,field", [
    ({"path": {"waypoints": [[-1.0, 1.0]]}}, "path.waypoints"),
    ({"limits": {"qd_max": [1.0, 1.0]}}, "limits.qdd_max[0]"),
    ({"final": {"q": [0.0, "free"]}, "limits": {"qdd_max": [1.0, 1.0]}}, "final.q[1]"),
    ({"cost": {"torque_rate": 1.0}, "limits": {"qdd_max": [1.0, 1.0]}}, "cost.torque_rate"),
])
def test_ruckig_problem_errors_name_the_field(changes, field):
    data = arm2("ruckig", **changes)
    if "limits" in changes:
        data["limits"] = changes["limits"]
    with pytest.raises(ProblemError) as err:
        planner.solve(data)
    assert err.value.field == field


def test_ruckig_input_errors_are_mapped_to_problem_fields():
    from ruckig import InputParameter, Ruckig, RuckigError

    inp = InputParameter(2)
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0, 0.0], [0.0, 3.0], [0.0, 0.0]
    inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0, 1.0], [0.0, 0.0], [0.0, 0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0, 1.0], [1.0, 1.0], [10.0, 10.0]
    with pytest.raises(RuckigError) as err:  # the binding raises, it does not return a code
        Ruckig(2).validate_input(inp, check_current_state_within_limits=True)
    assert _field_of(str(err.value)) == "initial.qd[1]"


# --- cross-checks and the collocation path -------------------------------------------------------

def test_collocation_over_a_free_path_is_never_slower_than_toppra_on_the_line_or_ruckig():
    colloc = planner.solve(planner.load_problem(REPO / "problems" / "arm2_p2p_mintime.toml"))
    line = planner.solve(arm2())
    ruck = planner.solve(planner.load_problem(REPO / "problems" / "arm2_ruckig.toml"))
    assert colloc.ok and line.ok and ruck.ok
    assert ruck.verification.passed  # its kinematic limits keep |tau| <= 40: a feasible motion
    tol = 1e-6 * colloc.final_time
    assert colloc.final_time <= line.final_time + tol
    assert colloc.final_time <= ruck.final_time + tol
    # measured: 0.4618 s (free path) < 0.6498 s (toppra, line) < 0.818 s (ruckig)
    assert colloc.final_time == pytest.approx(0.4618, abs=2e-3)
    assert line.final_time == pytest.approx(0.6498, abs=2e-3)


def test_collocation_then_toppra_retimes_the_same_path_faster():
    sol = planner.solve(planner.load_problem(REPO / "problems" / "arm2_collocation_toppra.toml"))
    assert sol.status == Status.OPTIMAL and sol.verification.passed and sol.method == "collocation+toppra"
    T_coll, T_top = sol.extra["collocation_duration"], sol.extra["toppra_duration"]
    assert T_coll == pytest.approx(1.5) and T_top == sol.final_time and T_top < T_coll
    stage = sol.extra["collocation"]  # the first stage's own outcome, reported with the answer
    assert stage["status"] == "optimal" and stage["final_time"] == T_coll and stage["verification_passed"]
    mintime = planner.solve(planner.load_problem(REPO / "problems" / "arm2_p2p_mintime.toml")).final_time
    assert T_top >= mintime  # the same motion, a fixed path: cannot beat the free-path optimum
    # the retimed motion stays on the collocation path
    bound = bind(sol.spec)
    coll = solve_collocation(bound)
    fn = trajectory_from_knots(bound, coll.knots)
    ref = fn.evaluate(np.linspace(0.0, fn.final_time, 20001))[0]
    q = sol.trajectory.q
    gap = np.min(np.linalg.norm(q[:, None, :] - ref[None, ::4, :], axis=2), axis=1)
    assert np.max(gap) < 2e-3
    np.testing.assert_allclose(q[[0, -1]], ref[[0, -1]], atol=1e-9)


def test_a_path_fitted_to_a_trajectory_drops_standstill():
    bound = bind(arm2())
    res = retime(bound, problem_path(bound), grid_points=50)
    path = JointPath.from_time_function(res.fn)
    assert path.length == pytest.approx(problem_path(bound).length, rel=1e-6)
    assert np.all(np.diff(path.s_knots) > 0)


# --- the solution contract -----------------------------------------------------------------------

@pytest.mark.parametrize("name", MINE)
def test_shipped_retiming_problems_solve_verify_and_rebuild_exactly_when_saved(name):
    problem = planner.load_problem(REPO / "problems" / f"{name}.toml")
    sol = planner.solve(problem)
    assert sol.status == Status.OPTIMAL and sol.verification.passed, (sol.message, sol.verification.notes)
    assert sol.spec == problem.to_data()
    assert sol.objective == sol.final_time and sol.trajectory.t[-1] == sol.final_time
    assert sol.knots.scheme in ("toppra", "ruckig") and sol.stats.solver.endswith(sol.knots.scheme)
    saved = Solution.from_json(sol.to_json())
    bound = bind(saved.spec)
    fn = rebuilt_time_function(bound, saved)
    assert fn is not None and verify(bound, fn).passed
    saved.trajectory.q[3, 0] += 1e-3  # an edited file is not rebuilt: its samples are checked instead
    assert rebuilt_time_function(bound, saved) is None


def test_timing_inverse_is_consistent():
    grid = np.linspace(0.0, 2.0, 11)
    sd = np.array([0.0, 1.0, 1.5, 1.7, 1.8, 1.8, 1.6, 1.4, 1.0, 0.6, 0.0])
    timing = ConstAccelTiming(grid, sd)
    s_probe = np.linspace(0.0, 2.0, 101)
    s_back = timing(timing.time_at(s_probe))[0]
    np.testing.assert_allclose(s_back, s_probe, atol=1e-12)


def test_cli_solves_a_toppra_problem(tmp_path):
    out = tmp_path / "arm2_toppra.json"
    proc = run_cli("solve", str(REPO / "problems" / "arm2_toppra.toml"), "--out", str(out), "--strict")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "optimal" in proc.stdout and "toppra" in proc.stdout
    assert Solution.from_json(out.read_text()).method == "toppra"


@pytest.mark.parametrize("name", ["arm2_toppra", "arm2_ruckig", "arm2_collocation_toppra"])
def test_saved_retiming_solutions_recheck_exactly(name):
    """check_saved rebuilds the retiming's own parameterization, not a lossy resampling."""
    sol = planner.solve(planner.load_problem(REPO / "problems" / f"{name}.toml"))
    again = check_saved(Solution.from_json(sol.to_json()))
    assert again.passed, again.notes
    assert again.max_limit_violation == sol.verification.max_limit_violation
    assert again.final_state_error == pytest.approx(sol.verification.final_state_error, rel=1e-6, abs=1e-9)
