"""Cost terms by name: LQR against Riccati, L1 effort, minimum jerk, custom model terms, bad values, schema."""

from pathlib import Path

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import planner
from planner.terms.costs import register_model_cost
from planner.dynamics import list_models, register_ode_model
from planner.errors import ProblemError
from planner.results.solution import Status

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


def _riccati_p0(A, B, Q, R, S, T):
    """P(0) of -P' = A'P + PA - P B R^-1 B' P + Q, P(T) = S (tight-tolerance backward integration)."""
    n = A.shape[0]

    def rhs(_t, p):
        P = p.reshape(n, n)
        return -(A.T @ P + P @ A - P @ B @ np.linalg.solve(R, B.T) @ P + Q).ravel()

    out = solve_ivp(rhs, (T, 0.0), S.ravel(), method="DOP853", rtol=1e-12, atol=1e-13)
    return out.y[:, -1].reshape(n, n)


def _ensure_ode(name, f, **kw):
    if name not in list_models():
        register_ode_model(name, f, **kw)


def test_lqr_with_a_terminal_weight_equals_the_riccati_cost_to_1e_6():
    """Double integrator, J = int x'Qx + r u^2 + x(T)'S x(T) (problems/point_mass_lqr.toml): J* = x0' P(0) x0."""
    sol = planner.solve(planner.load_problem(PROBLEMS / "point_mass_lqr.toml"))
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    A, B = np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])
    Q, R, S = np.diag([2.0, 0.5]), np.array([[0.5]]), np.diag([10.0, 1.0])
    P0 = _riccati_p0(A, B, Q, R, S, 2.0)
    x0 = np.array([1.0, 0.0])
    assert sol.objective == pytest.approx(x0 @ P0 @ x0, rel=1e-6)
    u0 = -np.linalg.solve(R, B.T @ P0 @ x0)  # the optimal feedback at t = 0
    assert sol.trajectory.tau[0] == pytest.approx(u0, rel=1e-6)


def test_explicit_ode_lqr_with_state_and_final_targets_equals_the_scalar_riccati_cost():
    """x' = -a x + u, J = int q x^2 + u^2 dt + s x(T)^2: the scalar Riccati cost x0 p(0) x0 (a state
    weight on an explicit-ODE model, which the five older terms could not express)."""
    _ensure_ode("terms_decay", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 0.5})
    q, s, T, x0 = 3.0, 4.0, 1.5, 2.0
    sol = planner.solve({
        "model": {"name": "terms_decay"}, "initial": {"q": [x0]}, "horizon": {"T": T},
        "cost": {"effort": 1.0, "state": {"weight": q}, "final_state": {"weight": [s]}},
        "transcription": {"method": "radau", "degree": 5, "N": 10}, "solver": {"tol": 1e-12}})
    assert sol.status == Status.OPTIMAL
    P0 = _riccati_p0(np.array([[-0.5]]), np.array([[1.0]]), np.array([[q]]), np.array([[1.0]]), np.array([[s]]), T)
    assert sol.objective == pytest.approx(x0 * P0[0, 0] * x0, rel=1e-6)


def test_final_state_target_is_a_parameter_and_the_optimum_is_the_gramian_one():
    """min int u^2 + w |x(T) - (r, 0)|^2 from rest: x(T) = w (W^-1 + w I)^-1 (r, 0), W the
    controllability Gramian; a new target reuses the compiled NLP."""
    base = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "horizon": {"T": 1.0},
            "cost": {"effort": 1.0, "final_state": {"weight": 100.0, "target": [0.2, 0.0]}},
            "transcription": {"N": 12, "method": "radau", "degree": 3}, "solver": {"tol": 1e-12}}
    planner.solve(base)
    base["cost"]["final_state"]["target"] = [0.5, 0.0]
    sol = planner.solve(base)
    assert sol.stats.cache_hit
    w, r, T = 100.0, 0.5, 1.0
    W = np.array([[T**3 / 3, T**2 / 2], [T**2 / 2, T]])
    z = w * np.linalg.solve(np.linalg.inv(W) + w * np.eye(2), [r, 0.0])
    assert [sol.trajectory.q[-1, 0], sol.trajectory.qd[-1, 0]] == pytest.approx(z, rel=1e-6)


def test_l1_effort_of_the_minimum_fuel_double_integrator_is_1():
    """|u| <= 1, 1 m in T = 2.5 s: bang (0.5 s) - coast - bang (0.5 s), int |u| = 1 (switches on mesh points)."""
    sol = planner.solve({
        "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 2.5}, "limits": {"tau_max": [1.0]}, "cost": {"effort_l1": 1.0},
        "transcription": {"method": "radau", "degree": 3, "N": 10}, "solver": {"tol": 1e-10}})
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert sol.objective == pytest.approx(1.0, rel=1e-6)
    tr = sol.trajectory
    assert np.trapezoid(np.abs(tr.tau[:, 0]), tr.t) == pytest.approx(1.0, abs=2e-2)


def test_minimum_jerk_cost_matches_the_optimal_quintic():
    """min int jerk^2, rest to rest over d = 1 m in T = 1 s with free end accelerations: the optimum is
    the quintic with q, qd fixed at both ends minimizing the same integral (solved here exactly)."""
    sol = planner.solve({
        "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 1.0}, "cost": {"jerk": 1.0}, "transcription": {"method": "hermite_simpson", "N": 40},
        "solver": {"tol": 1e-12}})
    assert sol.status == Status.OPTIMAL
    # quintic q(s) = sum c_k s^k: c0 = c1 = 0, and q(1) = 1, q'(1) = 0 leave c2, c3 free after elimination
    s = np.linspace(0, 1, 20001)

    def jerk_cost(c2, c3):
        # solve c4, c5 from q(1) = 1 and q'(1) = 0
        A = np.array([[1.0, 1.0], [4.0, 5.0]])
        c4, c5 = np.linalg.solve(A, [1.0 - c2 - c3, -2 * c2 - 3 * c3])
        j = 6 * c3 + 24 * c4 * s + 60 * c5 * s**2
        return np.trapezoid(j**2, s)

    from scipy.optimize import minimize
    best = minimize(lambda c: jerk_cost(*c), [3.0, -2.0], method="Nelder-Mead",
                    options={"xatol": 1e-10, "fatol": 1e-12, "maxiter": 4000})
    assert sol.objective == pytest.approx(best.fun, rel=1e-3)


def test_custom_running_and_terminal_costs_equal_the_named_terms():
    """A model's custom u^2 integral and (x(T) - 1)^2 terminal cost give the named terms' optimum;
    cost.custom.<name> = 0 switches one off."""
    name = "terms_decay_custom"
    if name not in list_models():
        register_ode_model(name, lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 0.5})
        register_model_cost(name, "u_squared", running=lambda t, x, u, p: ca.sumsqr(u))
        register_model_cost(name, "miss", terminal=lambda T, x, p: (x[0] - 1.0) ** 2, weight=5.0)
    common = {"initial": {"q": [0.0]}, "horizon": {"T": 1.0}, "transcription": {"method": "radau", "degree": 4, "N": 8},
              "solver": {"tol": 1e-12}}
    custom = planner.solve({"model": {"name": name}, **common})
    named = planner.solve({"model": {"name": "terms_decay_custom"}, **common,
                           "cost": {"custom": {"u_squared": 0.0, "miss": 0.0}, "effort": 1.0,
                                    "final_state": {"weight": 5.0, "target": [1.0]}}})
    assert custom.status == named.status == Status.OPTIMAL
    assert custom.objective == pytest.approx(named.objective, rel=1e-9)
    assert custom.trajectory.q[-1, 0] == pytest.approx(named.trajectory.q[-1, 0], rel=1e-8)


def test_maximized_final_position_is_the_bang_bang_reach_of_a_quarter_metre():
    """problems/point_mass_max_reach.toml: |u| <= 1 for 1 s, rest at the end: q(T) = 1/4 (switch at 0.5 s)."""
    sol = planner.solve(planner.load_problem(PROBLEMS / "point_mass_max_reach.toml"))
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert sol.trajectory.q[-1, 0] == pytest.approx(0.25, rel=1e-7)
    assert sol.objective == pytest.approx(-0.25, rel=1e-7)  # sense = "max" minimizes -q(T)


def test_negative_time_weight_maximizes_the_duration_within_its_bounds():
    """time is linear, so time = -1 is allowed: the longest horizon wins."""
    sol = planner.solve({"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
                         "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T_min": 1.0, "T_max": 3.0},
                         "limits": {"tau_max": [1.0]}, "cost": {"time": -1.0, "effort": 0.01},
                         "transcription": {"N": 10}})
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(3.0, rel=1e-6)


BASE = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
        "horizon": {"T": 1.0}}


@pytest.mark.parametrize("cost, field, words", [
    ({"effort": -1.0}, "cost.effort", "squared"),
    ({"jerk": -0.1}, "cost.jerk", "squared"),
    ({"effort_l1": -1.0}, "cost.effort_l1", ">= 0"),
    ({"state": {"weight": [1.0, -2.0]}}, "cost.state.weight", "entry 1"),
    ({"final_state": {"weight": -1.0}}, "cost.final_state.weight", "negative"),
    ({"final_state": {"target": [1.0]}}, "cost.final_state.target", "expected 2 values"),
    ({"state": {"weight": [1.0, 2.0, 3.0]}}, "cost.state.weight", "expected 2 values"),
    ({"final_value": {"component": "q[3]"}}, "cost.final_value.component", "unknown state component"),
    ({"final_value": {"component": "q[0]", "sense": "up"}}, "cost.final_value.sense", ""),
    ({"final_value": {"sense": "max"}}, "cost.final_value.component", "required"),
    ({"final_state": {"weight": 1.0, "targte": [0, 0]}}, "cost.final_state.targte", "unknown field"),
    ({"custom": {"nope": 1.0}}, "cost.custom.nope", "no custom cost"),
    ({"final_value": {"component": "q[0]", "weight": float("inf")}}, "cost.final_value.weight", "finite"),
    ({"state": {"target": [0.0, "x"]}}, "cost.state.target[1]", ""),
])
def test_bad_cost_values_name_their_field(cost, field, words):
    with pytest.raises(ProblemError) as err:
        planner.solve({**BASE, "cost": cost})
    assert err.value.field == field
    assert words in err.value.reason


def test_ruckig_refuses_a_terminal_objective():
    pr = {**BASE, "method": "ruckig", "limits": {"qd_max": [1.0], "qdd_max": [1.0]},
          "cost": {"final_value": {"component": "q[0]", "sense": "max"}}}
    pr.pop("horizon")
    with pytest.raises(ProblemError) as err:
        planner.solve(pr)
    assert err.value.field == "cost.final_value"


def test_json_schema_shows_the_new_cost_fields():
    schema = planner.problem_json_schema()
    text = str(schema)
    cost = schema["$defs"]["Cost"]["properties"]
    for name in ("effort", "time", "jerk", "effort_l1", "state", "final_state", "final_value", "custom"):
        assert name in cost, name
    assert {"component", "sense", "weight"} <= set(schema["$defs"]["FinalValue"]["properties"])
    assert set(schema["$defs"]["FinalValue"]["properties"]["sense"]["enum"]) == {"max", "min"}
    assert {"weight", "target"} <= set(schema["$defs"]["FinalState"]["properties"])
    assert "maximize" in text
