"""Where ``refine()`` stops, and what the answer says of it, on a small minimum-time solve.

The double integrator's minimum time (rest to rest over 1 m, |u| <= 1: T = 2) on a coarse
trapezoidal mesh with a tight ``transcription.tol``, so that its first round never ends the
refinement.  The stops are made by construction, never by the machine's speed: an iteration cap
that the first solve cannot converge within, and a clock (the refinement's own ``time``) that
reads past the deadline once the first round is done.  Also: an objective_tol out of the
trapezoid's reach stops at the budget the defect sets, and the width switches are bracketed at.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

import planner
from planner.collocation import refine as refine_module


def _di(**transcription) -> dict:
    return dict(name="di_stops", model={"name": "point_mass"}, initial={"q": [0.0], "qd": [0.0]},
                final={"q": [1.0], "qd": [0.0]}, horizon={"T_min": 0.5, "T_max": 10.0, "T_guess": 2.0},
                limits={"tau_max": [1.0]}, cost={"time": 1.0},
                transcription=dict({"method": "trapezoidal", "N": 10, "tol": 1e-6}, **transcription))


def _quarter_turn(**transcription) -> dict:
    """A pendulum's least-effort quarter turn in 2 s on a trapezoidal mesh: smooth, no switch."""
    return dict(_di(**transcription), name="quarter_turn", model={"name": "pendulum"}, horizon={"T": 2.0},
                final={"q": [math.pi / 2], "qd": [0.0]}, limits={}, cost={"effort": 1.0})


def test_a_first_solve_that_does_not_converge_is_answered_unrefined_and_says_so():
    """Three IPOPT iterations cannot reach the optimum: the answer is that first solve's, one
    round, stopped by its status, and its message says the mesh was not refined."""
    sol = planner.solve(dict(_di(), solver={"max_iter": 3}))
    assert not sol.ok
    assert sol.stats.stopped_by == "status" and len(sol.stats.rounds) == 1
    assert "(the first solve did not converge, so its mesh was not refined)" in sol.message, sol.message


def test_a_deadline_that_passes_after_the_first_round_stops_the_refinement_with_that_answer(monkeypatch):
    """The first round converges (its deadline is far off), then the refinement's clock reads past
    it: the answer is that round's (optimal, one round, T near 2), stopped by the wall time, and
    its message says so."""
    monkeypatch.setattr(refine_module, "time", SimpleNamespace(perf_counter=time.perf_counter,
                                                               monotonic=lambda: math.inf))
    sol = planner.solve(_di(), deadline_at=time.monotonic() + 1e6)
    assert sol.ok, sol.message
    assert sol.stats.stopped_by == "solver.max_wall_time" and len(sol.stats.rounds) == 1
    assert "(solver.max_wall_time ran out)" in sol.message, sol.message
    assert abs(sol.final_time - 2.0) < 0.1


def test_an_objective_tol_out_of_reach_stops_at_objective_growth_times_the_intervals_the_defect_needed():
    """The least-effort move (T = 2 s fixed) on 10 trapezoidal intervals: the effort is linear in
    time, the states cubic, so the first round's defect is round-off, within tol; the trapezoid's
    objective estimate cannot reach objective_tol = 1e-12 within OBJECTIVE_GROWTH x those 10
    intervals, so the refinement stops there, at 40 intervals, and says why."""
    data = dict(_di(tol=1e-3, objective_tol=1e-12), horizon={"T": 2.0}, cost={"effort": 1.0}, limits={})
    sol = planner.solve(data)
    assert sol.ok, sol.message
    rounds = [r.intervals for r in sol.stats.rounds]
    assert rounds[0] == 10 and sol.stats.rounds[0].max_defect <= 1e-3
    assert sol.stats.stopped_by == "transcription.objective_tol"
    assert rounds[-1] == refine_module.OBJECTIVE_GROWTH * 10, rounds
    assert f"more than {refine_module.OBJECTIVE_GROWTH:g}x the 10 intervals the defect needed" in sol.message, sol.message


@pytest.mark.parametrize("objective_tol, width", [(1e-6, refine_module.EVENT_WIDTH), (3e-4, 3e-4), ("off", 1e-3)])
def test_switches_are_bracketed_at_the_width_they_are_judged_resolved_at(monkeypatch, objective_tol, width):
    """Radau (efforts may jump at mesh points) on N = 11, where the double integrator's switch at
    T / 2 is inside an interval, tol = 1e-3: every round's new mesh brackets the switches at the
    width they are judged resolved at, the smaller of tol and objective_tol, never below
    EVENT_WIDTH of T (the spy records both; the answer is the minimum time 2)."""
    seen = {"unresolved": [], "next_mesh": []}
    real_unresolved, real_next_mesh = refine_module.unresolved, refine_module.next_mesh

    def unresolved(br, switches, tol, continuous=False):
        seen["unresolved"].append(tol)
        return real_unresolved(br, switches, tol, continuous)

    def next_mesh(*args, **kwargs):
        seen["next_mesh"].append(kwargs["switch_tol"])
        return real_next_mesh(*args, **kwargs)

    monkeypatch.setattr(refine_module, "unresolved", unresolved)
    monkeypatch.setattr(refine_module, "next_mesh", next_mesh)
    sol = planner.solve(_di(method="radau", degree=3, N=11, tol=1e-3, objective_tol=objective_tol))
    assert sol.ok, sol.message
    assert seen["next_mesh"], "no round was refined"
    assert seen["next_mesh"] == pytest.approx([width] * len(seen["next_mesh"]), rel=1e-15)
    assert seen["unresolved"] == pytest.approx([width] * len(seen["unresolved"]), rel=1e-15)
    assert abs(sol.final_time - 2.0) < 1e-3


def test_a_far_deadline_changes_no_round():
    """A deadline a million seconds off (the service passes one with every query) leaves the
    refinement as it is without one: the same meshes, iterations and answer, every round solved
    from the previous round's trajectory."""
    free = planner.solve(_di())
    timed = planner.solve(_di(), deadline_at=time.monotonic() + 1e6)
    assert free.ok and timed.ok, (free.message, timed.message)
    assert len(free.stats.rounds) >= 2
    assert [(r.intervals, r.iterations) for r in timed.stats.rounds] == \
        [(r.intervals, r.iterations) for r in free.stats.rounds]
    assert timed.objective == pytest.approx(free.objective, rel=1e-12)


def test_a_refinement_stopped_above_tol_says_so_in_its_message_and_verification():
    """A pendulum's least-effort quarter turn on 10 trapezoidal intervals: two rounds cannot bring
    its defect within tol = 1e-6, so the answer stops at transcription.max_rounds, its summary
    compares the defect with '>', and its verification notes that the refinement stopped before
    tol."""
    sol = planner.solve(_quarter_turn(max_rounds=2))
    assert sol.ok, sol.message
    assert sol.stats.stopped_by == "transcription.max_rounds" and len(sol.stats.rounds) == 2
    assert sol.verification.max_relative_defect > 1e-6
    assert f"max defect {sol.verification.max_relative_defect:.2e} > tol 1e-06" in sol.message, sol.message
    assert "<= tol" not in sol.message
    assert any(n.startswith("mesh refinement stopped before tol: transcription.max_rounds = 2 reached")
               for n in sol.verification.notes), sol.verification.notes
    assert not sol.verification.passed


def test_a_problem_that_must_stay_uniform_refines_by_raising_n_uniformly(monkeypatch):
    """A block that assumes a uniform mesh (none ships; the rule is stood in for) makes every
    round's mesh uniform: N grows by at least 1.25x and at most MAX_GROWTH x a round, to multiples
    of N_STEP, until the defect is within tol, and the verification says why it stayed uniform."""
    monkeypatch.setattr(refine_module, "uniform_only", lambda bound: "the test's block assumes a uniform mesh")
    sol = planner.solve(_quarter_turn(tol=1e-4))
    assert sol.ok and sol.verification.passed, sol.message
    Ns = [r.intervals for r in sol.stats.rounds]
    assert len(Ns) >= 3, Ns
    for a, b in zip(Ns[:-1], Ns[1:]):
        assert 1.25 * a <= b <= refine_module.MAX_GROWTH * a + refine_module.N_STEP and b % refine_module.N_STEP == 0, Ns
    lengths = np.diff(np.union1d(np.asarray(sol.knots.t)[sol.knots.interval_starts], [sol.knots.t[-1]]))
    assert len(lengths) == Ns[-1]
    assert np.ptp(lengths) < 1e-9 * sol.final_time, (min(lengths), max(lengths))
    assert "refined uniformly: the test's block assumes a uniform mesh" in sol.verification.notes


def test_without_an_objective_tol_an_open_switch_ends_the_rounds_once_the_objective_settles():
    """objective_tol = "off", tol = 1e-3: the trapezoid cannot pin the double integrator's switch
    closer than tol, so the rounds that bracket it go on until the objective changes by at most
    SAFETY * SETTLED * tol of max(1, |J|); every earlier bracketing round changed it by more.
    The last minimum time is then within 1e-5 of 2."""
    sol = planner.solve(_di(tol=1e-3, objective_tol="off"))
    assert sol.ok and sol.verification.passed, sol.message
    J = [r.objective for r in sol.stats.rounds]
    limit = refine_module.SAFETY * refine_module.SETTLED * 1e-3
    changes = [abs(b - a) / max(1.0, abs(b)) for a, b in zip(J[:-1], J[1:])]
    assert len(J) >= 3, J
    assert changes[-1] <= limit and all(c > limit for c in changes[:-1]), changes
    assert all(r.switches for r in sol.stats.rounds[1:])
    assert abs(sol.final_time - 2.0) < 1e-5


def test_a_round_that_kept_n_and_hardly_cut_the_defect_grows_the_mesh_assuming_first_order(monkeypatch):
    """A round on the same N whose defect fell less than 1 / STALLED: its error model is off, so
    the next mesh assumes the defect falls only as h (rate 1, not the trapezoid's 2) and has at
    least STALL_GROWTH times the intervals.  Made by construction: the first mesh the rounds ask
    for is the first round's own, so the second round repeats it and its defect does not fall."""
    real = refine_module.next_mesh
    calls = []

    def same_mesh_first(breaks, defects, tol, rate, N0, *args, **kwargs):
        calls.append({"N": len(breaks) - 1, "rate": rate, "min_intervals": kwargs.get("min_intervals", 0)})
        if len(calls) == 1:
            return np.diff(np.asarray(breaks, dtype=float))
        return real(breaks, defects, tol, rate, N0, *args, **kwargs)

    monkeypatch.setattr(refine_module, "next_mesh", same_mesh_first)
    sol = planner.solve(_quarter_turn(max_rounds=3))
    rounds = sol.stats.rounds
    assert len(rounds) == 3 and rounds[0].intervals == rounds[1].intervals == 10, [r.intervals for r in rounds]
    assert rounds[1].max_defect > refine_module.STALLED * rounds[0].max_defect
    normal, stalled = calls[0], calls[1]
    assert normal["rate"] == 2 and normal["min_intervals"] == 0, normal
    assert stalled["rate"] == 1, stalled
    assert stalled["min_intervals"] == math.ceil(refine_module.STALL_GROWTH * 10), stalled
    assert rounds[2].intervals >= math.ceil(refine_module.STALL_GROWTH * 10)
