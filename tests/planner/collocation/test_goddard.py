"""The Goddard rocket in its COPS form, through the public Python API.

Data: COPS 3.0 (Dolan, Moré, Munson, "Benchmarking optimization software with COPS 3.0",
ANL/MCS-TM-273, 2004), problem "Goddard rocket", in nondimensional units:
h0 = 1, v0 = 0, m0 = 1, Tc = 3.5, hc = 500, vc = 620, mc = 0.6, g0 = 1;
drag D = Dc v^2 exp(-hc (h - h0) / h0) with Dc = 0.5 vc m0 / g0, gravity g = g0 (h0 / h)^2,
mass flow -T / c with c = 0.5 sqrt(g0 h0), thrust 0 <= T <= Tc g0 m0, final mass mf = mc m0,
free final time; maximize h(T).  The formulation was checked against two public transcriptions of
the COPS problem (TOMLAB PROPT's "Goddard rocket, maximum ascent" and OpenGoddard's example, which
list the same constants and the inverse-square gravity); the optimum h(T) = 1.01284 is the value
issue 12 pins (1.012832 here at N = 100, 1.012837 at N = 400 trapezoidal).
"""

import casadi as ca
import numpy as np
import pytest

import planner
from planner.dynamics import list_models, register_ode_model
from planner.results.solution import Status

H0, V0, M0, TC, HC, VC, MC, G0 = 1.0, 0.0, 1.0, 3.5, 500.0, 620.0, 0.6, 1.0
H_FINAL_COPS = 1.01284


def _goddard(x, u, p):
    h, v, m = x[0], x[1], x[2]
    drag = p["Dc"] * v**2 * ca.exp(-p["hc"] * (h - p["h0"]) / p["h0"])
    gravity = p["g0"] * (p["h0"] / h) ** 2
    return ca.vertcat(v, (u[0] - drag) / m - gravity, -u[0] / p["c"])


def _register() -> None:
    if "cops_goddard" not in list_models():
        register_ode_model("cops_goddard", _goddard, nx=3, nu=1,
                           params={"Dc": 0.5 * VC * M0 / G0, "hc": HC, "h0": H0, "g0": G0, "c": 0.5 * np.sqrt(G0 * H0)},
                           state_names=("h", "v", "m"), input_names=("thrust",),
                           description="Goddard rocket (COPS 3.0), nondimensional")


def test_goddard_rocket_reaches_the_cops_final_altitude():
    _register()
    sol = planner.solve({
        "name": "goddard_cops", "model": {"name": "cops_goddard"},
        "initial": {"q": [H0, V0, M0]}, "final": {"q": ["free", "free", MC * M0]},
        "horizon": {"T_min": 0.05, "T_max": 1.0, "T_guess": 0.2},
        "limits": {"tau_min": [0.0], "tau_max": [TC * G0 * M0], "q_min": [H0, 0.0, MC * M0], "q_max": [None, None, M0]},
        "cost": {"final_value": {"component": "h", "sense": "max"}},
        "transcription": {"method": "trapezoidal", "N": 100, "coarse_start": "off"}, "solver": {"tol": 1e-10}})
    assert sol.status == Status.OPTIMAL, sol.message
    h_final = sol.trajectory.q[-1, 0]
    assert h_final == pytest.approx(H_FINAL_COPS, rel=1e-4)
    assert sol.objective == pytest.approx(-h_final, rel=1e-12)  # sense = "max": the objective is -h(T)
    assert sol.trajectory.q[-1, 2] == pytest.approx(MC * M0, abs=1e-9)
    v = sol.verification
    assert v.passed, v.notes
    assert v.final_state_error < 1e-4  # the thrust profile, forward-simulated, lands where the solver says
    thrust = sol.trajectory.tau[:, 0]
    assert thrust[0] == pytest.approx(TC, rel=1e-6) and np.min(thrust) >= -1e-8  # full thrust first, never negative
