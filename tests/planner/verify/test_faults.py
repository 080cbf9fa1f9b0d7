"""Faults of verification's simulations (planner/verify.py) that its answers show.

The integrators are checked where their answer is exact: classical RK4 integrates the double
integrator driven by a linear effort without error (its state is a cubic in time, and RK4 is
exact for polynomial solutions up to degree 4), so every output of every step count is the
closed-form state to round-off, and the step-doubling estimate of such a motion is round-off.
"""

from __future__ import annotations

from types import SimpleNamespace

import casadi as ca
import numpy as np
import pytest

from planner.verify import dense as verify_dense, integrators as verify_integrators, simulate as verify_simulate
from planner.problem import bind
from planner.results.trajectory import CollocationTrajectory, PiecewisePolynomial
from planner.verify import LIMIT_RTOL, dense_grid, effort_scale, limit_violations, verify
from tests.planner.support import BREAKS, local_coeffs, point_mass, trajectory


def _exact(x0, c0, c1, h, s):
    """The double integrator (unit mass) from x0 = (q0, v0) under u = c0 + c1 s, s = t / h."""
    q0, v0 = x0
    v = v0 + h * (c0 * s + c1 * s**2 / 2)
    q = q0 + v0 * h * s + h**2 * (c0 * s**2 / 2 + c1 * s**3 / 6)
    return np.vstack([q, v])


@pytest.mark.parametrize("substeps", [1, 2, 4])
def test_each_rk4_output_is_the_exact_state_at_its_dense_point(substeps):
    """One interval of h = 0.4 s, u = 1.5 - 3 s, from (0.2, -0.7): the RK4 integrator's 5 outputs
    are the states at s = 0.2, 0.4, ..., 1 to 1e-13, for 1, 2 and 4 steps per output.  Rules out
    outputs taken between dense points (a step early), steps that evaluate the effort at the
    wrong time, and the interval length left out of the local-time dynamics."""
    model = point_mass().model
    per, h, c0, c1, x0 = 5, 0.4, 1.5, -3.0, (0.2, -0.7)
    F = verify_integrators._interval_integrator(model.f_ode, model.nx, model.nu, 1, per, substeps)
    p = np.concatenate([[c0, c1, h], np.asarray(model.param_values, dtype=float)])
    got = np.array(F(x0=x0, p=p)["xf"])
    s = np.arange(1, per + 1) / per
    assert got.shape == (2, per)
    assert np.max(np.abs(got - _exact(x0, c0, c1, h, s))) < 1e-13


def test_an_exactly_integrable_motion_is_accepted_by_rk4_at_the_first_doubling():
    """The double integrator's exact motion (q = 3t^2 - 2t^3, u = 6 - 12t) on 8 intervals: RK4
    with 1 and 2 steps per dense point agree to round-off, so the step doubling stops at 2 steps
    and never falls back to CVODES; the local errors are round-off.  Rules out an RK4 whose
    outputs disagree between step counts (every answer then integrated by the CVODES fallback,
    which hides a wrong RK4 behind correct numbers)."""
    bound = point_mass(limits={"tau_max": [6.0]})
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    dense, _ = verify_dense._dense(bound, fn)
    sims = verify_simulate._simulate(bound, fn, dense)
    assert sims.method == "RK4, 2 steps per dense point"
    assert np.max(sims.local) < 1e-13 and sims.final_error < 1e-13


@pytest.mark.parametrize("off", [0.5, 1e-4])
def test_the_local_error_on_a_fast_system_is_the_independent_integrations_to_the_accuracy_rk4_promises(off):
    """A fast pendulum (l = 1 cm: 31 rad/s) returned as standing still ``off`` rad from its hanging
    rest for 60 s on 3 intervals: the returned state is wrong, so the local error is the swing
    the simulation finds, about 31 off rad/s (15.5 and 3.1e-3).  RK4 with 2 steps per dense point
    errs by 0.5 % of it here; the step doubling must go on until its estimate is within SIM_RTOL =
    0.1 % of the error reported (or SIM_ATOL = 1e-9), so every interval's local error is CVODES's
    (tolerances 1e-12) to 1e-3 relative.  Rules out an RK4 result accepted on an estimate as large
    as the error it reports, or (the small swing) on an absolute bound of 1e-3."""
    T, N = 60.0, 3
    bound = bind({"model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.01, "b": 0.0}},
                  "initial": {"q": [-np.pi / 2 + off], "qd": [0.0]}, "final": {"q": [-np.pi / 2 + off], "qd": [0.0]},
                  "horizon": {"T": T}, "cost": {"effort": 1.0}})
    breaks = np.linspace(0.0, T, N + 1)
    fn = trajectory(breaks, q=[[-np.pi / 2 + off]], qd=[[0.0]], tau=[[0.0]])
    dense, _ = verify_dense._dense(bound, fn)
    sims = verify_simulate._simulate(bound, fn, dense)
    per = (len(dense.t) - 1) // N
    # every interval starts from the same (still) state with no effort: one integration is each one's
    # truth; CVODES at 1e-12 built here from the model's ODE (a variable-order BDF/Adams method)
    x, p = ca.SX.sym("x", 2), np.asarray(bound.model.param_values, dtype=float)
    cv = ca.integrator("truth", "cvodes", {"x": x, "ode": bound.model.f_ode(x, 0.0, p)}, 0.0,
                       dense.t[1:per + 1].tolist(), {"abstol": 1e-12, "reltol": 1e-12, "max_num_steps": 10**6})
    xs = np.array(cv(x0=dense.x[0])["xf"]).T
    truth = [float(np.max(np.abs(xs - dense.x[1:per + 1])))] * N
    assert truth[0] > 25.0 * off  # the swing the returned (still) state misses
    assert sims.method != "RK4, 2 steps per dense point"
    assert np.allclose(sims.local, truth, rtol=verify_simulate.SIM_RTOL, atol=0.0)


ARM = {"model": {"name": "arm2"}, "initial": {"q": [0.0, 0.0], "qd": [0.0, 0.0]},
       "final": {"q": [0.5, 0.5], "qd": [0.0, 0.0]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0}}
JERK_BREAKS = [0.0, 0.2, 0.5, 1.0]  # unequal intervals: the jerk's 1 / h^2 scaling counts
# q0 = 0.05 t^4 (jerk 1.2 t), q1 = -0.25 t^4 (jerk -6 t): largest |jerk| 1.2 and 6, both at t = 1
JERK_Q = [[0, 0, 0, 0, 0.05], [0, 0, 0, 0, -0.25]]
JERK_QD = [[0, 0, 0, 0.2], [0, 0, 0, -1.0]]


def _jerk_trajectory():
    return trajectory(JERK_BREAKS, q=JERK_Q, qd=JERK_QD, tau=[[0.0], [0.0]])


def test_the_polynomial_jerk_of_each_joint_is_its_exact_largest_third_derivative():
    """Joint 0 moves as 0.05 t^4, joint 1 as -0.25 t^4, on intervals of 0.2, 0.3 and 0.5 s: the
    largest |d^3 q / dt^3| is 1.2 and 6 (at t = 1, a closed interval's end), per joint.  Rules out
    derivatives not taken or divided instead of multiplied, the local-time scaling wrong (h, h^3),
    points outside each interval, one maximum over all joints, and no jerk at all."""
    jerk = verify_dense.polynomial_jerk(_jerk_trajectory())
    assert jerk.shape == (2,)
    assert np.max(np.abs(jerk - [1.2, 6.0])) < 1e-12


def test_a_jerk_limit_reports_exactly_its_excess_beyond_its_tolerance_and_zero_where_it_holds():
    """jerk_max = (1, 10): joint 0's 1.2 exceeds it by 0.2, less the tolerance LIMIT_RTOL *
    max(1, 1) = 1e-6; with jerk_max = (1.3, 6.5) the jerk holds and the violation is 0.  Rules out
    the excess measured from -jerk_max, a tolerance of its own, a violation of 1 when it holds, the
    jerk check under another name or skipped."""
    bound = bind(dict(ARM, limits={"jerk_max": [1.0, 10.0]}))
    v = verify(bound, _jerk_trajectory())
    assert v.limit_violations["jerk_max"] == pytest.approx(0.2 - verify_dense.LIMIT_RTOL, abs=1e-12)
    assert not v.passed and any("jerk_max by" in n for n in v.notes)
    held = verify(bind(dict(ARM, limits={"jerk_max": [1.3, 6.5]})), _jerk_trajectory())
    assert held.limit_violations["jerk_max"] == 0.0


def test_a_dense_grid_of_many_intervals_keeps_ten_points_in_each():
    """400 intervals: 2001 points overall would leave 5 per interval; the grid keeps
    DENSE_PER_INTERVAL = 10 in each, 4001 points.  Rules out fewer points per interval on a fine
    mesh (limits and defects then go unseen between them)."""
    fn = trajectory(np.linspace(0.0, 1.0, 401), q=[[0.0]], qd=[[0.0]], tau=[[0.0]])
    assert len(dense_grid(fn)) == 4001


def test_effort_scales_are_per_actuator_and_per_joint_without_limits():
    """The arm without torque limits: actuator scales are each actuator's own largest |tau| (1 and
    3, not 3 for both); with no effort at all, each joint's largest generalized force (0.2 and 0.4);
    with no samples, 1.  Rules out one maximum over every actuator or joint, and a crash on no
    samples."""
    bound = bind(ARM)
    assert effort_scale(bound, np.array([[1.0, -3.0], [0.5, 2.0]])).tolist() == [1.0, 3.0]
    forces = np.array([[0.1, -0.4], [0.2, 0.3]])
    assert effort_scale(bound, np.zeros((2, 2)), forces).tolist() == [0.2, 0.4]
    assert effort_scale(point_mass(), np.zeros((0, 1))).tolist() == [1.0]


def test_a_motion_without_its_force_is_measured_against_the_force_it_needs():
    """The double integrator's motion q = 3t^2 - 2t^3 (force 6 - 12t) returned with zero effort and
    no torque limit: nothing sets the effort scale but the force the motion needs, 6 N, and the
    defect is that whole force: relative defect 1 exactly.  Rules out a defect measured in newtons
    (6) when the scale falls back."""
    fn = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[0.0]])
    v = verify(point_mass(), fn)
    assert v.effort_scale == [6.0]
    assert v.max_relative_defect == pytest.approx(1.0, rel=1e-12) and not v.passed


def test_a_defect_that_peaks_at_the_final_time_counts_in_the_last_interval():
    """The exact motion with 0.3 s N added to the last interval's effort ramp (u + 0.3 s): the defect
    grows to 0.3 N at t = T, the grid's last point, relative 0.3 / 6 = 0.05.  The last interval's
    other dense points stop one step short of it (0.05 (per - 1) / per).  Rules out the final point
    left out of the last interval's defect (or another point's taken for it)."""
    exact = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    tau = exact.tau_poly.coeffs.copy()
    tau[-1, 1, 0] += 0.3
    fn = CollocationTrajectory(1.0, BREAKS, "test", exact.q_poly, exact.qd_poly, PiecewisePolynomial(BREAKS, tau))
    v = verify(point_mass(limits={"tau_max": [6.0], "tau_min": [-6.0]}), fn)
    assert v.interval_defects[-1] == pytest.approx(0.05, rel=1e-12)
    assert max(v.interval_defects[:-1]) < 1e-13


def test_a_single_sample_beyond_a_limit_is_a_violation():
    """One row of samples 0.25 beyond tau_max = 2: violation 0.25 - 2e-6; no rows: 0.  Rules out
    a one-sample check skipped."""
    bound = point_mass(limits={"tau_max": [2.0]})
    one = np.zeros((1, 1))
    got = limit_violations(bound, one, one, one, np.array([[2.25]]))
    assert got["tau_max"] == pytest.approx(0.25 - 2.0 * LIMIT_RTOL, abs=1e-12)
    none = np.zeros((0, 1))
    assert limit_violations(bound, none, none, none, none)["tau_max"] == 0.0


def test_a_defect_exactly_at_the_tolerance_passes_and_notes_name_only_what_failed():
    """``passed`` needs the relative defect *at most* defect_tol: the 0.5 N error on one interval
    (relative 0.5 / 6) passes with transcription.tol set to exactly that defect.  A passing answer's
    notes say no limit was exceeded; an unconverged one's say it was not simulated.  Rules out a
    strict comparison at the tolerance and a "limits exceeded" note listing limits that hold."""
    exact = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])
    tau = exact.tau_poly.coeffs.copy()
    tau[3, 0, 0] -= 0.5
    fn = CollocationTrajectory(1.0, BREAKS, "test", exact.q_poly, exact.qd_poly, PiecewisePolynomial(BREAKS, tau))
    limits = {"tau_max": [6.0], "tau_min": [-6.0]}
    first = verify(point_mass(limits=limits), fn)
    assert not first.passed
    at = verify(point_mass(limits=limits, transcription={"tol": first.max_relative_defect}), fn)
    assert at.max_relative_defect == at.defect_tol and at.passed, at.notes
    assert not any("limits exceeded" in n for n in at.notes), at.notes
    late = verify(point_mass(limits=limits), fn, simulate=False)
    assert any(n.startswith("not simulated: the solve did not converge") for n in late.notes), late.notes


def test_a_simulation_that_raises_is_reported_with_its_reason_and_no_errors():
    """A time function whose effort pieces cannot be read: the simulation fails, verification says
    so with the reason, and reports no simulated errors (rather than crashing or staying silent)."""
    exact = trajectory(BREAKS, q=[[0, 0, 3, -2]], qd=[[0, 6, -6]], tau=[[6, -12]])

    def broken():
        raise RuntimeError("no pieces here")

    fn = SimpleNamespace(final_time=1.0, breakpoints=BREAKS, interpolation="broken", evaluate=exact.evaluate,
                         tau_pieces=broken)
    v = verify(point_mass(limits={"tau_max": [6.0]}), fn)
    assert v.final_state_error is None and v.max_local_state_error is None
    assert "forward simulation failed: no pieces here" in v.notes, v.notes


def test_an_ode_models_defect_is_relative_to_its_largest_rate_and_its_local_error_is_exact():
    """xdot = -a x + u (a = 0.5) moving as x = 1 - 0.5 t with u = xdot + a x, so the rates are -0.5
    everywhere (scale 0.5, below 1); u raised by 0.1 on interval 3.  Relative defect there 0.1 / 0.5
    = 0.2 exactly, 0 elsewhere; local state error there e(h) = 0.1 (1 - exp(-a h)) / a (the linear
    ODE of the error), 0 elsewhere.  Rules out the ODE branch's scale fixed at 1 or floored at 1,
    and a defect or simulation of the ODE without its input."""
    from planner.dynamics import list_models, register_ode_model

    if "decay_ode" not in list_models():
        register_ode_model("decay_ode", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0})
    a, h, delta = 0.5, 0.125, 0.1
    bound = bind({"model": {"name": "decay_ode", "params": {"a": a}}, "initial": {"q": [1.0]},
                  "final": {"q": [0.5]}, "horizon": {"T": 1.0}, "cost": {"effort": 1.0}})
    x = local_coeffs([[1.0, -0.5]], BREAKS)
    u = local_coeffs([[-0.5 + a, -0.5 * a]], BREAKS)  # xdot + a x = -0.5 + a (1 - 0.5 t)
    u[3, 0, 0] += delta
    xp = PiecewisePolynomial(BREAKS, x)
    fn = CollocationTrajectory(1.0, BREAKS, "test", xp, xp, PiecewisePolynomial(BREAKS, u), second_order=False)
    v = verify(bound, fn)
    assert v.effort_scale == [0.5]
    assert v.interval_defects[3] == pytest.approx(delta / 0.5, rel=1e-12)
    assert max(v.interval_defects[:3] + v.interval_defects[4:]) < 1e-13
    assert v.interval_state_errors[3] == pytest.approx(delta * (1 - np.exp(-a * h)) / a, rel=1e-9)
    assert max(v.interval_state_errors[:3] + v.interval_state_errors[4:]) < 1e-12



def _linear_ode(a: float, T: float, N: int, x: float, u: float):
    """The ODE model xdot = -a x + u returned as x and u constant on N intervals of [0, T]."""
    from planner.dynamics import list_models, register_ode_model

    if "decay_ode" not in list_models():
        register_ode_model("decay_ode", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0})
    bound = bind({"model": {"name": "decay_ode", "params": {"a": a}}, "initial": {"q": [x]}, "final": {"q": [x]},
                  "horizon": {"T": T}, "cost": {"effort": 1.0}})
    br = np.linspace(0.0, T, N + 1)
    xp = PiecewisePolynomial(br, local_coeffs([[x]], br))
    return bound, CollocationTrajectory(T, br, "test", xp, xp, PiecewisePolynomial(br, local_coeffs([[u]], br)),
                                        second_order=False)


def test_an_open_loop_that_overflows_is_reported_as_diverged():
    """xdot = 50 x + u from x = 0 with u = 1e-12 for 20 s: x(T) = 1e-12 / 50 (exp(1000) - 1)
    overflows, while each 0.5 s interval's local error stays finite (about 1.4e-3).  Verification
    says the open loop diverged and reports no drift.  Rules out the divergence reported silently."""
    bound, fn = _linear_ode(-50.0, 20.0, 40, 0.0, 1e-12)
    v = verify(bound, fn)
    assert v.final_state_error is None and v.max_local_state_error is not None
    assert "open-loop simulation diverged or stopped early (reported, not judged)" in v.notes, v.notes


def test_a_time_function_without_pieces_is_integrated_to_its_tolerance_of_1e_10():
    """xdot = -2 x + 0.5 from x = 1, returned as staying at 1 for 3 s, given as a bare time function
    (no effort pieces: the generic DOP853 path at tolerances 1e-10): the drift at T is
    |exp(-6) + 0.25 (1 - exp(-6)) - 1| exactly, to 1e-9 (a stable linear ODE keeps the global error
    within ten times the tolerance).  Rules out the generic path at a looser absolute tolerance
    (scipy's default 1e-6 leaves an error of 5e-9 here)."""
    bound, fn = _linear_ode(2.0, 3.0, 3, 1.0, 0.5)
    plain = SimpleNamespace(final_time=fn.final_time, breakpoints=fn.breakpoints, interpolation="plain",
                            evaluate=fn.evaluate)
    exact = abs(np.exp(-6.0) + 0.25 * (1.0 - np.exp(-6.0)) - 1.0)
    v = verify(bound, plain)
    assert v.max_local_state_error is None
    assert v.final_state_error == pytest.approx(exact, abs=1e-9)
