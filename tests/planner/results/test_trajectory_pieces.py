"""What a sampled Trajectory carries besides its samples (planner/trajectory.py, planner/piecewise.py):
the explicit pieces a reader rebuilds the same function from, the column labels and units, and
the sample times at the edge of their tolerance.

The motion is a polynomial that every representation reproduces exactly: q = t^3 - t (cubic, so
the cubic Hermite interpolant of (q, qd) is q itself), qd = 3 t^2 - 1, qdd = 6 t, tau = 2 + t
(linear, so linear interpolation is exact), on unequal intervals.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from planner.results.piecewise import PiecewisePolynomial
from planner.problem import bind
from planner.results.trajectory import CollocationTrajectory, PiecewiseTrajectory, sample, sample_times
from tests.planner.support import local_coeffs

BREAKS = np.array([0.0, 0.25, 0.6, 1.0])
Q, QD, QDD, TAU = [[0, -1, 0, 1]], [[-1, 0, 3]], [[0, 6]], [[2, 1]]
TIMES = np.random.default_rng(3).uniform(0.0, 1.0, 200)


def _exact(t):
    t = np.asarray(t, dtype=float)[:, None]
    return t**3 - t, 3 * t**2 - 1, 6 * t, 2 + t


def _collocation(second_order: bool = True) -> CollocationTrajectory:
    qp = PiecewisePolynomial(BREAKS, local_coeffs(Q, BREAKS))
    # a first-order trajectory's qd is its state's derivative: hand it a wrong qd polynomial to prove it
    qdp = PiecewisePolynomial(BREAKS, local_coeffs(QD if second_order else [[5.0]], BREAKS))
    return CollocationTrajectory(1.0, BREAKS, "test scheme", qp, qdp, PiecewisePolynomial(BREAKS, local_coeffs(TAU, BREAKS)),
                                 second_order=second_order)


def _assert_exact(values, t, which=(0, 1, 2, 3)):
    for k in which:
        assert np.max(np.abs(values[k] - _exact(t)[k])) < 1e-12, k


def test_the_samples_of_a_collocation_trajectory_carry_its_own_polynomials():
    """sample() of a collocation trajectory keeps the scheme's polynomials as the pieces (q, qd and
    tau as they are, qdd the derivative of qd's), and those pieces evaluate to the motion at any
    time.  Rules out pieces rebuilt from the samples instead, or missing, or a piece left out."""
    fn = _collocation()
    traj = sample(fn, 0.1)
    p = traj.pieces
    assert p is not None and p.source == "the scheme's own polynomials (test scheme)"
    assert np.array_equal(p.breaks, BREAKS) and np.array_equal(p.q, fn.q_poly.coeffs)
    assert np.array_equal(p.qd, fn.qd_poly.coeffs) and np.array_equal(p.tau, fn.tau_poly.coeffs)
    _assert_exact(PiecewiseTrajectory(p).evaluate(TIMES), TIMES)


def test_a_first_order_trajectorys_pieces_differentiate_its_state():
    """A first-order (ODE) trajectory's velocity is its state polynomial's derivative, whatever its
    qd polynomial holds: the pieces give 3 t^2 - 1 and 6 t, as evaluate does.  Rules out the qd
    polynomial exported for a first-order trajectory."""
    fn = _collocation(second_order=False)
    pieces = sample(fn, 0.1).pieces
    _assert_exact(fn.evaluate(TIMES), TIMES, which=(0, 1, 2))
    _assert_exact(PiecewiseTrajectory(pieces).evaluate(TIMES), TIMES, which=(0, 1, 2))


@pytest.mark.parametrize("dt", [0.25, 0.3, 1.5])
def test_samples_of_a_function_without_pieces_get_hermite_and_linear_pieces_through_them(dt):
    """A time function with no polynomials of its own, sampled every dt (a multiple of T, not one,
    and longer than T: just the two ends): the pieces through the samples are cubic Hermite for q
    and qd, linear for qdd and tau, so they reproduce this motion exactly everywhere.  Rules out no
    pieces for two samples, pieces built from the wrong samples, and wrong Hermite or linear
    coefficients."""
    fn = _collocation()
    bare = SimpleNamespace(final_time=1.0, breakpoints=BREAKS, interpolation="bare", evaluate=fn.evaluate)
    traj = sample(bare, dt)
    assert traj.pieces is not None and traj.pieces.source.startswith("samples")
    assert np.array_equal(traj.pieces.breaks, traj.t)
    _assert_exact(PiecewiseTrajectory(traj.pieces).evaluate(TIMES), TIMES)


def test_samples_carry_the_models_joint_and_actuator_names_and_si_units():
    """The cart-pole's columns: a prismatic cart (m, m/s, m/s^2) and a revolute pole (rad, ...),
    one actuator (N) on the cart.  Rules out labels dropped or units not per joint kind."""
    model = bind({"model": {"name": "cartpole"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
                  "final": {"q": [0.1, 0.1], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0}}).model
    fn = CollocationTrajectory(1.0, BREAKS, "test", *(PiecewisePolynomial(BREAKS, np.zeros((3, 1, n))) for n in (2, 2, 1)))
    traj = sample(fn, 0.5, model=model)
    assert traj.joint_names == ["cart", "pole"] and traj.actuator_names == ["cart"]
    assert traj.units == {"t": "s", "q": ["m", "rad"], "qd": ["m/s", "rad/s"], "qdd": ["m/s^2", "rad/s^2"],
                          "tau": ["N"]}


def test_a_piecewise_polynomials_derivative_is_one_degree_lower_and_exact():
    """d/dt of the cubic q is 3 t^2 - 1 (3 coefficients), of the linear tau the constant 1 (1
    coefficient), of a constant the zero polynomial (1 coefficient), on the same breaks.  Rules out
    wrong derivative factors, a linear polynomial's derivative taken as 0, and a degree-0
    derivative with no or two coefficients."""
    q = PiecewisePolynomial(BREAKS, local_coeffs(Q, BREAKS)).derivative()
    assert q.coeffs.shape == (3, 3, 1) and np.array_equal(q.breaks, BREAKS)
    assert np.max(np.abs(q(TIMES) - _exact(TIMES)[1])) < 1e-12
    tau = PiecewisePolynomial(BREAKS, local_coeffs(TAU, BREAKS)).derivative()
    assert tau.coeffs.shape == (3, 1, 1) and np.allclose(tau(TIMES), 1.0, atol=1e-12)
    zero = PiecewisePolynomial(BREAKS, np.full((3, 1, 1), 4.0)).derivative()
    assert zero.coeffs.shape == (3, 1, 1) and np.all(zero(TIMES) == 0.0)


@pytest.mark.parametrize("T, dt, expected", [
    (1.0 + 1.5e-9, 0.5, [0.0, 0.5, 1.0, 1.0 + 1.5e-9]),  # 1.5e-9 s past a multiple: T is a sample of its own
    (1.0 + 0.5e-9, 0.5, [0.0, 0.5, 1.0 + 0.5e-9]),       # within 1e-9 s: the multiple is moved to T
    (1e5 + 5e-6, 1000.0, list(np.arange(100) * 1000.0) + [1e5 + 5e-6]),  # within 1e-9 T (1e-4 s) of 1e5
])
def test_the_last_sample_is_t_and_a_multiple_of_dt_within_1e_9_relative_of_it_is_merged(T, dt, expected):
    """The tolerance for "T is a multiple of dt" is 1e-9 * max(1, T) seconds.  Rules out a
    tolerance of 2e-9 below T = 2 and one that shrinks with T (1e-9 / T)."""
    t = sample_times(T, dt)
    assert t.tolist() == expected


def test_a_state_without_a_unit_keeps_its_rates_without_one():
    """An ODE model's states carry no unit, so neither do their rates: "" (not "/s" or a
    placeholder).  Rules out a unit invented for a unitless state's derivatives."""
    from planner.dynamics import list_models, register_ode_model

    if "decay_ode" not in list_models():
        register_ode_model("decay_ode", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0})
    model = bind({"model": {"name": "decay_ode"}, "initial": {"q": [1.0]}, "final": {"q": [0.0]},
                  "horizon": {"T": 1.0}, "cost": {"effort": 1.0}}).model
    fn = CollocationTrajectory(1.0, BREAKS, "test", *(PiecewisePolynomial(BREAKS, np.zeros((3, 1, 1))) for _ in range(3)),
                               second_order=False)
    traj = sample(fn, 0.5, model=model)
    assert traj.joint_names == ["x0"] and traj.actuator_names == ["u0"]
    assert traj.units == {"t": "s", "q": [""], "qd": [""], "qdd": [""], "tau": [""]}
