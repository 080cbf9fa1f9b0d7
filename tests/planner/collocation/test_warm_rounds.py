"""A re-plan on a refined warm start's final mesh: its first round has no earlier round of its
own.  Where the warm start posed the same problem, the change from its objective,
``|J - J_warm| / max(1, |J|)``, is part of the first round's objective error (the same problem's
answer moved: a switch bracketed differently, another basin).  Where the problem changed (a moved
goal, a neighbouring query) that change is the problem's, not an error of the answer: the
reported error is the answer's own estimate (quadrature, limits, dynamics), as for a fresh solve.
"""

from __future__ import annotations

import math

from planner import solve
from tests.planner.collocation.references import pendulum_effort


def _first():
    first = solve(pendulum_effort(10, 1e-6))
    assert first.ok and len(first.stats.rounds) > 1
    return first


def test_a_re_plan_of_the_same_problem_counts_the_change_from_the_warm_objective():
    first = _first()
    # the same problem, its warm objective off by 1e-2 relative: the re-plan lands on the true one
    shifted = first.model_copy(update={"objective": first.objective + 1e-2 * max(1.0, abs(first.objective))})
    again = solve(pendulum_effort(10, 1e-6), warm_start=shifted)
    assert again.ok
    r0 = again.stats.rounds[0]
    assert r0.intervals == first.stats.rounds[-1].intervals  # on the warm start's final mesh
    change = abs(r0.objective - shifted.objective) / max(1.0, abs(r0.objective))
    assert change > 5e-3
    assert r0.objective_error >= change * (1 - 1e-12)


def test_a_moved_goal_reports_its_own_error_not_the_change_of_the_problem():
    first = _first()
    moved = pendulum_effort(10, 1e-6)
    moved["final"] = {"q": [math.pi / 2 + 0.05], "qd": [0.0]}
    again = solve(moved, warm_start=first)
    assert again.ok and again.verification.passed
    r0 = again.stats.rounds[0]
    assert r0.intervals == first.stats.rounds[-1].intervals
    change = abs(r0.objective - first.objective) / max(1.0, abs(r0.objective))
    assert change > 1e-3  # the moved goal changes the optimum far more than the answer's error
    # the reported error is the answer's estimate: within objective_tol, so far below the change
    assert again.stats.objective_error <= 1e-6 < change
    # and the answer is that good: a fresh solve of the moved problem agrees to the estimate's size
    fresh = solve(moved)
    assert abs(again.objective - fresh.objective) <= 1e-5 * max(1.0, abs(fresh.objective))
