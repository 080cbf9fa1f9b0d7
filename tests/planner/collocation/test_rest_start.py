"""``initial_guess.start = "rest"``: the system held in its initial posture as the first start.

Checked against independent truth: the held efforts against the seed's closed-form gravity vector
G(theta); the optima against the straight line's (lower on a swing-up whose line the torque limit
does not allow, the same on a point-to-point motion and an ODE model); the answers verified.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

import planner
from planner.collocation.guess import linear_arrays
from planner.collocation.setup import make_setup, uses_coarse_start
from planner.errors import CollocateError
from planner.problem import bind, parse_problem

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


def _data(name: str, **changes) -> dict:
    data = planner.load_problem(PROBLEMS / f"{name}.toml").model_dump(mode="json", exclude_none=True)
    for key, value in changes.items():
        data[key] = value
    return data


def test_rest_arrays_hold_the_initial_posture_with_the_seed_gravity_torques():
    """arm2 (uniform 1 m rods: m = 1, a1 = 1, r01 = r12 = 0.5, g = 9.81) resting at q0 = (0.3, 0.4):
    every grid point at q0 with zero velocity and acceleration, and the efforts the seed's
    G(theta) = ((m1 r01 + m2 a1) g cos t1 + m2 r12 g cos(t1 + t2), m2 r12 g cos(t1 + t2))."""
    data = _data("arm2_p2p_effort", initial={"q": [0.3, 0.4], "qd": [0.0, 0.0]}, initial_guess={"start": "rest"})
    setup = make_setup(bind(parse_problem(data)))
    X, U, Z = linear_arrays(setup.bound, setup.nlp, rest=True)
    assert np.array_equal(X[:2], np.repeat([[0.3], [0.4]], X.shape[1], axis=1))
    assert not X[2:].any() and not Z.any()
    g, t1, t12 = 9.81, 0.3, 0.7
    G = np.array([(0.5 + 1.0) * g * math.cos(t1) + 0.5 * g * math.cos(t12), 0.5 * g * math.cos(t12)])
    np.testing.assert_allclose(U, np.repeat(G[:, None], U.shape[1], axis=1), rtol=1e-12, atol=1e-12)
    line_X, _, _ = linear_arrays(setup.bound, setup.nlp)
    assert not np.array_equal(line_X, X)  # the default is still the straight line


def test_rest_efforts_stop_at_the_limits():
    """A posture the actuators cannot hold: the held efforts are clipped to the torque limits."""
    data = _data("arm2_p2p_effort", initial={"q": [0.0, 0.0], "qd": [0.0, 0.0]}, initial_guess={"start": "rest"},
                 limits={"tau_max": [10.0, 10.0]})
    setup = make_setup(bind(parse_problem(data)))
    _, U, _ = linear_arrays(setup.bound, setup.nlp, rest=True)
    assert np.all(U[0] == 10.0)  # (1.5 + 0.5) * 9.81 = 19.6 N m needed at the shoulder
    assert np.allclose(U[1], 0.5 * 9.81)


def test_a_swing_up_from_rest_finds_a_lower_verified_optimum():
    """pendulum_mintime (|u| <= 3 against m g l = 9.81, free T): the straight line over the T guess
    asks for more than the limit, and its answer is the 28.204 swing (test_refine's reference);
    from rest the solve pumps to 25.660, verified, in fewer iterations."""
    line = planner.solve(_data("pendulum_mintime"))
    rest = planner.solve(_data("pendulum_mintime", initial_guess={"start": "rest"}))
    assert line.verification.passed and rest.verification.passed
    assert line.objective == pytest.approx(28.204, abs=1e-3)
    assert rest.objective == pytest.approx(25.660, abs=1e-3)
    assert rest.stats.iterations < line.stats.iterations
    assert "coarse start on N = 25" in rest.message  # the coarse start is kept, and starts from rest too


def test_a_point_to_point_motion_and_an_ode_model_reach_the_same_optimum_from_rest():
    for name in ("bryson_denham", "vanderpol"):
        line = planner.solve(_data(name))
        rest = planner.solve(_data(name, initial_guess={"start": "rest"}))
        assert line.verification.passed and rest.verification.passed, name
        assert rest.objective == pytest.approx(line.objective, rel=1e-5), name


def test_a_guess_trajectory_still_turns_the_coarse_start_off():
    with_guess = parse_problem(_data("pendulum_mintime", initial_guess={"t": [0.0, 1.0], "q": [[-1.57], [1.57]]}))
    assert not uses_coarse_start(with_guess)
    assert uses_coarse_start(parse_problem(_data("pendulum_mintime", initial_guess={"start": "rest"})))
    assert uses_coarse_start(parse_problem(_data("pendulum_mintime")))


@pytest.mark.parametrize("guess, field, words", [
    ({"start": "rest", "t": [0.0, 1.0], "q": [[0.0], [1.0]]}, "initial_guess", "without a guess trajectory"),
    ({"start": "rest", "T": 5.0}, "initial_guess", "without a guess trajectory"),
    ({"start": "upright"}, "initial_guess.start", "'line' or 'rest'"),
])
def test_bad_starts_name_the_field(guess, field, words):
    data = _data("pendulum_mintime", initial_guess=copy.deepcopy(guess))
    with pytest.raises(CollocateError) as err:
        planner.solve(data)
    assert err.value.field == field, str(err.value)
    assert words in str(err.value)
