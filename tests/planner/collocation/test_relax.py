"""The time relaxation of a fixed-time problem (planner/collocation/attempts.py, the third start).

A fixed-T problem whose straight-line start and passive start both fail is solved with T free in
[T/2, 2T] and a time cost added; that answer then starts the real fixed-T problem.  The tests
rule out the relaxed answer returned as the fixed-T answer, the re-solve started from nowhere,
and the relaxation solved within the fixed-T bounds (where it is the failed first start again).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner
from planner.collocation.setup import block_mask, make_setup
from planner.nlp.compiled import CACHE
from planner.problem import InitialGuess, bind

T_FIXED = 6.0


def _swing_up(N: int = 45) -> dict:
    """The torque-limited pendulum (3 N m against a 9.81 N m gravity torque) swung up in exactly
    6 s: at N = 45 IPOPT ends both the straight line and the passive start locally infeasible."""
    return {"name": "pendulum_fixed_T", "model": {"name": "pendulum", "params": {"m": 1.0, "l": 1.0, "b": 0.1}},
            "initial": {"q": [-math.pi / 2], "qd": [0.0]}, "final": {"q": [math.pi / 2], "qd": [0.0]},
            "horizon": {"T": T_FIXED}, "limits": {"tau_max": [3.0]}, "cost": {"effort": 1.0},
            "transcription": {"method": "hermite_simpson", "N": N}}


@pytest.fixture(scope="module")
def relaxed_answer():
    return planner.solve(_swing_up())


def test_a_fixed_time_problem_whose_first_starts_fail_is_solved_through_the_time_relaxation(relaxed_answer):
    """The answer reached through the relaxation is the fixed-T problem's: it ends at exactly
    T = 6 s in the goal state, and it is a minimum of the fixed-T NLP, since the fixed-T problem
    started from it converges at once to the same objective (to 1e-6).  Rules out the relaxed
    problem's own answer (another final time, an objective with the time cost) returned as the
    answer, the re-solve started from no point, and a relaxation that could not move T."""
    sol = relaxed_answer
    assert sol.ok, sol.message
    assert "initial guess: infeasible" in sol.message and "passive efforts: infeasible" in sol.message, sol.message
    assert "time relaxation: optimal" in sol.message, sol.message
    tr = sol.trajectory
    assert tr.t[-1] == T_FIXED
    assert np.allclose(tr.q[-1], [math.pi / 2], atol=1e-8) and np.allclose(tr.qd[-1], [0.0], atol=1e-8)
    again = _swing_up()
    again["initial_guess"] = InitialGuess(t=tr.t.tolist(), q=tr.q.tolist(), qd=tr.qd.tolist(),
                                          tau=tr.tau.tolist()).model_dump()
    check = planner.solve(again)
    assert check.ok and "attempts" not in check.message, check.message  # the first start converged
    assert check.objective == pytest.approx(sol.objective, rel=1e-6)
    assert check.stats.iterations < sol.stats.iterations / 10


def test_the_relaxations_bounds_free_the_final_time_only():
    """``Setup.bounds_for((T/2, 2T))`` of a fixed-T problem bounds the final time to [3, 12] s and
    leaves every other variable's bounds as the problem's.  Rules out the relaxation solved in the
    fixed-T bounds (T pinned at 6), the one place these bounds are asked for."""
    CACHE.clear()
    setup = make_setup(bind(_swing_up(N=10)))
    assert setup.T_bounds == (T_FIXED, T_FIXED)
    lo, hi = setup.bounds_for((0.5 * T_FIXED, 2.0 * T_FIXED))
    is_T = block_mask(setup.nlp.layout, "T")
    assert (lo[is_T].tolist(), hi[is_T].tolist()) == ([3.0], [12.0])
    assert (setup.lo[is_T].tolist(), setup.hi[is_T].tolist()) == ([T_FIXED], [T_FIXED])
    assert np.array_equal(lo[~is_T], setup.lo[~is_T]) and np.array_equal(hi[~is_T], setup.hi[~is_T])
