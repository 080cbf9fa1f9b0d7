"""Batch logic in-process: path expansion, sweep expansion, warm-start chaining, error capture."""

import pytest

from collocate.batch import expand_paths, load_tasks, output_stem, run_sweep, run_task, solve_one, sweep_members
from planner.errors import ProblemError
from planner.problem import parse_problem
from planner.results.solution import Status
from tests.support import FAST_PROBLEM_TOML, make_solution

BASE = {"name": "di", "model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]},
        "final": {"q": [1], "qd": [0]}, "horizon": {"T_min": 0.5, "T_max": 10}, "limits": {"tau_max": [1.0]},
        "cost": {"time": 1.0}, "transcription": {"method": "trapezoidal", "N": 10}}


def _problem(**extra):
    return parse_problem({**BASE, **extra})


def test_a_problem_without_sweep_is_one_member():
    p = _problem()
    assert sweep_members(p) == [("di", p)]


def test_sweep_members_are_labelled_and_overridden_in_order():
    members = sweep_members(_problem(sweep={"limits.tau_max": [[4], [6], [8]]}))
    assert [label for label, _ in members] == ["di[limits.tau_max=[4]]", "di[limits.tau_max=[6]]",
                                               "di[limits.tau_max=[8]]"]
    assert [m.limits.tau_max for _, m in members] == [[4.0], [6.0], [8.0]]
    assert all(m.sweep is None and m.name == label for label, m in members)


def test_several_sweep_keys_are_zipped():
    members = sweep_members(_problem(sweep={"limits.tau_max": [[2], [3]], "transcription.N": [10, 20]}))
    assert [(m.limits.tau_max, m.transcription.N) for _, m in members] == [([2.0], 10), ([3.0], 20)]
    assert members[1][0] == "di[limits.tau_max=[3], transcription.N=20]"


def test_sweep_lists_of_different_lengths_name_the_field():
    with pytest.raises(ProblemError) as err:
        sweep_members(_problem(sweep={"limits.tau_max": [[2], [3]], "transcription.N": [10, 20, 30]}))
    assert err.value.field == "sweep.transcription.N"
    assert "same length" in err.value.reason


def test_an_empty_sweep_list_and_a_bad_value_name_the_field():
    with pytest.raises(ProblemError) as err:
        sweep_members(_problem(sweep={"limits.tau_max": []}))
    assert err.value.field == "sweep.limits.tau_max"
    with pytest.raises(ProblemError) as err:
        sweep_members(_problem(sweep={"transcription.N": [10, "many"]}))
    assert "transcription.N" in err.value.field


def test_run_sweep_warm_starts_each_member_from_the_last_converged_one():
    calls = []
    statuses = iter([Status.OPTIMAL, Status.INFEASIBLE, Status.OPTIMAL, Status.OPTIMAL])

    def fake_solve(problem, warm_start=None):
        calls.append((problem.limits.tau_max[0], None if warm_start is None else warm_start.extra["tau"]))
        sol = make_solution("point_mass", status=next(statuses))
        sol.extra["tau"] = problem.limits.tau_max[0]
        return sol

    members = sweep_members(_problem(sweep={"limits.tau_max": [[1], [2], [3], [4]]}))
    seen = []
    results = run_sweep(members, solve=fake_solve, on_result=seen.append, source="s.toml")
    assert calls == [(1.0, None), (2.0, 1.0), (3.0, 1.0), (4.0, 3.0)]  # skips the infeasible neighbour
    assert [r.warm_start for r in results] == [False, True, True, True]
    assert [r.index for r in results] == [0, 1, 2, 3] and seen == results
    assert [r.ok for r in results] == [True, False, True, True]
    assert "infeasible" in results[1].reason


def test_solve_one_turns_exceptions_into_failed_results():
    def invalid(problem, **_):
        raise ProblemError("limits.tau_max", "expected 1 value")

    def buggy(problem, **_):
        raise ZeroDivisionError("oops")

    r = solve_one(_problem(), source="p.toml", solve=invalid)
    assert not r.ok and r.invalid and r.status == "invalid"
    assert r.reason == "p.toml: limits.tau_max: expected 1 value"
    r = solve_one(_problem(), source="p.toml", solve=buggy)
    assert not r.ok and not r.invalid and r.status == "error"
    assert r.reason.startswith("p.toml: internal error: ZeroDivisionError: oops")


def test_solve_one_fills_in_a_missing_spec():
    def bare(problem, **_):
        sol = make_solution("point_mass")
        return sol.model_copy(update={"spec": None})

    r = solve_one(_problem(), solve=bare)
    assert r.solution.spec["name"] == "di" and r.solution.spec["model"]["name"] == "point_mass"


def test_expand_paths_takes_files_directories_and_globs_once_each(tmp_path):
    (tmp_path / "a.toml").write_text(FAST_PROBLEM_TOML)
    (tmp_path / "b.json").write_text("{}")
    (tmp_path / "notes.txt").write_text("not a problem")
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "c.toml").write_text(FAST_PROBLEM_TOML)
    files, missing = expand_paths([tmp_path, str(tmp_path / "a.toml"), str(tmp_path / "**" / "*.toml"),
                                   tmp_path / "nope.toml", str(tmp_path / "*.yaml")])
    assert [f.name for f in files] == ["a.toml", "b.json", "c.toml"]
    assert [why for _, why in missing] == ["no such file or directory", "the pattern matches no problem files"]


def test_load_tasks_reports_a_broken_file_with_its_field_and_keeps_the_rest(tmp_path):
    good = tmp_path / "good.toml"
    good.write_text(FAST_PROBLEM_TOML)
    bad = tmp_path / "bad.toml"
    bad.write_text(FAST_PROBLEM_TOML.replace("T = 1.0", "T = -1.0"))
    syntax = tmp_path / "syntax.toml"
    syntax.write_text('name = "unterminated\n')
    saved = tmp_path / "saved.json"
    saved.write_text(make_solution("point_mass").to_json())
    tasks = load_tasks([good, bad, syntax, saved])
    assert [t.error == "" for t in tasks] == [True, False, False, False]
    assert tasks[1].error.startswith(f"{bad}: horizon.T: ") and tasks[1].invalid
    assert tasks[2].error.startswith(f"{syntax}: invalid TOML")
    assert tasks[3].error == f"{saved}: this is a saved Solution, not a problem file"
    result, = run_task(tasks[1])
    assert not result.ok and result.status == "invalid" and result.source == str(bad)


def test_output_stems_are_unique_and_sweep_members_are_numbered(tmp_path):
    (tmp_path / "x").mkdir()
    (tmp_path / "y").mkdir()
    for d in ("x", "y"):
        (tmp_path / d / "p.toml").write_text(FAST_PROBLEM_TOML)
    tasks = load_tasks([tmp_path / "x" / "p.toml", tmp_path / "y" / "p.toml"])
    assert [t.stem for t in tasks] == ["x_p", "y_p"]
    from collocate.batch import Result
    assert output_stem(tasks[0], Result(name="n", index=3)) == "x_p_3"
    assert output_stem(tasks[0], Result(name="n")) == "x_p"



def crash_on_doomed(task):
    """A worker job for the test below: dies (like a segfault) on the task named doomed."""
    import os

    from collocate.batch import Result

    if task.stem == "doomed":
        os._exit(70)
    return [Result(name=task.stem, source=task.source, solution=make_solution("point_mass"))]


def test_a_dying_worker_fails_only_its_own_task(tmp_path):
    from collocate.batch import ProblemFile, run_local

    tasks = [ProblemFile(source=f"{name}.toml", stem=name, members=[(name, {})]) for name in ("a", "doomed", "b", "c")]
    tasks.append(ProblemFile(source="bad.toml", stem="bad", error="bad.toml: horizon.T: must be > 0"))
    done = []
    results = run_local(tasks, 2, lambda task, rs: done.append(task.stem), runner=crash_on_doomed)
    by_name = {r.name: r for r in results}
    assert [r.name for r in results] == ["a", "doomed", "b", "c", "bad"]  # task order
    assert by_name["a"].ok and by_name["b"].ok and by_name["c"].ok
    assert not by_name["doomed"].ok and "worker process died" in by_name["doomed"].reason
    assert by_name["bad"].status == "invalid"
    assert sorted(done) == ["a", "b", "bad", "c", "doomed"]  # each reported exactly once
