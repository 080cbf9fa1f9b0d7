"""Closed-loop verification of the gains: swing-ups from perturbed starts, with and without a 5 % mass
mismatch, a UR5 with a 5 % payload error, saturation at the effort limits, and what ``passed`` judges."""

import numpy as np
import pytest

import planner
from planner.errors import ModelError
from planner.problem import bind
from planner.verify.closed_loop import CLOSED_LOOP_TOL_SHARE
from tests.planner.feedback.support import FAR, PERTURBATION, TOL, cartpole_problem, simulate_closed_loop


def _runs(sol) -> dict:
    return {r.label: r for r in sol.verification.closed_loop.runs}


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_a_perturbed_start_reaches_the_goal_in_closed_loop_where_the_open_loop_does_not(name, request):
    problem, sol = request.getfixturevalue(name)
    runs = _runs(sol)
    assert set(runs) == {"nominal", "+positions", "-positions", "nominal (mismatch)", "+positions (mismatch)",
                         "-positions (mismatch)"}
    nq = len(problem["initial"]["q"])
    assert runs["+positions"].start == [PERTURBATION] * nq + [0.0] * nq
    for label in ("+positions", "-positions"):
        assert runs[label].final_state_error < TOL / 2        # well inside the stated tolerance
        assert runs[label].open_loop_final_state_error > FAR  # the open loop is lost
    assert runs["nominal"].final_state_error < 1e-2


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_a_five_percent_mass_mismatch_is_tracked_in_closed_loop(name, request):
    problem, sol = request.getfixturevalue(name)
    cl = sol.verification.closed_loop
    assert cl.mismatch == problem["feedback"]["mismatch"]
    runs = _runs(sol)
    for label in ("nominal (mismatch)", "+positions (mismatch)", "-positions (mismatch)"):
        assert runs[label].mismatched
        assert runs[label].final_state_error < TOL
        assert runs[label].open_loop_final_state_error > FAR
    assert cl.passed and cl.worst_final_state_error <= TOL
    assert sol.verification.passed  # the answer itself verified, and its closed loop
    assert cl.open_loop_worst_final_state_error > FAR


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_the_reported_closed_loop_agrees_with_scipys_simulation_of_the_returned_gains(name, request):
    problem, sol = request.getfixturevalue(name)
    bound = bind(problem)
    model = bound.model
    params = np.asarray(model.param_values, dtype=float)
    x0 = np.concatenate([problem["initial"]["q"], problem["initial"]["qd"]]) + np.r_[
        [PERTURBATION] * model.nq, [0.0] * model.nq]
    x_T = np.concatenate([np.asarray(sol.trajectory.q)[-1], np.asarray(sol.trajectory.qd)[-1]])
    closed = simulate_closed_loop(sol, model.f_ode, params, x0, bound.tau_min, bound.tau_max)
    opened = simulate_closed_loop(sol, model.f_ode, params, x0, bound.tau_min, bound.tau_max, feedback=False)
    run = _runs(sol)["+positions"]
    # verification's step doubling holds each run's final state to CLOSED_LOOP_TOL_SHARE of feedback.tol
    assert abs(np.max(np.abs(closed - x_T)) - run.final_state_error) <= CLOSED_LOOP_TOL_SHARE * TOL
    assert np.max(np.abs(opened - x_T)) > FAR


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_the_closed_loop_efforts_stay_within_the_torque_limits(name, request):
    problem, sol = request.getfixturevalue(name)
    limit = problem["limits"]["tau_max"][0]
    for run in sol.verification.closed_loop.runs:
        assert max(run.max_effort) <= limit * (1 + 1e-12)
    assert max(sol.verification.closed_loop.max_effort) <= limit * (1 + 1e-12)


def test_tight_torque_limits_saturate_the_feedback_and_the_report_says_so():
    """A 20 N cart-pole plan tracked with efforts capped at the plan's own peak: the feedback that would
    push harder is clipped there (never beyond), and the runs that hit the cap say so."""
    problem = cartpole_problem(perturbation=0.2)
    plain = planner.solve(problem)
    peak = float(np.max(np.abs(np.asarray(plain.trajectory.tau))))
    capped = dict(problem, limits={**problem["limits"], "tau_max": [peak * 1.0001]})
    sol = planner.solve(capped)
    runs = _runs(sol)
    assert max(r.saturated for r in runs.values()) > 0
    for run in runs.values():
        assert max(run.max_effort) <= peak * 1.0001 * (1 + 1e-12)


def test_passed_judges_the_closed_loop_only_when_feedback_is_asked():
    """The same answer: passed without [feedback], failed with it when the closed loop misses a tiny tol,
    and passed again with feedback.check = false (the gains returned unchecked)."""
    plain = cartpole_problem()
    del plain["feedback"]
    base = planner.solve(plain)
    assert base.verification.passed and base.verification.closed_loop is None
    strict = planner.solve(cartpole_problem(tol=1e-9))
    assert not strict.verification.closed_loop.passed and not strict.verification.passed
    assert any("feedback.tol" in n for n in strict.verification.notes)
    unchecked = planner.solve(cartpole_problem(tol=1e-9, check=False))
    assert unchecked.verification.passed and unchecked.gains is not None and unchecked.verification.closed_loop is None


def test_each_state_is_perturbed_both_ways_by_default():
    problem = cartpole_problem(perturbation=[0.05, 0.05, 0.0, 0.1])
    problem["feedback"].pop("starts")
    sol = planner.solve(problem)
    labels = [r.label for r in sol.verification.closed_loop.runs]
    assert labels == ["nominal", "+q_cart", "-q_cart", "+q_pole", "-q_pole", "+qd_pole", "-qd_pole", "+positions"]


# --- the UR5 with a payload error ------------------------------------------------------------------

def _robots_or_skip():
    from planner.dynamics.urdf import robots_dir

    try:
        robots_dir()
    except ModelError:
        pytest.skip("the robots extra (example-robot-data) is not installed: make robots")


def test_ur5_rest_to_rest_is_tracked_in_closed_loop_with_a_five_percent_payload_error_on_the_last_link():
    _robots_or_skip()
    q0 = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
    q1 = [0.8, -1.0, 1.0, -1.2, -1.2, 0.5]
    problem = {"model": {"robot": "ur5"}, "initial": {"q": q0, "qd": [0.0] * 6}, "final": {"q": q1, "qd": [0.0] * 6},
               "horizon": {"T": 2.0}, "cost": {"effort": 1.0},
               "transcription": {"method": "hermite_simpson", "N": 30},  # refined to the default tol 1e-3
               "feedback": {"mismatch_link_mass": {"wrist_3_link": 1.05}, "starts": "positions"}}
    sol = planner.solve(problem)
    assert sol.ok
    cl = sol.verification.closed_loop
    assert cl.mismatch == {"link wrist_3_joint mass": 1.05}
    runs = _runs(sol)
    assert len(runs) == 6 and runs["+positions (mismatch)"].mismatched
    for run in runs.values():
        assert run.final_state_error < TOL
        if run.label != "nominal":  # its open loop drifts 0.13 rad: the answer's own accuracy, unstable
            assert run.open_loop_final_state_error > FAR
    assert cl.passed and sol.verification.passed
    assert runs["nominal"].final_state_error < 1e-4  # a verified answer tracks itself
    assert np.asarray(sol.gains.K).shape == (len(sol.trajectory.t), 6, 12)
