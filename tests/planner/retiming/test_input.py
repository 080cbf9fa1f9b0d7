"""Retiming input at the edges: degenerate paths, limits outside ruckig's range, sample counts."""

from __future__ import annotations

import pytest
from ruckig import InputParameter, Result, Ruckig, Trajectory

import planner
from planner.errors import ProblemError
from planner.retiming.ruckig_adapter import MAX_DURATION, RESULTS, result_text
from planner.results.solution import Status

POINT = {"name": "slide", "method": "toppra", "model": {"name": "point_mass"},
         "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
         "limits": {"tau_max": [50.0], "qd_max": [2.0]}, "cost": {"time": 1.0}}
ARM2_RUCKIG = {"name": "arm2", "method": "ruckig", "model": {"name": "arm2"},
               "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]}, "final": {"q": [1.0, 1.0], "qd": [0.0, 0.0]},
               "limits": {"qdd_max": [1.0, 1.0]}, "cost": {"time": 1.0}}


def _with(base: dict, **changes) -> dict:
    return {**base, **changes}


# --- toppra: degenerate paths are the caller's error, named -------------------------------------

@pytest.mark.parametrize("changes,field,words", [
    ({"path": {"waypoints": []}}, "path.waypoints", "empty"),
    ({"path": {"waypoints": [[0.0]]}, "final": {"q": [0.0], "qd": [0.0]}}, "path.waypoints", "single point"),
    ({"path": {"waypoints": [[0.5], [0.5]]}}, "path.waypoints", "coincide"),
    ({"path": {"waypoints": [[0.0], [0.0]]}}, "path.waypoints", "coincide"),   # repeats initial.q
    ({"path": {"waypoints": [[1e300]]}}, "path.waypoints", "overflows"),
    ({"final": {"q": [0.0], "qd": [0.0]}}, "final.q", "coincide"),               # a zero-length line
    ({"final": {"q": [1e-11], "qd": [0.0]}}, "final.q", "shorter than"),          # shorter than toppra can time
])
def test_degenerate_toppra_paths_are_problem_errors_naming_the_path(changes, field, words):
    with pytest.raises(ProblemError) as err:
        planner.solve(_with(POINT, **changes))
    assert err.value.field == field and err.value.code == "BAD_REQUEST"
    assert words in err.value.reason


def test_a_single_waypoint_between_the_ends_is_a_path():
    sol = planner.solve(_with(POINT, path={"waypoints": [[0.4]]}))
    assert sol.status == Status.OPTIMAL and sol.verification.passed


# --- ruckig: every result readable, its duration range named -------------------------------------

def test_every_ruckig_result_code_reads_as_its_name_and_meaning():
    for member in Result:
        assert result_text(int(member)).startswith(f"{member.name} ({int(member)}): ")
    # the codes ruckig's C++ returns but this binding's enum lacks are known too
    assert result_text(-101).startswith("ErrorTrajectoryDuration (-101)") and -104 in RESULTS
    assert "unknown" in result_text(-999)


def test_ruckig_binding_raises_on_the_duration_code_it_does_not_know():
    """The pitfalls mapped here: with two joints calculate's -101 surfaces as a ValueError, not a
    Result; with one joint ruckig returns a 63,246 s motion beyond its own 7,600 s limit."""
    def calculate(dofs: int) -> Trajectory:
        inp = InputParameter(dofs)
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0] * dofs, [0.0] * dofs, [0.0] * dofs
        inp.target_position, inp.target_velocity, inp.target_acceleration = [1.0] * dofs, [0.0] * dofs, [0.0] * dofs
        inp.max_velocity, inp.max_acceleration, inp.max_jerk = [1.0] * dofs, [1e-9] * dofs, [float("inf")] * dofs
        trajectory = Trajectory(dofs)
        assert Ruckig(dofs).calculate(inp, trajectory) == Result.Working
        return trajectory

    with pytest.raises(ValueError, match="-101 is not a valid Result"):
        calculate(2)
    assert calculate(1).duration > MAX_DURATION
    one_joint = {"name": "slide", "method": "ruckig", "model": {"name": "point_mass"}, "initial": {"q": [0.0]},
                 "final": {"q": [1.0]}, "limits": {"qd_max": [1.0], "qdd_max": [1e-9]}}
    with pytest.raises(ProblemError) as err:
        planner.solve(one_joint)
    assert err.value.field == "limits.qdd_max[0]" and "at least 6.325e+04 s" in err.value.reason  # 2 sqrt(d / a)


@pytest.mark.parametrize("limits,field", [
    ({"qdd_max": [1e-9, 1e-9]}, "limits.qdd_max[0]"),
    ({"qdd_max": [1.0, 1.0], "qd_max": [1e-9, 1e-9]}, "limits.qd_max[0]"),
    ({"qdd_max": [1.0, 1.0], "qd_max": [1e-6, 1e-6]}, "limits.qd_max[0]"),
    ({"qdd_max": [1.0, 1.0], "jerk_max": [1e-12, 1e-12]}, "limits.jerk_max[0]"),
])
def test_ruckig_limits_too_small_for_its_duration_range_name_the_limit(limits, field):
    with pytest.raises(ProblemError) as err:
        planner.solve(_with(ARM2_RUCKIG, limits=limits))
    assert err.value.field == field
    assert f"{MAX_DURATION:g} s ruckig supports" in err.value.reason and "-101" in err.value.reason


def test_ruckig_horizon_beyond_its_duration_range_names_the_horizon():
    with pytest.raises(ProblemError) as err:
        planner.solve(_with(ARM2_RUCKIG, horizon={"T": 9000.0}, output={"dt": 10.0}))
    assert err.value.field == "horizon" and "7600" in err.value.reason


def test_ruckig_values_outside_its_numeric_range_are_a_problem_error_not_an_internal_one():
    with pytest.raises(ProblemError) as err:
        planner.solve(_with(ARM2_RUCKIG, limits={"qdd_max": [1e300, 1e300]}))
    assert err.value.field == "limits" and "ErrorExecutionTimeCalculation (-110)" in err.value.reason
    assert "\n" not in err.value.reason  # one readable line, not ruckig's dump of its input


# --- sample counts are bounded from the computed duration ----------------------------------------

def test_retiming_sample_count_is_refused_from_the_computed_duration():
    slide = {"name": "slide", "method": "ruckig", "model": {"name": "point_mass"},
             "initial": {"q": [0.0]}, "final": {"q": [20.0]},
             "limits": {"qd_max": [1.0], "qdd_max": [1.0], "jerk_max": [10.0]}}
    with pytest.raises(ProblemError) as err:   # 21.1 s at 5e-5 s: 422,002 samples
        planner.solve(_with(slide, output={"dt": 5e-5, "max_samples": 200000}))
    assert err.value.field == "output.dt" and "computed duration" in err.value.reason
    assert "422002 samples" in err.value.reason and "200000" in err.value.reason
    sol = planner.solve(_with(slide, output={"dt": 0.01}))
    assert sol.final_time == pytest.approx(21.1, abs=1e-12)  # d / v + v / a + a / j
    assert sol.extra["samples"] == len(sol.trajectory.t) == 2111  # 0, 0.01, ..., 21.1


@pytest.mark.parametrize("method", ["toppra", "ruckig"])
def test_a_horizon_too_long_for_the_sample_limit_is_refused_before_solving(method):
    data = _with(POINT, method=method, limits={"tau_max": [50.0], "qd_max": [2.0], "qdd_max": [5.0]},
                 horizon={"T": 30.0}, output={"dt": 1e-3, "max_samples": 10000})
    with pytest.raises(ProblemError) as err:
        planner.solve(data)
    assert err.value.field == "output.dt" and "shortest duration the horizon allows" in err.value.reason
