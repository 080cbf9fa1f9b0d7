"""Mesh refinement (transcription.tol) and solver.starts: claims against independent truth.

- the double integrator's minimum time is 2 (analytic), its switch between knots (odd N);
- the Drake-benchmark pendulum swing-up (free T, cost int u^2 + T) converges to the local optimum
  28.20394 at T = 5.40304 of the benchmark's high-order reference;
- a bang-bang minimum-time arm motion against a shooting solution of its switching structure
  (references.shooting_minimum_time: scipy's DOP853 on the model's forward dynamics,
  switch times and T by Newton);
- ``passed`` means the defect is within tolerance: it fails on a coarse fixed mesh and passes once
  refined;
- hp (Radau p-refinement) on a smooth swing-up reaches the maximum principle's optimum
  (references.pmp_minimum_effort: scipy's solve_bvp, then shooting) to the same tolerance
  with fewer NLP variables than h-only; the degree decay estimate tells a smooth arc from a kink.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from numpy.polynomial import polynomial as P
from planner import load_problem, solve
from planner.collocation.degree import choose_degree, degree_decay
from planner.collocation.mesh import SAFETY, next_mesh
from planner.errors import CollocateError
from planner.results.piecewise import PiecewisePolynomial
from planner.results.trajectory import CollocationTrajectory
from tests.planner.collocation.references import (arm_bang_bang, double_integrator, pendulum_effort,
                                                  pmp_minimum_effort, shooting_minimum_time)

PI = math.pi


@pytest.mark.parametrize("method", ["hermite_simpson", "trapezoidal", "radau"])
def test_double_integrator_minimum_time_is_2_to_1e6_with_refinement(method):
    fixed = solve(double_integrator(method, 21, None))
    assert abs(fixed.final_time - 2.0) > 1e-4  # the switch (t = 1) falls inside an interval
    sol = solve(double_integrator(method, 21, 1e-4))
    assert sol.ok and sol.verification.passed
    assert abs(sol.final_time - 2.0) < 1e-6
    rounds = sol.stats.rounds
    assert len(rounds) > 1 and rounds[0].intervals == 21
    if method == "trapezoidal":  # the dynamics' dual-weighted error at the ramp asks for a few more intervals
        assert len({r.intervals for r in rounds}) <= 3 and rounds[-1].intervals <= 60
    else:
        assert all(r.intervals == 21 for r in rounds)  # moving points only: one compiled NLP for every round
    assert any(abs(s - 1.0) < 1e-3 for s in rounds[-1].switches)  # the switch at T / 2 was found
    if method == "radau":  # hp is on by default; a bang-bang answer (defect 1e-16) needs no higher degree
        assert all(r.degree == 3 for r in rounds)
    # rules out a total that drops rounds: the answer's work is the sum over its rounds
    assert sol.stats.iterations == sum(r.iterations for r in rounds)


@pytest.mark.parametrize("method,degree", [("trapezoidal", None), ("hermite_simpson", None), ("radau", 3), ("radau", 4)])
def test_the_error_models_defect_rate_is_the_measured_order_of_the_defect(method, degree):
    """Refinement sizes intervals by ``d = c h^r`` with r = :func:`defect_rate`; the defect measured
    on a smooth, unconstrained problem at N = 20 and 40 must fall like h^r.  Measured orders:
    trapezoidal 2.00, Hermite–Simpson 2.66, Radau 3: 2.75, Radau 4: 3.56 (they approach r from
    below), so a wrong r (e.g. 2 for Hermite–Simpson or Radau) is more than 0.5 off."""
    from planner.collocation.mesh import defect_rate
    from planner.nlp.key import scheme_of
    from planner.problem import bind, parse_problem

    def data(N):
        tr = {"method": method, "N": N, "tol": "off", **({"degree": degree} if degree else {})}
        return dict(name="smooth", model={"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
                    initial={"q": [0.0], "qd": [0.0]}, final={"q": [1.0], "qd": [0.0]}, horizon={"T": 3.0},
                    cost={"effort": 1.0}, transcription=tr, output={"dt": 0.01})

    coarse, fine = (solve(data(N)).verification.max_relative_defect for N in (20, 40))
    observed = math.log2(coarse / fine)
    assert abs(observed - defect_rate(scheme_of(bind(parse_problem(data(20)))))) < 0.5, observed


def test_pendulum_swingup_converges_to_the_benchmark_reference():
    pr = load_problem("problems/pendulum_mintime.toml")  # Drake's benchmark: m = l = 1, b = 0.1, |u| <= 3
    pr.transcription.N = 50
    pr.transcription.tol = None
    pr.solver.tol = 1e-10
    coarse = solve(pr)
    assert coarse.ok and not coarse.verification.passed  # N = 50 is too coarse: defect > 1e-3
    assert coarse.verification.max_relative_defect > 1e-3
    assert any("transcription.tol" in n for n in coarse.verification.notes)
    pr.transcription.tol = 1e-5
    sol = solve(pr)
    assert sol.ok and sol.verification.passed
    assert sol.verification.max_relative_defect <= 1e-5
    assert len(sol.stats.rounds) >= 2
    # the reference (28.20394 at T = 5.40304) is given to 7 digits; the coarse mesh is 2.4e-3 off
    assert abs(sol.objective - 28.20394) < 2e-5
    assert abs(sol.final_time - 5.40304) < 1e-4
    assert abs(coarse.objective - 28.20394) > 100 * abs(sol.objective - 28.20394)


def test_bang_bang_arm_minimum_time_error_is_10x_below_the_uniform_mesh_of_equal_size():
    sol = solve(arm_bang_bang("hermite_simpson", 30, 1e-4))
    assert sol.ok and sol.verification.passed
    switches = sorted(sol.stats.rounds[-1].switches)
    assert len(switches) == 3
    z = shooting_minimum_time(arm_bang_bang("hermite_simpson", 30, None), [*switches, sol.final_time])
    T_exact = float(z[3])
    assert np.allclose(z[:3], switches, atol=1e-3)  # the refinement found the shooting's switching times
    N_final = sol.stats.rounds[-1].intervals
    uniform = solve(arm_bang_bang("hermite_simpson", N_final, None))
    assert uniform.ok
    err_refined = abs(sol.final_time - T_exact)
    err_uniform = abs(uniform.final_time - T_exact)
    assert err_refined * 10 < err_uniform, (err_refined, err_uniform, T_exact)


def test_refined_mesh_equidistributes_the_defect_and_keeps_n_when_it_suffices():
    br = np.linspace(0.0, 1.0, 11)
    d = np.full(10, 1e-6)
    d[3] = 1e-2  # one bad interval: its part of the mesh gets more points, the rest gives them
    tol, rate = 1e-3, 3
    mesh = next_mesh(br, d, tol, rate, N0=10)
    assert abs(mesh.sum() - 1.0) < 1e-12 and np.all(mesh > 0)
    knots = np.concatenate([[0.0], np.cumsum(mesh)])
    inside = np.sum((knots > br[3]) & (knots < br[4]))
    assert inside >= 2  # the bad interval is split (predicted: (1e-2 / 5e-4)^(1/3) = 2.7 parts)
    assert len(mesh) == 10  # the predicted need fits in the current N: same structure
    d[3] = 10.0  # far too coarse: N grows (to a multiple of 10)
    assert len(next_mesh(br, d, tol, rate, N0=10)) % 10 == 0 and len(next_mesh(br, d, tol, rate, N0=10)) > 10


def test_starts_return_the_best_verified_answer_and_list_the_others():
    data = dict(name="pendulum", model={"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
                initial={"q": [-PI / 2], "qd": [0.0]}, final={"q": [PI / 2], "qd": [0.0]},
                horizon={"T_min": 1.0, "T_max": 10.0, "T_guess": 5.0}, limits={"tau_max": [3.0]},
                cost={"effort": 1.0, "time": 1.0}, transcription={"N": 40}, solver={"starts": 4}, output={"dt": 0.01})
    sol = solve(data)
    starts = sol.stats.starts
    assert len(starts) == 4 and sum(s.chosen for s in starts) == 1
    chosen = next(s for s in starts if s.chosen)
    assert chosen.objective == pytest.approx(sol.objective)
    verified = [s.objective for s in starts if s.passed]
    assert verified  # N = 40 resolves this swing-up: at least the usual start passes
    assert chosen.passed and chosen.objective == pytest.approx(min(verified))
    one = solve(dict(data, solver={"starts": 1}))
    assert one.stats.starts == []
    assert sol.objective <= one.objective + 1e-9 or not one.verification.passed


def test_combined_starts_rank_verified_first_then_the_lower_objective():
    """Rules out a ranking that ignores the objective (the first verified start would win), that
    prefers a lower objective that failed verification, or that does not sum the starts' work."""
    from planner.collocation.starts import StartRun, combine_starts, missing_start
    from planner.results.solution import Status

    base = solve(dict(name="slide", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                      final={"q": [1.0], "qd": [0.0]}, horizon={"T": 2.0}, cost={"effort": 1.0},
                      transcription={"N": 10}, output={"dt": 0.1}))
    assert base.ok and base.verification.passed

    def variant(objective: float, passed: bool, iterations: int):
        return base.model_copy(deep=True, update={
            "objective": objective, "verification": base.verification.model_copy(update={"passed": passed}),
            "stats": base.stats.model_copy(update={"iterations": iterations})})

    runs = [StartRun(0, "usual start", variant(3.0, True, 5)), StartRun(1, "b", variant(1.0, False, 7)),
            StartRun(2, "c", variant(2.0, True, 11)), missing_start(3, Status.TIMEOUT, "not begun")]
    sol = combine_starts(list(reversed(runs)))  # any order in, listed by index out
    assert sol.objective == 2.0 and sol.verification.passed
    assert [s.chosen for s in sol.stats.starts] == [False, False, True, False]
    assert [s.objective for s in sol.stats.starts] == [3.0, 1.0, 2.0, None]
    assert sol.stats.starts[3].status == "timeout" and sol.stats.iterations == 5 + 7 + 11


def test_bad_refinement_fields_name_the_field():
    for bad in (-1e-3, 1.0, "on"):  # 0, null and "off" are a fixed mesh
        data = double_integrator("radau", 20, bad)
        with pytest.raises(CollocateError, match="transcription.tol"):
            solve(data)
    data = double_integrator("radau", 20, None)
    data["solver"]["starts"] = 0
    with pytest.raises(CollocateError, match="solver.starts"):
        solve(data)


def test_hp_reaches_the_maximum_principle_optimum_with_fewer_variables_than_h_only():
    tol = 1e-6
    h_only = solve(pendulum_effort(10, tol, max_degree=3))
    hp = solve(pendulum_effort(10, tol))  # max_degree null: up to 9
    J = pmp_minimum_effort(pendulum_effort(10, None), hp)
    for sol in (h_only, hp):
        assert sol.ok and sol.verification.passed
        assert sol.verification.max_relative_defect <= tol
        assert abs(sol.objective - J) < 1e-7 * J, (sol.objective, J)
    assert all(r.degree == 3 for r in h_only.stats.rounds)
    assert hp.stats.rounds[-1].degree > 3 and hp.knots.scheme == f"radau{hp.stats.rounds[-1].degree}"
    assert "radau degree 3 ->" in hp.message
    # measured: 483 against 3243 variables; the claim is at least half
    assert 2 * hp.stats.n_variables < h_only.stats.n_variables, (hp.stats.n_variables, h_only.stats.n_variables)


def _one_state(f, degree: int, breaks: np.ndarray) -> CollocationTrajectory:
    """f interpolated by a degree-``degree`` polynomial on each interval (Chebyshev points)."""
    s = 0.5 - 0.5 * np.cos(np.pi * (np.arange(degree + 1) + 0.5) / (degree + 1))
    c = np.array([P.polyfit(s, f(a + (b - a) * s), degree) for a, b in zip(breaks[:-1], breaks[1:])])[:, :, None]
    pp = PiecewisePolynomial(breaks, c)
    return CollocationTrajectory(final_time=float(breaks[-1]), breakpoints=breaks, interpolation="test",
                                 q_poly=pp, qd_poly=pp, tau_poly=pp, second_order=False)


@pytest.mark.parametrize("degree", [3, 5, 7])
def test_degree_decay_is_fast_on_an_analytic_arc_and_slow_at_a_kink(degree):
    breaks = np.linspace(0.0, 2.0, 11)  # h = 0.2
    # sin's Legendre coefficients on a half-width of 0.1 fall by about 0.1 / (2 j) a degree
    smooth = degree_decay(_one_state(np.sin, degree, breaks))
    assert np.all(smooth < 0.05)
    kink = degree_decay(_one_state(lambda t: np.abs(t - 0.93), degree, breaks))  # the kink in interval 4
    assert kink[4] > 0.4 and np.all(np.delete(kink, 4) < 0.1)


def test_choose_degree_raises_it_where_the_decay_is_fast_and_splits_where_it_is_slow():
    br = np.linspace(0.0, 1.0, 11)
    d = np.full(10, 1e-2)
    # sigma = 0.1: degree 3 needs 10 (1e-2 / 5e-7)^(1/3) = 272 intervals (816 points); degree 6 on
    # the defect 1e-5 it predicts needs 28 (168 points): raise by the most a round allows
    p, pred = choose_degree(br, d, np.full(10, 0.1), 1e-6, 3, 9, 10)
    assert p == 6 and np.allclose(pred, 1e-5)
    assert choose_degree(br, d, np.full(10, 0.1), 1e-6, 3, 4, 10)[0] == 4  # the cap
    # sigma = 0.9 (a kink): more degree barely helps, the mesh must be split
    assert choose_degree(br, d, np.full(10, 0.9), 1e-6, 3, 9, 10)[0] == 3
    # a mesh that already meets the tolerance is not made more expensive
    assert choose_degree(br, np.full(10, 1e-7), np.full(10, 0.1), 1e-6, 3, 9, 10)[0] == 3


def test_max_degree_below_degree_names_the_field():
    data = double_integrator("radau", 20, 1e-4)
    data["transcription"].update(degree=5, max_degree=4)
    with pytest.raises(CollocateError, match="transcription.max_degree"):
        solve(data)


def test_a_p_refined_warm_start_lends_its_degree_and_mesh_to_the_next_query():
    first = solve(pendulum_effort(10, 1e-6))
    degree = first.stats.rounds[-1].degree
    assert degree > 3
    again = solve(pendulum_effort(10, 1e-6), warm_start=first)  # starts on the final mesh and degree
    assert again.ok and again.verification.passed
    assert again.stats.rounds[0].degree == degree and again.stats.rounds[0].intervals == first.stats.rounds[-1].intervals
    assert len(again.stats.rounds) == 1
    assert again.objective == pytest.approx(first.objective, rel=1e-9)


def test_a_refined_warm_start_of_another_scheme_lends_no_mesh():
    """Rules out a Radau answer's mesh being reused by a Hermite–Simpson query (its breakpoints are
    placed for another scheme's error): only the same scheme and model lend their final mesh."""
    from planner.collocation.refine import warm_mesh
    from planner.problem import bind, parse_problem

    radau = solve(double_integrator("radau", 21, 1e-4))
    assert radau.ok and len(radau.stats.rounds) > 1
    same = bind(parse_problem(double_integrator("radau", 21, 1e-4)))
    other = bind(parse_problem(double_integrator("hermite_simpson", 21, 1e-4)))
    lent = warm_mesh(same, radau)
    assert lent is not None and len(lent) == radau.stats.rounds[-1].intervals
    assert warm_mesh(other, radau) is None


def _pendulum_swing(starts: int = 1, N: int = 30, method: str = "trapezoidal") -> dict:
    return dict(name="pendulum", model={"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
                initial={"q": [-PI / 2], "qd": [0.0]}, final={"q": [PI / 2], "qd": [0.0]},
                horizon={"T_min": 1.0, "T_max": 10.0, "T_guess": 5.0}, limits={"tau_max": [3.0]},
                cost={"effort": 1.0, "time": 1.0}, transcription={"method": method, "N": N},
                solver={"starts": starts}, output={"dt": 0.01})


def test_a_modal_start_keeps_the_ends_and_applies_the_efforts_that_follow_its_own_motion():
    """The pendulum (point mass m = 1 kg at l = 0.5 m, b = 0.1) on the straight line plus three sine
    modes: positions, velocities and efforts against the closed forms written here
    (q = line + sum a_k sin(k pi s), tau = clip(m l^2 qdd + m g l cos q + b qd, +-3)).  Rules out
    a start whose velocity is not its path's (a stale straight-line velocity), efforts of the line
    instead of the swing, or modes that move the boundary positions."""
    from planner.collocation.setup import make_setup
    from planner.collocation.guess import modal_guess
    from planner.problem import bind

    bound = bind(_pendulum_swing())
    setup = make_setup(bound)
    nlp = setup.nlp
    T, a = 3.0, np.array([[0.7, -0.3, 0.2]])
    w = modal_guess(bound, nlp, T, a, None)
    X, U = nlp.layout.view(w, "X"), nlp.layout.view(w, "U")
    s = nlp.grid.times(None)
    k = PI * np.arange(1, 4)
    q = -PI / 2 + PI * s + np.sin(np.outer(s, k)) @ a[0]
    qd = (PI + (np.cos(np.outer(s, k)) * k) @ a[0]) / T
    qdd = -(np.sin(np.outer(s, k)) * k**2) @ a[0] / T**2
    assert X[0] == pytest.approx(q, abs=1e-12) and X[1] == pytest.approx(qd, abs=1e-12)
    assert X[0, 0] == pytest.approx(-PI / 2, abs=1e-15) and X[0, -1] == pytest.approx(PI / 2, abs=1e-12)
    f = nlp.grid.f_grid
    tau = np.clip(0.25 * qdd + 9.81 * 0.5 * np.cos(q) + 0.1 * qd, -3.0, 3.0)[f]
    assert U[0] == pytest.approx(tau, abs=1e-10)
    assert nlp.layout.view(w, "T")[0, 0] == T


def test_diverse_starts_spread_the_final_time_over_the_horizon_and_are_the_same_on_every_call():
    """K - 1 = 7 starts of the free-time pendulum (T in [1, 10]): every final time inside the
    horizon, no two alike, at least one in each third of it (a scrambled Halton sequence fills the
    box evenly; a generator that repeats one T or ignores the horizon fails), every start's
    amplitudes within pi / k on mode k, and the same starts again on a second call (a solve's
    starts are reproducible)."""
    from planner.collocation.attempts import START_MODES, diverse_starts
    from planner.collocation.setup import make_setup
    from planner.problem import bind

    setup = make_setup(bind(_pendulum_swing(starts=8)))
    first, again = diverse_starts(setup, 8), diverse_starts(setup, 8)
    assert len(first) == 7 and [lab for lab, _ in first] == [lab for lab, _ in again]
    assert all(np.array_equal(w1, w2) for (_, w1), (_, w2) in zip(first, again))
    lay = setup.nlp.layout
    Ts = np.array([lay.view(w, "T")[0, 0] for _, w in first])
    assert np.all((Ts > 1.0) & (Ts < 10.0)) and len(set(np.round(Ts, 9))) == 7
    assert all(np.any((Ts >= 1 + 3 * i) & (Ts < 4 + 3 * i)) for i in range(3))
    s = setup.nlp.grid.times(None)
    line = -PI / 2 + PI * s
    basis = np.sin(np.outer(s, PI * np.arange(1, START_MODES + 1)))  # the modes on the grid
    largest = 0.0
    for _, w in first:
        amps = np.linalg.lstsq(basis, lay.view(w, "X")[0] - line, rcond=None)[0]
        assert np.all(np.abs(amps) <= PI / np.arange(1, START_MODES + 1) + 1e-9)
        largest = max(largest, float(np.max(np.abs(amps))))
    assert largest > 1.0  # the starts do swing (not straight lines over other final times)
    assert diverse_starts(setup, 1) == []


def test_with_a_tolerance_every_start_is_refined_and_the_answer_is_the_best_refined_one():
    """solver.starts = 3 with transcription.tol = 1e-4 on the pendulum swing-up: every start that
    converged lists its own refinement (the chosen answer's rounds), passes at the tolerance, and
    the answer is the lowest of the starts' refined objectives.  Rules out ranking on the first
    mesh and refining only the winner (the others would list unrefined objectives that do not pass
    1e-4 on N = 20)."""
    data = _pendulum_swing(starts=3, N=20, method="hermite_simpson")
    data["transcription"]["tol"] = 1e-4
    sol = solve(data)
    assert sol.verification.passed and len(sol.stats.rounds) >= 2
    done = [s for s in sol.stats.starts if s.status == "optimal"]
    assert len(done) >= 2 and all(s.passed for s in done)
    assert sol.objective == pytest.approx(min(s.objective for s in done))
    coarse = solve(dict(data, transcription={"method": "hermite_simpson", "N": 20, "tol": "off"}, solver={"starts": 1}))
    assert not coarse.verification.passed or coarse.verification.max_relative_defect > 1e-4


def test_a_prismatic_joints_start_reach_is_its_travel_or_half_its_range_and_a_revolute_joints_pi():
    """The cart-pole (cart prismatic, pole revolute): with |x| <= 2 m the cart's reach is half its
    4 m range, without limits its 1 m travel, with no travel and no limits 0.1 m; the pole's is pi
    every time.  Rules out a reach from the sum of the limits, a revolute joint taken for the
    prismatic one, or no floor (a start that never moves the cart)."""
    from planner.collocation.attempts import start_reach
    from planner.problem import bind

    def cartpole(final_x: float, limits: dict) -> dict:
        return dict(model={"name": "cartpole"}, initial={"q": [0.0, -PI / 2], "qd": [0.0, 0.0]},
                    final={"q": [final_x, PI / 2], "qd": [0.0, 0.0]}, horizon={"T": 2.0},
                    limits={"tau_max": [20.0], **limits}, cost={"effort": 1.0})

    limited = {"q_min": [-2.0, "free"], "q_max": [2.0, "free"]}
    assert start_reach(bind(cartpole(1.0, limited))) == pytest.approx([2.0, PI])
    assert start_reach(bind(cartpole(1.0, {}))) == pytest.approx([1.0, PI])
    assert start_reach(bind(cartpole(0.0, {}))) == pytest.approx([0.1, PI])
    shifted = {"q_min": [-0.5, "free"], "q_max": [3.0, "free"]}  # span 3.5 (half 1.75), not the sum 2.5
    assert start_reach(bind(cartpole(1.2, shifted))) == pytest.approx([1.75, PI])
    free_end = cartpole(1.0, {})
    free_end["final"]["q"] = ["free", PI / 2]  # a free final cart position has no travel to measure
    assert start_reach(bind(free_end)) == pytest.approx([0.1, PI])


def test_a_start_index_outside_the_starts_is_refused_and_a_start_after_the_deadline_is_missing_with_why():
    """solver.starts = 3: start 3 is refused by name (not an IndexError from inside); a diverse
    start asked for after its deadline is not run and says so, with its label; the K starts of
    best_of_starts pass that deadline on (every diverse start missing, the usual one answered)."""
    import time

    from planner.collocation.starts import best_of_starts, solve_start
    from planner.problem import bind

    bound = bind(_pendulum_swing(starts=3, N=20))
    with pytest.raises(ValueError, match="start 3 of solver.starts = 3"):
        solve_start(bound, 3)
    past = time.monotonic() - 1.0
    missing = solve_start(bound, 1, deadline_at=past)
    assert missing.solution is None and missing.label.startswith("modes 1 over T")
    assert missing.reason == "the deadline passed before it began"
    sol = best_of_starts(bound, None, past)
    assert [s.status for s in sol.stats.starts][1:] == ["timeout", "timeout"]
    assert all("the deadline passed" in s.label for s in sol.stats.starts[1:])


def test_a_warm_started_many_start_solve_starts_from_the_warm_start_alone():
    """solver.starts = 4 warm-started with that problem's own many-start answer: the answer is the
    warm start's, in at most 3 iterations, and the starts are not re-run (the warm start is what
    they chose).  Rules out a re-plan that pays for every start again."""
    data = _pendulum_swing(starts=4, N=20)
    first = solve(data)
    assert first.ok and len(first.stats.starts) == 4
    again = solve(data, warm_start=first)
    assert again.objective == pytest.approx(first.objective, rel=1e-7)
    assert again.stats.iterations <= 3 and again.stats.starts == []
    assert "not re-run" in again.message


def test_a_re_plan_of_an_answer_stopped_at_max_rounds_keeps_that_stop_and_answer():
    """Hermite–Simpson pendulum at the default tolerances with max_rounds = 2 (it needs a third
    round for the objective): the answer stops at transcription.max_rounds with its defect within
    tol; the same query warm-started from it is one round of at most 3 iterations, the same
    objective and the same stop, not two more rounds.  Rules out a repeat that refines further than
    the answer it repeats (and a carried stop that skips an unmet defect: the defect is checked)."""
    data = _pendulum_swing(N=50, method="hermite_simpson")
    data["transcription"]["max_rounds"] = 2
    first = solve(data)
    assert first.ok and first.stats.stopped_by == "transcription.max_rounds", first.message
    assert first.verification.max_relative_defect <= 1e-3
    again = solve(data, warm_start=first)
    assert again.stats.iterations <= 3 and len(again.stats.rounds) == 1, again.stats.rounds
    assert again.stats.stopped_by == "transcription.max_rounds"
    assert again.objective == pytest.approx(first.objective, rel=1e-7)


def test_a_re_plan_whose_objective_moved_more_than_objective_tol_does_not_keep_the_carried_stop():
    """The carried stop holds only for a re-plan that lands where the answer it repeats ended:
    within SAFETY * objective_tol of its objective when an objective_tol is set, not within SAFETY
    * tol.  The Hermite–Simpson pendulum with objective_tol = 1e-8, stopped at max_rounds = 2 and
    solved to IPOPT's tol 1e-3, asked again at the default solver tol (the same problem on the
    same final mesh: neither the solver nor the transcription is the problem): its first round's
    objective moves by about 1.3e-8, above SAFETY * objective_tol = 5e-9 and below SAFETY * tol =
    5e-4, so the refinement goes on past that round instead of repeating the stop."""
    data = _pendulum_swing(N=50, method="hermite_simpson")
    data["transcription"]["objective_tol"] = 1e-8
    loose = copy.deepcopy(data)
    loose["transcription"]["max_rounds"] = 2
    loose["solver"]["tol"] = 1e-3
    first = solve(loose)
    assert first.ok and first.stats.stopped_by == "transcription.max_rounds", first.message
    again = solve(data, warm_start=first)
    assert again.ok, again.message
    rounds = again.stats.rounds
    moved = abs(rounds[0].objective - first.objective) / max(1.0, abs(rounds[0].objective))
    assert SAFETY * 1e-8 < moved <= SAFETY * 1e-3, moved
    assert len(rounds) >= 2 and again.stats.stopped_by != "transcription.max_rounds", (again.stats.stopped_by, rounds)


def test_a_diverse_start_on_a_refined_warm_starts_mesh_solves_on_that_mesh():
    """A diverse start given a non-uniform mesh (a refined warm start's) is laid out and solved on
    it: its answer's intervals are that mesh's (rules out a mesh taken for the deadline)."""
    from planner.collocation.starts import solve_start
    from planner.problem import bind

    data = _pendulum_swing(starts=2, N=20)
    data["transcription"]["tol"] = 0.5  # a mesh-parameter structure, met on the first mesh (no round moves it)
    data["transcription"]["objective_tol"] = "off"
    data["solver"]["screen"] = 1  # the first candidate (another one's first mesh does not meet tol = 0.5)
    bound = bind(data)
    mesh = np.r_[np.full(10, 0.03), np.full(10, 0.07)]
    run = solve_start(bound, 1, mesh=mesh)
    assert run.solution is not None and run.solution.ok
    t = np.asarray(run.solution.knots.t)
    br = t[np.asarray(run.solution.knots.interval_starts)] / t[-1]
    assert np.diff(br) == pytest.approx(mesh, abs=1e-12)  # interval_starts holds the end knot too


def test_a_screened_start_continues_from_its_lowest_converged_candidate_and_counts_every_candidates_work():
    """solver.starts = 3, solver.screen = 4: start 1 owns candidates 1, 3, 5, 7 of the sequence and
    start 2 owns 2, 4, 6, 8.  Each candidate solved alone from its own start point with at most
    SCREEN_MAX_ITER iterations; a start's answer is the lowest converged objective among its four
    (on this pendulum the 4th and the 3rd of them, after infeasible and worse ones), its label
    names that candidate, and its iterations are the sum of the four.  Rules out screening the
    wrong candidates, keeping the first, the last or the worst one, and counting one candidate's
    work only."""
    from planner.collocation.attempts import diverse_starts
    from planner.collocation.starts import SCREEN_MAX_ITER, solve_start
    from planner.collocation.setup import make_setup
    from planner.collocation.one_mesh import solve_once
    from planner.problem import bind

    data = _pendulum_swing(starts=3, N=20)
    data["solver"]["screen"] = 4
    data["transcription"]["tol"] = "off"  # a start's answer is its screened candidate's, unrefined
    bound = bind(data)
    pool = diverse_starts(make_setup(bound), 3, 4)
    assert len(pool) == 8
    chosen_positions = []
    for index in (1, 2):
        alone = []
        for label, w0 in pool[index - 1::2]:
            sol, _ = solve_once(bound, None, None, None, start=lambda setup, w0=w0: w0, retry=False,
                                max_iter=SCREEN_MAX_ITER)
            alone.append((label, sol))
        converged = [(k, label, sol) for k, (label, sol) in enumerate(alone) if sol.ok]
        assert 0 < len(converged) < 4  # some candidates fail: the screen has something to choose
        position, best_label, best = min(converged, key=lambda kls: kls[2].objective)
        chosen_positions.append(position)
        run = solve_start(bound, index)
        assert run.label.startswith(best_label + " (best first-mesh objective of 4")
        assert run.solution.objective == pytest.approx(best.objective, rel=1e-9)
        assert run.solution.stats.iterations == sum(sol.stats.iterations for _, sol in alone)
    assert chosen_positions == [3, 2]  # neither the first candidate nor always the last


def test_a_screening_solve_stops_at_its_iteration_cap_with_status_max_iterations():
    """A candidate that needs more iterations than the cap stops there, with status
    ``max_iterations``, and the same start without a cap converges (rules out a cap that is not
    applied, or one that outlives its solve)."""
    from planner.collocation.one_mesh import solve_once
    from planner.problem import bind

    bound = bind(_pendulum_swing(N=20))
    free, _ = solve_once(bound, retry=False)
    assert free.ok and free.stats.iterations > 3
    capped, _ = solve_once(bound, retry=False, max_iter=3)
    assert capped.status.value == "max_iterations" and capped.stats.iterations <= 3
    again, _ = solve_once(bound, retry=False)
    assert again.ok and again.stats.iterations == free.stats.iterations


@pytest.mark.parametrize("term", ["torque_rate", "jerk", "custom"])
def test_cost_terms_take_each_intervals_length_so_no_weighted_term_keeps_the_mesh_uniform(term):
    """The torque-rate, jerk and custom terms are written with each interval's length and time
    (Totals.h_row, Totals.t_f): weighted, they leave the mesh free to refine non-uniformly
    (tests/planner/collocation/test_verified.py solves two on such a mesh); via-points pin mesh
    points instead of keeping the mesh uniform."""
    from planner.nlp.key import uniform_only
    from planner.problem import bind

    data = _pendulum_swing(N=20)
    if term == "custom":
        data["cost"]["custom"] = {}
    else:
        data["cost"][term] = 0.1
    assert uniform_only(bind(data)) is None
    fixed_via = dict(_pendulum_swing(N=20), horizon={"T": 5.0}, waypoints=[{"t": 2.6, "q": [0.0]}])  # inside interval 10
    assert uniform_only(bind(fixed_via)) is None
    free_via = dict(fixed_via, waypoints=[{"t": "free", "q": [0.0]}])
    assert uniform_only(bind(free_via)) is None


def test_free_via_points_hold_their_mesh_points_while_the_mesh_refines_non_uniformly():
    """The shipped jerk-limited arm through two free via-points (minimum time): a free via-point's
    time is its mesh point's fraction of T, so a mesh that moved it lengthened each round's T (1.45 s
    fixed, 4.60 s refined).  Refined, each via-point stays at the fraction of T the problem's own
    mesh gives it (1/3 and 2/3 of N = 30) while the intervals between them are not uniform; the answer is
    verified and its T within 0.5 % of the fixed mesh's, and of a uniform mesh of 600 intervals."""
    from planner import load_problem
    from planner.problem import bind
    from planner.terms.constraints import waypoint_times
    from tests.support import REPO

    data = load_problem(REPO / "problems" / "arm2_jerk_waypoints.toml").model_dump(mode="json", exclude_none=True)
    fixed = solve(dict(data, transcription=dict(data["transcription"], tol="off")))
    default = solve(data)
    assert default.ok and default.verification.passed, default.message
    assert len(default.stats.rounds) >= 2
    assert default.objective <= fixed.objective * 1.005, (default.objective, fixed.objective)
    assert abs(default.final_time - 1.43967) <= 0.005 * 1.43967  # N = 600 uniform: 1.439667 s
    breaks = np.asarray(default.trajectory.pieces.breaks)
    widths = np.diff(breaks)
    assert widths.max() > 1.5 * widths.min()  # refined non-uniformly
    times = waypoint_times(bind(data), default.final_time, breaks)
    assert np.allclose(np.array(times) / default.final_time, [1 / 3, 2 / 3], atol=1e-12)
    assert all(np.min(np.abs(breaks - t)) < 1e-9 for t in times)  # each is a mesh point


def test_one_starts_candidates_are_its_slice_of_the_whole_sequence():
    """diverse_starts(..., start=i) builds exactly points i, i + K - 1, ... of the full sequence,
    the same labels and start points (rules out another slice or other points)."""
    from planner.collocation.attempts import diverse_starts
    from planner.collocation.setup import make_setup
    from planner.problem import bind

    acrobot = dict(_pendulum_swing(starts=4, N=20), model={"name": "acrobot"},
                   initial={"q": [-PI / 2, 0.0], "qd": [0.0, 0.0]}, final={"q": [PI / 2, 0.0], "qd": [0.0, 0.0]},
                   limits={"tau_max": [8.0]})
    for data in (_pendulum_swing(starts=4, N=20), acrobot):  # one joint and two
        setup = make_setup(bind(data))
        pool = diverse_starts(setup, 4, 3)
        assert len(pool) == 9
        for i in (1, 2, 3):
            mine = diverse_starts(setup, 4, 3, start=i)
            assert [label for label, _ in mine] == [label for label, _ in pool[i - 1::3]]
            assert all(np.array_equal(a, b) for (_, a), (_, b) in zip(mine, pool[i - 1::3]))


def test_the_screen_passes_its_deadline_and_cap_sums_its_solve_time_and_lists_failed_candidates(monkeypatch):
    """Start 1 of starts = 3, screen = 4 (the pendulum of the test above): every screening solve
    gets the start's deadline and the cap; the start's solve time is the sum of its candidates';
    the message lists each candidate, a failed one by its status.  With a cap of 3 iterations no
    candidate converges and the start falls back to its first candidate with the retry chain.
    Rules out a screen without deadline or cap, a solve time of one candidate, and failed
    candidates left out of the message."""
    import time as time_mod

    from planner.collocation import starts as starts_mod
    from planner.problem import bind

    data = _pendulum_swing(starts=3, N=20)
    data["solver"]["screen"] = 4
    data["transcription"]["tol"] = "off"  # a start's answer is its screened candidate's, unrefined
    bound = bind(data)
    calls = []
    real = starts_mod.solve_once

    def recording(*args, **kwargs):
        sol, fn = real(*args, **kwargs)
        calls.append((args[2], kwargs.get("max_iter"), kwargs.get("retry", True), sol.stats.solve_time, sol.status.value))
        return sol, fn

    monkeypatch.setattr(starts_mod, "solve_once", recording)
    deadline = time_mod.monotonic() + 600.0
    run = starts_mod.solve_start(bound, 1, deadline_at=deadline)
    assert len(calls) == 4 and all(c[0] == deadline and c[1] == starts_mod.SCREEN_MAX_ITER and c[2] is False
                                   for c in calls)
    assert run.solution.stats.solve_time == pytest.approx(sum(c[3] for c in calls), rel=1e-12)
    listed = run.solution.message.split("chosen on the first mesh among 4 candidates (")[1].split(")")[0].split(", ")
    assert len(listed) == 4 and listed[2] == calls[2][4] == "infeasible"

    calls.clear()
    monkeypatch.setattr(starts_mod, "SCREEN_MAX_ITER", 3)
    capped = starts_mod.solve_start(bound, 1, deadline_at=deadline)
    assert [c[4] for c in calls] == ["max_iterations"] * 4 + ["optimal"]
    assert all(c[1] == 3 for c in calls[:4]) and calls[4][1] is None and calls[4][2] is True  # the fallback
    first_label, first_w0 = starts_mod.diverse_starts(starts_mod.make_setup(bound), 3, 4, start=1)[0]
    assert capped.label == first_label and capped.solution.ok
    alone, _ = real(bound, None, None, None, start=lambda setup: first_w0)  # that candidate, not the usual start
    assert capped.solution.objective == pytest.approx(alone.objective, rel=1e-9)
    assert capped.solution.stats.iterations == alone.stats.iterations  # the same path (the fallback's own work)


def test_a_diverse_start_whose_deadline_passed_is_missing_under_its_first_candidates_label():
    """Rules out a missing start labelled by another candidate or without its reason."""
    import time as time_mod

    from planner.collocation import starts as starts_mod
    from planner.problem import bind

    data = _pendulum_swing(starts=3, N=20)
    data["solver"]["screen"] = 4
    data["transcription"]["tol"] = "off"  # a start's answer is its screened candidate's, unrefined
    bound = bind(data)
    pool = starts_mod.diverse_starts(starts_mod.make_setup(bound), 3, 4)
    run = starts_mod.solve_start(bound, 2, deadline_at=time_mod.monotonic() - 1.0)
    assert run.solution is None and run.label == pool[1][0]
    assert run.reason == "the deadline passed before it began"


@pytest.mark.parametrize("t", [1.3, 1.27])
def test_a_fixed_time_via_point_keeps_its_interval_while_the_mesh_refines_non_uniformly(t):
    """The pendulum's swing over T = 3 s through q = 0 at a fixed time, from N = 20: each round's
    rows read the via-point's interval at the uniform mesh's local time, so a refined mesh keeps that
    interval's uniform ends (or, on a knot, that knot) and is free elsewhere.  The answer is
    verified, passes through the point at t on its own polynomials, and matches N = 400 uniform."""
    from planner.collocation import rebuild_collocation
    from planner.problem import bind

    data = dict(_pendulum_swing(N=20, method="hermite_simpson"), horizon={"T": 3.0}, cost={"effort": 1.0},
                waypoints=[{"t": t, "q": [0.0]}])
    sol = solve(data)
    assert sol.ok and sol.verification.passed and len(sol.stats.rounds) >= 2, sol.message
    breaks = np.asarray(sol.trajectory.pieces.breaks)
    widths = np.diff(breaks)
    assert widths.max() > 1.5 * widths.min()
    N = len(widths)
    pos = t / 3.0 * N
    k = int(math.floor(pos + 1e-12))
    if pos - k > 1e-9:
        assert breaks[k] == pytest.approx(k * 3.0 / N, abs=1e-12) and breaks[k + 1] == pytest.approx((k + 1) * 3.0 / N, abs=1e-12)
    else:
        assert breaks[k] == pytest.approx(t, abs=1e-12)
    q_t = rebuild_collocation(bind(data), sol).evaluate(np.array([t]))[0]
    assert abs(float(np.ravel(q_t)[0])) <= 1e-6
    fine = solve(dict(data, transcription={"method": "hermite_simpson", "N": 400, "tol": "off"}))
    assert abs(sol.objective - fine.objective) <= 1e-5 * abs(fine.objective)
