"""The hint for an answer that failed its verification: what failed, and the field that fixes it."""

from planner.results.hints import unverified, unverified_hint
from planner.results.solution import Status
from tests.support import make_solution


def _failed(tol=None, notes=(), violations=None, method="collocation", stopped=None):
    sol = make_solution("pendulum")
    sol.method = method
    sol.spec["transcription"]["tol"] = tol
    ver = sol.verification
    ver.passed, ver.max_relative_defect, ver.defect_tol = False, 0.05, 1e-3
    ver.notes = list(notes)
    ver.limit_violations = violations or {}
    if stopped is not None and "stopped_by" in type(sol.stats).model_fields:
        sol.stats.stopped_by = stopped
    elif stopped is not None:  # a Stats without the field yet: the attribute the hint reads
        sol.stats.__dict__["stopped_by"] = stopped
    return sol


def test_a_passed_or_unconverged_answer_gets_no_hint():
    sol = make_solution("pendulum")
    sol.verification.passed = True
    assert not unverified(sol) and unverified_hint(sol) is None
    failed = make_solution("pendulum", status=Status.INFEASIBLE)
    failed.verification.passed = False
    assert not unverified(failed) and unverified_hint(failed) is None


def test_a_fixed_mesh_is_told_to_set_transcription_tol():
    hint = unverified_hint(_failed(tol=None))
    assert "relative dynamics defect 5.00e-02 > 1e-03" in hint and "set transcription.tol" in hint


def test_a_refinement_stopped_by_a_limit_names_that_limit():
    """From ``stats.stopped_by`` where the Solution carries it, else from the verification's note."""
    by_note = unverified_hint(_failed(tol=1e-3, notes=["mesh refinement stopped before tol: "
                                                       "transcription.max_intervals = 1000 reached"]))
    assert "stopped at transcription.max_intervals" in by_note and "transcription.tol = 0.001" in by_note
    by_stats = unverified_hint(_failed(tol=1e-3, stopped="solver.max_wall_time"))
    assert "raise solver.max_wall_time" in by_stats


def test_limits_exceeded_are_listed_and_a_retimed_answer_is_not_told_about_meshes():
    hint = unverified_hint(_failed(tol=1e-3, violations={"tau_max": 0.2, "q_max": 0.0}, method="toppra"))
    assert "limits exceeded between the knots: tau_max" in hint and "q_max" not in hint
    assert "transcription" not in hint
