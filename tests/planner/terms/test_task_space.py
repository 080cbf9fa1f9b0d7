"""Task-space goals, obstacles and pose costs against pin's kinematics and brute-force geometry."""

import math
from pathlib import Path

import casadi as ca
import numpy as np
import pinocchio as pin
import pytest

import planner
from planner.verify.saved import rebuilt_time_function
from planner.nlp.builder import obtain
from planner.nlp.key import scheme_of, structure_key
from planner.terms.constraints import dense_checks
from planner.terms.costs import cost_terms
from planner.dynamics.kinematics import frame_pose_function
from planner.dynamics.geometry import (box_point_distance, box_point_distance_np, segment_box_distance,
                                       segment_point_distance_np)
from planner.dynamics.urdf import SHIPPED, robots_dir, shipped_model
from planner.errors import CollocateError
from planner.problem import bind, load_problem, parse_problem
from planner.terms.task_space import PoseTarget, pose_errors, quaternion_matrix, rpy_matrix
from planner.verify import verify

REPO = Path(__file__).resolve().parents[3]
UR5_PROBLEM = REPO / "problems" / "ur5_reach_around_sphere.toml"
RNG = np.random.default_rng(13)


def _pin(name: str):
    pm = pin.buildModelFromUrdf(str(robots_dir() / SHIPPED[name].path))
    return pm, pm.createData()


def _angle(R, Rt) -> float:
    return math.acos(min(1.0, max(-1.0, (np.trace(Rt.T @ R) - 1.0) / 2.0)))


# --- kinematics of the terms -------------------------------------------------------------------

@pytest.mark.parametrize("name,frames", [("ur5", ("tool0", "wrist_2_link", "forearm_link")),
                                         ("panda", ("panda_hand_tcp", "panda_link4"))])
def test_goal_pose_errors_are_zero_at_pins_frame_placement_and_exact_off_it(name, frames):
    """The goal rows' forward kinematics against pin's frame placement on random configurations."""
    model, robot = shipped_model(name)
    pm, data = _pin(name)
    for _ in range(5):
        q = RNG.uniform(-2.5, 2.5, size=model.nq)
        pin.framesForwardKinematics(pm, data, np.concatenate([q, np.zeros(pm.nq - model.nq)]))  # fingers at 0
        for frame in frames:
            placement = data.oMf[pm.getFrameId(frame)]
            quat = pin.Quaternion(placement.rotation).coeffs()  # x, y, z, w
            at = PoseTarget(frame=frame, position=list(placement.translation), quaternion=list(quat))
            pos, angle = pose_errors(robot, frame, q, at)
            assert pos < 1e-10 and angle < 1e-6
            offset = RNG.normal(size=3)
            turn = pin.exp3(np.array([0.0, 0.0, 0.3]))  # 0.3 rad about the target's own z
            off = PoseTarget(frame=frame, position=list(placement.translation + offset),
                             quaternion=list(pin.Quaternion(placement.rotation @ turn).coeffs()))
            pos, angle = pose_errors(robot, frame, q, off)
            assert abs(pos - np.linalg.norm(offset)) < 1e-10 and abs(angle - 0.3) < 1e-9


def test_rpy_and_quaternion_targets_are_the_urdf_and_ros_conventions():
    for _ in range(10):
        rpy = RNG.uniform(-3, 3, size=3)
        assert np.allclose(rpy_matrix(rpy), pin.rpy.rpyToMatrix(*rpy), atol=1e-14)
        quat = RNG.normal(size=4)
        expected = pin.Quaternion(quat[3], *quat[:3]).normalized().matrix()  # pin's constructor is (w, x, y, z)
        assert np.allclose(quaternion_matrix(quat), expected, atol=1e-14)


def test_final_pose_cost_is_the_weighted_pose_distance_at_pins_placement():
    """coefficients . features = w_p |p - p_t|^2 + w_R |R - R_t|_F^2, with p, R from pin."""
    model, _ = shipped_model("ur5")
    pm, data = _pin("ur5")
    term = {t.name: t for t in cost_terms()}["final_pose"]
    entry = planner.problem.Cost.model_validate(
        {"final_pose": {"frame": "tool0", "position": [0.4, -0.1, 0.3], "rpy": [3.0, 0.2, -0.5],
                        "weight_position": 7.0, "weight_orientation": 0.3}}).final_pose
    c = term.coefficient_values(entry, model)
    qs = ca.SX.sym("q", 6)
    features = ca.Function("f", [qs], [_features_of(term, model, qs)])
    for _ in range(5):
        q = RNG.uniform(-2.5, 2.5, size=6)
        pin.framesForwardKinematics(pm, data, q)
        pl = data.oMf[pm.getFrameId("tool0")]
        expected = (7.0 * np.sum((pl.translation - [0.4, -0.1, 0.3]) ** 2)
                    + 0.3 * np.sum((pl.rotation - pin.rpy.rpyToMatrix(3.0, 0.2, -0.5)) ** 2))
        assert abs(float(c @ np.array(features(q)).ravel()) - expected) < 1e-10 * max(1.0, expected)


def _features_of(term, model, qs):
    """A terminal term's features at x(T) = [q; 0] (a one-column Totals)."""
    from planner.terms.costs import Totals

    X = ca.vertcat(qs, ca.SX.zeros(6))
    return term.total(Totals(T=ca.SX(1), U=ca.SX(6, 1), f_times=np.zeros(1), h=ca.SX(1), X=X, model=model),
                      ("tool0",))


# --- geometry -------------------------------------------------------------------------------------

def _box_distance_by_clipping(p, center, R, half):
    """Signed distance of points p (..., 3) to a box through the closest point (outside) and the
    nearest face (inside)."""
    local = (np.asarray(p) - center) @ R
    outside = np.linalg.norm(local - np.clip(local, -half, half), axis=-1)
    inside = -np.min(half - np.abs(local), axis=-1)
    return np.where(np.any(np.abs(local) > half, axis=-1), outside, inside)


def test_capsule_box_and_sphere_distances_equal_dense_sampling_of_the_segment():
    s = np.linspace(0.0, 1.0, 20001)
    for _ in range(25):
        a, b = RNG.normal(scale=0.6, size=(2, 3))
        center = RNG.normal(scale=0.3, size=3)
        R = pin.exp3(RNG.normal(size=3))
        half = RNG.uniform(0.05, 0.4, size=3)
        pts = a[None, :] + s[:, None] * (b - a)[None, :]
        brute_box = float(np.min(_box_distance_by_clipping(pts, center, R, half)))
        fine = np.min(box_point_distance_np(pts, center, R, half))
        exact = float(segment_box_distance(a[None], b[None], center, R, half)[0])
        assert exact <= brute_box + 1e-12 and abs(exact - brute_box) < 1e-4 * np.linalg.norm(b - a) + 1e-12
        assert abs(exact - fine) < 1e-4 * np.linalg.norm(b - a) + 1e-12
        c = RNG.normal(size=3)
        exact_sphere = float(segment_point_distance_np(a, b, c))
        assert abs(exact_sphere - np.min(np.linalg.norm(pts - c, axis=1))) < 1e-4 * np.linalg.norm(b - a) + 1e-12
    ps, cs, Rs, hs = ca.SX.sym("p", 3), ca.SX.sym("c", 3), ca.SX.sym("R", 3, 3), ca.SX.sym("h", 3)
    f = ca.Function("sd", [ps, cs, Rs, hs], [box_point_distance(ps, cs, Rs, hs)])
    for _ in range(20):
        p, center = RNG.normal(scale=0.4, size=(2, 3))
        R, half = pin.exp3(RNG.normal(size=3)), RNG.uniform(0.05, 0.4, size=3)
        assert abs(float(f(p, center, R, half)) - float(_box_distance_by_clipping(p, center, R, half))) < 1e-8


# --- the UR5 reach around a ball -----------------------------------------------------------------

@pytest.fixture(scope="module")
def ur5_reach():
    problem = load_problem(UR5_PROBLEM)
    return problem, planner.solve(problem)


def _pin_clearance(problem, q_rows):
    """Least capsule-ball distance with the capsules placed by pin, sampled along each segment."""
    _, robot = shipped_model("ur5")
    pm, data = _pin("ur5")
    ball = problem.obstacles.spheres[0]
    s = np.linspace(0.0, 1.0, 201)
    least = np.inf
    for q in q_rows:
        pin.framesForwardKinematics(pm, data, q)
        for cap in robot.capsules:
            if cap.joint < 0:
                continue
            placement = data.oMi[cap.joint + 1]  # pin's joint k + 1 moves our link k
            a, b = (placement.rotation @ e + placement.translation for e in (cap.a, cap.b))
            pts = a[None, :] + s[:, None] * (b - a)[None, :]
            d = np.min(np.linalg.norm(pts - np.asarray(ball.center), axis=1)) - cap.radius - ball.radius
            least = min(least, float(d))
    return least


def _assert_tool_reaches_its_goal_by_pin(problem, sol):
    """The UR5's tool0 at T, placed by pin, is within the goal's position and orientation tolerances."""
    pm, data = _pin("ur5")
    pin.framesForwardKinematics(pm, data, np.asarray(sol.trajectory.q)[-1])
    placement = data.oMf[pm.getFrameId("tool0")]
    goal = problem.goals[0]
    assert np.linalg.norm(placement.translation - goal.position) <= goal.position_tol + 1e-6
    assert _angle(placement.rotation, rpy_matrix(goal.rpy)) <= goal.orientation_tol + 1e-6


def test_ur5_reach_ends_within_its_pose_tolerance_by_pins_kinematics(ur5_reach):
    problem, sol = ur5_reach
    assert sol.status.value == "optimal", sol.message
    assert sol.verification.passed, sol.verification.notes
    _assert_tool_reaches_its_goal_by_pin(problem, sol)


def test_ur5_reach_keeps_the_margin_on_the_dense_grid_where_the_straight_line_does_not(ur5_reach):
    problem, sol = ur5_reach
    t = np.linspace(0.0, sol.final_time, 2001)  # 1 ms apart over the 2 s motion
    q = np.asarray(sol.at(t).q)
    margin = problem.obstacles.margin
    assert _pin_clearance(problem, q) >= margin - 1e-6
    guess = np.asarray(problem.initial_guess.q)  # the joint-space line the solve started from
    line = guess[0] + np.linspace(0.0, 1.0, 201)[:, None] * (guess[1] - guess[0])
    assert _pin_clearance(problem, line) < 0.0  # it runs through the ball: the constraint did the work


def test_a_refined_ur5_reach_moves_its_mesh_and_still_keeps_goal_and_margin_by_pin():
    """Goals and obstacles are pointwise rows, so refinement may place the mesh non-uniformly.

    Rules out: a refined (non-uniform) mesh whose goal or clearance rows still assumed T / N (the
    pose would miss its tolerance, or the capsules would cut the ball between the moved points),
    and task-space problems being kept to a uniform mesh (the breakpoints would be equally spaced).
    """
    data = load_problem(UR5_PROBLEM).to_data()
    data["transcription"]["tol"] = 3e-7  # below the N = 30 mesh's defect (1.4e-6): at least one re-mesh
    problem = parse_problem(data)
    sol = planner.solve(problem)
    assert sol.status.value == "optimal", sol.message
    assert sol.verification.passed, sol.verification.notes
    assert sol.verification.max_relative_defect <= 3e-7
    h = np.diff(sol.verification.breakpoints)
    assert len(sol.stats.rounds) >= 2 and h.max() / h.min() > 1.2  # refined, and not uniformly
    _assert_tool_reaches_its_goal_by_pin(problem, sol)
    q = np.asarray(sol.at(np.linspace(0.0, sol.final_time, 2001)).q)
    assert _pin_clearance(problem, q) >= problem.obstacles.margin - 1e-6


def test_a_clearance_below_the_margin_fails_verification_naming_the_obstacle_and_link(ur5_reach):
    problem, sol = ur5_reach
    data = problem.to_data()
    data["obstacles"]["margin"] = 0.05  # more than the solution keeps
    data["obstacles"]["spheres"][0]["name"] = "the_ball"
    bound = bind(data)
    fn = rebuilt_time_function(bound, sol)
    v = verify(bound, fn)
    assert not v.passed and v.limit_violations["obstacles"] > 0.02
    assert any("the_ball and link" in n and "below the margin" in n for n in v.notes), v.notes


def test_a_box_in_the_way_is_measured_exactly_on_the_dense_grid(ur5_reach):
    problem, sol = ur5_reach
    t = np.linspace(0.0, sol.final_time, 501)
    q = np.asarray(sol.at(t).q)
    data = problem.to_data()
    data["obstacles"] = {"margin": 0.0, "boxes": [{"name": "crate", "center": [0.36, 0.21, 0.28],
                                                   "size": [0.1, 0.1, 0.1]}]}
    bound = bind(data)
    (check,) = [c for c in dense_checks(bound, t, q) if c.name == "obstacles"]
    _, robot = shipped_model("ur5")
    pm, pdata = _pin("ur5")
    least = np.inf
    s = np.linspace(0.0, 1.0, 401)
    for qk in q:
        pin.framesForwardKinematics(pm, pdata, qk)
        for cap in robot.capsules:
            if cap.joint >= 0:
                pl = pdata.oMi[cap.joint + 1]
                a, b = (pl.rotation @ e + pl.translation for e in (cap.a, cap.b))
                pts = a[None, :] + s[:, None] * (b - a)[None, :]
                d = np.min(_box_distance_by_clipping(pts, np.array([0.36, 0.21, 0.28]), np.eye(3), np.full(3, 0.05)))
                least = min(least, float(d) - cap.radius)
    reported = float(check.note.split("least signed distance ")[1].split(" m")[0])
    assert abs(reported - least) < 1e-4 * max(1.0, abs(least))  # the note has 4 significant digits


def test_a_moved_ball_and_goal_are_honoured_by_the_same_compiled_nlp(ur5_reach):
    """The fixed blocks carry the new numbers: no stale target or centre from the cached solve."""
    problem, first = ur5_reach
    obtain(bind(problem))  # the fixture's NLP, built again if a test since cleared the cache (cold caches)
    data = problem.to_data()
    data["goals"][0]["position"] = [0.43, -0.08, 0.27]
    data["obstacles"]["spheres"][0]["center"] = [0.35, 0.18, 0.30]
    moved = parse_problem(data)
    old = np.asarray(first.at(np.linspace(0.0, first.final_time, 1001)).q)
    assert _pin_clearance(moved, old) < moved.obstacles.margin  # the first motion cuts through the moved ball
    sol = planner.solve(moved)
    assert sol.stats.cache_hit and sol.status.value == "optimal" and sol.verification.passed, sol.message
    pm, pdata = _pin("ur5")
    pin.framesForwardKinematics(pm, pdata, np.asarray(sol.trajectory.q)[-1])
    assert np.linalg.norm(pdata.oMf[pm.getFrameId("tool0")].translation - [0.43, -0.08, 0.27]) <= 1e-3 + 1e-6
    q = np.asarray(sol.at(np.linspace(0.0, sol.final_time, 2001)).q)
    assert _pin_clearance(moved, q) >= moved.obstacles.margin - 1e-6


def _pin_box_clearance(box, links, q_rows):
    """Least capsule-box distance of the named links, capsules placed by pin, sampled along each segment."""
    _, robot = shipped_model("ur5")
    pm, data = _pin("ur5")
    center, R, half = np.asarray(box["center"]), rpy_matrix(box["rpy"]), 0.5 * np.asarray(box["size"])
    s = np.linspace(0.0, 1.0, 201)
    least = np.inf
    for q in q_rows:
        pin.framesForwardKinematics(pm, data, q)
        for cap in robot.capsules:
            if cap.link in links:
                pl = data.oMi[cap.joint + 1]
                a, b = (pl.rotation @ e + pl.translation for e in (cap.a, cap.b))
                pts = a[None, :] + s[:, None] * (b - a)[None, :]
                least = min(least, float(np.min(_box_distance_by_clipping(pts, center, R, half))) - cap.radius)
    return least


def test_ur5_reach_keeps_a_turned_box_in_the_way_at_the_margin(ur5_reach):
    """The box rows (samples along each capsule) keep the exact clearance on the dense grid."""
    problem, _ = ur5_reach
    data = problem.to_data()
    links = ["wrist_1_link", "wrist_2_link", "wrist_3_link", "ee_link"]
    box = {"name": "crate", "center": [0.36, 0.21, 0.26], "size": [0.1, 0.1, 0.12], "rpy": [0.0, 0.0, 0.4]}
    data["obstacles"] = {"margin": 0.02, "buffer": 0.002, "links": links, "boxes": [box]}
    sol = planner.solve(data)
    assert sol.status.value == "optimal" and sol.verification.passed, sol.message
    q = np.asarray(sol.at(np.linspace(0.0, sol.final_time, 1001)).q)
    assert _pin_box_clearance(box, links, q) >= 0.02 - 1e-6
    guess = np.asarray(problem.initial_guess.q)
    line = guess[0] + np.linspace(0.0, 1.0, 101)[:, None] * (guess[1] - guess[0])
    assert _pin_box_clearance(box, links, line) < 0.0  # the straight line runs through the box


def test_a_new_goal_or_a_moved_obstacle_reuses_the_compiled_structure():
    base = load_problem(UR5_PROBLEM).to_data()
    moved = load_problem(UR5_PROBLEM).to_data()
    moved["goals"][0]["position"] = [0.4, 0.0, 0.3]
    moved["goals"][0]["position_tol"] = 0.003
    moved["obstacles"]["spheres"][0]["center"] = [0.3, 0.2, 0.3]
    moved["obstacles"]["margin"] = 0.05
    two = load_problem(UR5_PROBLEM).to_data()
    two["obstacles"]["spheres"].append({"center": [0.0, 0.5, 0.5], "radius": 0.1})
    keys = []
    for data in (base, moved, two):
        b = bind(data)
        keys.append(structure_key(b, scheme_of(b))[0])
    assert keys[0] == keys[1] and keys[0] != keys[2]


def test_a_final_pose_cost_pulls_the_double_pendulum_tip_to_its_target():
    _, robot = shipped_model("double_pendulum")
    target = [float(v) for v in np.array(frame_pose_function(robot, "link2")([0.7, 0.5])[1]).ravel()]  # reachable
    sol = planner.solve({
        "model": {"robot": "double_pendulum"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
        "final": {"qd": [0.0, 0.0]}, "horizon": {"T": 2.0}, "transcription": {"N": 20},
        "cost": {"effort": 1e-3, "final_pose": {"frame": "link2", "position": target, "weight_position": 1e4}}})
    assert sol.status.value == "optimal", sol.message
    pos, _ = pose_errors(robot, "link2", np.asarray(sol.trajectory.q)[-1], PoseTarget(frame="link2", position=target))
    assert pos < 2e-3


# --- bad input ------------------------------------------------------------------------------------

def _ur5(**extra):
    data = {"model": {"robot": "ur5"}, "initial": {"q": [0.9, -1.9, 1.9, -1.57, -1.57, 0.0]},
            "horizon": {"T": 2.0}}
    data.update(extra)
    return data


@pytest.mark.parametrize("extra,field", [
    ({"goals": [{"frame": "no_such_link", "position": [0, 0, 0]}]}, "goals[0].frame"),
    ({"goals": [{"frame": "tool0", "position": [0.0, 0.1]}]}, "goals[0].position"),
    ({"goals": [{"frame": "tool0", "quaternion": [0, 0, 0, 0]}]}, "goals[0].quaternion"),
    ({"goals": [{"frame": "tool0", "rpy": [0, 0, 0], "quaternion": [0, 0, 0, 1]}]}, "goals[0]"),
    ({"goals": [{"frame": "tool0"}]}, "goals[0]"),
    ({"goals": [{"frame": "tool0", "position": [0, 0, 0], "position_tol": -1}]}, "goals[0].position_tol"),
    ({"obstacles": {"spheres": [{"center": [0, 0, 1], "radius": -0.1}]}}, "obstacles.spheres[0].radius"),
    ({"obstacles": {"boxes": [{"center": [0, 0, 1], "size": [0.1, 0, 0.1]}]}}, "obstacles.boxes[0].size[1]"),
    ({"obstacles": {"links": ["nope"], "spheres": [{"center": [0, 0, 1], "radius": 0.1}]}}, "obstacles.links[0]"),
    ({"obstacles": {"spheres": [{"center": [0.13, 0.34, 0.41], "radius": 0.05}]}}, "initial.q"),
    ({"cost": {"final_pose": {"frame": "nope", "position": [0, 0, 0]}}}, "cost.final_pose.frame"),
    ({"method": "toppra", "final": {"q": [0.0] * 6}, "goals": [{"frame": "tool0", "position": [0, 0, 0.5]}]},
     "goals"),
])
def test_bad_task_space_input_names_its_field(extra, field):
    with pytest.raises(CollocateError) as err:
        bind(parse_problem(_ur5(**extra)))
    assert err.value.field == field, err.value


_FIXED_BASE = """<robot name='post'>
<link name='base'><collision><geometry><cylinder radius='0.05' length='0.4'/></geometry></collision></link>
<link name='arm'><inertial><mass value='1'/><inertia ixx='0.01' iyy='0.01' izz='0.01' ixy='0' ixz='0' iyz='0'/>
 </inertial></link>
<joint name='j' type='revolute'><parent link='base'/><child link='arm'/><origin xyz='0 0 0.2'/><axis xyz='0 0 1'/>
 <limit effort='10' velocity='2' lower='-3' upper='3'/></joint>
</robot>"""


def test_an_obstacle_on_a_link_that_never_moves_names_the_obstacle():
    data = {"model": {"urdf_text": _FIXED_BASE}, "horizon": {"T": 1.0}, "initial": {"q": [0.0]},
            "obstacles": {"spheres": [{"center": [0.1, 0.0, 0.0], "radius": 0.02}, {"center": [0.0, 0.06, 0.0],
                                                                                  "radius": 0.02}]}}
    with pytest.raises(CollocateError) as err:
        bind(data)
    assert err.value.field == "obstacles.spheres[1]" and "does not move" in err.value.reason
    data["obstacles"]["links"] = ["arm"]  # the base left out of the check: the post may touch it
    assert bind(data).model.robot.capsules[0].link == "base"


def test_task_space_terms_on_a_model_without_a_urdf_name_the_field():
    with pytest.raises(CollocateError) as err:
        bind({"model": {"name": "arm2"}, "horizon": {"T": 1.0}, "goals": [{"frame": "tip", "position": [1, 0, 0]}]})
    assert err.value.field == "goals" and "URDF" in err.value.reason
