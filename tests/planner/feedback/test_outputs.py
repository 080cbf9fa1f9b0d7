"""The gains everywhere the trajectory goes: JSON, NPZ and the service's binary encoding carry them and
read back; the ROS form carries none (docs say where they are); ``collocate plot --closed-loop`` draws the runs."""

import numpy as np
import pytest

from planner.results.output import npz_arrays, read_solution, to_ros, write_solution
from planner.results.plots import RunTrace, plot_solution
from service.encoding import decode_solution, encode_solution

GAIN_ARRAYS = ("t", "K", "breaks", "coeffs", "S0", "Qf", "tail_K")


def _same_gains(a, b) -> None:
    for key in GAIN_ARRAYS:
        np.testing.assert_array_equal(np.asarray(getattr(a, key)), np.asarray(getattr(b, key)), err_msg=key)
    assert (a.Q, a.R, a.qf, a.state_names, a.input_names) == (b.Q, b.R, b.qf, b.state_names, b.input_names)
    np.testing.assert_array_equal(a.at(np.linspace(0, 2, 17)), b.at(np.linspace(0, 2, 17)))


def test_json_carries_the_gains_and_the_closed_loop_and_reads_them_back(cartpole, tmp_path):
    _, sol = cartpole
    path = write_solution(sol, tmp_path / "cp.json")
    back = read_solution(path)
    _same_gains(back.gains, sol.gains)
    assert back.verification.closed_loop == sol.verification.closed_loop
    np.testing.assert_array_equal(back.gain(0.7), sol.gain(0.7))


def test_npz_carries_the_gains_as_arrays(cartpole, tmp_path):
    _, sol = cartpole
    path = write_solution(sol, tmp_path / "cp.npz")
    with np.load(path, allow_pickle=False) as z:
        for key in GAIN_ARRAYS:
            np.testing.assert_array_equal(z[f"gains_{key}"], np.asarray(getattr(sol.gains, key)), err_msg=key)
        assert z["gains_K"].shape == (len(sol.trajectory.t), 1, 4)
        assert list(z["gains_state_names"]) == sol.gains.state_names
        assert list(z["gains_input_names"]) == sol.gains.input_names
        assert str(z["gains_qf"]) == "lqr"
        np.testing.assert_array_equal(z["gains_R"], sol.gains.R)
        assert bool(z["closed_loop_passed"]) is sol.verification.closed_loop.passed
    # a solution without gains writes none
    plain = sol.model_copy(update={"gains": None})
    assert not any(k.startswith("gains_") for k in npz_arrays(plain))


def test_the_binary_encoding_carries_the_gains(cartpole):
    _, sol = cartpole
    back = decode_solution(encode_solution(sol, "binary"))
    _same_gains(back.gains, sol.gains)
    assert back.verification.closed_loop == sol.verification.closed_loop
    json_back = decode_solution(encode_solution(sol, "json"))
    _same_gains(json_back.gains, sol.gains)


def test_the_ros_form_has_no_gains_and_the_docs_say_where_they_are(cartpole):
    from tests.support import REPO

    _, sol = cartpole
    assert set(to_ros(sol)) == {"header", "joint_names", "points"}
    page = (REPO / "docs" / "feedback.md").read_text(encoding="utf-8")
    assert "gains_K" in page and "ROS" in page


def test_plot_draws_the_closed_loop_runs_beside_the_nominal(cartpole, tmp_path, monkeypatch):
    from collocate.cli import main
    import planner.results.plots as plots

    _, sol = cartpole
    saved = write_solution(sol, tmp_path / "cp.json")
    drawn: list = []
    real = plots.plot_solution

    def spy(solution, out, **kwargs):
        drawn.append(kwargs.get("runs", ()))
        return real(solution, out, **kwargs)

    monkeypatch.setattr("collocate.commands.plot_solution", spy)
    out = tmp_path / "cp.png"
    assert main(["plot", str(saved), "--closed-loop", "-o", str(out)]) == 0
    assert out.stat().st_size > 0
    (runs,) = drawn
    assert [r.label for r in runs] == [r.label for r in sol.verification.closed_loop.runs]
    by_label = {r.label: r for r in runs}
    run = by_label["+positions"]
    assert run.q.shape == (len(run.t), 2) and run.tau.shape == (len(run.t), 1)
    np.testing.assert_allclose(run.q[0], np.asarray(sol.trajectory.q)[0] + 0.05, atol=1e-12)
    final = np.concatenate([run.q[-1], run.qd[-1]])
    x_T = np.concatenate([np.asarray(sol.trajectory.q)[-1], np.asarray(sol.trajectory.qd)[-1]])
    err = sol.verification.closed_loop.runs[[r.label for r in runs].index("+positions")].final_state_error
    assert np.max(np.abs(final - x_T)) == pytest.approx(err, rel=1e-9, abs=1e-12)


def test_plot_refuses_closed_loop_without_gains(cartpole, tmp_path):
    from collocate.cli import main

    _, sol = cartpole
    saved = write_solution(sol.model_copy(update={"gains": None}), tmp_path / "plain.json")
    assert main(["plot", str(saved), "--closed-loop", "-o", str(tmp_path / "x.png")]) != 0


def test_plot_solution_accepts_traces_directly(cartpole, tmp_path):
    _, sol = cartpole
    t = np.asarray(sol.trajectory.t)
    run = RunTrace("shifted", t, np.asarray(sol.trajectory.q) + 0.1, np.asarray(sol.trajectory.qd),
                   np.asarray(sol.trajectory.tau))
    assert plot_solution(sol, tmp_path / "p.png", runs=[run]).stat().st_size > 0


def test_collocate_check_re_simulates_the_saved_gains(cartpole, tmp_path):
    from planner.verify.saved import check_saved

    _, sol = cartpole
    back = read_solution(write_solution(sol, tmp_path / "cp.json"))
    ver = check_saved(back)
    assert ver.passed and ver.closed_loop is not None and ver.closed_loop.passed
    mine = {r.label: r.final_state_error for r in ver.closed_loop.runs}
    theirs = {r.label: r.final_state_error for r in sol.verification.closed_loop.runs}
    assert mine.keys() == theirs.keys()
    for label, err in theirs.items():
        assert mine[label] == pytest.approx(err, rel=1e-9, abs=1e-12)
    missing = check_saved(back.model_copy(update={"gains": None}))
    assert not missing.passed and any("no gains" in n for n in missing.notes)
