"""The NLP's bookkeeping (planner/nlp.py) against values worked out by hand.

The grid's index sets, the mesh times, the named blocks of the decision vector, the rows kept of
a Bernstein map and the per-process cache decide where every bound and row of the NLP lands; a
wrong index puts a limit on the wrong variable, which a solve may or may not show.  These are
exact: integers, or fractions of the horizon that are sums of the given interval fractions.
"""

from __future__ import annotations

import time

import casadi as ca
import numpy as np
import pytest

import planner
from planner.nlp.compiled import DeadlineCallback, NLPCache
from planner.nlp.layout import Grid, Layout
from planner.nlp.graph import _bern_rows, _interleave
from planner.transcription import HERMITE_SIMPSON, TRAPEZOIDAL, radau


@pytest.mark.parametrize("scheme, M, f_grid, state_idx, f_idx, grid_s", [
    # Hermite-Simpson: knot, midpoint, knot; collocated at every grid point
    (HERMITE_SIMPSON, 7, range(7), [[0, 1, 2], [2, 3, 4], [4, 5, 6]], [[0, 1, 2], [2, 3, 4], [4, 5, 6]],
     [0, 0.5, 1, 1.5, 2, 2.5, 3]),
    (TRAPEZOIDAL, 4, range(4), [[0, 1], [1, 2], [2, 3]], [[0, 1], [1, 2], [2, 3]], [0, 1, 2, 3]),
    # Radau: the start of an interval is not a collocation point, so grid point 0 has no effort
    (radau(1), 4, [1, 2, 3], [[0, 1], [1, 2], [2, 3]], [[0], [1], [2]], [0, 1, 2, 3]),
])
def test_grid_index_sets_on_3_intervals_are_the_hand_counted_ones(scheme, M, f_grid, state_idx, f_idx, grid_s):
    """Rules out an interval's points shifted by one, shared ends counted twice, or the Radau
    start collocated."""
    g = Grid.make(scheme, 3)
    assert g.M == M
    np.testing.assert_array_equal(g.f_grid, list(f_grid))
    np.testing.assert_array_equal(g.state_idx, state_idx)
    np.testing.assert_array_equal(g.f_idx, f_idx)
    np.testing.assert_array_equal(g.grid_s, grid_s)


def test_radau3_grid_has_the_radau_points_inside_each_interval():
    """Radau IIA of degree 3 on 2 intervals: 4 state points an interval (start, the two interior
    Radau points (4 -+ sqrt 6) / 10, end), the end shared; collocated at all but the first."""
    g = Grid.make(radau(3), 2)
    r1, r2 = (4 - np.sqrt(6)) / 10, (4 + np.sqrt(6)) / 10
    assert g.M == 7
    np.testing.assert_array_equal(g.state_idx, [[0, 1, 2, 3], [3, 4, 5, 6]])
    np.testing.assert_array_equal(g.f_idx, [[0, 1, 2], [3, 4, 5]])
    np.testing.assert_array_equal(g.f_grid, [1, 2, 3, 4, 5, 6])
    np.testing.assert_allclose(g.grid_s, [0, r1, r2, 1, 1 + r1, 1 + r2, 2], rtol=0, atol=1e-15)


def test_grid_times_on_a_mesh_are_the_cumulative_interval_fractions():
    """Hermite-Simpson on intervals of 1/2, 1/4, 1/4 of T: knots at 0, 1/2, 3/4, 1 and each
    midpoint halfway through its own interval.  Rules out every interval taking the first
    interval's length, a midpoint placed by the mean interval, or the uniform times."""
    g = Grid.make(HERMITE_SIMPSON, 3)
    np.testing.assert_array_equal(g.times(np.array([0.5, 0.25, 0.25])), [0, 0.25, 0.5, 0.625, 0.75, 0.875, 1])
    np.testing.assert_array_equal(g.times(), np.array([0, 0.5, 1, 1.5, 2, 2.5, 3]) / 3)


def test_the_last_mesh_time_is_exactly_1_when_the_fractions_sum_below_it_in_floating_point():
    """Ten intervals of 0.1 added one after the other reach 0.9999999999999999: the end is
    still exactly T, so the final state is evaluated at the final time, not 1e-16 before it."""
    fractions = np.full(10, 0.1)
    assert np.cumsum(fractions)[-1] != 1.0  # the case in question
    t = Grid.make(TRAPEZOIDAL, 10).times(fractions)
    assert t[-1] == 1.0 and t[0] == 0.0
    np.testing.assert_allclose(t, np.linspace(0, 1, 11), rtol=0, atol=1e-15)


def test_layout_blocks_follow_one_another_column_major_and_pack_inverts_view():
    """Blocks X (2 x 3) then U (1 x 2) then T: X's column k is entries 2k, 2k+1; packing named
    arrays and viewing them back gives the arrays; a block not given packs as zeros."""
    lay = Layout()
    lay.add("X", 2, 3)
    lay.add("U", 1, 2)
    lay.add("T", 1, 1)
    assert lay.size == 9 and lay.blocks == {"X": (0, (2, 3)), "U": (6, (1, 2)), "T": (8, (1, 1))}
    X = np.array([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0]])
    w = lay.pack(X=X, T=np.array([[7.5]]))
    np.testing.assert_array_equal(w, [1, 4, 2, 5, 3, 6, 0, 0, 7.5])
    np.testing.assert_array_equal(lay.view(w, "X"), X)
    np.testing.assert_array_equal(lay.view(w, "U"), [[0.0, 0.0]])
    sym = ca.DM(ca.Function("v", [s := ca.SX.sym("w", 9)], [lay.view(s, "X")])(w))
    np.testing.assert_array_equal(np.array(sym), X)  # the symbolic view is the same block


def test_layout_packs_the_chosen_columns_of_a_wider_array():
    """The compressed form's X holds the knots only: packed from the full grid (5 columns), it
    takes columns 0, 2, 4; an array already of the block's width is taken as it is."""
    lay = Layout()
    lay.add("X", 1, 3, of_columns=np.array([0, 2, 4]))
    np.testing.assert_array_equal(lay.pack(X=np.array([[10.0, 11.0, 12.0, 13.0, 14.0]])), [10, 12, 14])
    np.testing.assert_array_equal(lay.pack(X=np.array([[1.0, 2.0, 3.0]])), [1, 2, 3])
    np.testing.assert_array_equal(lay.pack(nothing=np.ones(3)), [0, 0, 0])  # an unknown name is ignored


def test_bernstein_rows_kept_are_those_that_are_not_a_plain_value_or_zero():
    """Rows (1, 0), (1/2, 1/2), (0, 0), (0, 1): the unit rows are the values at the points
    themselves (already bounded as variables), the zero row bounds nothing."""
    m = np.array([[1.0, 0.0], [0.5, 0.5], [0.0, 0.0], [0.0, 1.0]])
    np.testing.assert_array_equal(_bern_rows(m, skip_units=True), [1])
    np.testing.assert_array_equal(_bern_rows(m, skip_units=False), [0, 1, 3])
    # a row with one entry of 2 is not a plain value (the 1.0 test), one of 1 - 1e-9 is not either
    np.testing.assert_array_equal(_bern_rows(np.array([[2.0, 0.0], [1 - 1e-9, 0.0]]), skip_units=True), [0, 1])


def test_interleave_alternates_knot_and_midpoint_columns():
    """a (2 x 3) knots, b (2 x 2) midpoints -> a0 b0 a1 b1 a2; no rows -> an empty (0 x 5)."""
    a = ca.DM([[1, 2, 3], [10, 20, 30]])
    b = ca.DM([[1.5, 2.5], [15, 25]])
    np.testing.assert_array_equal(np.array(_interleave(a, b)), [[1, 1.5, 2, 2.5, 3], [10, 15, 20, 25, 30]])
    empty = _interleave(ca.DM(0, 3), ca.DM(0, 2))
    assert empty.shape == (0, 5)


def test_nlp_cache_builds_once_per_key_and_evicts_the_least_recently_used():
    """maxsize 2: a, b, a again (a hit: a becomes the most recent), c evicts b, not a."""
    cache, built = NLPCache(maxsize=2), []

    def builder(key):
        return lambda: built.append(key) or f"nlp {key}"

    assert cache.get("a", builder("a")) == ("nlp a", False)
    assert cache.get("b", builder("b")) == ("nlp b", False)
    assert cache.get("a", builder("a")) == ("nlp a", True)
    assert cache.get("c", builder("c")) == ("nlp c", False)
    assert cache.get("a", builder("a")) == ("nlp a", True)
    assert cache.get("b", builder("b")) == ("nlp b", False)  # b was evicted, so built again
    assert built == ["a", "b", "c", "b"] and (cache.hits, cache.misses) == (2, 4)
    cache.put("b", "compiled b")
    assert cache.get("b", builder("b")) == ("compiled b", True)
    cache.clear()
    assert cache.get("b", builder("b")) == ("nlp b", False)


def test_the_deadline_callback_stops_only_after_its_deadline():
    """IPOPT's iteration callback answers 1 (stop) once time.monotonic() is past the deadline,
    and remembers that it did; before it, 0."""
    cb = DeadlineCallback(2, 1, 0)
    assert cb.eval([]) == [0] and not cb.expired  # no deadline: never stops
    cb.deadline = time.monotonic() + 3600.0
    assert cb.eval([]) == [0] and not cb.expired
    cb.deadline = time.monotonic() - 1e-3
    assert cb.eval([]) == [1] and cb.expired


BLOCK_MOVE = {"name": "block", "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
              "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0},
              "transcription": {"method": "hermite_simpson", "N": 20}}


def test_a_repeat_warm_started_with_its_multipliers_converges_at_once_to_the_same_optimum():
    """The block move (exact optimum 12: Hermite-Simpson integrates its linear-effort optimum
    exactly) solved again from its own primal-dual answer: the warm solver (its own IPOPT
    options) starts at the optimum and stays there, at 12.  Rules out a warm solver that is
    never made (``None`` called).  (A QP: the cold solve takes one iteration too, so the
    iteration count tells nothing here; tests/planner/nlp/test_cache.py counts them on a pendulum.)"""
    first = planner.solve(BLOCK_MOVE)
    assert first.ok and first.multipliers is not None
    again = planner.solve(BLOCK_MOVE, warm_start=first)
    assert again.ok and again.stats.iterations <= 3
    assert again.objective == pytest.approx(12.0, rel=1e-9) and first.objective == pytest.approx(12.0, rel=1e-9)


def test_a_warm_started_solve_keeps_the_problems_solver_options(capfd):
    """solver.print_level = 0 (the default) holds for the warm solver too: IPOPT prints nothing.
    Rules out a warm solver made from the warm-start options alone (IPOPT's defaults: print level
    5, its banner and iteration table on stdout, tol 1e-8 instead of the problem's)."""
    first = planner.solve(BLOCK_MOVE)
    capfd.readouterr()
    again = planner.solve(dict(BLOCK_MOVE, final={"q": [1.5], "qd": [0.0]}), warm_start=first)
    out = capfd.readouterr()
    assert again.ok and again.objective == pytest.approx(12.0 * 1.5**2, rel=1e-9)
    assert "Ipopt" not in out.out + out.err and "iter" not in out.out


ARM2 = {"name": "arm", "model": {"name": "arm2"}, "initial": {"q": [-np.pi / 2, 0.0], "qd": [0.0, 0.0]},
        "final": {"q": [0.0, np.pi / 2], "qd": [0.0, 0.0]}, "horizon": {"T": 1.5}, "cost": {"effort": 1.0},
        "transcription": {"method": "hermite_simpson", "N": 20, "dynamics": "explicit"}}


@pytest.mark.parametrize("dynamics", ["explicit", "implicit"])
def test_an_acceleration_limit_on_one_joint_limits_that_joint_only(dynamics):
    """arm2's minimum-effort motion peaks at about 26 rad/s^2 on joint 1 and 77 on joint 2.  A
    limit of 1.2 x joint 1's own peak on joint 1 alone is inactive: the optimum is the unlimited
    one, joint 2 still reaching its 77.  Rules out the acceleration rows of the limited joints
    applied to every joint (joint 2 capped at joint 1's limit, a dearer optimum)."""
    problem = dict(ARM2, transcription=dict(ARM2["transcription"], dynamics=dynamics))
    free = planner.solve(problem)
    peaks = np.max(np.abs(free.trajectory.qdd), axis=0)
    assert peaks[1] > 2 * 1.2 * peaks[0]  # the case in question: joint 1's limit would bind on joint 2
    limited = planner.solve(dict(problem, limits={"qdd_max": [1.2 * float(peaks[0]), float("inf")]}))
    assert free.ok and limited.ok
    assert limited.objective == pytest.approx(free.objective, rel=1e-7)
    np.testing.assert_allclose(np.max(np.abs(limited.trajectory.qdd), axis=0), peaks, rtol=1e-5)
