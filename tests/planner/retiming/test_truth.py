"""toppra and ruckig against closed-form motions (not against themselves).

* ruckig, one joint, rest to rest, with velocity, acceleration and jerk limits all reached: the
  time-optimal motion is the seven-phase constant-jerk profile ``+j, 0, -j, 0, -j, 0, +j`` with
  phase lengths ``a/j``, ``v/a - a/j``, ``a/j``, ``d/v - v/a - a/j`` (then mirrored); its
  positions follow by integrating the jerk exactly.  The saved solution's rebuild (which reruns
  ruckig) is compared with that profile, so a rebuild that merely agreed with itself would fail.
* toppra, a point mass on a straight line with only an acceleration limit ``a``: bang-bang,
  ``T = 2 sqrt(d / a)``, peak speed ``sqrt(a d)`` at the midpoint.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import planner
from planner.problem import bind
from planner.retiming import rebuild_ruckig, rebuild_toppra
from planner.results.solution import Solution, Status


def seven_phase(d: float, v: float, a: float, j: float, t: np.ndarray) -> tuple[np.ndarray, ...]:
    """``(q, qd, qdd)`` of the jerk-limited rest-to-rest profile reaching v, a and j, at times ``t``."""
    tj, ta = a / j, v / a - a / j
    tv = d / v - v / a - a / j
    assert tj > 0 and ta > 0 and tv > 0, "the profile must reach every limit"
    phases = [(j, tj), (0.0, ta), (-j, tj), (0.0, tv), (-j, tj), (0.0, ta), (j, tj)]
    starts, state, q, qd, qdd = [], (0.0, 0.0, 0.0), [], [], []
    t0 = 0.0
    for jerk, h in phases:  # exact states at the phase starts
        starts.append((t0, jerk, state))
        p, s, acc = state
        state = (p + s * h + acc * h**2 / 2 + jerk * h**3 / 6, s + acc * h + jerk * h**2 / 2, acc + jerk * h)
        t0 += h
    for ti in t:
        t_start, jerk, (p, s, acc) = next(ph for ph in reversed(starts) if ph[0] <= ti)
        tau = ti - t_start
        q.append(p + s * tau + acc * tau**2 / 2 + jerk * tau**3 / 6)
        qd.append(s + acc * tau + jerk * tau**2 / 2)
        qdd.append(acc + jerk * tau)
    return np.array(q), np.array(qd), np.array(qdd)


def test_ruckig_rebuild_equals_the_closed_form_seven_phase_profile():
    d, v, a, j = 1.0, 1.0, 2.0, 10.0
    data = {"name": "slide", "method": "ruckig", "model": {"name": "point_mass"},
            "initial": {"q": [0.0], "qd": [0.0]}, "final": {"q": [d], "qd": [0.0]},
            "limits": {"qd_max": [v], "qdd_max": [a], "jerk_max": [j]}, "output": {"dt": 1e-3}}
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL
    assert sol.final_time == pytest.approx(4 * a / j + 2 * (v / a - a / j) + d / v - v / a - a / j, abs=1e-12)
    saved = Solution.from_json(sol.to_json())
    fn = rebuild_ruckig(bind(saved.spec), saved)
    assert fn is not None
    t = np.linspace(0.0, fn.final_time, 2001)
    q, qd, qdd, tau = fn.evaluate(t)
    q_true, qd_true, qdd_true = seven_phase(d, v, a, j, t)
    np.testing.assert_allclose(q[:, 0], q_true, atol=1e-9)
    np.testing.assert_allclose(qd[:, 0], qd_true, atol=1e-9)
    np.testing.assert_allclose(qdd[:, 0], qdd_true, atol=1e-7)
    np.testing.assert_allclose(tau[:, 0], 1.0 * qdd_true, atol=1e-7)  # m = 1 kg, no gravity: tau = m qdd
    # boundary states exact, limits held on the dense grid
    assert (q[0, 0], qd[0, 0], q[-1, 0], qd[-1, 0]) == pytest.approx((0.0, 0.0, d, 0.0), abs=1e-12)
    assert np.max(np.abs(qd)) <= v * (1 + 1e-12) and np.max(np.abs(qdd)) <= a * (1 + 1e-12)
    # and the saved samples are that profile too
    tr = saved.trajectory
    np.testing.assert_allclose(tr.q[:, 0], seven_phase(d, v, a, j, np.asarray(tr.t))[0], atol=1e-9)


def test_toppra_point_mass_with_only_an_acceleration_limit_is_bang_bang():
    d, a = 1.3, 2.0
    data = {"name": "slide", "method": "toppra", "model": {"name": "point_mass"},
            "initial": {"q": [0.0]}, "final": {"q": [d]}, "limits": {"qdd_max": [a]},
            "path": {"grid_points": 201}, "output": {"dt": 1e-3}}   # the switch at d / 2 falls on a grid point
    sol = planner.solve(data)
    assert sol.status == Status.OPTIMAL and sol.verification.passed
    T = 2.0 * math.sqrt(d / a)
    # toppra's forward pass shaves each step's speed by a tiny margin; measured 1.1e-7 relative at 201 points
    assert T * (1 - 1e-12) <= sol.final_time <= T * (1 + 1e-6)
    fn = rebuild_toppra(bind(sol.spec), sol)
    t = np.linspace(0.0, fn.final_time, 4001)
    q, qd, qdd, _ = fn.evaluate(t)
    assert np.max(np.abs(qdd)) == pytest.approx(a, rel=1e-9)
    assert np.max(qd) == pytest.approx(math.sqrt(a * d), rel=1e-6)
    # q(t) = a t^2 / 2 up to the switch, then the mirror image
    half = t <= T / 2 * (1 - 1e-3)
    np.testing.assert_allclose(q[half, 0], 0.5 * a * t[half] ** 2, atol=1e-6)
    assert (q[0, 0], q[-1, 0], qd[-1, 0]) == pytest.approx((0.0, d, 0.0), abs=1e-9)
