"""One time budget for toppra and ruckig: where a solve looks at the clock, and what it answers.

Where the work stops is tested with a budget that runs out at its n-th look (no timing involved);
real deadlines are only checked for their status.  Overshoot in seconds is measured by
``python -m bench.bench_retiming``, not asserted here.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import planner
from planner.problem import bind
from planner.retiming.common import Budget, OutOfTime
from planner.retiming.path import problem_path
from planner.retiming.timing import CHECK_EVERY, retime
from planner.results.solution import Status
from tests.support import REPO

ARM2_LINE = {"name": "arm2_line", "method": "toppra", "model": {"name": "arm2"},
             "initial": {"q": [-np.pi / 2, 0.0]}, "final": {"q": [0.0, np.pi / 2]},
             "limits": {"tau_max": [40.0, 40.0]}}


class Countdown:
    """A budget that runs out at its ``looks``-th look at the clock, recording where each look was."""

    def __init__(self, looks: float = float("inf")) -> None:
        self.looks = looks
        self.seen: list[str] = []

    def check(self, during: str) -> None:
        self.seen.append(during)
        if len(self.seen) >= self.looks:
            raise OutOfTime(during)

    def left(self) -> float:
        return float("inf")  # never short of time for a step it estimates; only the looks count

    def timeout_message(self, during: str) -> str:
        return f"the countdown ran out during {during}"


def _line(grid_points: int):
    bound = bind({**ARM2_LINE, "path": {"grid_points": grid_points}})
    return bound, problem_path(bound)


def test_toppra_looks_at_the_clock_inside_its_passes_and_stops_there():
    bound, path = _line(2000)
    free = Countdown()
    full = retime(bound, path, budget=free)
    assert full.status == Status.OPTIMAL
    in_pass = [k for k, where in enumerate(free.seen) if where == "toppra pass 1"]
    # 1999 stages: two stage problems each backward, one forward, a look every CHECK_EVERY of them
    assert len(in_pass) >= 3 * 1999 // CHECK_EVERY
    stopped = retime(bound, path, budget=Countdown(in_pass[2] + 1))   # the third look inside pass 1
    assert stopped.status == Status.TIMEOUT and stopped.fn is None and stopped.timing is None
    assert stopped.passes == 1 and "during toppra pass 1" in stopped.message


def test_toppra_looks_at_the_clock_between_passes_and_stops_before_the_next():
    bound, path = _line(200)
    free = Countdown()
    full = retime(bound, path, budget=free)
    assert full.status == Status.OPTIMAL and full.passes >= 2   # the first pass exceeds 40 N m between points
    before_second = free.seen.index("toppra pass 2")
    stopped = retime(bound, path, budget=Countdown(before_second + 1))
    assert stopped.status == Status.TIMEOUT and stopped.passes == 1 < full.passes
    assert stopped.time_optimal_duration == pytest.approx(full.time_optimal_duration, rel=1e-12)


def test_toppra_torque_setup_and_self_check_are_chunked():
    bound, path = _line(5000)
    free = Countdown()
    retime(bound, path, budget=free)
    assert free.seen.count("toppra's torque constraints") >= 5          # 5000 grid points, 1000 per chunk
    assert free.seen.count("toppra's check between grid points") >= 10   # ~100,000 points, 4000 per chunk


def _slow_looks(monkeypatch, seconds: float = 0.005) -> None:
    """Every look at the clock of a retiming budget first sleeps ``seconds``: toppra on 20000
    grid points looks at it hundreds of times (once every CHECK_EVERY stage problems), so it lasts
    at least about a second on any machine, and a 0.2 s budget always ends it."""
    original = Budget.check

    def check_slowly(self, during):
        time.sleep(seconds)
        return original(self, during)

    monkeypatch.setattr(Budget, "check", check_slowly)


def test_a_deadline_shorter_than_a_large_toppra_grid_needs_ends_as_a_timeout(monkeypatch):
    _slow_looks(monkeypatch)
    data = planner.load_problem(REPO / "problems" / "arm2_toppra.toml").model_dump(mode="json", exclude_none=True)
    data["path"]["grid_points"] = 20000
    sol = planner.solve(data, deadline_at=time.monotonic() + 0.2)
    assert sol.status == Status.TIMEOUT and sol.trajectory is None
    assert "deadline" in sol.message and sol.extra["toppra"]["passes"] <= 1


def test_solver_max_wall_time_bounds_toppra_too(monkeypatch):
    _slow_looks(monkeypatch)
    data = planner.load_problem(REPO / "problems" / "arm2_toppra.toml").model_dump(mode="json", exclude_none=True)
    data["path"]["grid_points"] = 20000
    data["solver"] = {"max_wall_time": 0.2}
    sol = planner.solve(data)
    assert sol.status == Status.TIMEOUT and "solver.max_wall_time = 0.2 s" in sol.message


@pytest.mark.parametrize("name", ["arm2_ruckig", "arm2_toppra", "arm2_collocation_toppra"])
def test_a_deadline_already_past_is_a_timeout_for_every_retiming_method(name):
    problem = planner.load_problem(REPO / "problems" / f"{name}.toml")
    sol = planner.solve(problem, deadline_at=time.monotonic() - 1.0)
    assert sol.status == Status.TIMEOUT and sol.trajectory is None and sol.message


def test_ruckig_answer_whose_verification_cannot_fit_is_a_timeout_not_a_late_answer():
    problem = planner.load_problem(REPO / "problems" / "arm2_ruckig.toml")
    sol = planner.solve(problem, deadline_at=time.monotonic() + 1e-3)  # ruckig itself takes microseconds
    assert sol.status == Status.TIMEOUT and "verification" in sol.message and "not verified" in sol.message
    assert planner.solve(problem).status == Status.OPTIMAL  # with the default budget it fits
