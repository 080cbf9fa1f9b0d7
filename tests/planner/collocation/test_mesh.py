"""The next mesh of a refinement round (planner/collocation/mesh.py) on error data chosen by hand,
so that every expected length follows from the error model in closed form: ``d = c h^r`` per
interval asks for ``h_req = (SAFETY tol / c)^(1/r)`` (at most MAX_SPLIT parts, at most MAX_MERGE
times longer, at most MAX_COARSE / N0), and the new points equidistribute ``h / h_req``.  Split,
merge, the interval count, the junction cuts and the switch brackets are each checked against
those numbers, never against the code's own output."""

from __future__ import annotations

import math

import numpy as np
import pytest

from planner.collocation import mesh as meshing
from planner.collocation.estimate import _runs, merged_brackets
from planner.collocation.mesh import (JUNCTION_SPLIT, MAX_COARSE, MAX_MERGE, MAX_SPLIT, N_STEP, SAFETY,
                                      SWITCH_SHRINK, defect_rate, next_mesh, objective_lengths, objective_rate,
                                      required_lengths, unresolved)
from planner.collocation.refine import _change
from planner.results.solution import Round
from planner.transcription import get_scheme

TOL = 1e-3


def _knots(fractions) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(fractions)])


def _defect_for(h, ratio, rate=2, tol=TOL):
    """The defect on an interval of length h that asks for h / ratio: ``SAFETY tol ratio^rate``."""
    return SAFETY * tol * np.asarray(ratio, dtype=float) ** rate * np.ones_like(np.asarray(h, dtype=float))


@pytest.mark.parametrize("method, degree, defect, objective", [
    ("trapezoidal", None, 2, 2), ("hermite_simpson", None, 3, 4),
    ("radau", 1, 1, 1), ("radau", 3, 3, 5), ("radau", 5, 5, 9)])
def test_the_rates_are_the_schemes_orders(method, degree, defect, objective):
    scheme = get_scheme(method, degree)
    assert (defect_rate(scheme), objective_rate(scheme)) == (defect, objective)


def test_the_required_length_is_the_error_models_and_is_clipped_to_split_merge_and_the_coarsest():
    """h = 0.1 everywhere, rate 2: a defect of SAFETY tol r^2 asks for h / r; r = 3 gives 1/30;
    r = 20 is clipped to MAX_SPLIT parts; r = 0.5 (a merge to 0.2) to MAX_MERGE h = 0.15; no defect
    gives the coarsest allowed, here MAX_MERGE h again; a longest of 0.12 caps the merge."""
    h = np.full(5, 0.1)
    d = np.array([_defect_for(0.1, 3), _defect_for(0.1, 20), _defect_for(0.1, 0.5), 0.0, _defect_for(0.1, 1)])
    skip = np.zeros(5, dtype=bool)
    req = required_lengths(h, d, TOL, 2, MAX_COARSE / 10, skip)
    assert req == pytest.approx([0.1 / 3, 0.1 / MAX_SPLIT, MAX_MERGE * 0.1, MAX_MERGE * 0.1, 0.1], rel=1e-12)
    req = required_lengths(h, d, TOL, 2, 0.12, skip)
    assert req[2:4] == pytest.approx([0.12, 0.12], rel=1e-12)
    bare = required_lengths(h, d, TOL, 2, 1.0, skip, clip=False)
    assert bare[:3] == pytest.approx([0.1 / 3, 0.1 / 20, 0.2], rel=1e-12) and bare[3] == 1.0


def test_a_switchs_interval_takes_the_larger_constant_of_its_two_nearest_neighbours():
    """The interval holding a switch has a defect no mesh can shrink (the jump): its constant is
    replaced by the larger of its two nearest others', so it asks for their length."""
    h = np.full(5, 0.2)
    d = np.array([_defect_for(0.2, 2), _defect_for(0.2, 4), 1e6, _defect_for(0.2, 1), _defect_for(0.2, 1.5)])
    skip = np.array([False, False, True, False, False])
    req = required_lengths(h, d, TOL, 2, 1.0, skip)
    assert req[2] == pytest.approx(0.2 / 4, rel=1e-12)  # neighbours 1 (r = 4) and 3 (r = 1): the larger c
    assert req[[0, 1, 3, 4]] == pytest.approx([0.1, 0.05, 0.2, 0.2 / 1.5], rel=1e-12)


def test_a_uniform_split_is_uniform_with_n_rounded_up_to_n_step():
    """Ten intervals each asking for h / 1.7: the need is 17, rounded up to 20 (N_STEP), spread
    evenly (the constant is the same everywhere)."""
    br = np.linspace(0.0, 1.0, 11)
    frac = next_mesh(br, _defect_for(np.diff(br), 1.7), TOL, 2, N0=10)
    assert len(frac) == 2 * N_STEP and frac == pytest.approx(np.full(20, 1 / 20), rel=1e-12)


def test_the_new_points_equidistribute_the_need_between_a_fine_and_a_coarse_half():
    """The first five intervals ask for h / 2.62, the last five for h / 1.1: the need is 18.6 (20
    intervals), and every new interval inside an old one is its required length times 18.6 / 20.
    Rules out a split that ignores where the defect is (uniform), and the wrong direction."""
    br = np.linspace(0.0, 1.0, 11)
    ratio = np.array([2.62] * 5 + [1.1] * 5)
    frac = next_mesh(br, _defect_for(np.diff(br), ratio), TOL, 2, N0=10)
    assert len(frac) == 20
    knots = _knots(frac)
    for a, b in zip(knots[:-1], knots[1:]):
        k0, k1 = int(np.floor(a * 10 + 1e-9)), int(np.ceil(b * 10 - 1e-9)) - 1
        if k0 == k1:  # inside old interval k0
            assert b - a == pytest.approx(0.1 / ratio[k0] * 18.6 / 20, rel=1e-9)
    assert np.sum(knots < 0.5) > np.sum(knots > 0.5) + 5


def test_a_need_within_n_keeps_n_and_moves_points_to_the_larger_defects():
    """Half the intervals ask for h / 1.2, half may merge (h / 0.7): the need, 9.5, fits in
    N = 10, so N stays (the compiled NLP is reused) and the points move to the first half."""
    br = np.linspace(0.0, 1.0, 11)
    ratio = np.array([1.2] * 5 + [0.7] * 5)
    frac = next_mesh(br, _defect_for(np.diff(br), ratio), TOL, 2, N0=10)
    assert len(frac) == 10 and sum(frac) == pytest.approx(1.0, abs=1e-15)
    # each new interval holds 9.5 / 10 = 0.95 of the need: the first half's 6 units fill six whole
    # ones (0.95 h / 1.2 each) and 0.3 of a seventh, which ends 0.65 units into the second half;
    # the last three are 0.95 h / 0.7 each
    expected = [0.95 * 0.1 / 1.2] * 6 + [0.3 * 0.1 / 1.2 + 0.65 * 0.1 / 0.7] + [0.95 * 0.1 / 0.7] * 3
    assert frac == pytest.approx(expected, rel=1e-12)


def test_growth_is_capped_per_round_and_by_max_intervals_and_min_intervals_raises_it():
    br = np.linspace(0.0, 1.0, 11)
    d = _defect_for(np.diff(br), 7.9)  # a need of 79
    assert len(next_mesh(br, d, TOL, 2, N0=10)) == 40  # MAX_GROWTH x N
    assert len(next_mesh(br, d, TOL, 2, N0=10, max_intervals=25)) == 25
    assert len(next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10)) == 10
    assert len(next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10, min_intervals=21)) == 30


def test_without_max_intervals_a_mesh_stops_at_5000_intervals():
    """N = 2000 asking for 8 times as many: MAX_GROWTH N = 8000, capped at the default 5000."""
    br = np.linspace(0.0, 1.0, 2001)
    assert len(next_mesh(br, _defect_for(np.diff(br), 8.0), TOL, 2, N0=2000)) == 5000


def test_the_objectives_lengths_take_the_shorter_of_its_and_the_defects():
    """``required`` lengths (from the objective's estimate) shorter than the defect's win, but no
    interval is cut into more than MAX_SPLIT parts by them."""
    br = np.linspace(0.0, 1.0, 11)
    d = _defect_for(np.diff(br), 1.0)  # the defect alone keeps the mesh
    required = np.array([0.1 / 3] * 5 + [1.0] * 5)
    frac = next_mesh(br, d, TOL, 2, N0=10, required=required)
    assert len(frac) == 20  # need 5 * 3 + 5 = 20
    inside = frac[_knots(frac)[1:] <= 0.5 + 1e-12]
    assert inside == pytest.approx(np.full(15, 0.5 / 15), rel=1e-9)
    frac = next_mesh(br, d, TOL, 2, N0=10, required=np.full(10, 1e-6))
    assert len(frac) == 40  # MAX_SPLIT = 8 parts each would be 80: capped at MAX_GROWTH N


def test_a_junction_bracket_is_cut_into_junction_split_equal_intervals():
    """A limit arc begins in (0.43, 0.51), where this mesh has no point: the next mesh has the
    bracket's JUNCTION_SPLIT + 1 equally spaced points and no other point inside it."""
    br = np.linspace(0.0, 1.0, 11)
    a, b = 0.43, 0.51
    frac = next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10, junctions=[(a, b)])
    knots = _knots(frac)
    cuts = a + (b - a) * np.arange(JUNCTION_SPLIT + 1) / JUNCTION_SPLIT
    for c in cuts:
        assert np.min(np.abs(knots - c)) < 1e-12
    step = (b - a) / JUNCTION_SPLIT
    assert np.sum((knots > a - 0.5 * step) & (knots < b + 0.5 * step)) == JUNCTION_SPLIT + 1
    assert len(frac) == N_STEP * math.ceil((10 + JUNCTION_SPLIT) / N_STEP)


def test_a_junction_brackets_own_mesh_point_stays_and_the_cuts_near_it_make_way():
    """The bracket (0.35, 0.45) holds this mesh's point 0.4 (maybe the junction itself, where a
    Radau effort may jump): 0.4 stays; the cut at 0.4 is that point, no second one beside it."""
    br = np.linspace(0.0, 1.0, 11)
    a, b = 0.35, 0.45
    knots = _knots(next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10, junctions=[(a, b)]))
    step = (b - a) / JUNCTION_SPLIT
    inside = knots[(knots > a - 0.5 * step) & (knots < b + 0.5 * step)]
    assert np.min(np.abs(inside - 0.4)) < 1e-15
    assert len(inside) == JUNCTION_SPLIT + 1 and np.min(np.diff(inside)) > 0.5 * step


def test_an_unresolved_switch_is_bracketed_switch_shrink_times_closer_and_a_resolved_one_as_close_as_now():
    """A switch at 0.537 in an interval of 0.1 > tol: two new points at 0.537 -+ h / SWITCH_SHRINK,
    none between, where h is the shorter of its interval and the new mesh's shortest (the bracket
    shrinks tenfold against both).  Here the need is 10 (every interval asks for its own length),
    the two bracket points make it 12 > N, so N becomes 20 with 18 equidistributed intervals of
    1/18 < 0.1: the bracket is 1/180 each side.  In an interval already within the tolerance the
    bracket is the interval's own half-width each side."""
    br = np.linspace(0.0, 1.0, 11)
    s = 0.537
    frac = next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10, switches=[s])
    knots = _knots(frac)
    assert len(frac) == 20
    below, above = knots[knots < s].max(), knots[knots > s].min()
    assert (s - below, above - s) == pytest.approx((1 / 18 / SWITCH_SHRINK, 1 / 18 / SWITCH_SHRINK), rel=1e-9)
    fine = np.concatenate([np.linspace(0, 0.5, 6), [0.5375], np.linspace(0.6, 1.0, 5)])  # 0.5 .. 0.5375 .. 0.6
    fine = np.sort(np.concatenate([fine, [0.536, 0.5365]]))  # the switch's interval is 5e-4 < tol
    k = np.searchsorted(fine, 0.5362) - 1
    h = fine[k + 1] - fine[k]
    knots = _knots(next_mesh(fine, _defect_for(np.diff(fine), 1.0), TOL, 2, N0=10, switches=[0.5362]))
    below, above = knots[knots < 0.5362].max(), knots[knots > 0.5362].min()
    assert (0.5362 - below, above - 0.5362) == pytest.approx((0.5 * h, 0.5 * h), rel=1e-9)


def test_a_switch_bracket_never_shrinks_below_a_quarter_of_its_resolution():
    """The bracket around a switch in an interval of 0.1, with a resolution of 0.2 (switch_tol)...
    is the interval's half-width (resolved); with 0.05 it is max(0.1 / 10, 0.05 / 4) = 0.0125."""
    br = np.linspace(0.0, 1.0, 11)
    s = 0.537
    knots = _knots(next_mesh(br, _defect_for(np.diff(br), 1.0), TOL, 2, N0=10, switches=[s], switch_tol=0.05))
    below, above = knots[knots < s].max(), knots[knots > s].min()
    assert (s - below, above - s) == pytest.approx((0.0125, 0.0125), rel=1e-9)


def test_unresolved_switches_on_knots_and_inside_intervals():
    br = np.array([0.0, 0.2, 0.25, 0.6, 1.0])
    assert unresolved(br, [], 0.1) == []
    assert unresolved(br, [0.22, 0.3], 0.1) == [0.3]  # 0.22 is in an interval of 0.05 <= tol
    assert unresolved(br, [0.25], 0.1) == []  # on a knot: resolved where efforts may jump
    # continuous efforts: a switch on a knot is judged by the longer interval it touches
    assert unresolved(br, [0.25], 0.1, continuous=True) == [0.25]  # 0.25..0.6 is 0.35
    assert unresolved(br, [0.2], 0.3, continuous=True) == []  # 0..0.2 and 0.2..0.25 are both <= 0.3
    assert unresolved(br, [0.2], 0.1, continuous=True) == [0.2]


def test_overlapping_brackets_merge_in_order():
    assert merged_brackets([(0.5, 0.7), (0.1, 0.2), (0.15, 0.3), (0.7, 0.8)]) == [(0.1, 0.3), (0.5, 0.8)]
    assert merged_brackets([]) == []


def _round(objective):
    return Round(intervals=10, max_defect=0.0, objective=objective, final_time=1.0, iterations=1, time=0.0,
                 status="optimal", switches=[])


def test_the_objective_change_between_rounds_is_relative_to_at_least_one():
    assert _change([_round(5.0)]) is None
    assert _change([_round(4.0), _round(5.0)]) == pytest.approx(0.2, rel=1e-15)
    assert _change([_round(0.3), _round(0.1)]) == pytest.approx(0.2, rel=1e-15)  # |J| < 1: absolute
    assert _change([_round(None), _round(5.0)]) is None and _change([_round(5.0), _round(None)]) is None


def test_the_objectives_lengths_share_the_budget_in_proportion_to_length():
    """A quadrature estimate ``e_k = c_k h^(1 + r)`` (r = 2) with the budget ``SAFETY objective_tol
    scale``: an interval needs ``(budget / c_k)^(1 / r)``; zero estimates ask for the coarsest;
    the limits' part falls at LIMIT_RATE and the dynamics' by its magnitude."""
    br = np.linspace(0.0, 1.0, 5)  # h = 0.25
    h = 0.25
    budget = SAFETY * 1e-6 * 3.0

    class Est:
        scale = 3.0
        quadrature = np.array([1e-6, 0.0, 0.0, 0.0])
        limits = np.array([0.0, 2e-6, 0.0, 0.0])
        dynamics = np.array([0.0, 0.0, -4e-6, 0.0])

    out = objective_lengths(br, Est, 1e-6, N0=4, rate=2)
    expected = [(budget / (1e-6 / h ** 3)) ** 0.5, (budget / (2e-6 / h ** (1 + meshing.LIMIT_RATE))) ** 0.5,
                (budget / (4e-6 / h ** 3)) ** 0.5, MAX_COARSE / 4]
    assert out == pytest.approx(expected, rel=1e-12)


def test_a_limits_activity_is_bracketed_where_it_begins_and_ends():
    """``estimate._runs`` on a grid t = 0, 0.1, ..., 1: an arc on the upper limit over points 3..5
    gives the brackets (t2, t4) and (t4, t6); a touch at point 8 alone one bracket (t7, t9); an arc
    that reaches the horizon's end begins in (t8, t10) and does not end; one from the start ends
    in (t0, t2); a lower limit counts the same; slack is relative to max(1, |limit|)."""
    t = np.linspace(0.0, 1.0, 11)
    v = np.zeros(11)
    v[3:6] = 2.0
    v[8] = 2.0
    assert np.allclose(_runs(t, v, -np.inf, 2.0, 1e-6), [(0.2, 0.4), (0.4, 0.6), (0.7, 0.9)], rtol=0, atol=1e-15)
    end = np.zeros(11)
    end[9:] = 2.0
    assert np.allclose(_runs(t, end, -np.inf, 2.0, 1e-6), [(0.8, 1.0)], rtol=0, atol=1e-15)
    last = np.zeros(11)
    last[10] = -3.0
    assert np.allclose(_runs(t, last, -3.0, np.inf, 1e-6), [(0.9, 1.0)], rtol=0, atol=1e-15)
    first = np.zeros(11)
    first[:2] = 2.0
    assert np.allclose(_runs(t, first, -np.inf, 2.0, 1e-6), [(0.0, 0.2)], rtol=0, atol=1e-15)
    near = np.full(11, 2.0 - 1.5e-6)  # within 1e-6 * 2 of the limit: active everywhere, no junction
    assert _runs(t, near, -np.inf, 2.0, 1e-6) == []  # an arc over the whole grid: no junction inside
    assert len(_runs(t, near, -np.inf, 2.0, 1e-7)) == 0  # and with a tighter slack none is active


def _pins(*pairs):
    """A pin rule with the same fractions at every N: knot = round(fraction N)."""
    def rule(N, N0):
        return [(0, 0.0)] + [(int(round(f * N)), f) for f in pairs] + [(N, 1.0)]
    return rule


def test_a_pinned_mesh_holds_its_pins_and_equidistributes_the_need_between_them():
    """20 equal intervals, the defect asking for 4 parts in each of the first five and one in the
    rest (c h^2 with a 16x ratio): the need is 5 * 4 + 15 = 35 intervals, but the stretch [0, 1/4]
    alone needs 20, and the uniform rule gives it a quarter of N: N = 80.  The pins at 1/4 and 1/2
    sit at knots 20 and 40 exactly, and each stretch's need is uniform, so are its knots."""
    h = np.full(20, 1 / 20)
    d = np.where(np.arange(20) < 5, 16.0, 1.0) * _defect_for(h, 1.0)
    mesh = meshing.pinned_mesh(_knots(h), d, TOL, 2, 20, _pins(0.25, 0.5), 5000)
    k = _knots(mesh)
    assert len(mesh) == 80
    assert k[20] == 0.25 and k[40] == 0.5
    assert np.allclose(mesh, 1 / 80)


def test_a_pinned_stretch_that_needs_more_intervals_grows_n_until_it_has_them():
    """Defect ratio 64 (8 parts, the MAX_SPLIT clip) in the first 5 of 20: stretch [0, 1/4] needs
    40 intervals, which the uniform rule gives it at N = 160, but a round grows N at most MAX_GROWTH
    times: N = 80.  Inside the rest the need grows towards the end, and so the intervals shrink."""
    h = np.full(20, 1 / 20)
    d = np.where(np.arange(20) < 5, 64.0, 1.0) * _defect_for(h, 1.0)
    d[5:] = np.linspace(1.0, 2.0, 15) ** 2 * _defect_for(h, 1.0)[5:]  # asks for h / 1 ... h / 2
    mesh = meshing.pinned_mesh(_knots(h), d, TOL, 2, 20, _pins(0.25), 5000)
    k = _knots(mesh)
    assert len(mesh) == meshing.MAX_GROWTH * 20 == 80
    assert k[20] == 0.25 and np.allclose(mesh[:20], 1 / 80)
    rest = mesh[20:]
    assert np.all(np.diff(rest) <= 1e-15) and rest[-1] < 0.75 * rest[0]
    assert abs(k[-1] - 1.0) < 1e-15


def test_pins_only_at_the_ends_give_the_unpinned_mesh_grown_to_a_multiple_of_n_step():
    """25 equal intervals each asking for 1.5 parts (ratio 1.5, c h^2): the need is 37.5
    intervals, so N grows to 40, the N_STEP multiple at or above it (as next_mesh rounds, so that
    rounds share structures), not to 45 by steps of N_STEP from 25. With pins at the ends only,
    the pinned mesh is next_mesh's."""
    h = np.full(25, 1 / 25)
    d = _defect_for(h, 1.5)
    mesh = meshing.pinned_mesh(_knots(h), d, TOL, 2, 25, lambda N, N0: [(0, 0.0), (N, 1.0)], 5000)
    assert len(mesh) == math.ceil(37.5 / N_STEP) * N_STEP == 40
    assert np.allclose(mesh, 1 / 40)
    assert np.allclose(mesh, next_mesh(_knots(h), d, TOL, 2, 25, [], 5000))


def test_a_count_whose_pins_do_not_fit_is_skipped_for_the_next_that_fits():
    """The need is 30 intervals (20 asking for 1.5 parts each), but the pin at T / 2 has a knot
    only on an N divisible by 20: N = 30 is skipped, and the mesh has 40 intervals with the pin at
    knot 20."""
    h = np.full(20, 1 / 20)
    rule = lambda N, N0: [(0, 0.0), (N // 2, 0.5), (N, 1.0)] if N % 20 == 0 else None
    mesh = meshing.pinned_mesh(_knots(h), _defect_for(h, 1.5), TOL, 2, 20, rule, 5000)
    assert mesh is not None and len(mesh) == 40
    assert _knots(mesh)[20] == 0.5


def test_pins_that_disagree_leave_the_round_to_the_uniform_rule():
    h = np.full(20, 1 / 20)
    assert meshing.pinned_mesh(_knots(h), _defect_for(h, 4.0), TOL, 2, 20, lambda N, N0: None, 5000) is None
