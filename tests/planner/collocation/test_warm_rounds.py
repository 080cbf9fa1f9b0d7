"""A re-plan on a refined warm start's final mesh (issue 30, the ``refine`` mutation target's
survivor ``refine`` 123): its first round has no earlier round of its own, so its objective error
counts the change from the warm start's objective, ``|J - J_warm| / max(1, |J|)``; without it a
moved goal would look converged on the old mesh by the quadrature estimate alone."""

from __future__ import annotations

import math

from planner import solve
from tests.planner.collocation.references import pendulum_effort


def test_a_re_plans_first_round_counts_the_change_from_the_warm_objective():
    first = solve(pendulum_effort(10, 1e-6))
    assert first.ok and len(first.stats.rounds) > 1
    moved = pendulum_effort(10, 1e-6)
    moved["final"] = {"q": [math.pi / 2 + 0.05], "qd": [0.0]}
    again = solve(moved, warm_start=first)
    assert again.ok
    r0 = again.stats.rounds[0]
    assert r0.intervals == first.stats.rounds[-1].intervals  # on the warm start's final mesh
    change = abs(r0.objective - first.objective) / max(1.0, abs(r0.objective))
    assert change > 1e-3  # the moved goal changes the objective far more than any estimate here
    assert r0.objective_error >= change * (1 - 1e-12)
