"""Verified by default: mesh refinement to the verification's tolerance and an objective error
estimate, without being asked.

Known optima are the independent truth: Bryson–Denham's 4 / (9 l), the double integrator's
minimum time 2, COPS 3.0's Goddard rocket and catalyst mixing, the bang-bang arm's minimum time by
shooting (tests/planner/collocation/references.py), and closed forms of the estimates' parts.
"""

from __future__ import annotations

import numpy as np
import pytest

import planner
from planner.collocation.estimate import quadrature_error
from planner.collocation.mesh import unresolved
from planner.collocation.refine import interval_cap
from planner.nlp import obtain
from planner.problem import bind, load_problem, parse_problem
from planner.results.piecewise import PiecewisePolynomial
from planner.results.solution import Status
from planner.results.trajectory import CollocationTrajectory
from tests.planner.collocation.references import arm_bang_bang, drake_acrobot, shooting_minimum_time
from tests.support import REPO

PROBLEMS = REPO / "problems"


def _solve_file(stem: str, **transcription):
    pr = load_problem(PROBLEMS / f"{stem}.toml")
    for k, v in transcription.items():
        setattr(pr.transcription, k, v)
    return planner.solve(pr)


def _di(N: int) -> dict:
    return dict(name=f"di_{N}", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": [1.0], "qd": [0.0]}, horizon={"T_min": 0.5, "T_max": 10.0, "T_guess": 2.0},
                limits={"tau_max": [1.0]}, cost={"time": 1.0}, transcription={"N": N})


# --- the defaults -------------------------------------------------------------------------------

def test_refinement_is_on_by_default_and_off_keeps_the_fixed_mesh():
    tr = parse_problem({"model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]},
                        "final": {"q": [1], "qd": [0]}, "horizon": {"T": 1}}).transcription
    assert (tr.tol, tr.objective_tol, tr.refine_tol, tr.objective_tolerance) == (1e-3, 1e-6, 1e-3, 1e-6)
    for off in ("off", 0, None):
        data = {"model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]}, "final": {"q": [1], "qd": [0]},
                "horizon": {"T": 1}, "transcription": {"tol": off, "objective_tol": off}}
        tr = parse_problem(data).transcription
        assert tr.tol == "off" and tr.refine_tol is None and tr.objective_tolerance is None
    # "off" survives a JSON round trip (a saved solution's spec re-checks on the same terms)
    assert parse_problem(parse_problem(data).to_data()).transcription.tol == "off"


def test_a_fixed_mesh_is_one_round_and_a_default_answer_reports_its_objective_error():
    fixed = planner.solve(dict(_di(21), transcription={"N": 21, "tol": "off"}))
    assert fixed.stats.rounds == [] and fixed.stats.objective_error is not None
    default = planner.solve(_di(21))
    assert len(default.stats.rounds) > 1 and default.stats.objective_error <= 1e-6
    assert "objective error" in default.message


@pytest.mark.parametrize("bad, field", [({"tol": "on"}, "transcription.tol"), ({"tol": 1.5}, "transcription.tol"),
                                        ({"objective_tol": -1e-6}, "transcription.objective_tol"),
                                        ({"max_intervals": 1}, "transcription.max_intervals")])
def test_bad_tolerances_name_their_field(bad, field):
    with pytest.raises(planner.ProblemError) as info:
        parse_problem(dict(_di(21), transcription=dict({"N": 21}, **bad)))
    assert info.value.field == field


# --- known optima at the default settings --------------------------------------------------------

def test_bryson_denham_is_4_to_1e6_with_its_junctions_on_mesh_points():
    """The state constraint x <= 1/9 is active on [1/3, 2/3]: at N = 50 both junctions fall inside
    intervals (4.7e-5 off, defect 1e-16); refinement finds them from the solver's active set and
    gives them mesh points."""
    fixed = _solve_file("bryson_denham", tol="off")
    assert abs(fixed.objective - 4.0) > 1e-5 and fixed.verification.max_relative_defect < 1e-12
    sol = _solve_file("bryson_denham")
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert abs(sol.objective - 4.0) / 4.0 < 1e-6
    junctions = [t for r in sol.stats.rounds for t in r.junctions]
    assert any(abs(t - 1 / 3) < 0.02 for t in junctions) and any(abs(t - 2 / 3) < 0.02 for t in junctions)


@pytest.mark.parametrize("N", [100, 101], ids=["switch_on_a_knot", "switch_between_knots"])
def test_double_integrator_minimum_time_is_2_to_1e6_with_its_switch_found(N):
    """At an even N the switch (t = 1) falls on a mesh point, where Hermite–Simpson's continuous
    effort cannot jump (3.4e-5 too long at N = 100); at an odd N between mesh points."""
    sol = planner.solve(_di(N))
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert abs(sol.final_time - 2.0) / 2.0 < 1e-6
    switches = sol.stats.rounds[1].switches
    assert len(switches) == 1 and switches[0] == pytest.approx(1.0, abs=0.02)


def test_a_switch_on_a_mesh_point_is_open_for_a_continuous_effort_and_resolved_for_radau():
    br = np.linspace(0.0, 1.0, 11)
    assert unresolved(br, [0.5], 1e-3, continuous=True) == [0.5]
    assert unresolved(br, [0.5], 1e-3, continuous=False) == []


def test_goddard_reaches_the_cops_altitude_to_1e4():
    sol = _solve_file("goddard")
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert abs(-sol.objective - 1.01284) / 1.01284 < 1e-4


def test_catalyst_mixing_reaches_the_cops_conversion_to_1e4():
    sol = _solve_file("catalyst_mixing")
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    assert abs((1.0 - sol.objective) - 0.048055) / 0.048055 < 1e-4


def test_the_bang_bang_arms_minimum_time_is_exact_to_1e6():
    data = arm_bang_bang("hermite_simpson", 30, None)
    data["transcription"].pop("tol", None)  # the default settings
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    switches = sorted(sol.stats.rounds[-1].switches)
    t1, t2, t3, T = shooting_minimum_time(data, [switches[0], switches[1], switches[2], sol.final_time])
    assert abs(sol.final_time - T) / T < 1e-6


# --- the objective error estimate ----------------------------------------------------------------

def test_the_quadrature_estimate_is_simpsons_closed_form_error():
    """A linear-in-s effort u = a + b s on one interval of length h: the exact integral of u^2 is
    h (a^2 + a b + b^2 / 3); Hermite–Simpson's quadrature (the points 0, 1/2, 1) is exact for it
    (a quadratic), the trapezoid's is h (a^2 + a b + b^2 / 2): an error of h b^2 / 6."""
    data = dict(name="quad", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": ["free"], "qd": ["free"]}, horizon={"T": 2.0}, cost={"effort": 1.0},
                transcription={"method": "trapezoidal", "N": 2, "tol": "off"})
    bound = bind(parse_problem(data))
    nlp, _ = obtain(bound)
    a, b, h = 0.7, -2.0, 1.0
    breaks = np.array([0.0, h, 2 * h])
    zero = np.zeros((2, 3, 1))
    fn = CollocationTrajectory(final_time=2 * h, breakpoints=breaks, interpolation="",
                               q_poly=PiecewisePolynomial(breaks, zero), qd_poly=PiecewisePolynomial(breaks, zero),
                               tau_poly=PiecewisePolynomial(breaks, np.array([[[a], [b]], [[a], [2 * b]]])),
                               second_order=True)
    assert quadrature_error(bound, nlp, fn) == pytest.approx([h * b * b / 6, h * 4 * b * b / 6], rel=1e-12)


def test_the_dynamics_estimate_predicts_the_objectives_change_under_refinement():
    """The dual-weighted dynamics estimate of the Drake-benchmark acrobot on a uniform mesh of 400
    intervals against the objective's actual change from N = 400 to N = 800 (independent: a second
    solve): within a factor 3."""
    data = drake_acrobot(400)
    coarse = planner.solve(data)
    fine = planner.solve(dict(data, transcription=dict(data["transcription"], N=800)), warm_start=coarse)
    assert coarse.ok and fine.ok
    estimate = coarse.stats.objective_error * max(1.0, abs(coarse.objective))
    actual = abs(coarse.objective - fine.objective)
    assert actual / 3 < estimate < 3 * actual, (estimate, actual)


# --- caps and messages ----------------------------------------------------------------------------

def test_the_interval_cap_scales_with_the_problem_and_a_capped_run_names_it():
    small = bind(parse_problem(_di(21)))
    ur_like = bind(parse_problem(dict(_di(21), model={"name": "planar_chain", "params": {
        "masses": [1.0] * 6, "lengths": [1.0] * 6, "coms": [0.5] * 6, "inertias": [0.1] * 6}},
        initial={"q": [0.0] * 6, "qd": [0.0] * 6}, final={"q": [0.1] * 6, "qd": [0.0] * 6}, limits={})))
    assert interval_cap(small) == 5000 and 1000 <= interval_cap(ur_like) < interval_cap(small)
    capped = planner.solve(dict(_di(21), transcription={"N": 21, "tol": 1e-3, "objective_tol": 1e-12,
                                                        "max_intervals": 21, "max_rounds": 30}))
    assert capped.stats.stopped_by in ("transcription.max_intervals", "transcription.max_rounds")
    assert capped.stats.stopped_by in capped.message


def test_a_failed_fixed_mesh_names_transcription_tol_in_its_hint():
    data = drake_acrobot(100)
    sol = planner.solve(data)
    assert not sol.verification.passed
    assert any("transcription.tol" in n for n in sol.verification.notes), sol.verification.notes


# --- terms on a refined, non-uniform mesh ----------------------------------------------------------

@pytest.mark.parametrize("term", ["torque_rate", "jerk"])
def test_terms_written_per_interval_refine_non_uniformly_to_the_fine_uniform_answer(term):
    """The torque-rate and jerk cost terms take each interval's length: a refined (non-uniform)
    mesh reaches the objective of a fine uniform mesh, and no note says it refined uniformly."""
    data = dict(name=term, model={"name": "arm2"}, initial={"q": [-1.0, 0.0], "qd": [0.0, 0.0]},
                final={"q": [0.5, 1.0], "qd": [0.0, 0.0]}, horizon={"T": 1.5}, limits={"tau_max": [60.0, 60.0]},
                cost={"effort": 1.0, term: 1e-3}, transcription={"N": 20})
    sol = planner.solve(data)
    assert sol.ok and sol.verification.passed
    assert not any("uniformly" in n for n in sol.verification.notes)
    fine = planner.solve(dict(data, transcription={"N": 400, "tol": "off"}))
    assert sol.objective == pytest.approx(fine.objective, rel=1e-5)


def test_a_ramp_between_saturated_arcs_refines_beside_it_to_a_verified_answer():
    """The pendulum's least-effort swing-up in T = 3 s under |u| <= 3 from N = 12 at the default
    settings: its effort ramps from -3 to +3 between two saturated arcs.  The ramp's ends are pinned
    and the mesh beside them is still refined by the defect, so the answer passes within a few
    rounds.  Rules out a ramp whose bracket swallows the neighbouring intervals (the defect stayed
    at 1.2e-2 on 12 rounds and 209 intervals, the answer unverified)."""
    data = {"model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
            "initial": {"q": [-np.pi / 2], "qd": [0.0]}, "final": {"q": [np.pi / 2], "qd": [0.0]},
            "horizon": {"T": 3.0}, "limits": {"tau_max": [3.0]}, "cost": {"effort": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 12}}
    sol = planner.solve(data)
    assert sol.ok and sol.verification.passed, sol.message
    assert sol.stats.stopped_by is None and len(sol.stats.rounds) <= 6, sol.message
    assert sol.verification.max_relative_defect <= 1e-3
