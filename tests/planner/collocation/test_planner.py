"""The collocation planner against analytic optima, convergence orders and its own verification."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest

import planner
from planner.dynamics import register_ode_model, list_models
from planner.errors import CollocateError, ProblemError
from planner.nlp.compiled import CACHE
from planner.results.solution import Solution, Status
from planner.verify.saved import check_saved
from tests.planner.support import slow_iterations

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


@pytest.fixture
def without_between_knot_rows(monkeypatch):
    """Solve a problem with the NLP built without its between-knot limit rows (the proof that those
    rows bind): the schemes' Bernstein maps are replaced by the values at the points alone (control,
    acceleration) and by the interval's ends alone (state), and the compiled-NLP cache is cleared
    before and after so neither build leaks into another test."""
    from planner.transcription.base import Scheme

    state = Scheme.bernstein_of_state

    def ends_only(self):
        e, D = state(self)
        return e[[0, -1]], D[[0, -1]]

    def solve(problem):
        with monkeypatch.context() as m:
            m.setattr(Scheme, "bernstein_of_values", lambda self: np.eye(self.n_points))
            m.setattr(Scheme, "bernstein_of_state", ends_only)
            CACHE.clear()
            try:
                return planner.solve(problem)
            finally:
                CACHE.clear()

    return solve


def block_move(method="hermite_simpson", N=20, **extra):
    pr = {"name": "block", "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
          "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0},
          "transcription": {"method": method, "N": N}}
    pr.update(extra)
    return pr


# --- known optima ---------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["hermite_simpson", "radau"])
@pytest.mark.parametrize("dynamics", ["implicit", "explicit"])
def test_block_move_minimum_effort_is_12(method, dynamics):
    """x: 0 -> 1 at rest in 1 s, min integral u^2: u = 6 - 12 t, J = 12 (exact for cubic states)."""
    sol = planner.solve(block_move(method, transcription={"method": method, "N": 20, "dynamics": dynamics},
                                   solver={"tol": 1e-10}))
    assert sol.status == Status.OPTIMAL
    assert sol.objective == pytest.approx(12.0, abs=1e-8)
    tr = sol.trajectory
    assert np.allclose(tr.tau[:, 0], 6 - 12 * tr.t, atol=1e-6)
    assert np.allclose(tr.q[:, 0], 3 * tr.t**2 - 2 * tr.t**3, atol=1e-8)
    assert sol.verification.passed and sol.verification.final_state_error < 1e-8


def test_double_integrator_minimum_time_is_2():
    sol = planner.solve(planner.load_problem(PROBLEMS / "double_integrator_mintime.toml"))
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(2.0, abs=1e-6)
    assert sol.verification.passed
    assert sol.verification.limit_violations["tau_max"] == 0.0
    # bang-bang: +1 then -1, switching at T/2
    tr = sol.trajectory
    assert np.all(tr.tau[tr.t < 0.95, 0] > 1 - 1e-6) and np.all(tr.tau[tr.t > 1.05, 0] < -1 + 1e-6)


def _velocity_limited(N):
    return {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
            "horizon": {"T_min": 0.5, "T_max": 10.0, "T_guess": 3.0}, "limits": {"tau_max": [1.0], "qd_max": [0.5]},
            "cost": {"time": 1.0}, "transcription": {"method": "radau", "degree": 3, "N": N, "tol": "off"}, "solver": {"tol": 1e-10}}


def test_velocity_limited_minimum_time_is_trapezoidal_profile():
    """|u| <= 1, |qd| <= 0.5 over 1 m: accelerate 0.5 s, cruise 1.5 s, brake 0.5 s -> T = 2.5.

    At N = 20 both corners (0.5 s, 2 s) fall on knots, so the answer is exact."""
    sol = planner.solve(_velocity_limited(20))
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(2.5, abs=1e-6)
    assert sol.verification.passed and np.max(np.abs(sol.trajectory.qd)) <= 0.5 + 1e-6


def test_velocity_limit_holds_between_knots_where_it_binds(without_between_knot_rows):
    """At N = 17 the corners fall inside intervals.  Radau IIA-3 integrates this double integrator's
    knot values exactly (3-point Radau quadrature is exact for the cubic velocity), so the answer is
    a real motion with |qd| <= 0.5 everywhere and T >= 2.5 (it cannot beat the continuum optimum).

    Rules out the between-knot state rows being absent: built without them (the proof below) the
    returned velocity polynomial leaves |qd| <= 0.5 between the points."""
    sol = planner.solve(_velocity_limited(17))
    assert sol.status == Status.OPTIMAL
    assert sol.verification.limit_violations["qd_max"] == 0.0
    assert sol.final_time >= 2.5 - 1e-8
    broken = without_between_knot_rows(_velocity_limited(17))
    assert broken.status == Status.OPTIMAL and broken.verification.limit_violations["qd_max"] > 1e-3


def test_custom_ode_model_minimum_energy_has_closed_form():
    """xdot = -a x + u, x(0) = 1, x(T) = 0, min integral u^2: J* = 2a / (exp(2aT) - 1)."""
    if "decay_ode" not in list_models():
        register_ode_model("decay_ode", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0})
    a, T = 0.7, 1.5
    pr = {"model": {"name": "decay_ode", "params": {"a": a}}, "initial": {"q": [1.0]}, "final": {"q": [0.0]},
          "horizon": {"T": T}, "cost": {"effort": 1.0}, "transcription": {"method": "radau", "degree": 4, "N": 20},
          "solver": {"tol": 1e-12}}
    sol = planner.solve(pr)
    assert sol.status == Status.OPTIMAL
    assert sol.objective == pytest.approx(2 * a / (math.exp(2 * a * T) - 1), rel=1e-8)
    assert sol.verification.passed and sol.verification.final_state_error < 1e-7


# --- convergence orders -----------------------------------------------------------------------------

def _order(errors, Ns):
    return [math.log(errors[k] / errors[k + 1]) / math.log(Ns[k + 1] / Ns[k]) for k in range(len(errors) - 1)]


def test_convergence_orders_on_a_smooth_problem():
    """Objective error on the pendulum swing-down... a smooth fixed-time min-effort problem.

    Reference: Radau degree 5 on a fine mesh.  Trapezoidal converges at order 2, Hermite–Simpson
    at order 4 (measured orders are printed and asserted within a band).
    """
    base = {"model": {"name": "pendulum", "params": {"b": 0.1}}, "initial": {"q": [-1.5707963267948966], "qd": [0.0]},
            "final": {"q": [0.0], "qd": [0.0]}, "horizon": {"T": 2.0}, "cost": {"effort": 1.0},
            "solver": {"tol": 1e-13, "max_iter": 500}}
    ref = planner.solve(dict(base, transcription={"method": "radau", "degree": 5, "N": 80, "tol": "off"})).objective
    Ns = [10, 20, 40, 80]
    orders = {}
    for method, expected in (("trapezoidal", 2), ("hermite_simpson", 4)):
        errs = []
        for N in Ns:
            sol = planner.solve(dict(base, transcription={"method": method, "N": N, "tol": "off"}))
            assert sol.status == Status.OPTIMAL
            errs.append(abs(sol.objective - ref))
        orders[method] = _order(errs, Ns)
        print(method, "errors", errs, "orders", orders[method])
        assert all(expected - 0.3 < o < expected + 0.6 for o in orders[method][:2]), orders
    # the state error of the simulated answer falls with N as well
    fse = [planner.solve(dict(base, transcription={"method": "hermite_simpson", "N": N, "tol": "off"})).verification.final_state_error
           for N in (10, 20, 40)]
    assert fse[0] > fse[1] > fse[2]


def test_two_schemes_converge_to_the_same_optimum():
    pr = planner.load_problem(PROBLEMS / "cartpole_swingup.toml")
    objs = {}
    for method, N in (("hermite_simpson", 100), ("radau", 60)):
        p = pr.model_copy(deep=True)
        p.transcription.method = method
        p.transcription.N = N
        sol = planner.solve(p)
        assert sol.ok
        objs[method] = sol.objective
    assert objs["hermite_simpson"] == pytest.approx(objs["radau"], rel=2e-3)


# --- every shipped problem -----------------------------------------------------------------------

# Shipped problems whose mesh is too coarse for the default defect tolerance (relative dynamics
# defect between collocation points, measured): they fail `passed` honestly.  Remove an entry when
# it passes: the test then fails on it.  (The four that were listed set transcription.tol = 1e-3
# now and pass after mesh refinement.)
TOO_COARSE: dict[str, float] = {}


@pytest.mark.parametrize("path", sorted(PROBLEMS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_problem_file_solves_and_passes_verification(path):
    """Every shipped problem solves, holds every limit on the dense grid and, except the listed
    too-coarse meshes, meets the defect tolerance.  Rules out a `passed` that ignores the defect
    (the listed ones must fail, and only by their defect)."""
    problem = planner.load_problem(path)
    sol = planner.solve(problem)
    assert sol.status == Status.OPTIMAL, sol.message
    v = sol.verification
    assert v.max_limit_violation == 0.0
    if path.stem in TOO_COARSE:
        assert not v.passed and v.max_relative_defect > v.defect_tol
        assert v.max_relative_defect == pytest.approx(TOO_COARSE[path.stem], rel=0.1)
        assert any("refine the mesh" in n for n in v.notes), v.notes
    else:
        assert v.passed, v.notes
    tr = sol.trajectory
    assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(sol.final_time)
    assert np.allclose(np.diff(tr.t)[:-1], problem.output.dt)
    assert tr.q.shape[0] == tr.qd.shape[0] == tr.qdd.shape[0] == tr.tau.shape[0] == len(tr.t)
    # the returned trajectory starts and ends where the problem says
    for side, k in (("initial", 0), ("final", -1)):
        b = getattr(problem, side)
        for name, arr in (("q", tr.q), ("qd", tr.qd)):
            want = getattr(b, name)
            if want is not None:
                fixed = [i for i, w in enumerate(want) if isinstance(w, (int, float))]
                assert np.allclose(arr[k, fixed], [want[i] for i in fixed], atol=1e-6), (side, name)


# --- limits and costs against analytic optima ----------------------------------------------------

def _rest_to_rest(limits, N=20, **extra):
    pr = {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
          "horizon": {"T_min": 0.5, "T_max": 10.0, "T_guess": 3.0}, "limits": limits, "cost": {"time": 1.0},
          "transcription": {"method": "radau", "degree": 3, "N": N}, "solver": {"tol": 1e-10}}
    pr.update(extra)
    return pr


def test_asymmetric_torque_limits_give_the_asymmetric_bang_bang_time():
    """u in [-0.25, 1], 1 m rest to rest: accelerate t1 at 1, brake 4 t1 at 0.25, so
    2.5 t1^2 = 1 and T = 5 t1 = sqrt(10).  The switch at T/5 falls on knot 4 of N = 20, where
    Radau's per-interval controls may jump: exact.
    Rules out tau_min ignored (symmetric: T = 2) or min and max swapped."""
    sol = planner.solve(_rest_to_rest({"tau_max": [1.0], "tau_min": [-0.25]}))
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(math.sqrt(10.0), abs=1e-6)
    tr = sol.trajectory
    assert np.min(tr.tau) == pytest.approx(-0.25, abs=1e-6) and np.max(tr.tau) == pytest.approx(1.0, abs=1e-6)


def test_acceleration_limit_alone_gives_the_bang_bang_time():
    """|qdd| <= 0.5 (torque unbounded), 1 m rest to rest: T = 2 sqrt(1 / 0.5) = 2 sqrt(2), with the
    switch at T/2 on a knot (N = 20, Radau: the acceleration may jump there).  Rules out qdd_max not reaching the NLP."""
    sol = planner.solve(_rest_to_rest({"qdd_max": [0.5]}))
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(2 * math.sqrt(2.0), abs=1e-6)
    assert sol.verification.limit_violations["qdd_max"] == 0.0
    assert np.max(np.abs(sol.trajectory.qdd)) == pytest.approx(0.5, abs=1e-6)


def test_velocity_cost_with_effort_matches_the_euler_lagrange_optimum():
    """min int u^2 + w qd^2 with u = m qdd, m = 2: the optimum solves x'''' = (w / m^2) x'', so
    x = A + B t + C cosh(k t) + D sinh(k t) with k = sqrt(w) / m; the four boundary conditions fix
    it and J follows by quadrature of the exact solution.  Rules out the velocity term integrating
    anything but |qd|^2 (or being dropped)."""
    from scipy.integrate import quad
    m, w = 2.0, 9.0
    k = math.sqrt(w) / m
    basis = lambda t: np.array([1.0, t, math.cosh(k * t), math.sinh(k * t)])
    dbasis = lambda t: np.array([0.0, 1.0, k * math.sinh(k * t), k * math.cosh(k * t)])
    ddbasis = lambda t: np.array([0.0, 0.0, k * k * math.cosh(k * t), k * k * math.sinh(k * t)])
    coef = np.linalg.solve(np.array([basis(0.0), dbasis(0.0), basis(1.0), dbasis(1.0)]), [0.0, 0.0, 1.0, 0.0])
    J = quad(lambda t: (m * ddbasis(t) @ coef) ** 2 + w * (dbasis(t) @ coef) ** 2, 0.0, 1.0, epsabs=1e-13)[0]
    pr = block_move("radau", model={"name": "point_mass", "params": {"m": m}}, cost={"effort": 1.0, "velocity": w},
                    transcription={"method": "radau", "degree": 4, "N": 20}, solver={"tol": 1e-12})
    sol = planner.solve(pr)
    assert sol.status == Status.OPTIMAL
    assert sol.objective == pytest.approx(J, rel=1e-9)
    assert J > 12 * m**2  # the velocity term costs something (the effort-only optimum is 12 m^2)


def test_acceleration_cost_is_the_integral_of_qdd_squared_not_of_effort():
    """m = 2: int qdd^2 has the block move's optimum 12, int tau^2 = m^2 int qdd^2 has 48.
    Rules out the acceleration term reading the effort (or the other way round)."""
    acc = planner.solve(block_move(model={"name": "point_mass", "params": {"m": 2.0}},
                                   cost={"acceleration": 1.0}, solver={"tol": 1e-10}))
    eff = planner.solve(block_move(model={"name": "point_mass", "params": {"m": 2.0}},
                                   cost={"effort": 1.0}, solver={"tol": 1e-10}))
    assert acc.objective == pytest.approx(12.0, abs=1e-8)
    assert eff.objective == pytest.approx(48.0, abs=1e-7)


# --- failures are answers ------------------------------------------------------------------------

def test_infeasible_problem_is_reported_as_infeasible():
    """|u| <= 4 < m g l: the pendulum cannot stay near horizontal (q in [-0.1, 0.1]) for 2 s."""
    pr = {"name": "cannot_hold", "model": {"name": "pendulum"}, "initial": {"q": [0.0], "qd": [0.0]},
          "final": {"q": [0.0], "qd": [0.0]}, "horizon": {"T": 2.0},
          "limits": {"tau_max": [4.0], "q_min": [-0.1], "q_max": [0.1]}, "cost": {"effort": 1.0},
          "transcription": {"N": 40}, "solver": {"max_wall_time": 20.0}}
    sol = planner.solve(pr)
    assert sol.status == Status.INFEASIBLE
    assert "infeasible" in sol.message
    assert not sol.verification.passed
    assert isinstance(Solution.from_json(sol.to_json()), Solution)


def test_max_wall_time_is_honoured(monkeypatch):
    """The swing-up at N = 400 needs hundreds of IPOPT iterations, each made to last 20 ms here
    (:func:`tests.planner.support.slow_iterations`): at least seconds on any machine, so a 0.6 s
    budget ends the solve as a timeout (not as max_iterations or an error) and its answer does
    not pass.  No timing is asserted: the load on the machine decides how far 0.6 s gets (on a
    busy one, not past the build)."""
    slow_iterations(monkeypatch)
    pr = planner.load_problem(PROBLEMS / "pendulum_swingup.toml")
    pr.transcription.N = 400
    pr.transcription.coarse_start = "off"
    pr.solver.max_wall_time = 0.6
    sol = planner.solve(pr)
    assert sol.status == Status.TIMEOUT
    assert "max_wall_time" in sol.message
    assert not sol.verification.passed


def test_max_iterations_status():
    pr = planner.load_problem(PROBLEMS / "pendulum_mintime.toml")
    pr.solver.max_iter = 3
    sol = planner.solve(pr)
    assert sol.status == Status.MAX_ITERATIONS and sol.trajectory is not None and not sol.ok


def test_robustness_sweep_of_final_time_guesses():
    """Pendulum (m = l = 1, b = 0.1, |u| <= 3), free T in [1, 10], cost u^2 + T, N = 100."""
    pr = planner.load_problem(PROBLEMS / "pendulum_mintime.toml")
    finals = []
    for guess in range(2, 11):
        p = pr.model_copy(deep=True)
        p.horizon.T_guess = float(guess)
        sol = planner.solve(p)
        assert sol.status == Status.OPTIMAL, (guess, sol.message)
        assert sol.verification.passed
        finals.append((sol.final_time, sol.objective))
    T = [f[0] for f in finals]
    J = [f[1] for f in finals]
    assert max(T) - min(T) < 1e-4 and max(J) - min(J) < 1e-4  # the same optimum from every guess


# --- caching, warm starts, reuse ---------------------------------------------------------------

def test_repeat_solve_hits_the_cache_and_numbers_enter_as_parameters():
    CACHE.clear()
    pr = planner.load_problem(PROBLEMS / "cartpole_swingup.toml")
    first = planner.solve(pr)
    assert not first.stats.cache_hit and first.stats.build_time > 0
    p2 = pr.model_copy(deep=True)
    p2.final.q = [0.5, 1.5707963267948966]          # new boundary values
    p2.limits.tau_max = [25.0]                       # new limits
    p2.model.params["m_pole"] = 0.4                  # new model parameters
    p2.cost.effort = 2.0                             # new weights
    second = planner.solve(p2)
    assert second.stats.cache_hit and second.stats.build_time == 0.0
    assert second.ok and second.trajectory.q[-1, 0] == pytest.approx(0.5, abs=1e-8)
    assert second.objective != pytest.approx(first.objective)


def test_warm_start_from_a_neighbour_takes_fewer_iterations():
    pr = planner.load_problem(PROBLEMS / "acrobot_swingup.toml")
    cold = planner.solve(pr)
    p2 = pr.model_copy(deep=True)
    p2.limits.tau_max = [10.5]
    warm = planner.solve(p2, warm_start=cold)
    fresh = planner.solve(p2)
    assert warm.ok and fresh.ok
    assert warm.stats.iterations < fresh.stats.iterations


def test_initial_guess_trajectory_from_a_previous_solution():
    """A nonlinear problem (the arm) needs several iterations from the default guess; from its own
    answer as the guess it needs fewer, and reaches the same optimum.  (The block move, a QP,
    converges in one iteration from anywhere, so it cannot show the guess is used.)"""
    pr = planner.load_problem(PROBLEMS / "arm2_p2p_effort.toml")
    pr.transcription.N = 20
    first = planner.solve(pr)
    assert first.ok and first.stats.iterations > 3
    tr = first.trajectory
    p2 = pr.model_copy(deep=True)
    p2.initial_guess = planner.problem.InitialGuess(t=tr.t.tolist(), q=tr.q.tolist(), qd=tr.qd.tolist(),
                                                    tau=tr.tau.tolist())
    sol = planner.solve(p2)
    assert sol.ok and sol.stats.iterations < first.stats.iterations
    assert sol.objective == pytest.approx(first.objective, rel=1e-8)


def test_saved_solution_rebuilds_the_returned_trajectory_exactly():
    """The re-check of a saved file rebuilds the scheme's own polynomials from the knots: they pass
    through every saved knot value (the raw decision values, not computed by verification) and
    every saved sample, so re-checking judges the trajectory that was returned."""
    from planner.verify.saved import rebuilt_time_function
    sol = planner.solve(planner.load_problem(PROBLEMS / "arm2_p2p_effort.toml"))
    saved = Solution.from_json(sol.to_json())
    bound = planner.problem.bind(saved.spec)
    fn = rebuilt_time_function(bound, saved)
    assert fn is not None
    kn = saved.knots
    q, qd, _, tau = fn.evaluate(np.asarray(kn.t))
    for mine, knot in ((q, kn.q), (qd, kn.qd), (tau, kn.tau)):
        assert np.max(np.abs(mine - knot)) < 1e-9 * max(1.0, float(np.max(np.abs(knot))))
    again = check_saved(saved)
    assert again.passed and again.max_relative_defect < again.defect_tol


def _bang_bang(N):
    return {"model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [1.0], "qd": [0.0]},
            "horizon": {"T_min": 0.5, "T_max": 10.0}, "limits": {"tau_max": [1.0]}, "cost": {"time": 1.0},
            "transcription": {"method": "hermite_simpson", "N": N, "tol": "off"}, "solver": {"tol": 1e-10}}


def test_limits_hold_between_knots_for_bang_bang_controls(without_between_knot_rows):
    """Minimum time, |u| <= 1, 1 m rest to rest (continuum T = 2, switch at 1 s), N = 16.

    Hermite–Simpson is exact for the double integrator at its knots (qdd is the quadratic control,
    Simpson's rule integrates the cubic velocity), and the Bernstein rows keep the quadratic
    control within |u| <= 1 everywhere, so the answer is a real motion: T >= 2, converging at
    O(h^2) (the switching interval loses a fraction of h).

    Rules out missing between-knot torque rows: built without them (the proof) the same problem
    returns T = 2 with the switching interval's quadratic overshooting |u| <= 1 by 1/8."""
    sol = planner.solve(_bang_bang(16))
    assert sol.ok and sol.verification.limit_violations["tau_max"] == 0.0 and sol.verification.passed
    assert np.max(np.abs(sol.trajectory.tau)) <= 1 + 1e-6
    finer = planner.solve(_bang_bang(32))
    err16, err32 = sol.final_time - 2.0, finer.final_time - 2.0
    assert err16 > 0 and err32 > 0               # never below the true optimum
    assert err32 < err16 / 3                     # order >= log2(3) = 1.6 (measured: 2)
    broken = without_between_knot_rows(_bang_bang(16))
    assert broken.ok and broken.final_time == pytest.approx(2.0, abs=1e-6)
    assert broken.verification.limit_violations["tau_max"] == pytest.approx(0.125, abs=1e-3)


def test_implicit_and_explicit_dynamics_agree():
    pr = planner.load_problem(PROBLEMS / "arm2_p2p_effort.toml")
    out = {}
    for form in ("implicit", "explicit"):
        p = pr.model_copy(deep=True)
        p.transcription.dynamics = form
        out[form] = planner.solve(p)
        assert out[form].ok
    assert out["implicit"].objective == pytest.approx(out["explicit"].objective, rel=1e-7)


@pytest.mark.parametrize("degree", [1, 2, 3, 5])
def test_radau_degrees(degree):
    """Block move, N = 10.  Degree >= 2 holds the cubic optimum exactly: J = 12.  Degree 1 is
    implicit Euler with piecewise-constant u; its discrete optimum is J = 12 N^2 / (N^2 - 1):
    with v_N = h sum u_k = 0 and q_N = h^2 sum (N - k) u_k = 1, the minimum of h sum u_k^2 is
    h / (h^4 sum (w - mean w)^2) for w = 1..N, and sum (w - mean w)^2 = N (N^2 - 1) / 12."""
    pr = block_move("radau", N=10, transcription={"method": "radau", "N": 10, "degree": degree},
                    solver={"tol": 1e-10})
    sol = planner.solve(pr)
    assert sol.status == Status.OPTIMAL
    expected = 12.0 if degree >= 2 else 12.0 * 10**2 / (10**2 - 1)
    assert sol.objective == pytest.approx(expected, rel=1e-9)


# --- schema and errors -------------------------------------------------------------------------

@pytest.mark.parametrize("patch, field, words", [
    ({"limits": {"tau_max": [1.0, 2.0]}}, "limits.tau_max", "expected 1 value for model point_mass (1 actuator), got 2"),
    ({"initial": {"q": [0.0, 1.0], "qd": [0.0]}}, "initial.q", "expected 1 value"),
    ({"horizon": {"T": -1.0}}, "horizon.T", "greater than 0"),
    ({"horizon": {"T_min": 3.0, "T_max": 1.0}}, "horizon", "exceeds"),
    ({"horizon": {"T": float("inf")}}, "horizon.T", "finite"),
    ({"transcription": {"method": "euler", "N": 10}}, "transcription.method", ""),
    ({"transcription": {"method": "radau", "N": 1}}, "transcription.N", ""),
    ({"model": {"name": "nope"}}, "model.name", "unknown model"),
    ({"model": {"name": "point_mass", "params": {"m": -1.0}}}, "model.params.m", "> 0"),
    ({"cost": {"effort": -1.0}}, "cost.effort", ""),
    ({"bogus": 1}, "bogus", "unknown field"),
    ({"output": {"dt": 0.0}}, "output.dt", ""),
    ({"output": {"dt": 1e-9}}, "output.dt", "samples"),
    ({"limits": {"tau_min": [2.0], "tau_max": [1.0]}}, "limits.tau_min[0]", "exceeds"),
    ({"limits": {"q_min": [0.5]}}, "initial.q[0]", "outside the joint limits"),
    ({"limits": {"qd_max": [-1.0]}}, "limits.qd_max[0]", "> 0"),
    ({"solver": {"tol": 2.0}}, "solver.tol", ""),
    ({"initial_guess": {"t": [0.0, 0.0], "q": [[0.0], [1.0]]}}, "initial_guess.t", "increasing"),
])
def test_bad_problems_name_the_field(patch, field, words):
    pr = block_move()
    pr.update(copy.deepcopy(patch))
    with pytest.raises(CollocateError) as err:
        planner.solve(pr)
    assert err.value.field == field, str(err.value)
    assert words in str(err.value)


def test_json_schema_export_and_round_trip():
    schema = planner.problem_json_schema()
    for key in ("model", "initial", "final", "horizon", "limits", "cost", "transcription", "solver", "output"):
        assert key in schema["properties"]
    problem = planner.load_problem(PROBLEMS / "acrobot_swingup.toml")
    again = planner.parse_problem(problem.model_dump_json())
    assert again == problem


def test_toml_syntax_error_is_a_problem_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n[model\n")
    with pytest.raises(ProblemError) as err:
        planner.load_problem(bad)
    assert "invalid TOML" in str(err.value)


def test_an_unoffered_solver_is_refused_by_the_schema_naming_the_choices():
    """The schema offers ipopt and fatrop (planner.nlp.stagewise), and names both when refusing another."""
    with pytest.raises(ProblemError) as err:
        planner.solve(block_move(solver={"name": "snopt"}))
    assert err.value.field == "solver.name" and "ipopt" in str(err.value) and "fatrop" in str(err.value)
    assert planner.problem_json_schema()["$defs"]["Solver"]["properties"]["name"]["enum"] == ["ipopt", "fatrop"]


def test_a_warm_start_from_another_model_is_an_error_naming_warm_start():
    """A pendulum's solution cannot start a point-mass problem: not dropped silently."""
    pend = planner.solve(planner.load_problem(PROBLEMS / "pendulum_mintime.toml").model_copy(
        update={"transcription": planner.problem.Transcription(N=10)}))
    with pytest.raises(ProblemError) as err:
        planner.solve(block_move(), warm_start=pend)
    assert err.value.field == "warm_start" and "pendulum" in str(err.value) and "point_mass" in str(err.value)


def test_compressed_hermite_simpson_reaches_the_same_optima():
    """The compressed form eliminates the midpoint states; the optimum is the separated one's."""
    sol = planner.solve(block_move(transcription={"method": "hermite_simpson", "N": 20, "variant": "compressed"}))
    assert sol.ok and sol.objective == pytest.approx(12.0, abs=1e-8)
    assert sol.stats.n_variables < planner.solve(block_move()).stats.n_variables
    pr = planner.load_problem(PROBLEMS / "cartpole_swingup.toml")
    sep = planner.solve(pr)
    pr.transcription.variant = "compressed"
    comp = planner.solve(pr)
    assert comp.ok and comp.verification.passed
    assert comp.objective == pytest.approx(sep.objective, rel=1e-7)
    # saved knots rebuild the same trajectory
    assert check_saved(Solution.from_json(comp.to_json())).passed


def test_a_goal_tolerance_lets_the_block_stop_short_at_the_cheaper_edge():
    """MoveIt-style goal tolerance: |q(T) - 1| <= 0.1 with effort cost stops at 0.9, J = 12 d^2 = 9.72
    (rules out a tolerance ignored: J = 12, or applied to the start: a different optimum)."""
    sol = planner.solve(block_move(final={"q": [1.0], "qd": [0.0], "q_tolerance": [0.1]}))
    assert sol.status == Status.OPTIMAL
    # IPOPT relaxes bounds by 1e-8 (bound_relax_factor): d may undershoot 0.9 by ~1e-8, J by 24 d 1e-8
    assert sol.objective == pytest.approx(12 * 0.9 ** 2, rel=1e-7)
    assert sol.trajectory.q[-1, 0] == pytest.approx(0.9, abs=2e-8) and sol.trajectory.q[0, 0] == 0.0


@pytest.mark.parametrize("change, field", [
    ({"final": {"q": [1.0], "qd": [0.0], "q_tolerance": [-0.1]}}, "final.q_tolerance[0]"),
    ({"final": {"q": [1.0], "qd": [0.0], "q_tolerance": [0.1, 0.1]}}, "final.q_tolerance"),
    ({"initial": {"q": [0.0], "qd": [0.0], "q_tolerance": [0.1]}}, "initial.q_tolerance"),
    ({"final": {"q": [1.0], "qd": [0.0], "qd_tolerance": ["x"]}}, "final.qd_tolerance[0]"),
])
def test_bad_goal_tolerances_name_their_field(change, field):
    with pytest.raises(ProblemError) as err:
        planner.solve(block_move(**change))
    assert err.value.field == field, str(err.value)
