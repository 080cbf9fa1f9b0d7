"""Plots and animations: exact pixel size, not blank, several frames, and the drawn geometry."""

import math
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image, ImageChops

from planner.dynamics import build_model, register_ode_model
from planner.results.plots import PlotError, animate_solution, limits_from_spec, mechanism_points, panels, plot_solution
from planner.results.solution import Status
from tests.support import REPO, make_solution


def _not_blank(img: Image.Image) -> None:
    rgb = np.asarray(img.convert("RGB"), dtype=float)
    assert rgb.std() > 10, "the image is (almost) one colour"
    assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 20, "too few colours for lines, text and limits"


@pytest.mark.parametrize("model", ["acrobot", "cartpole", "planar_chain"])
def test_plot_has_the_requested_size_and_is_not_blank(tmp_path, model):
    path = plot_solution(make_solution(model), tmp_path / "p.png", size=(800, 600))
    with Image.open(path) as img:
        assert img.format == "PNG" and img.size == (800, 600)
        _not_blank(img)


def test_plot_draws_the_limits_from_the_spec(tmp_path):
    sol = make_solution("pendulum", tau_max=5.0)
    with_limits = plot_solution(sol, tmp_path / "a.png")
    sol.spec["limits"] = {}
    without = plot_solution(sol, tmp_path / "b.png")
    with Image.open(with_limits) as a, Image.open(without) as b:
        assert a.size == b.size == (1200, 900)
        assert ImageChops.difference(a.convert("RGB"), b.convert("RGB")).getbbox() is not None


def test_limits_from_spec_are_binds_limits_free_entries_unbounded():
    spec = {"model": {"name": "arm2"}, "horizon": {"T": 1.0},
            "limits": {"tau_max": [4.0, 6.0], "q_min": [None, -1.0], "q_max": ["free", 1.0], "qd_max": [3.0, None]}}
    lim = limits_from_spec(spec, nq=2, nu=2)
    assert lim.tau == [(-4.0, 4.0), (-6.0, 6.0)]  # tau_min defaults to -tau_max, as bind says
    assert lim.q == [(None, None), (-1.0, 1.0)]
    assert lim.qd == [(-3.0, 3.0), (None, None)]
    assert limits_from_spec(None, 1, 1).tau == [(None, None)]
    one = {"model": {"name": "pendulum"}, "horizon": {"T": 1.0}, "limits": {"tau_max": [2.0], "tau_min": [-1.0]}}
    assert limits_from_spec(one, 1, 1).tau == [(-1.0, 2.0)]


def test_limits_of_a_spec_that_does_not_bind_are_not_drawn():
    spec = {"model": {"name": "no_such_model"}, "horizon": {"T": 1.0}, "limits": {"tau_max": [2.0]}}
    assert limits_from_spec(spec, 1, 1).tau == [(None, None)]


def test_the_cartpoles_cart_and_pole_get_separate_panels_with_their_units():
    rows = panels(make_solution("cartpole"), nq=2, nu=1)
    assert [(r.label, r.names) for r in rows] == [
        ("position  [m]", ("cart",)), ("position  [rad]", ("pole",)),
        ("velocity  [m/s]", ("cart",)), ("velocity  [rad/s]", ("pole",)), ("effort  [N]", ("cart",))]


def test_the_acrobots_legend_names_the_joints_and_the_elbow_actuator():
    rows = panels(make_solution("acrobot"), nq=2, nu=1)
    assert [(r.label, r.names, r.columns) for r in rows] == [
        ("position  [rad]", ("shoulder", "elbow"), (0, 1)), ("velocity  [rad/s]", ("shoulder", "elbow"), (0, 1)),
        ("effort  [N m]", ("elbow",), (0,))]


def test_a_point_mass_is_plotted_in_metres_not_radians():
    assert [r.label for r in panels(make_solution("point_mass"), nq=1, nu=1)] == [
        "position  [m]", "velocity  [m/s]", "effort  [N]"]


def test_plot_of_a_failed_solution_says_why(tmp_path):
    with pytest.raises(PlotError, match="no trajectory.*infeasible"):
        plot_solution(make_solution("pendulum", status=Status.INFEASIBLE), tmp_path / "x.png")


@pytest.mark.parametrize("model", ["cartpole", "acrobot"])
def test_animation_is_a_gif_of_several_distinct_frames(tmp_path, model):
    path = animate_solution(make_solution(model), tmp_path / "m.gif", fps=10, max_frames=12, size=(320, 240))
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.size == (320, 240)
        assert gif.n_frames > 1
        gif.seek(0)
        first = gif.convert("RGB")
        _not_blank(first)
        gif.seek(gif.n_frames - 1)
        last = gif.convert("RGB")
        assert ImageChops.difference(first, last).getbbox() is not None, "the mechanism does not move"


def test_mechanism_points_of_the_arm_end_at_the_tip():
    model = build_model("arm2", {"a1": 1.0, "a2": 0.7})
    q = np.array([0.3, -1.1])
    pts = mechanism_points(model, q)
    elbow = np.array([math.cos(0.3), math.sin(0.3)])
    tip = elbow + 0.7 * np.array([math.cos(0.3 - 1.1), math.sin(0.3 - 1.1)])
    np.testing.assert_allclose(pts, [[0.0, 0.0], elbow, tip], atol=1e-12)


def test_mechanism_points_of_the_cartpole_put_the_cart_on_the_rail():
    model = build_model("cartpole", {"l": 0.5})
    pts = mechanism_points(model, np.array([0.8, math.pi / 2]))  # pole upright
    np.testing.assert_allclose(pts, [[0.8, 0.0], [0.8, 0.0], [0.8, 0.5]], atol=1e-12)


def test_mechanism_points_of_a_pendulum_hanging_down():
    pts = mechanism_points(build_model("pendulum", {"l": 2.0}), np.array([-math.pi / 2]))
    np.testing.assert_allclose(pts, [[0.0, 0.0], [0.0, -2.0]], atol=1e-12)


def test_an_ode_model_cannot_be_animated(tmp_path):
    register_ode_model("plots_test_integrator", lambda x, u, p: u, nx=1, nu=1)
    sol = make_solution("point_mass")
    sol.spec["model"] = {"name": "plots_test_integrator", "params": {}}
    with pytest.raises(PlotError, match="explicit ODE"):
        animate_solution(sol, tmp_path / "x.gif")


def test_importing_plots_does_not_import_matplotlib():
    code = "import sys, planner.results.plots, planner.results.output, collocate.cli, collocate.batch; print('matplotlib' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == "False"


# --- 3-D chains -------------------------------------------------------------------------------

def _pendulum_around_a_ball():
    import planner
    return planner.solve({
        "name": "dp_ball", "model": {"robot": "double_pendulum"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
        "final": {"q": [1.0, -0.5], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "transcription": {"N": 12},
        "cost": {"effort": 1.0},
        "obstacles": {"spheres": [{"center": [0.3, 0.3, 0.3], "radius": 0.05}],
                      "boxes": [{"center": [-0.3, 0.0, 0.0], "size": [0.1, 0.2, 0.1], "rpy": [0.0, 0.0, 0.5]}]}})


def test_a_urdf_robot_is_animated_in_3d_with_its_obstacles(tmp_path):
    sol = _pendulum_around_a_ball()
    assert sol.status.value == "optimal", sol.message
    path = animate_solution(sol, tmp_path / "dp.gif", fps=10, max_frames=8, size=(320, 240))
    with Image.open(path) as gif:
        assert gif.format == "GIF" and gif.size == (320, 240) and gif.n_frames > 1
        gif.seek(0)
        first = gif.convert("RGB")
        _not_blank(first)
        gif.seek(gif.n_frames - 1)
        assert ImageChops.difference(first, gif.convert("RGB")).getbbox() is not None, "the robot does not move"
    red = np.asarray(first, dtype=int)
    c3 = np.array([214, 39, 40])  # matplotlib's C3, the obstacles' colour
    assert np.sum(np.all(np.abs(red - c3) < 40, axis=-1)) > 20, "no obstacle drawn"


def test_the_stick_figure_joins_pins_joint_origins_and_ends_at_the_tip():
    import pinocchio as pin

    from planner.dynamics import shipped_model
    from planner.dynamics.urdf import SHIPPED, robots_dir
    from planner.results.plots import stick_figure

    model, robot = shipped_model("ur5")
    pm = pin.buildModelFromUrdf(str(robots_dir() / SHIPPED["ur5"].path))
    data = pm.createData()
    q = np.random.default_rng(3).uniform(-2, 2, size=(4, 6))
    pts = stick_figure(model, q)
    assert pts.shape == (4, 8, 3)
    for k in range(4):
        pin.framesForwardKinematics(pm, data, q[k])
        np.testing.assert_allclose(pts[k, 0], 0.0, atol=1e-15)
        for j in range(6):
            np.testing.assert_allclose(pts[k, j + 1], data.oMi[j + 1].translation, atol=1e-12)
        np.testing.assert_allclose(pts[k, 7], data.oMf[pm.getFrameId("tool0")].translation, atol=1e-12)
