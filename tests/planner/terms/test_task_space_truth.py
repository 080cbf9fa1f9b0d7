"""Goal orientation errors and tolerances against an independent angle-axis computation: scipy's
``Rotation`` (its rotation vector's norm is the angle) of pin's frame placements.

The goal rows scale an orientation tolerance by ``2 sin(tol)`` and compare a trace; these tests
never read that formula: they solve problems whose tolerance binds and check the angle that
scipy measures at the answer, and compare the reported errors with scipy's on random rotations."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import brentq
from scipy.spatial.transform import Rotation

import planner
from planner.dynamics import robot_model
from planner.terms.task_space import PoseTarget, pose_errors, quaternion_matrix, rpy_matrix
from tests.planner.dynamics.test_urdf_truth import CHAIN, chain_urdf
from tests.planner.dynamics.test_urdf_tree import _pin_q, _pin_reduced

RNG = np.random.default_rng(20261231)

# one continuous joint about z carrying a link whose frame "arm" sits 0.5 m out along x
TURNTABLE = """<robot name='turntable'>
<link name='base'/>
<link name='disc'><inertial><origin xyz='0.2 0 0'/><mass value='2'/>
  <inertia ixx='0.01' ixy='0' ixz='0' iyy='0.02' iyz='0' izz='0.02'/></inertial></link>
<link name='arm'/>
<joint name='spin' type='continuous'><parent link='base'/><child link='disc'/><axis xyz='0 0 1'/>
  <limit effort='50' velocity='20'/></joint>
<joint name='mount' type='fixed'><parent link='disc'/><child link='arm'/><origin xyz='0.5 0 0'/></joint>
</robot>"""


def _scipy_angle(R, Rt) -> float:
    """The angle of the rotation from ``Rt`` to ``R``, from scipy's rotation vector."""
    return float(np.linalg.norm(Rotation.from_matrix(np.asarray(Rt).T @ np.asarray(R)).as_rotvec()))


def test_rpy_and_quaternion_targets_are_scipys_extrinsic_xyz_and_scalar_last_quaternions():
    for _ in range(20):
        rpy = RNG.uniform(-math.pi, math.pi, 3)
        assert np.allclose(rpy_matrix(rpy), Rotation.from_euler("xyz", rpy).as_matrix(), rtol=0, atol=1e-14)
        quat = RNG.normal(size=4) * RNG.uniform(0.1, 10)  # not unit: normalized by the reader
        assert np.allclose(quaternion_matrix(quat), Rotation.from_quat(quat).as_matrix(), rtol=0, atol=1e-14)
        assert np.allclose(PoseTarget(frame="f", rpy=list(rpy)).orientation(),
                           Rotation.from_euler("xyz", rpy).as_matrix(), rtol=0, atol=1e-14)


def test_the_reported_orientation_error_is_scipys_angle_of_the_relative_rotation():
    """Random configurations of the every-joint-type chain, random targets a known rotation away
    from pin's placement (any axis, angles up to pi): the error is that angle.  Rules out an
    angle of the wrong relative rotation (R R_t^T read in the frame of the other), a missing
    clamp, and half or double angles."""
    text = chain_urdf(CHAIN, np.random.default_rng(11))
    _, robot = robot_model(text, "every_type")
    pm = _pin_reduced(text, robot.joint_names)
    data = pm.createData()
    for _ in range(8):
        q = RNG.uniform(-1.5, 1.5, robot.n)
        pin.framesForwardKinematics(pm, data, _pin_q(pm, q))
        for frame in ("L5", "L8"):
            placement = data.oMf[pm.getFrameId(frame)]
            angle = RNG.uniform(0.01, math.pi - 0.01)
            axis = RNG.normal(size=3)
            turn = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis)).as_matrix()
            target_R = placement.rotation @ turn
            offset = RNG.normal(size=3)
            target = PoseTarget(frame=frame, position=list(placement.translation + offset),
                                quaternion=list(Rotation.from_matrix(target_R).as_quat()))
            pos, err = pose_errors(robot, frame, q, target)
            assert err == pytest.approx(_scipy_angle(placement.rotation, target_R), abs=1e-7)
            assert err == pytest.approx(angle, abs=1e-7)
            assert pos == pytest.approx(float(np.linalg.norm(offset)), rel=1e-12)


def _turntable(goal: dict) -> dict:
    return {"name": "turntable_goal", "model": {"urdf_text": TURNTABLE, "tip": "arm"},
            "initial": {"q": [0.0], "qd": [0.0]}, "final": {"qd": [0.0]}, "horizon": {"T": 1.0},
            "cost": {"effort": 1.0}, "goals": [{"frame": "arm", **goal}],
            "transcription": {"method": "hermite_simpson", "N": 20, "tol": "off"}, "solver": {"tol": 1e-10}}


def _final_pose(sol):
    _, robot = robot_model(TURNTABLE, "turntable", tip="arm")
    pm = _pin_reduced(TURNTABLE, robot.joint_names)
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, _pin_q(pm, np.asarray(sol.trajectory.q[-1], dtype=float)))
    return data.oMf[pm.getFrameId("arm")]


@pytest.mark.parametrize("tol", [0.05, 0.3, 1.0])
def test_an_orientation_tolerance_that_binds_ends_exactly_that_angle_away_by_scipy(tol):
    """A target turned 1.2 rad about z and tilted 0.04 rad about x: the turntable can reach no
    closer than 0.04 rad, and at least effort it stops where the angle first equals ``tol``,
    the root (scipy's angle, brentq) between the start and the target's turn.  Rules out a
    tolerance scaled differently on its two sides (the bound against the variable), read in
    degrees, or halved: each ends at another angle."""
    tilt, turn = 0.04, 1.2
    target = Rotation.from_euler("zx", [turn, tilt])  # extrinsic z then x: Rx(tilt) Rz(turn)
    sol = planner.solve(_turntable({"quaternion": list(target.as_quat()), "orientation_tol": tol}))
    assert sol.ok, sol.message
    end = _final_pose(sol)
    angle = _scipy_angle(end.rotation, target.as_matrix())

    def gap(q):
        return _scipy_angle(Rotation.from_euler("z", q).as_matrix(), target.as_matrix()) - tol

    expected_q = brentq(gap, 0.0, turn, xtol=1e-14)
    assert angle == pytest.approx(tol, abs=1e-6)
    assert float(sol.trajectory.q[-1][0]) == pytest.approx(expected_q, abs=1e-6)
    assert sol.verification.passed


def test_a_position_tolerance_that_binds_ends_exactly_that_far_away():
    """The arm frame (0.5 m out) to a point 1.2 rad round, within 0.1 m: the least-effort answer
    stops 0.1 m short along the circle, at the chord angle 2 asin(0.1 / (2 * 0.5))."""
    target = [0.5 * math.cos(1.2), 0.5 * math.sin(1.2), 0.0]
    sol = planner.solve(_turntable({"position": target, "position_tol": 0.1}))
    assert sol.ok, sol.message
    end = _final_pose(sol)
    assert float(np.linalg.norm(end.translation - np.array(target))) == pytest.approx(0.1, abs=1e-6)
    assert float(sol.trajectory.q[-1][0]) == pytest.approx(1.2 - 2 * math.asin(0.1), abs=1e-6)


def test_an_exact_orientation_goal_ends_on_the_target():
    sol = planner.solve(_turntable({"rpy": [0.0, 0.0, 0.8]}))
    assert sol.ok, sol.message
    assert _scipy_angle(_final_pose(sol).rotation, Rotation.from_euler("z", 0.8).as_matrix()) < 1e-6
