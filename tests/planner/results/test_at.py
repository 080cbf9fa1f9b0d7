"""``Solution.at`` and the piecewise polynomials it evaluates, against independent truth: scipy's
cubic Hermite spline and NumPy's linear interpolation for a trajectory without pieces, and a cubic
``t^3`` written out by hand in each interval's local time for one with pieces.  Outside
``[0, final_time]`` the trajectory holds its ends (clipped, never extrapolated)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from planner.results.piecewise import PiecewisePolynomial
from planner.results.solution import Pieces, Solution, Status, Trajectory

# non-uniform samples (the local time's scaling by h is seen), two joints, one actuator
T_S = np.array([0.0, 0.3, 0.45, 1.1, 1.6, 2.0])
Q = np.stack([np.sin(1.3 * T_S), T_S ** 2 - T_S], axis=1)
QD = np.stack([1.3 * np.cos(1.3 * T_S), 2 * T_S - 1], axis=1)
QDD = np.stack([-1.69 * np.sin(1.3 * T_S), np.full_like(T_S, 2.0)], axis=1)
TAU = np.cos(2.0 * T_S)[:, None] + 0.5 * T_S[:, None] ** 2


def _solution(pieces: Pieces | None = None, **traj) -> Solution:
    data = dict(t=T_S, q=Q, qd=QD, qdd=QDD, tau=TAU, pieces=pieces)
    data.update(traj)
    return Solution(status=Status.OPTIMAL, final_time=float(data["t"][-1]), trajectory=Trajectory(**data))


def test_without_pieces_positions_and_velocities_are_scipys_cubic_hermite_and_the_rest_numpys_linear():
    t = np.concatenate([np.linspace(0.0, 2.0, 41), T_S, [0.31, 1.599]])
    s = _solution().at(t)
    assert s.q == pytest.approx(CubicHermiteSpline(T_S, Q, QD)(t), abs=1e-12)
    assert s.qd == pytest.approx(CubicHermiteSpline(T_S, QD, QDD)(t), abs=1e-12)
    assert s.qdd == pytest.approx(np.stack([np.interp(t, T_S, QDD[:, j]) for j in range(2)], axis=1), abs=1e-12)
    assert s.tau == pytest.approx(np.interp(t, T_S, TAU[:, 0])[:, None], abs=1e-12)
    assert s.q.shape == s.qd.shape == s.qdd.shape == (len(t), 2) and s.tau.shape == (len(t), 1)


def test_a_scalar_time_gives_one_state_of_shape_n():
    s = _solution().at(0.7)
    assert s.q.shape == s.qd.shape == s.qdd.shape == (2,) and s.tau.shape == (1,)
    assert s.q == pytest.approx(CubicHermiteSpline(T_S, Q, QD)(0.7), abs=1e-12)
    assert s.tau == pytest.approx([np.interp(0.7, T_S, TAU[:, 0])], abs=1e-12)


@pytest.mark.parametrize("pieces", [False, True])
def test_outside_0_T_the_trajectory_holds_its_ends_and_is_not_extrapolated(pieces):
    """Before 0 every quantity is its first sample, after T its last; scipy's extrapolation of
    the same spline differs there by more than 0.1, so an extrapolating ``at`` fails."""
    sol = _solution(Pieces.from_samples(T_S, Q, QD, QDD, TAU) if pieces else None)
    for t, k in ((-0.5, 0), (-1e-3, 0), (2.0 + 1e-3, -1), (3.5, -1)):
        s = sol.at(t)
        assert (s.q, s.qd, s.qdd, s.tau) == (pytest.approx(Q[k], abs=1e-15), pytest.approx(QD[k], abs=1e-15),
                                             pytest.approx(QDD[k], abs=1e-15), pytest.approx(TAU[k], abs=1e-15))
    assert np.max(np.abs(CubicHermiteSpline(T_S, Q, QD)(3.5) - Q[-1])) > 0.1
    both = sol.at(np.array([-2.0, 5.0]))
    assert both.q == pytest.approx(np.stack([Q[0], Q[-1]]), abs=1e-15)


def _cube_pieces(breaks: np.ndarray) -> Pieces:
    """q = t^3 (qd = 3 t^2, qdd = 6 t, tau = 1 - t) in local time s on each interval, by the
    binomial expansion of (t_k + h s)^p."""
    t0, h = breaks[:-1], np.diff(breaks)
    q = np.stack([t0 ** 3, 3 * t0 ** 2 * h, 3 * t0 * h ** 2, h ** 3], axis=1)[:, :, None]
    qd = np.stack([3 * t0 ** 2, 6 * t0 * h, 3 * h ** 2], axis=1)[:, :, None]
    qdd = np.stack([6 * t0, 6 * h], axis=1)[:, :, None]
    tau = np.stack([1 - t0, -h], axis=1)[:, :, None]
    return Pieces(breaks=breaks, q=q, qd=qd, qdd=qdd, tau=tau, source="t^3")


def test_with_pieces_at_evaluates_them_not_the_samples():
    """The samples are deliberately wrong (zeros): ``at`` reads the pieces, t^3 and its derivatives."""
    breaks = np.array([0.0, 0.4, 0.5, 1.3])
    zeros = np.zeros((4, 1))
    sol = _solution(_cube_pieces(breaks), t=breaks, q=zeros, qd=zeros, qdd=zeros, tau=zeros)
    t = np.array([0.0, 0.1, 0.4, 0.45, 0.5, 0.99, 1.3])
    s = sol.at(t)
    assert s.q[:, 0] == pytest.approx(t ** 3, abs=1e-13) and s.qd[:, 0] == pytest.approx(3 * t ** 2, abs=1e-13)
    assert s.qdd[:, 0] == pytest.approx(6 * t, abs=1e-13) and s.tau[:, 0] == pytest.approx(1 - t, abs=1e-13)
    assert sol.at(2.0).q == pytest.approx([1.3 ** 3], abs=1e-13) and sol.at(-1.0).q == pytest.approx([0.0], abs=1e-15)


def test_the_polynomials_time_derivatives_are_the_cubes():
    """``PiecewisePolynomial`` on t^3: derivative 1, 2, 3 are 3 t^2, 6 t, 6 (the 1/h^d scaling of
    local time), a 4th is zero; ``derivative()`` is the same function; ``local`` is each
    interval's polynomial at the same local times."""
    breaks = np.array([0.0, 0.4, 0.5, 1.3])
    pp = PiecewisePolynomial(breaks, _cube_pieces(breaks).q)
    t = np.array([0.05, 0.4, 0.47, 1.0, 1.3])
    for d, truth in enumerate([t ** 3, 3 * t ** 2, 6 * t, np.full_like(t, 6.0), np.zeros_like(t)]):
        assert pp(t, derivative=d)[:, 0] == pytest.approx(truth, abs=1e-12), d
    assert pp.derivative()(t)[:, 0] == pytest.approx(3 * t ** 2, abs=1e-12)
    assert pp.derivative().derivative().derivative().derivative()(t)[:, 0] == pytest.approx(np.zeros_like(t), abs=1e-15)
    s = np.array([0.0, 0.5, 1.0])
    local = pp.local(s)
    assert local.shape == (3, 3, 1)
    ends = breaks[:-1, None] + np.diff(breaks)[:, None] * s[None, :]
    assert local[:, :, 0] == pytest.approx(ends ** 3, abs=1e-12)
    assert pp.local(s, derivative=1)[:, :, 0] == pytest.approx(3 * ends ** 2, abs=1e-12)
    assert pp.local(s, derivative=4)[:, :, 0] == pytest.approx(np.zeros((3, 3)), abs=1e-15)
    # at a mesh point __call__ takes the right-hand interval (the same value here: t^3 is continuous)
    assert pp(np.array([0.4]), derivative=3)[0, 0] == pytest.approx(6.0, abs=1e-12)


def test_pieces_from_samples_pass_through_every_sample_and_say_what_they_are():
    p = Pieces.from_samples(T_S, Q, QD, QDD, TAU)
    q, qd, qdd, tau = p.evaluate(T_S)
    assert (q, qd, qdd, tau) == (pytest.approx(Q, abs=1e-13), pytest.approx(QD, abs=1e-13),
                                 pytest.approx(QDD, abs=1e-13), pytest.approx(TAU, abs=1e-13))
    assert "cubic Hermite" in p.source and "linear" in p.source
    # one-dimensional columns are read as (m, 1)
    p1 = Pieces.from_samples(T_S, Q[:, 0], QD[:, 0], QDD[:, 0], TAU[:, 0])
    assert np.asarray(p1.q).shape == (len(T_S) - 1, 4, 1)


def test_a_solution_without_a_trajectory_says_so_and_names_its_status():
    sol = Solution(status=Status.INFEASIBLE)
    with pytest.raises(ValueError, match="no trajectory.*infeasible"):
        sol.at(0.5)
    one = Solution(status=Status.OPTIMAL, trajectory=Trajectory(t=[0.0], q=[[0.0]], qd=[[0.0]], qdd=[[0.0]], tau=[[0.0]]))
    with pytest.raises(ValueError, match="no trajectory"):
        one.at(0.0)


def test_at_a_mesh_point_a_jumping_effort_takes_the_interval_that_starts_there():
    """Efforts piecewise constant 1, 2, 3 on three intervals (a Radau effort may jump at a mesh
    point): at each inner mesh point the value is the next interval's; at T, the last one's."""
    breaks = np.array([0.0, 0.4, 0.5, 1.3])
    cube = _cube_pieces(breaks)
    steps = Pieces(breaks=breaks, q=cube.q, qd=cube.qd, qdd=cube.qdd, tau=np.array([[[1.0]], [[2.0]], [[3.0]]]))
    zeros = np.zeros((4, 1))
    sol = _solution(steps, t=breaks, q=zeros, qd=zeros, qdd=zeros, tau=zeros)
    assert sol.at(breaks).tau[:, 0] == pytest.approx([1.0, 2.0, 3.0, 3.0], abs=0)
    assert sol.at(np.array([0.3999999, 0.4999999])).tau[:, 0] == pytest.approx([1.0, 2.0], abs=0)


def test_a_piecewise_constant_is_its_constants_everywhere_and_its_derivative_zero():
    """Degree 0 (one coefficient a piece): ``local`` and the call give the constants, and a first
    derivative is zero, not the constants."""
    breaks = np.array([0.0, 0.4, 0.5, 1.3])
    pp = PiecewisePolynomial(breaks, np.array([[[1.0, -2.0]], [[2.0, 0.5]], [[3.0, 7.0]]]))
    s = np.array([0.0, 0.3, 1.0])
    assert pp.local(s) == pytest.approx(np.array([[[1.0, -2.0]] * 3, [[2.0, 0.5]] * 3, [[3.0, 7.0]] * 3]), abs=0)
    assert pp.local(s, derivative=1) == pytest.approx(np.zeros((3, 3, 2)), abs=0)
    assert pp(np.array([0.1, 0.45, 1.0])) == pytest.approx(np.array([[1.0, -2.0], [2.0, 0.5], [3.0, 7.0]]), abs=0)
    assert pp(np.array([0.1, 1.0]), derivative=1) == pytest.approx(np.zeros((2, 2)), abs=0)
