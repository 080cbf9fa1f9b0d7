"""Verification, the trajectory sampler and time functions, against exact values.

Most cases build a trajectory by hand (no solve), so every expected number is known in closed
form: a limit exceeded by exactly 0.25, a torque error of exactly 0.5 N on one interval, the
state error that error causes over that interval (delta h^2 / 2, delta h), and so on.
"""

from __future__ import annotations

import dataclasses

from types import SimpleNamespace

import numpy as np
import pytest
from numpy.polynomial import Polynomial

import planner
from planner.verify.saved import check_saved
from planner.problem import bind
from planner.results.solution import Solution, Status
from planner.results.trajectory import (CollocationTrajectory, PiecewisePolynomial, SampledTrajectory, integrate_poly,
                                polynomial_from_basis, sample, sample_times)
from planner.verify import (DEFAULT_DEFECT_TOL, LIMIT_RTOL, defect_tolerance, dense_grid, effort_scale,
                            limit_violations, verify)
from tests.planner.support import BREAKS, local_coeffs, point_mass, trajectory

from pathlib import Path

PROBLEMS = Path(__file__).resolve().parents[3] / "problems"


# --- limit checks, each limit on each side -------------------------------------------------------

LIMITS = {"tau_max": [2.0, 3.0], "tau_min": [-1.0, -4.0], "q_min": [-1.0, -2.0], "q_max": [1.0, 2.0],
          "qd_max": [1.5, 2.5], "qdd_max": [5.0, 6.0]}


@pytest.fixture(scope="module")
def arm_bound():
    return bind({"model": {"name": "arm2"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
                 "final": {"q": [0.5, 0.5], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "limits": LIMITS,
                 "cost": {"effort": 1.0}})


# (limit broken, array, joint, value): the value lies 0.25 beyond that one limit
CASES = [("tau_max", "tau", 0, 2.25), ("tau_max", "tau", 1, 3.25), ("tau_min", "tau", 0, -1.25),
         ("tau_min", "tau", 1, -4.25), ("q_max", "q", 0, 1.25), ("q_max", "q", 1, 2.25), ("q_min", "q", 0, -1.25),
         ("q_min", "q", 1, -2.25), ("qd_max", "qd", 0, 1.75), ("qd_max", "qd", 0, -1.75), ("qd_max", "qd", 1, 2.75),
         ("qd_max", "qd", 1, -2.75), ("qdd_max", "qdd", 0, 5.25), ("qdd_max", "qdd", 0, -5.25),
         ("qdd_max", "qdd", 1, 6.25), ("qdd_max", "qdd", 1, -6.25)]


@pytest.mark.parametrize("limit, array, joint, value", CASES, ids=lambda v: str(v))
def test_each_limit_reports_exactly_its_own_excess(arm_bound, limit, array, joint, value):
    """Rules out: a limit checked on one side only (qd, qdd are magnitudes), the wrong joint's limit,
    a swapped min/max, a dropped or mis-scaled tolerance, an excess reported under another name."""
    arrays = {name: np.zeros((5, 2)) for name in ("q", "qd", "qdd", "tau")}
    arrays[array][3, joint] = value
    viol = limit_violations(arm_bound, arrays["q"], arrays["qd"], arrays["qdd"], arrays["tau"])
    lim = abs(LIMITS[limit][joint])
    assert viol[limit] == pytest.approx(0.25 - LIMIT_RTOL * max(1.0, lim), abs=1e-15)
    assert all(v == 0.0 for k, v in viol.items() if k != limit), viol
    # on the other joint's column the same value meets that joint's own limit
    arrays[array][3, joint] = 0.0
    arrays[array][3, 1 - joint] = value
    other_lim = LIMITS[limit][1 - joint]
    excess = {"tau_max": value - other_lim, "q_max": value - other_lim, "tau_min": other_lim - value,
              "q_min": other_lim - value}.get(limit, abs(value) - other_lim)
    other = limit_violations(arm_bound, arrays["q"], arrays["qd"], arrays["qdd"], arrays["tau"])[limit]
    assert other == pytest.approx(max(0.0, excess - LIMIT_RTOL * max(1.0, abs(other_lim))), abs=1e-15)


@pytest.mark.parametrize("limit, array, joint, value", CASES, ids=lambda v: str(v))
def test_a_value_on_the_limit_or_within_its_tolerance_holds(arm_bound, limit, array, joint, value):
    arrays = {name: np.zeros((3, 2)) for name in ("q", "qd", "qdd", "tau")}
    edge = np.sign(value) * abs(LIMITS[limit][joint])
    for v in (edge, edge + np.sign(value) * 0.5 * LIMIT_RTOL * max(1.0, abs(edge))):
        arrays[array][1, joint] = v
        assert max(limit_violations(arm_bound, *(arrays[n] for n in ("q", "qd", "qdd", "tau"))).values()) == 0.0
    arrays[array][1, joint] = edge + np.sign(value) * 2 * LIMIT_RTOL * max(1.0, abs(edge))
    assert limit_violations(arm_bound, *(arrays[n] for n in ("q", "qd", "qdd", "tau")))[limit] > 0.0


def test_unlimited_entries_are_not_checked():
    b = point_mass()
    big = np.full((4, 1), 1e9)
    assert set(limit_violations(b, big, big, big, big).values()) == {0.0}


# --- the sampler ----------------------------------------------------------------------------------

@pytest.mark.parametrize("T, dt, expected", [
    (1.0, 0.25, [0.0, 0.25, 0.5, 0.75, 1.0]),          # a multiple of dt: no duplicate end sample
    (0.3, 0.1, [0.0, 0.1, 0.2, 0.3]),                  # a multiple up to rounding (0.3 / 0.1 = 2.9999...)
    (1.05, 0.25, [0.0, 0.25, 0.5, 0.75, 1.0, 1.05]),   # not a multiple: the end is appended
    (0.04, 0.1, [0.0, 0.04]),                          # T < dt: start and end
])
def test_samples_run_from_0_at_dt_and_end_exactly_at_T(T, dt, expected):
    t = sample_times(T, dt)
    assert np.allclose(t, expected, rtol=0, atol=1e-12) and len(t) == len(expected)
    assert t[-1] == T and t[0] == 0.0
    assert np.all(np.diff(t) > 0)


def test_the_sampler_evaluates_the_time_function_at_its_times():
    fn = trajectory([0.0, 0.5, 1.05], q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    tr = sample(fn, 0.25)
    assert np.allclose(tr.t, [0.0, 0.25, 0.5, 0.75, 1.0, 1.05])
    assert np.allclose(tr.q[:, 0], 3 * tr.t**2 - 2 * tr.t**3, atol=1e-14)
    assert np.allclose(tr.qd[:, 0], 6 * tr.t - 6 * tr.t**2, atol=1e-14)
    assert np.allclose(tr.qdd[:, 0], 6 - 12 * tr.t, atol=1e-13)
    assert np.allclose(tr.tau[:, 0], 6 - 12 * tr.t, atol=1e-14)
    assert tr.interpolation == "test"


def test_too_many_samples_is_refused():
    with pytest.raises(ValueError, match="samples"):
        sample_times(10.0, 1e-3, max_samples=1000)
    assert len(sample_times(10.0, 1e-2, max_samples=1002)) == 1001


# --- time functions -------------------------------------------------------------------------------

def test_piecewise_polynomial_values_and_derivatives_match_the_global_polynomial():
    c = [0.3, -1.0, 2.0, 0.5]  # 0.3 - t + 2 t^2 + 0.5 t^3
    br = np.array([0.0, 0.3, 0.7, 1.6, 2.0])
    pp = PiecewisePolynomial(br, local_coeffs([c], br))
    t = np.concatenate([np.linspace(0, 2, 37), br])
    poly = Polynomial(c)
    for d in range(4):
        assert np.allclose(pp(t, d)[:, 0], poly.deriv(d)(t), atol=1e-12), d
    assert np.all(pp(t, 4) == 0.0)


def test_piecewise_polynomial_takes_the_right_interval_at_a_breakpoint():
    br = np.array([0.0, 1.0, 2.0])
    pp = PiecewisePolynomial(br, np.array([[[0.0], [1.0]], [[5.0], [0.0]]]))  # s on [0, 1), 5 on [1, 2]
    assert pp(np.array([0.5, 1.0, 2.0]))[:, 0].tolist() == [0.5, 5.0, 5.0]


def test_piecewise_polynomial_extends_its_end_pieces_outside_the_breaks():
    """Before 0 the first piece, after T the last one (not a wrapped-around index)."""
    br = np.array([0.0, 1.0, 2.0])
    pp = PiecewisePolynomial(br, np.array([[[0.0], [1.0]], [[5.0], [0.0]]]))
    assert pp(np.array([-0.5, 2.5]))[:, 0].tolist() == [-0.5, 5.0]


def test_polynomial_helpers_combine_and_integrate_coefficients():
    basis = np.array([[1.0, -1.0], [0.0, 1.0]])  # 1 - s and s: linear interpolation
    vals = np.array([[[2.0], [4.0]]])             # from 2 to 4
    lin = polynomial_from_basis(basis, vals)
    assert lin[0, :, 0].tolist() == [2.0, 2.0]
    assert integrate_poly(lin)[0, :, 0].tolist() == [0.0, 2.0, 1.0]


def test_sampled_trajectory_reproduces_cubics_and_linear_efforts():
    """Cubic Hermite of (q, qd) is exact for a cubic q; of (qd, qdd) for a quadratic qd."""
    t = np.array([0.0, 0.3, 0.55, 1.0])
    q = 1 + t - 2 * t**2 + t**3
    qd = 1 - 4 * t + 3 * t**2
    qdd = -4 + 6 * t
    tau = 2 * t
    col = lambda a: a[:, None]
    fn = SampledTrajectory.from_samples(planner.results.solution.Trajectory(t=t, q=col(q), qd=col(qd), qdd=col(qdd),
                                                                    tau=col(tau)))
    tt = np.linspace(0, 1, 41)
    qv, qdv, qddv, tauv = fn.evaluate(tt)
    assert np.allclose(qv[:, 0], 1 + tt - 2 * tt**2 + tt**3, atol=1e-13)
    assert np.allclose(qdv[:, 0], 1 - 4 * tt + 3 * tt**2, atol=1e-13)
    assert np.allclose(qddv[:, 0], -4 + 6 * tt, atol=1e-13)
    assert np.allclose(tauv[:, 0], 2 * tt, atol=1e-14)
    br, coeffs = fn.tau_pieces()
    assert np.allclose(coeffs[:, 0, 0] + coeffs[:, 1, 0], tau[1:]) and np.allclose(coeffs[:, 0, 0], tau[:-1])


def test_sampled_trajectory_interpolates_each_interval_from_its_own_samples():
    """Random samples (no global polynomial, so the wrong interval gives a wrong value): at each
    interval's midpoint the cubic Hermite value is (y0 + y1) / 2 + h (d0 - d1) / 8, the linear one
    (y0 + y1) / 2; at the samples, the samples.  Outside [0, T] the ends are held."""
    rng = np.random.default_rng(5)
    t = np.cumsum(np.concatenate([[0.0], rng.uniform(0.1, 0.5, 6)]))
    q, qd, qdd, tau = rng.normal(size=(4, len(t), 2))
    fn = SampledTrajectory.from_samples(planner.results.solution.Trajectory(t=t, q=q, qd=qd, qdd=qdd, tau=tau))
    assert fn.interpolation.startswith("sampled: cubic Hermite") and fn.final_time == t[-1]
    h = np.diff(t)[:, None]
    mid = fn.evaluate(t[:-1] + h[:, 0] / 2)
    hermite_mid = lambda y, d: (y[:-1] + y[1:]) / 2 + h * (d[:-1] - d[1:]) / 8
    assert np.allclose(mid[0], hermite_mid(q, qd), atol=1e-13) and np.allclose(mid[1], hermite_mid(qd, qdd), atol=1e-13)
    assert np.allclose(mid[2], (qdd[:-1] + qdd[1:]) / 2) and np.allclose(mid[3], (tau[:-1] + tau[1:]) / 2)
    at = fn.evaluate(t)
    for got, want in zip(at, (q, qd, qdd, tau)):
        assert np.allclose(got, want, atol=1e-13)
    outside = fn.evaluate(np.array([-1.0, t[-1] + 1.0]))
    for got, want in zip(outside, (q, qd, qdd, tau)):
        assert np.allclose(got, want[[0, -1]], atol=1e-13)


def test_collocation_trajectory_holds_its_ends_outside_0_T():
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    before, start = fn.evaluate(np.array([-0.5])), fn.evaluate(np.array([0.0]))
    after, end = fn.evaluate(np.array([1.5])), fn.evaluate(np.array([1.0]))
    for a, b in zip(before + after, start + end):
        assert np.allclose(a, b, atol=1e-14)
    assert np.allclose(end[0], 1.0) and np.allclose(end[3], -6.0)


def test_a_first_order_trajectory_differentiates_its_state_polynomial():
    """Explicit-ODE models: qd and qdd are the first and second derivatives of q's polynomial."""
    br = np.array([0.0, 0.4, 1.0])
    q = PiecewisePolynomial(br, local_coeffs([[1.0, 2.0, -3.0, 0.5]], br))
    fn = CollocationTrajectory(1.0, br, "ode", q, q, PiecewisePolynomial(br, local_coeffs([[0.0]], br)),
                               second_order=False)
    t = np.linspace(0, 1, 9)
    qv, qdv, qddv, _ = fn.evaluate(t)
    assert np.allclose(qv[:, 0], 1 + 2 * t - 3 * t**2 + 0.5 * t**3)
    assert np.allclose(qdv[:, 0], 2 - 6 * t + 1.5 * t**2) and np.allclose(qddv[:, 0], -6 + 3 * t)


def test_a_time_function_without_effort_pieces_is_simulated_open_loop_only():
    """A third-party time function (no ``tau_pieces``): simulated over the whole horizon by the
    generic integrator, no local error, and still judged by its defect."""
    exact = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    plain = SimpleNamespace(final_time=1.0, breakpoints=BREAKS, interpolation="plain", evaluate=exact.evaluate)
    v = verify(point_mass(limits={"tau_max": [6.0]}), plain)
    assert v.passed and v.final_state_error < 1e-8 and v.max_local_state_error is None
    assert any("no local state error" in n for n in v.notes)


def test_dense_grid_starts_every_interval_at_its_breakpoint():
    fn = trajectory([0.0, 0.2, 1.0], q=[[0.0]], qd=[[0.0]], tau=[[0.0]])
    t = dense_grid(fn)
    per = (len(t) - 1) // 2
    assert len(t) == 2 * per + 1 and per >= 10 and len(t) >= 2001
    assert t[0] == 0.0 and t[per] == pytest.approx(0.2) and t[-1] == 1.0 and np.all(np.diff(t) > 0)


# --- the dynamics defect and the local state error -----------------------------------------------

def test_effort_scale_is_the_limit_else_the_largest_effort():
    tau = np.array([[0.5], [-2.0]])
    assert effort_scale(point_mass(limits={"tau_max": [3.0]}), tau).tolist() == [3.0]
    assert effort_scale(point_mass(limits={"tau_max": [3.0], "tau_min": [-7.0]}), tau).tolist() == [7.0]
    assert effort_scale(point_mass(), tau).tolist() == [2.0]
    assert effort_scale(point_mass(), np.zeros((2, 1)), np.array([[0.1], [-0.4]])).tolist() == [0.4]
    assert effort_scale(point_mass(), np.zeros((2, 1))).tolist() == [1.0]
    acro = bind({"model": {"name": "acrobot"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
                 "final": {"q": [0.1, 0.0], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "limits": {"tau_max": [8.0]},
                 "cost": {"effort": 1.0}})
    assert effort_scale(acro, np.zeros((2, 1))).tolist() == [8.0, 8.0]  # the unactuated shoulder: the system's


def test_the_defect_tolerance_comes_from_transcription_tol_when_set():
    b = point_mass()
    assert defect_tolerance(b) == DEFAULT_DEFECT_TOL == 1e-3  # the default tol
    for tol, want in ((1e-6, 1e-6), ("off", DEFAULT_DEFECT_TOL)):
        problem = b.problem.model_copy(deep=True)
        problem.transcription = problem.transcription.model_copy(update={"tol": tol})
        assert defect_tolerance(dataclasses.replace(b, problem=problem)) == want


def test_an_exact_trajectory_passes_with_zero_defect_and_zero_local_error():
    """q = 3t^2 - 2t^3 with u = 6 - 12t is the double integrator's exact motion."""
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    v = verify(point_mass(limits={"tau_max": [6.0]}), fn)
    assert v.passed, v.notes
    assert v.max_relative_defect < 1e-14 and v.max_local_state_error < 1e-9 and v.final_state_error < 1e-9
    assert len(v.interval_defects) == len(v.interval_state_errors) == 8 and v.breakpoints == BREAKS.tolist()
    assert v.defect_tol == DEFAULT_DEFECT_TOL and v.effort_scale == [6.0]


def test_a_torque_error_on_one_interval_is_found_there_with_its_exact_size():
    """The returned torque is 0.5 N short on interval 3 only, with |u| <= 6.

    Relative defect there: 0.5 / 6 exactly, 0 elsewhere.  Local state error there: from
    the exact start state, the motion lags by 0.5 h^2 / 2 in position and 0.5 h in velocity;
    the other intervals start from the returned state, so their local error is 0 (the open-loop
    drift, which carries the lag on, is delta h (T - t_4) + delta h^2 / 2 in position).
    """
    h, delta = 0.125, 0.5
    exact = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    tau = exact.tau_poly.coeffs.copy()
    tau[3, 0, 0] -= delta
    fn = CollocationTrajectory(1.0, BREAKS, "test", exact.q_poly, exact.qd_poly, PiecewisePolynomial(BREAKS, tau))
    bound = point_mass(limits={"tau_max": [6.0], "tau_min": [-6.0]})
    scale = 6.0
    v = verify(bound, fn)
    assert not v.passed and any("defect" in n and "interval 3" in n for n in v.notes), v.notes
    assert v.interval_defects[3] == pytest.approx(delta / scale, rel=1e-12)
    assert max(v.interval_defects[:3] + v.interval_defects[4:]) < 1e-13
    assert v.max_defect == pytest.approx(delta, rel=1e-12)
    assert v.interval_state_errors[3] == pytest.approx(max(delta * h**2 / 2, delta * h), rel=1e-7)
    assert max(v.interval_state_errors[:3] + v.interval_state_errors[4:]) < 1e-9
    # open-loop: the velocity lag delta h persists, the position lag grows by it until T
    lag_q = delta * h**2 / 2 + delta * h * (1.0 - BREAKS[4])
    assert v.final_state_error == pytest.approx(max(lag_q, delta * h), rel=1e-7)


def test_open_loop_drift_of_an_unstable_equilibrium_is_reported_but_does_not_fail():
    """The pendulum held upright (q = pi/2, where gravity exerts no torque) for 8 s, with a torque
    error of 1e-9 N m.

    Accurate (relative defect 1e-9 / 12): passes.  Open-loop the 1e-9 grows like exp(sqrt(g/l) t),
    a factor 7e10 over 8 s: the simulated pendulum falls over, so the drift is O(1).  That is the
    system, not the answer.
    """
    bound = bind({"model": {"name": "pendulum"}, "initial": {"q": [np.pi / 2], "qd": [0.0]},
                  "final": {"q": [np.pi / 2], "qd": [0.0]}, "horizon": {"T": 8.0}, "limits": {"tau_max": [12.0]},
                  "cost": {"effort": 1.0}})
    assert abs(float(bound.model.inverse_dynamics([np.pi / 2], [0.0], [0.0])[0])) < 1e-12
    fn = trajectory(np.linspace(0, 8, 41), q=[[np.pi / 2]], qd=[[0.0]], tau=[[1e-9]])
    v = verify(bound, fn)
    assert v.passed, v.notes
    assert v.max_relative_defect == pytest.approx(1e-9 / 12.0, rel=1e-6)
    assert v.max_local_state_error < 1e-8
    assert v.final_state_error > 0.1  # fell over open-loop
    assert any("unstable system diverges open-loop" in n for n in v.notes)


def test_an_unconverged_iterate_never_passes_and_is_not_simulated():
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    v = verify(point_mass(), fn, simulate=False)
    assert not v.passed and v.final_state_error is None and v.max_local_state_error is None
    assert v.max_relative_defect < 1e-14


def test_a_limit_broken_between_samples_fails_even_with_zero_defect():
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    v = verify(point_mass(limits={"qd_max": [1.49]}), fn)  # max qd = 1.5 at t = 0.5 (a breakpoint ...)
    assert not v.passed and v.limit_violations["qd_max"] == pytest.approx(0.01 - 1.49e-6, rel=1e-6)
    fn = trajectory([0.0, 0.3, 1.0], q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    v = verify(point_mass(limits={"qd_max": [1.49]}), fn)  # ... or between them
    assert not v.passed and v.limit_violations["qd_max"] == pytest.approx(0.01 - 1.49e-6, rel=1e-4)


def test_summary_line_says_verdict_defect_and_drift():
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    line = verify(point_mass(limits={"tau_max": [6.0]}), fn).summary()
    assert line.startswith("verification passed") and "dynamics defect" in line and "open-loop drift" in line
    bad = verify(point_mass(limits={"tau_max": [5.0]}), fn).summary()
    assert bad.startswith("verification FAILED") and "tau_max by" in bad


# --- solved problems ------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def arm_solution():
    """The shipped arm's answer on its fixed mesh (N = 30, local errors of 1e-5 for the
    integrators to measure; a refined mesh leaves them at 1e-9)."""
    pr = planner.load_problem(PROBLEMS / "arm2_p2p_effort.toml")
    pr.transcription.tol = "off"
    sol = planner.solve(pr)
    assert sol.status == Status.OPTIMAL
    return sol


def test_halved_torques_of_a_saved_solution_fail_verification(arm_solution):
    """Rules out a verification that checks limits only (halved torques are well within them)."""
    assert arm_solution.verification.passed and check_saved(Solution.from_json(arm_solution.to_json())).passed
    tampered = Solution.from_json(arm_solution.to_json())
    tampered.trajectory.tau = 0.5 * tampered.trajectory.tau
    # a tampered file is re-checked from its samples (cubic Hermite), which graze the velocity limit
    # by 7e-5 between samples: drop that limit so that only the dynamics can fail it
    tampered.spec["limits"]["qd_max"] = None
    v = check_saved(tampered)
    assert not v.passed and v.max_limit_violation == 0.0
    assert any("dynamics defect" in n for n in v.notes), v.notes
    tau = arm_solution.trajectory.tau
    # the defect is the missing half of the torque (up to the original's own defect, 2e-4 of 40 N m)
    assert v.max_defect == pytest.approx(0.5 * np.max(np.abs(tau)), rel=0.02)
    assert v.max_relative_defect > 10 * v.defect_tol


def test_the_open_loop_error_of_halved_torques_matches_an_independent_integration(arm_solution):
    """A second integrator (classical RK4 written here, 8 steps per sample interval, on the model's
    forward dynamics, the effort linear between samples) gives the same final-state error: rules
    out a simulation error that is not computed (forced to 0) or integrates something else."""
    tampered = Solution.from_json(arm_solution.to_json())
    tr = tampered.trajectory
    tr.tau = 0.5 * tr.tau
    v = check_saved(tampered)
    ode = bind(tampered.spec).model.ode
    t = np.asarray(tr.t)
    x = np.concatenate([tr.q[0], tr.qd[0]])
    for k in range(len(t) - 1):
        h = (t[k + 1] - t[k]) / 8
        u = lambda s: tr.tau[k] + (s - t[k]) / (t[k + 1] - t[k]) * (tr.tau[k + 1] - tr.tau[k])
        for j in range(8):
            s = t[k] + j * h
            k1 = ode(x, u(s))
            k2 = ode(x + 0.5 * h * k1, u(s + 0.5 * h))
            k3 = ode(x + 0.5 * h * k2, u(s + 0.5 * h))
            k4 = ode(x + h * k3, u(s + h))
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    err = float(np.max(np.abs(x - np.concatenate([tr.q[-1], tr.qd[-1]]))))
    assert err > 1.0  # the halved torques miss the goal by radians
    assert v.final_state_error == pytest.approx(err, rel=1e-6)


def test_the_defect_check_fails_a_coarse_mesh_and_passes_a_fine_one():
    """The same fixed-time arm motion on 6 and on 60 Hermite–Simpson intervals: the coarse answer is
    optimal for its NLP and within every limit, but its defect between points is not."""
    pr = planner.load_problem(PROBLEMS / "arm2_p2p_effort.toml")
    out = {}
    for N in (6, 60):
        p = pr.model_copy(deep=True)
        p.transcription.N = N
        p.transcription.tol = "off"  # fixed meshes: refinement would pass both
        sol = planner.solve(p)
        assert sol.status == Status.OPTIMAL and sol.verification.max_limit_violation == 0.0
        out[N] = sol.verification
    assert not out[6].passed and out[6].max_relative_defect > 10 * DEFAULT_DEFECT_TOL
    assert out[60].passed and out[60].max_relative_defect < DEFAULT_DEFECT_TOL
    # Hermite-Simpson's defect between points falls at least as h^2: 10x finer, >= 100x smaller
    assert out[60].max_relative_defect < out[6].max_relative_defect / 100
    assert out[60].max_local_state_error < out[6].max_local_state_error / 100


# --- the simulations' integrator ------------------------------------------------------------------

def _cvodes_only(monkeypatch):
    """Make the local integration skip RK4 (no doubling allowed): the CVODES path at 1e-11."""
    from planner.verify import simulate as verify_simulate
    monkeypatch.setattr(verify_simulate, "RK4_MAX_SUBSTEPS", 0)


def test_the_rk4_simulations_agree_with_cvodes_at_1e_11(arm_solution, monkeypatch):
    """The fixed-step RK4 with step doubling (the default) against the CVODES integrator at
    tolerances 1e-11 on a solved two-link arm: every interval's local state error within 1e-8
    (rad, rad/s) and the open-loop drift within 1e-8 plus 1e-6 relative."""
    from planner.collocation import rebuild_collocation
    bound = bind(arm_solution.spec)
    fn = rebuild_collocation(bound, arm_solution)
    fast = verify(bound, fn)
    _cvodes_only(monkeypatch)
    slow = verify(bound, fn)
    assert len(fast.interval_state_errors) == len(slow.interval_state_errors) == bound.problem.transcription.N
    assert np.max(np.abs(np.subtract(fast.interval_state_errors, slow.interval_state_errors))) < 1e-8
    assert fast.final_state_error == pytest.approx(slow.final_state_error, rel=1e-6, abs=1e-8)
    assert fast.max_state_deviation == pytest.approx(slow.max_state_deviation, rel=1e-6, abs=1e-8)


def test_the_local_error_of_a_swing_up_matches_an_independent_dop853_integration():
    """A pendulum swing-up on a coarse mesh (N = 12): each interval integrated here with scipy's
    DOP853 at tolerances 1e-12 from the returned start state, the returned torque polynomial
    applied; the largest deviation from the returned states at the dense points is the reported
    local state error, within 1e-8."""
    from scipy.integrate import solve_ivp

    from planner.collocation import rebuild_collocation
    data = {"model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
            "initial": {"q": [-np.pi / 2], "qd": [0.0]}, "final": {"q": [np.pi / 2], "qd": [0.0]},
            "horizon": {"T": 3.0}, "limits": {"tau_max": [3.0]}, "cost": {"effort": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 12, "tol": "off"}}  # the coarse mesh itself
    sol = planner.solve(data)
    assert sol.ok
    bound = bind(sol.spec)
    fn = rebuild_collocation(bound, sol)
    v = verify(bound, fn)
    breaks, coeffs = fn.tau_pieces()
    t = dense_grid(fn)
    per = (len(t) - 1) // (len(breaks) - 1)
    q, qd, _, _ = fn.evaluate(t)
    x_ref = np.hstack([q, qd])
    ode = bound.model.ode
    errs = []
    for k in range(len(breaks) - 1):
        h = breaks[k + 1] - breaks[k]
        tau = lambda tt: np.polynomial.polynomial.polyval((tt - breaks[k]) / h, coeffs[k])
        sim = solve_ivp(lambda tt, x: np.asarray(ode(x, tau(tt)), dtype=float).ravel(), (breaks[k], breaks[k + 1]),
                        x_ref[k * per], method="DOP853", t_eval=t[k * per + 1:(k + 1) * per + 1], rtol=1e-12, atol=1e-12)
        errs.append(np.max(np.abs(sim.y.T - x_ref[k * per + 1:(k + 1) * per + 1])))
    assert v.max_local_state_error > 1e-4  # a coarse mesh: the check has something to measure
    assert np.max(np.abs(np.subtract(v.interval_state_errors, errs))) < 1e-8


def test_the_local_integration_falls_back_to_cvodes_when_step_doubling_does_not_settle(arm_solution, monkeypatch):
    """With the acceptance bound at 0 no RK4 result is accepted: the CVODES path gives the numbers."""
    from planner.collocation import rebuild_collocation
    from planner.verify import dense as verify_dense, simulate as verify_simulate
    bound = bind(arm_solution.spec)
    fn = rebuild_collocation(bound, arm_solution)
    rk4 = verify(bound, fn)
    monkeypatch.setattr(verify_simulate, "SIM_ATOL", 0.0)
    monkeypatch.setattr(verify_simulate, "SIM_RTOL", 0.0)
    dense, _ = verify_dense._dense(bound, fn)
    sims = verify_simulate._simulate(bound, fn, dense)
    assert sims.method == "CVODES" and sims.note is None
    assert sims.final_error == pytest.approx(rk4.final_state_error, rel=1e-6, abs=1e-8)  # the open loop, by CVODES
    _cvodes_only(monkeypatch)
    assert np.array_equal(sims.local, verify_simulate._simulate(bound, fn, dense).local)
