"""The gains against an independent computation: finite-difference Jacobians of the model's forward
dynamics, SciPy's backward Riccati integration and SciPy's algebraic Riccati solver."""

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from planner.problem import bind
from tests.planner.feedback.support import fd_jacobians, reference_gains


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_gains_match_a_fine_backward_riccati_integration_on_finite_difference_jacobians(name, request):
    problem, sol = request.getfixturevalue(name)
    assert sol.ok and sol.gains is not None
    model = bind(problem).model
    g = sol.gains
    params = np.asarray(model.param_values, dtype=float)
    times, K_ref = reference_gains(sol, model.f_ode, params, np.diag(g.Q), np.diag(g.R), np.asarray(g.Qf))
    K = sol.gain(times)
    assert K.shape == K_ref.shape == (len(times), model.nu, model.nx)
    assert np.max(np.abs(K - K_ref)) <= 1e-6 * np.max(np.abs(K_ref))
    assert g.fit_error <= 1e-7  # the polynomials between their nodes (1e-9 is the aim; a note says when missed)
    # the sampled gains are the polynomials at the trajectory's times
    np.testing.assert_allclose(np.asarray(g.K), sol.gain(np.asarray(sol.trajectory.t)), rtol=0, atol=1e-12)
    assert np.asarray(g.K).shape == (len(sol.trajectory.t), model.nu, model.nx)


@pytest.mark.parametrize("name", ["acrobot", "cartpole"])
def test_the_final_weight_is_scipys_algebraic_riccati_solution_at_the_upright_goal(name, request):
    problem, sol = request.getfixturevalue(name)
    model = bind(problem).model
    g = sol.gains
    assert g.qf == "lqr"  # "auto": the goal is an equilibrium LQR stabilizes
    x_T = np.concatenate([problem["final"]["q"], problem["final"]["qd"]])
    u_eq = np.zeros(model.nu)  # upright at rest: no holding effort
    A, B = fd_jacobians(model.f_ode, x_T, u_eq, np.asarray(model.param_values, dtype=float))
    Q, R = np.diag(g.Q), np.diag(g.R)
    S = solve_continuous_are(A, B, Q, R)
    np.testing.assert_allclose(np.asarray(g.Qf), S, rtol=1e-6, atol=1e-6 * np.max(np.abs(S)))
    K_inf = np.linalg.solve(R, B.T @ S)
    np.testing.assert_allclose(np.asarray(g.tail_K), K_inf, rtol=1e-6, atol=1e-6 * np.max(np.abs(K_inf)))
    assert np.max(np.linalg.eigvals(A - B @ K_inf).real) < 0
    # the time-varying gain at T hands over to that stabilizer (the trajectory's final effort is ~0)
    np.testing.assert_allclose(sol.gain(sol.final_time), K_inf, rtol=0, atol=1e-4 * np.max(np.abs(K_inf)))


def test_weights_given_as_numbers_are_used_as_diagonals_and_qf_q_is_the_state_weight():
    from planner.feedback import lqr_gains
    from planner.problem.methods import get_method
    import planner
    from tests.planner.feedback.support import cartpole_problem

    problem = cartpole_problem(Q=2.0, R=[0.5], Qf="Q", check=False)
    sol = planner.solve(problem)
    assert sol.verification.closed_loop is None  # check = false: the gains unchecked
    g = sol.gains
    assert g.Q == [2.0] * 4 and g.R == [0.5] and g.qf == "Q"
    np.testing.assert_array_equal(np.asarray(g.Qf), 2.0 * np.eye(4))
    assert len(g.tail_K) == 0
    assert g.state_names == ["q_cart", "q_pole", "qd_cart", "qd_pole"] and g.input_names == ["cart"]
    bound = bind(problem)
    again = lqr_gains(bound, get_method(sol.method).rebuild(bound, sol), np.asarray(sol.trajectory.t))
    np.testing.assert_allclose(np.asarray(again.K), np.asarray(g.K), rtol=0, atol=1e-12)


def test_without_feedback_there_are_no_gains_and_gain_says_why():
    import planner
    from tests.planner.feedback.support import cartpole_problem

    problem = cartpole_problem()
    del problem["feedback"]
    sol = planner.solve(problem)
    assert sol.gains is None and sol.verification.closed_loop is None
    with pytest.raises(ValueError, match=r"\[feedback\]"):
        sol.gain(0.0)
