"""collocation+toppra between its stages: the end speed it hands toppra, and the budget it hands the packaging.

The collocation's path is a spline fitted to its trajectory, so the trajectory's end velocity is
along the fitted tangent only up to the fit error; the stage must project it (not refuse it as a
user's off-tangent boundary velocity).  And the one time budget of both stages must still bound
the verification after toppra: a timing found without the time left to verify it is a
``timeout``, not a late answer.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import planner
import planner.retiming.toppra_adapter as toppra_adapter
from planner.collocation import solve_collocation, trajectory_from_knots
from planner.problem import bind
from planner.retiming.common import Budget
from planner.retiming.path import TANGENT_RTOL, JointPath
from planner.results.solution import Status
from tests.support import REPO

END_QD = np.array([0.5, 0.3])  # rad/s: the collocation stage ends moving


def _arm2(**changes) -> dict:
    data = planner.load_problem(REPO / "problems" / "arm2_collocation_toppra.toml").to_data()
    data.update(changes)
    return data


def test_an_end_velocity_off_the_fitted_tangent_is_projected_onto_it_not_refused():
    """arm2 ends at qd = (0.5, 0.3) rad/s.  The fitted path's end tangent p'(L) is off that
    velocity's direction by far more than the tangent tolerance (computed here from the fitted
    path), and toppra still retimes it, ending at the projection sd1 p'(L) with
    sd1 = qd . p'(L) / |p'(L)|^2: the velocity the collocation handed it, to the fit error.
    Rules out the end speed computed strictly (a ProblemError on final.qd, as for a user's
    off-tangent velocity) and an end speed of 0 (the motion would end at rest)."""
    data = _arm2(final={"q": [0.0, np.pi / 2], "qd": END_QD.tolist()})
    bound = bind(data)
    path = JointPath.from_time_function(trajectory_from_knots(bound, solve_collocation(bound).knots))
    tangent = path(path.length, 1)
    sd1 = float(END_QD @ tangent / (tangent @ tangent))
    off = float(np.max(np.abs(END_QD - sd1 * tangent)))
    assert off > 1e3 * TANGENT_RTOL  # the strict check would refuse it
    sol = planner.solve(data)
    assert sol.status is Status.OPTIMAL and sol.verification.passed, sol.message
    np.testing.assert_allclose(sol.trajectory.qd[-1], sd1 * tangent, atol=1e-6)
    np.testing.assert_allclose(sol.trajectory.qd[-1], END_QD, atol=2 * off)


class _Spent(Budget):
    """A budget with a finite deadline that never stops the work but has no time left to verify."""

    def check(self, during: str) -> None:
        pass

    def left(self) -> float:
        return 0.0


def test_a_timing_found_with_no_time_left_to_verify_is_a_timeout_not_a_late_answer(monkeypatch):
    """Without torque limits toppra never asks for the time left, so the first to ask is the
    packaging, which must see the stages' one budget: with none left, the answer is a timeout
    that reports the duration found.  Rules out the budget not passed to the packaging (an
    unverified-in-time answer returned as optimal)."""
    def spent(bound, deadline_at):
        now = time.monotonic()
        return _Spent(started=now, deadline=now + 3600.0, reason="the test's budget")

    monkeypatch.setattr(toppra_adapter.Budget, "of", staticmethod(spent))
    data = _arm2(limits={"qd_max": [6.0, 6.0], "qdd_max": [20.0, 20.0]})
    sol = planner.solve(data)
    assert sol.status is Status.TIMEOUT and sol.trajectory is None
    found = sol.extra["toppra_duration"]
    assert found is not None and found > 0
    assert sol.message.startswith("the test's budget ran out during the verification: ")
    assert f"(the {found:.6g} s motion was found, not verified)" in sol.message


def test_the_same_problem_with_time_left_is_answered_and_verified():
    """The control of the test above: the same problem with the real budget (no limit) is an
    optimal, verified answer, so the timeout above comes from the budget alone."""
    sol = planner.solve(_arm2(limits={"qd_max": [6.0, 6.0], "qdd_max": [20.0, 20.0]}))
    assert sol.status is Status.OPTIMAL and sol.verification.passed, sol.message
    assert sol.final_time == pytest.approx(sol.extra["toppra_duration"], rel=1e-12)
