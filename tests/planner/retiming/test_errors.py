"""What a retiming says when it cannot answer: the field, the reason, the elapsed time.

Each test says which wrong answer it rules out; the figures are exact (a message built from the
problem's own numbers), so a garbled or misattributed message fails.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
import pytest

import planner
from planner.collocation import solve_collocation, trajectory_from_knots
from planner.errors import ProblemError
from planner.problem import bind
from planner.retiming.common import Budget
from planner.retiming.path import JointPath
from planner.retiming.ruckig_adapter import MAX_DURATION, _field_of, _too_long
from planner.results.solution import Status
from tests.support import REPO


@pytest.mark.parametrize("message, field", [
    ("ruckig: current velocity of DoF 1 exceeds its limit", "initial.qd[1]"),
    ("ruckig: target velocity of DoF 0 exceeds its limit", "final.qd[0]"),
    ("ruckig: current position of DoF 2 is not finite", "initial.q[2]"),
    ("ruckig: target position of DoF 1 is not finite", "final.q[1]"),
    ("ruckig: velocity limit of DoF 0 is negative", "limits.qd_max[0]"),
    ("ruckig: acceleration limit of DoF 3 is negative", "limits.qdd_max[3]"),
    ("ruckig: jerk limit of DoF 1 is zero", "limits.jerk_max[1]"),
    ("ruckig: minimum duration of DoF 1 exceeds the given duration", "horizon"),
    ("ruckig: something else", "limits"),
])
def test_each_ruckig_input_error_names_its_problem_field(message, field):
    """ruckig names a DoF and a quantity; the error names the problem field holding it (a duration
    is the horizon, not one joint's).  Rules out a quantity mapped to the wrong field, or to none."""
    assert _field_of(message) == field


def test_a_motion_no_single_limit_makes_too_long_names_the_limits_together():
    """The arm's shipped ruckig problem: every limit alone allows a motion of well under
    ``MAX_DURATION``, so when ruckig still reports -101 no single limit is to blame: the error
    names ``limits`` as a whole.  Rules out blaming one limit (or no field)."""
    bound = bind(planner.load_problem(REPO / "problems" / "arm2_ruckig.toml"))
    with pytest.raises(ProblemError) as info:
        _too_long(bound)
    assert info.value.field == "limits"
    assert f"longer than the {MAX_DURATION:g} s ruckig supports" in info.value.reason


def test_a_velocity_limit_too_small_for_ruckig_is_named_with_the_duration_it_implies():
    """qd_max = 1e-4 rad/s over joint 1's pi/2 rad: that joint alone needs 15708 s, above the
    7600 s ruckig supports.  Rules out naming another joint or limit, or the wrong duration."""
    data = planner.load_problem(REPO / "problems" / "arm2_ruckig.toml").to_data()
    data["limits"]["qd_max"] = [6.0, 1e-4]
    with pytest.raises(ProblemError) as info:
        _too_long(bind(data))
    assert info.value.field == "limits.qd_max[1]"
    assert info.value.reason.startswith("0.0001 is too small for this motion: joint 1 alone needs at least 1.571e+04 s")


def test_a_timeout_message_says_which_limit_ran_out_during_what_and_after_how_long():
    """Rules out a garbled elapsed time (e.g. the start instant added instead of subtracted)."""
    budget = Budget(started=time.monotonic() - 2.0, deadline=0.0, reason="solver.max_wall_time = 2 s")
    assert budget.timeout_message("the second toppra pass") == (
        "solver.max_wall_time = 2 s ran out during the second toppra pass, after 2 s; give more time or a smaller "
        "problem")


def test_an_infeasible_retiming_fails_verification_with_its_reason():
    """Torque limits gravity alone breaks: INFEASIBLE, no trajectory, and a verification that did
    not pass and says why.  Rules out a failed retiming reported as verified."""
    data = planner.load_problem(REPO / "problems" / "arm2_toppra.toml").to_data()
    data["limits"]["tau_max"] = [10.0, 10.0]  # holding link 1 against gravity needs more
    sol = planner.solve(data)
    assert sol.status is Status.INFEASIBLE and sol.trajectory is None
    assert sol.verification.passed is False and sol.verification.notes == [sol.message]


def _collocation_toppra(**changes) -> dict:
    data = planner.load_problem(REPO / "problems" / "arm2_collocation_toppra.toml").to_data()
    for section, values in changes.items():
        data[section] = {**data[section], **values}
    return data


def test_a_start_faster_than_the_controllable_speed_is_infeasible_naming_that_speed():
    """collocation+toppra from initial.qd = (0.5, -0.3) rad/s: the collocation path starts at the
    path speed qd0 . p'(0) / |p'(0)|^2 (computed here from the fitted path), above the range
    toppra can control from there; the message names that speed.  Rules out a start speed taken
    from the wrong point of the path (e.g. its position at s = 1), and a crash in the diagnosis."""
    data = _collocation_toppra(initial={"qd": [0.5, -0.3]})
    bound = bind(data)
    path = JointPath.from_time_function(trajectory_from_knots(bound, solve_collocation(bound).knots))
    tangent = path(0.0, 1)
    sd0 = float(np.dot([0.5, -0.3], tangent) / np.dot(tangent, tangent))
    sol = planner.solve(data)
    assert sol.status is Status.INFEASIBLE and sol.trajectory is None
    assert sol.message.startswith(f"not controllable: the initial path speed {sd0:.4g} is outside the "
                                  "controllable range [0, ")


def test_a_path_with_no_speed_profile_between_its_end_speeds_says_so():
    """collocation+toppra back to its own start (final.q = initial.q): toppra finds no profile;
    the reason is the documented one.  Rules out a garbled or missing diagnosis."""
    data = _collocation_toppra(final={"q": [-1.5707963267948966, 0.0]})
    sol = planner.solve(data)
    assert sol.status is Status.INFEASIBLE and sol.message == (
        "not controllable: no path velocity profile from the initial to the final path speed satisfies the "
        "limits (toppra)")


def test_a_trajectory_that_stands_still_has_no_path():
    """Twenty samples of one configuration: the path fit refuses it.  Rules out a zero-length
    path handed to toppra (``or`` weakened to ``and`` in the check)."""
    still = SimpleNamespace(breakpoints=np.linspace(0.0, 1.0, 3), final_time=1.0,
                            evaluate=lambda t: (np.tile([0.3, -0.2], (len(t), 1)),))
    with pytest.raises(ValueError, match="^the trajectory does not move: there is no path to retime$"):
        JointPath.from_time_function(still)


def test_collocation_then_toppra_of_a_motion_that_stays_put_is_an_error_saying_which_stage():
    """block_move back to its own start: the effort-optimal collocation stands still, so there is
    no path to retime; the answer is an ERROR naming the collocation stage and why.  Rules out a
    missing message and a zero-length path handed to toppra."""
    data = planner.load_problem(REPO / "problems" / "block_move.toml").to_data()
    data["method"], data["final"]["q"] = "collocation+toppra", data["initial"]["q"]
    data["limits"] = {**data.get("limits", {}), "qd_max": [1.0], "qdd_max": [1.0]}
    sol = planner.solve(data)
    assert sol.status is Status.ERROR and sol.trajectory is None
    assert sol.message == "collocation stage: the trajectory does not move: there is no path to retime"
    assert sol.extra["collocation"]["status"] == "optimal"


@pytest.mark.parametrize("end, q, field", [("initial", [-1.5707963267948966, "free"], "path.waypoints[0]"),
                                           ("final", ["free", 1.5707963267948966], "path.waypoints[0]")])
def test_a_waypoint_at_a_partly_given_end_must_agree_with_its_given_entries(end, q, field):
    """An end with one joint free: the path's end waypoint (-1.1, 1.0) is taken as that end, so
    its given entry must match; here it does not.  Rules out a silently moved end point and an
    error without its reason."""
    data = planner.load_problem(REPO / "problems" / "arm2_toppra.toml").to_data()
    data[end]["q"] = q
    with pytest.raises(ProblemError) as info:
        planner.solve(data)
    assert (info.value.field, info.value.reason) == (field, f"disagrees with the given entries of {end}.q")
