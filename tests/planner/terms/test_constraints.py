"""Constraint blocks: jerk limits, via-points and custom path constraints in collocation."""

from pathlib import Path

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

import planner
from planner.collocation import rebuild_collocation
from planner.terms.constraints import register_path_constraint, waypoint_times
from planner.dynamics import list_models, register_ode_model
from planner.errors import ProblemError
from planner.problem import bind
from planner.results.solution import Status
from planner.verify import polynomial_jerk

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


def test_jerk_limited_arm_through_two_via_points_holds_every_limit_and_is_slower_than_ruckig():
    """problems/arm2_jerk_waypoints.toml: rest to rest through two via-points in minimum time.

    Jerk, velocity, acceleration, torque and joint limits hold on the dense grid (every interval's
    polynomial, both ends), the via-points are met within their tolerance, and the duration is no
    shorter than ruckig's time-optimal motion between the same end states under the same velocity,
    acceleration and jerk limits without via-points (a superset of collocation's trajectories);
    without the via-points, collocation comes within 1 % of ruckig's time.
    """
    pr = planner.load_problem(PROBLEMS / "arm2_jerk_waypoints.toml")
    sol = planner.solve(pr)
    assert sol.status == Status.OPTIMAL, sol.message
    v = sol.verification
    assert v.passed and v.max_limit_violation == 0.0, v.notes
    assert v.limit_violations["jerk_max"] == 0.0
    b = bind(pr)
    fn = rebuild_collocation(b, sol)
    jerk = polynomial_jerk(fn)
    assert np.all(jerk <= b.jerk_max * (1 + 1e-6))
    assert np.max(jerk / b.jerk_max) > 0.99  # the jerk limit is active
    t = np.linspace(0.0, sol.final_time, 20001)
    q, qd, qdd, _ = fn.evaluate(t)
    assert np.all(q <= b.q_max + 1e-9) and np.all(q >= b.q_min - 1e-9)
    assert np.all(np.abs(qd) <= b.qd_max * (1 + 1e-6)) and np.all(np.abs(qdd) <= b.qdd_max * (1 + 1e-6))
    times = waypoint_times(b, sol.final_time, fn.breakpoints)  # a refined answer's own mesh
    assert 0.0 < times[0] < times[1] < sol.final_time
    q_wp = fn.evaluate(np.array(times))[0]
    for wp, reached in zip(pr.waypoints, q_wp):
        assert np.all(np.abs(reached - np.array(wp.q)) <= wp.tol + 1e-6)  # IPOPT's feasibility tolerance
    ends = {side: {"q": getattr(pr, side).q, "qd": getattr(pr, side).qd} for side in ("initial", "final")}
    ruckig = planner.solve({"method": "ruckig", "model": {"name": "arm2"}, **ends,
                            "limits": {"qd_max": pr.limits.qd_max, "qdd_max": pr.limits.qdd_max,
                                       "jerk_max": pr.limits.jerk_max}})
    assert ruckig.status == Status.OPTIMAL
    ratio = sol.final_time / ruckig.final_time
    print(f"via-points + joint limits: T = {sol.final_time:.4f} s, ruckig without them: {ruckig.final_time:.4f} s, "
          f"ratio {ratio:.3f}")
    assert ratio >= 1.0 - 1e-6
    # without the via-points collocation meets ruckig's optimum from above (a second implementation)
    free = pr.model_copy(deep=True)
    free.waypoints = None
    direct = planner.solve(free)
    assert direct.status == Status.OPTIMAL and direct.verification.passed
    assert ruckig.final_time * (1 - 1e-6) <= direct.final_time <= ruckig.final_time * 1.01


def test_one_joint_jerk_limited_minimum_time_approaches_ruckig_from_above():
    """Rest to rest over 1 m, |qd| <= 1, |qdd| <= 1, |jerk| <= 10: ruckig's time is optimal; the
    collocation polynomials are a subset of its trajectories, and on N = 60 they come within 2 %."""
    limits = {"qd_max": [1.0], "qdd_max": [1.0], "jerk_max": [10.0]}
    ends = {"initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]}}
    exact = planner.solve({"method": "ruckig", "model": {"name": "point_mass"}, **ends, "limits": limits})
    rest = {"initial": {"q": [0.0], "qd": [0.0], "qdd": [0.0]}, "final": {"q": [1.0], "qd": [0.0], "qdd": [0.0]}}
    sol = planner.solve({"model": {"name": "point_mass"}, **rest, "limits": limits,
                         "horizon": {"T_min": 1.0, "T_max": 6.0, "T_guess": 3.0}, "cost": {"time": 1.0},
                         "transcription": {"method": "trapezoidal", "N": 60}})
    assert sol.status == Status.OPTIMAL and sol.verification.passed, sol.verification.notes
    assert exact.final_time * (1 - 1e-6) <= sol.final_time <= exact.final_time * 1.02


def test_fixed_time_waypoint_on_a_mesh_point_gives_the_clamped_cubic_spline():
    """min int u^2 of the double integrator from rest to rest through q(0.4) = 0.8: the optimum is
    the clamped cubic spline through (0, 0), (0.4, 0.8), (1, 1) (minimum int qdd^2 interpolant)."""
    sol = planner.solve({
        "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "waypoints": [{"t": 0.4, "q": [0.8]}],
        "transcription": {"method": "hermite_simpson", "N": 10}, "solver": {"tol": 1e-12}})
    assert sol.status == Status.OPTIMAL
    spline = CubicSpline([0.0, 0.4, 1.0], [0.0, 0.8, 1.0], bc_type=((1, 0.0), (1, 0.0)))
    s = np.linspace(0.0, 1.0, 200001)
    exact = np.trapezoid(spline(s, 2) ** 2, s)
    assert sol.objective == pytest.approx(exact, rel=1e-8)


def test_fixed_time_waypoint_between_mesh_points_is_met_by_the_interpolant():
    """t = 0.37 lies inside interval 3 of 10: the scheme's own state polynomial passes the waypoint."""
    sol = planner.solve({
        "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "waypoints": [{"t": 0.37, "q": [0.8], "qd": [1.0]}],
        "transcription": {"method": "hermite_simpson", "N": 10}, "solver": {"tol": 1e-12}})
    assert sol.status == Status.OPTIMAL
    fn = rebuild_collocation(bind(sol.spec), sol)
    q, qd, _, _ = fn.evaluate(np.array([0.37]))
    assert q[0, 0] == pytest.approx(0.8, abs=1e-9) and qd[0, 0] == pytest.approx(1.0, abs=1e-9)


def _integrator() -> str:
    """x' = u with the path constraint u <= 1 + t."""
    name = "terms_integrator"
    if name not in list_models():
        register_ode_model(name, lambda x, u, p: u, nx=1, nu=1)
        register_path_constraint(name, "ramp", lambda t, x, u, p: u[0] - (1.0 + t))
    return name


def test_time_dependent_path_constraint_caps_the_input_exactly():
    """x' = u, maximize x(1) subject to u <= 1 + t (a custom g(t, x, u, p) <= 0): u = 1 + t, x(1) = 1.5."""
    name = _integrator()
    sol = planner.solve({"model": {"name": name}, "initial": {"q": [0.0]}, "horizon": {"T": 1.0},
                         "cost": {"final_value": {"component": "q[0]", "sense": "max"}, "effort": 1e-9},
                         "transcription": {"method": "radau", "degree": 3, "N": 8}, "solver": {"tol": 1e-12}})
    assert sol.status == Status.OPTIMAL
    assert sol.trajectory.q[-1, 0] == pytest.approx(1.5, abs=1e-6)
    tr = sol.trajectory
    assert tr.tau[:, 0] == pytest.approx(1.0 + tr.t, abs=1e-5)


def test_free_waypoints_take_mesh_points_in_their_order():
    """Two free waypoints on N = 30 split the motion at mesh points 10 and 20."""
    pr = planner.load_problem(PROBLEMS / "arm2_jerk_waypoints.toml")
    b = bind(pr)
    assert waypoint_times(b, 3.0) == pytest.approx([1.0, 2.0])


BASE = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 1.0}, "cost": {"effort": 1.0}, "transcription": {"method": "hermite_simpson", "N": 4}}


@pytest.mark.parametrize("change, field, words", [
    ({"waypoints": [{"t": 1.5, "q": [0.5]}]}, "waypoints[0].t", "must lie in"),
    ({"waypoints": [{"t": 0.6, "q": [0.5]}, {"t": 0.3, "q": [0.5]}]}, "waypoints[1].t", "after the previous"),
    ({"waypoints": [{"t": 0.5, "q": [0.5, 1.0]}]}, "waypoints[0].q", "expected 1 value"),
    ({"waypoints": [{"t": 0.5}]}, "waypoints[0]", "give q or qd"),
    ({"waypoints": [{"t": -1.0, "q": [0.5]}]}, "waypoints[0].t", ""),
    ({"waypoints": [{"t": 0.5, "q": [0.5], "tol": -1.0}]}, "waypoints[0].tol", ""),
    ({"waypoints": [{"t": 0.5, "q": [0.5], "speed": 1}]}, "waypoints[0].speed", "unknown field"),
    ({"waypoints": [{"t": "free", "q": [0.2]}] * 4}, "waypoints[0].t", "raise transcription.N"),
    ({"horizon": {"T_min": 0.5, "T_max": 2.0}, "waypoints": [{"t": 0.5, "q": [0.5]}]}, "waypoints[0].t",
     "fixed horizon.T"),
    ({"limits": {"jerk_max": [10.0]}, "transcription": {"method": "radau", "N": 4}}, "limits.jerk_max", "jump"),
    ({"limits": {"jerk_max": [0.0]}}, "limits.jerk_max[0]", "> 0"),
    ({"initial": {"q": [0.0], "qd": [0.0], "qdd": [0.0, 1.0]}}, "initial.qdd", "expected 1 value"),
    ({"method": "ruckig", "horizon": None, "limits": {"qd_max": [1.0], "qdd_max": [1.0]}, "cost": {},
      "waypoints": [{"t": "free", "q": [0.5]}]}, "waypoints", "collocation"),
    ({"final": {"q": [1.0], "qd": [0.0], "qdd": ["x"]}}, "final.qdd[0]", ""),
    ({"method": "ruckig", "horizon": None, "limits": {"qd_max": [1.0], "qdd_max": [1.0]}, "cost": {},
      "final": {"q": [1.0], "qd": [0.0], "qdd": [0.0]}}, "final.qdd", "collocation"),
    ({"model": {"name": "terms_integrator"}, "initial": {"q": [0.0]}, "final": {"q": [1.0]},
      "waypoints": [{"t": 0.5, "qd": [1.0]}]}, "waypoints[0].qd", "first-order ODE"),
    ({"model": {"name": "terms_integrator"}, "initial": {"q": [0.0]}, "final": {"q": [1.0]},
      "limits": {"jerk_max": [1.0]}}, "limits.jerk_max", "first-order ODE"),
])
def test_bad_waypoints_and_jerk_limits_name_their_field(change, field, words):
    _integrator()
    with pytest.raises(ProblemError) as err:
        planner.solve({**BASE, **change})
    assert err.value.field == field
    assert words in err.value.reason


def test_json_schema_shows_waypoints_and_the_collocation_jerk_limit():
    schema = planner.problem_json_schema()
    assert "waypoints" in schema["properties"]
    assert {"t", "q", "qd", "tol"} <= set(schema["$defs"]["Waypoint"]["properties"])
    assert "collocation" in schema["$defs"]["Limits"]["properties"]["jerk_max"]["description"]


def test_a_jerk_limited_minimum_time_refines_to_ruckigs_optimum():
    """The arm's rest-to-rest minimum time under velocity, acceleration and jerk limits only, at
    default settings, against ruckig's time-optimal answer to the same limits (a second
    implementation): its jerk switches between the limits inside intervals, which refinement finds
    as acceleration and jerk junctions and brackets.  Without those brackets the default answer
    stopped after one round at 1.3e-3 above ruckig's T (estimated error 6e-7); with them it is
    within 1e-4 (5.3e-5 here), closer than a uniform mesh of 100 intervals (6.9e-5)."""
    pr = planner.load_problem(PROBLEMS / "arm2_jerk_waypoints.toml")
    limits = {"qd_max": pr.limits.qd_max, "qdd_max": pr.limits.qdd_max, "jerk_max": pr.limits.jerk_max}
    ends = {side: {"q": getattr(pr, side).q, "qd": getattr(pr, side).qd} for side in ("initial", "final")}
    ruckig = planner.solve({"method": "ruckig", "model": {"name": "arm2"}, **ends, "limits": limits})
    data = pr.model_dump(mode="json", exclude_none=True)
    data.pop("waypoints")
    data.update(cost={"time": 1.0}, limits=limits)
    sol = planner.solve(data)
    assert sol.ok and sol.verification.passed and len(sol.stats.rounds) >= 3, sol.message
    assert any(r.junctions for r in sol.stats.rounds)
    assert ruckig.final_time * (1 - 1e-6) <= sol.final_time <= ruckig.final_time * (1 + 1e-4)
