"""Faults of the collocation pipeline (planner/collocation/*) that a solve's answer shows.

Each test states the wrong answer it rules out; the values are exact (a sample count, the known
optimum of a problem the scheme solves exactly) or follow from the problem's own data.
"""

from __future__ import annotations

import time

import pytest

import planner
from planner.errors import ProblemError
from planner.results.solution import Status


def _block(**extra) -> dict:
    data = {"name": "block", "model": {"name": "point_mass"}, "initial": {"q": [0.0], "qd": [0.0]},
            "final": {"q": [1.0], "qd": [0.0]}, "horizon": {"T_min": 0.5, "T_max": 1.0},
            "cost": {"effort": 1.0, "time": 1.0}, "transcription": {"method": "hermite_simpson", "N": 10}}
    data.update(extra)
    return data


def test_an_output_rate_beyond_max_samples_at_the_longest_horizon_is_refused_before_solving():
    """dt = 0.01 s up to T_max = 1 s: samples at 0, 0.01, ..., 1 and one more for the end, 102.
    output.max_samples = 101 is refused naming output.dt with that count; 102 is solved.  Rules
    out the count taken at T_min, off by one, or the refusal of a rate that fits."""
    with pytest.raises(ProblemError) as err:
        planner.solve(_block(output={"dt": 0.01, "max_samples": 101}))
    assert err.value.field == "output.dt"
    assert str(err.value) == "output.dt: 0.01 s over up to 1.0 s gives 102 samples (output.max_samples = 101)"
    sol = planner.solve(_block(output={"dt": 0.01, "max_samples": 102}))
    assert sol.ok and len(sol.trajectory.t) <= 102


def test_prebuild_builds_the_problems_nlp_and_its_coarse_starts_once_and_then_solves_hit_the_cache():
    """transcription.coarse_start = "on" with N = 40: a solve uses two NLPs, on 40 and on
    max(10, 40 // 4) = 10 intervals.  prebuild (a service worker's start-up) builds exactly those
    two, a second prebuild none, and the solves that follow (the problem, and the N = 10 problem
    itself) find their NLP in the cache.  Rules out a prebuild that builds nothing, only one, or
    reports builds it did not do."""
    from planner.collocation import prebuild
    from planner.nlp.compiled import CACHE
    from planner.problem import bind

    CACHE.clear()
    problem = dict(_block(), transcription={"method": "hermite_simpson", "N": 40, "coarse_start": "on"})
    assert prebuild(bind(problem)) == 2
    assert prebuild(bind(problem)) == 0
    coarse = dict(_block(), transcription={"method": "hermite_simpson", "N": 10, "coarse_start": "off"})
    assert prebuild(bind(coarse)) == 0
    assert planner.solve(problem).stats.cache_hit and planner.solve(coarse).stats.cache_hit


def test_a_solve_that_finds_its_nlp_in_the_cache_reports_no_build_time():
    """The second solve of one structure builds nothing: its build time is exactly 0, also when
    its deadline has already passed (a timeout before the first iteration).  Rules out the first
    build counted again on every cache hit, in either answer."""
    problem = _block(transcription={"method": "hermite_simpson", "N": 13})
    first = planner.solve(problem)
    assert first.stats.cache_hit or first.stats.build_time > 0.0
    again = planner.solve(problem)
    assert again.stats.cache_hit and again.stats.build_time == 0.0
    late = planner.solve(problem, deadline_at=time.monotonic() - 1.0)
    assert late.status is Status.TIMEOUT and late.stats.return_status == "not started"
    assert late.stats.cache_hit and late.stats.build_time == 0.0


@pytest.mark.parametrize("mode,N,guess,used", [("on", 40, False, True), ("off", 40, False, False),
                                               ("auto", 40, False, False), ("auto", 80, False, True),
                                               ("on", 40, True, False)])
def test_the_coarse_start_runs_exactly_when_transcription_coarse_start_says(mode, N, guess, used):
    """``coarse_start``: "on" always, "auto" from N = 80, "off" never, and never over a given guess
    (the guess is the user's start).  Rules out a coarse start never run, run only with a guess, or
    run over the user's guess; the attempts list of the message is what the user reads, and the
    answer is the same optimum either way (the block's effort + time optimum, to 1e-6)."""
    extra = {"initial_guess": {"t": [0.0, 1.0], "q": [[0.0], [1.0]]}} if guess else {}
    sol = planner.solve(_block(transcription={"method": "hermite_simpson", "N": N, "coarse_start": mode}, **extra))
    assert sol.ok, sol.message
    assert ("coarse start on N = " in sol.message) is used, sol.message
    reference = planner.solve(_block(transcription={"method": "hermite_simpson", "N": N, "coarse_start": "off"}))
    assert sol.objective == pytest.approx(reference.objective, rel=1e-6)


def test_a_first_start_that_ends_infeasible_is_retried_from_the_other_starts():
    """The Drake-benchmark acrobot on N = 25 from the straight line: IPOPT ends that start at a
    point of local infeasibility, and the solve goes on to the next start (passive efforts), which
    converges.  Rules out a solve that answers its first failed start (no retry by default)."""
    pi = 3.141592653589793
    sol = planner.solve({
        "name": "acrobot_drake", "model": {"name": "acrobot", "params": {"b1": 0.1, "b2": 0.1}},
        "initial": {"q": [-pi / 2, 0.0], "qd": [0.0, 0.0]}, "final": {"q": [pi / 2, 0.0], "qd": [0.0, 0.0]},
        "horizon": {"T_min": 2.0, "T_max": 6.0, "T_guess": 4.0}, "limits": {"tau_max": [8.0]},
        "cost": {"effort": 1.0, "time": 1.0}, "transcription": {"method": "hermite_simpson", "N": 25, "tol": "off"},
        "output": {"dt": 0.01}})
    assert sol.ok, sol.message
    assert "initial guess: infeasible" in sol.message and "passive efforts: optimal" in sol.message, sol.message
