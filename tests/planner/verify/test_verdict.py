"""The verification rule (planner.verify.verdict.verify) on trajectories whose every number is known:
a point mass moved by a cubic (exact torque 6 - 12 t) and the same motion with wrong torques; the
deadline between its checks, on a clock the test drives; and the constraint blocks' own dense
checks (a task-space goal) entering ``limit_violations`` and ``passed``."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import planner
import planner.verify.verdict as verdict
from planner.problem import bind
from planner.terms.task_space.spec import CHECK_ATOL
from planner.verify.saved import rebuilt_time_function
from planner.verify.verdict import VerificationDeadline, verify
from tests.planner.support import point_mass, trajectory
from tests.planner.terms.test_task_space_truth import TURNTABLE

BREAKS = np.linspace(0.0, 1.0, 11)
Q, QD = [0.0, 0.0, 3.0, -2.0], [0.0, 6.0, -6.0]  # q = 3 t^2 - 2 t^3: 0 to 1 m, at rest at both ends


def _cubic(torque_factor: float = 1.0):
    """The rest-to-rest cubic of the unit point mass with its exact force ``m qdd = 6 - 12 t``
    times ``torque_factor``."""
    return trajectory(BREAKS, [Q], [QD], [[6.0 * torque_factor, -12.0 * torque_factor]])


def test_the_exact_forces_pass_and_wrong_ones_fail_by_their_exact_relative_defect():
    """Forces 1.5x the exact ones: the defect is 0.5 |6 - 12 t|, largest 3 N at both ends, and the
    effort scale is the largest effort magnitude (9 N, no actuator limit): 1/3 exactly."""
    good = verify(point_mass(), _cubic())
    assert good.passed and good.max_relative_defect < 1e-12
    bad = verify(point_mass(), _cubic(1.5))
    assert not bad.passed
    assert bad.max_relative_defect == pytest.approx(1.0 / 3.0, rel=1e-9)
    assert bad.effort_scale == pytest.approx([9.0], rel=1e-12)
    assert bad.breakpoints == pytest.approx(list(BREAKS), abs=0) and all(type(v) is float for v in bad.breakpoints)


@pytest.mark.parametrize("extra, fix", [
    ({}, "mesh refinement stopped short of it (see why below)"),  # refinement on by default
    ({"transcription": {"tol": "off"}},
     "mesh refinement is off: set transcription.tol (e.g. 1e-3) to refine to it, or raise transcription.N"),
    ({"method": "toppra"}, "a finer path or sampling"),
])
def test_a_failed_defect_names_its_size_the_tolerance_and_the_fix_that_fits_the_method(extra, fix):
    """Rules out a note that suggests refinement to a fixed mesh (or the reverse), or to a
    retiming method, which has no mesh."""
    v = verify(point_mass(**extra), _cubic(1.5))
    (note,) = [n for n in v.notes if n.startswith("dynamics defect")]
    assert note.startswith(f"dynamics defect 0.333 of the effort scale exceeds defect_tol = {v.defect_tol:.3g} "
                           f"(worst on interval ")
    assert note.endswith(f" of 10): {fix}")


LABELS = ["before the dense grid", "the dense grid", "the limits and the dynamics defect", "the forward simulations"]


@pytest.mark.parametrize("k", range(len(LABELS)))
def test_a_deadline_stops_verification_at_the_next_check_and_names_the_check_under_way(k, monkeypatch):
    """verify looks at the clock before each of its four stages; on a clock that advances one
    second per look, a deadline between look k and k + 1 stops it at look k + 1, naming it.
    Rules out a check that is skipped or names another stage."""
    looks = iter(range(100))
    monkeypatch.setattr(verdict, "time", SimpleNamespace(monotonic=lambda: float(next(looks))))
    with pytest.raises(VerificationDeadline) as info:
        verify(point_mass(), _cubic(), deadline_at=k - 0.5)
    assert info.value.during == LABELS[k]
    assert str(info.value) == f"the deadline passed during verification ({LABELS[k]})"


def test_no_deadline_or_one_not_reached_runs_every_check(monkeypatch):
    looks = iter(range(100))
    monkeypatch.setattr(verdict, "time", SimpleNamespace(monotonic=lambda: float(next(looks))))
    assert verify(point_mass(), _cubic(), deadline_at=3.5).passed  # the 4th look is at 3
    assert verify(point_mass(), _cubic()).passed


@pytest.fixture(scope="module")
def turned():
    """The turntable turned to a goal 1.0 rad round (exact): its answer and problem data."""
    data = {"name": "turntable_goal", "model": {"urdf_text": TURNTABLE, "tip": "arm"},
            "initial": {"q": [0.0], "qd": [0.0]}, "final": {"qd": [0.0]}, "horizon": {"T": 1.0},
            "cost": {"effort": 1.0}, "goals": [{"frame": "arm", "rpy": [0.0, 0.0, 1.0]}],
            "transcription": {"method": "hermite_simpson", "N": 20, "tol": "off"}, "solver": {"tol": 1e-10}}
    sol = planner.solve(data)
    assert sol.ok and sol.verification.passed
    return sol, data


def test_a_goal_missed_on_the_dense_grid_is_a_limit_violation_of_its_exact_excess(turned):
    """The same trajectory checked against the goal turned 0.2 rad further, with a 0.05 rad
    tolerance: it ends 0.2 rad away (scipy's angle), so ``goals[0].orientation`` exceeds by
    0.2 - 0.05 - CHECK_ATOL and the answer fails, naming it.  Rules out a constraint block's
    dense check dropped from the verdict or stored without its value."""
    sol, data = turned
    assert sol.verification.limit_violations["goals[0].orientation"] == 0.0
    moved = dict(data, goals=[{"frame": "arm", "rpy": [0.0, 0.0, 1.2], "orientation_tol": 0.05}])
    fn = rebuilt_time_function(bind(data), sol)
    assert fn is not None
    v = verify(bind(moved), fn)
    angle = float(np.linalg.norm((Rotation.from_euler("z", 1.2).inv()
                                  * Rotation.from_euler("z", float(sol.trajectory.q[-1][0]))).as_rotvec()))
    assert angle == pytest.approx(0.2, abs=1e-6)
    assert v.limit_violations["goals[0].orientation"] == pytest.approx(angle - 0.05 - CHECK_ATOL, abs=1e-9)
    assert v.max_limit_violation == v.limit_violations["goals[0].orientation"]
    assert not v.passed and v.max_relative_defect <= v.defect_tol
    assert any(n.startswith("goals[0].orientation: frame arm ends 0.2 rad from its target") for n in v.notes)
    assert any(n.startswith("limits exceeded on the dense grid: goals[0].orientation by ") for n in v.notes)
    assert math.isfinite(v.max_limit_violation)
