"""Bang-bang switches as mesh refinement finds them (planner/collocation/events.py, mesh.py), on hand-built
efforts whose switching times are known exactly.

Radau's efforts are polynomials per interval that may jump at a mesh point: a switch there is
already resolved (the mesh point is the switching time) and must be kept, not bracketed again.
"""

from __future__ import annotations

import numpy as np
import pytest

from planner.collocation.events import switch_brackets, switching_times
from planner.collocation.mesh import next_mesh, unresolved
from planner.problem import bind
from planner.results.trajectory import CollocationTrajectory, PiecewisePolynomial
from planner.verify import dense_grid, verify

BREAKS = np.linspace(0.0, 1.0, 7)  # six intervals of 1/6 s


def _effort(levels, slopes=None) -> CollocationTrajectory:
    """A point mass whose effort is ``levels[k] + slopes[k] * s`` on interval k (s in [0, 1])."""
    n = len(BREAKS) - 1
    tau = np.zeros((n, 2, 1))
    tau[:, 0, 0] = levels
    if slopes is not None:
        tau[:, 1, 0] = slopes
    zero = PiecewisePolynomial(BREAKS, np.zeros((n, 1, 1)))
    return CollocationTrajectory(1.0, BREAKS, "test", zero, zero, PiecewisePolynomial(BREAKS, tau))


@pytest.fixture(scope="module")
def bound():
    return bind({"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
                 "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T": 1.0},
                 "limits": {"tau_max": [2.0], "tau_min": [-2.0]}, "cost": {"effort": 1.0}})


def test_every_jump_of_an_effort_at_a_mesh_point_is_a_switch_at_that_point(bound):
    """+2 on [0, 1/3), -2 on [1/3, 2/3), +2 after: two jumps, each exactly at a mesh point (the
    dense grid evaluates every mesh point on its new interval).  Rules out the search stopping at
    the first jump of an actuator (the second switch lost) and a jump time off its mesh point."""
    fn = _effort([2.0, 2.0, -2.0, -2.0, 2.0, 2.0])
    assert switching_times(bound, fn) == [BREAKS[2], BREAKS[4]]


def test_a_jump_at_a_mesh_point_and_a_later_crossing_are_both_switches(bound):
    """-2 -> +2 at t = 1/6 (a jump at a mesh point), then a linear passage from +2 to -2 across
    interval 3 (u = 2 - 4 s) crossing mid-range at s = 1/2, t = 3/6 + 1/12 = 7/12 (linear, so the
    interpolation between dense points is exact).  Rules out the crossing lost after the jump."""
    fn = _effort([-2.0, 2.0, 2.0, 2.0, -2.0, -2.0], slopes=[0.0, 0.0, 0.0, -4.0, 0.0, 0.0])
    got = switching_times(bound, fn)
    assert len(got) == 2 and got[0] == BREAKS[1]
    assert got[1] == pytest.approx(7.0 / 12.0, abs=1e-12)


def test_a_switch_on_a_mesh_point_is_resolved_and_one_inside_an_interval_is_not():
    """Mesh points 0, 1/3, 2/3, 1, tol 0.01: a switch at 1/3 is on a mesh point, where the mesh
    already resolves it exactly, whatever its interval's length; one at 1/2 lies inside an
    interval of 1/3 > tol.  Rules out a mesh point never recognised as a switch's (every switch
    unresolved, so refinement keeps bracketing a jump it already has)."""
    br = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    assert unresolved(br, [1.0 / 3.0], 0.01) == []
    assert unresolved(br, [0.5], 0.01) == [0.5]
    assert unresolved(br, [1.0 / 3.0, 0.5], 0.01) == [0.5]


def test_the_next_mesh_keeps_a_switch_on_a_mesh_point_as_a_mesh_point():
    """A jump at the mesh point 1/3 stays a mesh point of the next mesh (it is the switching
    time); a switch at 1/2 inside an interval is bracketed by two new points around it instead.
    Rules out the jump's mesh point replaced by a bracket around it."""
    br = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    frac = next_mesh(br, np.zeros(3), tol=1e-3, rate=2, N0=3, switches=[1.0 / 3.0])
    knots = np.concatenate([[0.0], np.cumsum(frac)])
    assert np.min(np.abs(knots - 1.0 / 3.0)) < 1e-12
    frac = next_mesh(br, np.zeros(3), tol=1e-3, rate=2, N0=3, switches=[0.5])
    knots = np.concatenate([[0.0], np.cumsum(frac)])
    assert np.min(np.abs(knots - 0.5)) > 1e-6
    assert np.any((knots > 0.5 - 0.1) & (knots < 0.5)) and np.any((knots > 0.5) & (knots < 0.5 + 0.1))


def test_verification_keeps_the_dense_efforts_a_rounds_switch_brackets_read(bound):
    """Verification evaluates the efforts on the dense grid once; the switch brackets read those
    (``Verification._dense_efforts``) and find what evaluating the trajectory again finds: jumps
    at the mesh points 2/6 and 3/6, and the ramp -4 s of the fourth interval crossing mid-range at
    3.5/6."""
    fn = _effort([2.0, 2.0, -2.0, 2.0, -2.0, -2.0], [0.0, 0.0, 0.0, -4.0, 0.0, 0.0])
    v = verify(bound, fn, simulate=False)
    t, tau = v._dense_efforts
    assert np.array_equal(t, dense_grid(fn)) and np.array_equal(tau, fn.evaluate(t)[3])
    again = switch_brackets(bound, fn)
    assert switch_brackets(bound, fn, v._dense_efforts) == again
    assert [x for x, _, _ in again] == pytest.approx([2 / 6, 3 / 6, 3.5 / 6], abs=1e-12)
