"""06: a custom model with a terminal objective and a path constraint: the Goddard rocket, drag-limited.

The rocket (COPS 3.0's nondimensional Goddard problem) climbs as high as it can: the objective is
``final_value`` with ``sense = "max"`` on the altitude, a named term that also travels over the
service.  The model is registered from Python with a path constraint g(t, x, u, p) <= 0 limiting
the drag to 0.5 (the unconstrained optimum peaks near 0.72), imposed at every collocation point.
The drag limit costs altitude: the COPS optimum without it is h(T) = 1.01284.
"""

import casadi as ca
import numpy as np

import planner
from planner.terms.constraints import register_path_constraint
from planner.dynamics import list_models, register_ode_model

D_MAX = 0.5


def drag(h, v, p, exp=ca.exp):
    """Aerodynamic drag Dc v^2 exp(-hc (h - h0) / h0) (nondimensional; ``exp=np.exp`` for arrays)."""
    return p["Dc"] * v**2 * exp(-p["hc"] * (h - p["h0"]) / p["h0"])


def goddard(x, u, p):
    """x = (altitude h, speed v, mass m), u = thrust: xdot = (v, (u - D) / m - g0 (h0 / h)^2, -u / c)."""
    h, v, m = x[0], x[1], x[2]
    return ca.vertcat(v, (u[0] - drag(h, v, p)) / m - p["g0"] * (p["h0"] / h) ** 2, -u[0] / p["c"])


PARAMS = {"Dc": 310.0, "hc": 500.0, "h0": 1.0, "g0": 1.0, "c": 0.5}
if "goddard_drag_limited" not in list_models():
    register_ode_model("goddard_drag_limited", goddard, nx=3, nu=1, params=PARAMS, state_names=("h", "v", "m"),
                       input_names=("thrust",), description="Goddard rocket (COPS) with a drag limit")
    register_path_constraint("goddard_drag_limited", "max_drag", lambda t, x, u, p: drag(x[0], x[1], p) - D_MAX)

solution = planner.solve({
    "model": {"name": "goddard_drag_limited"},
    "initial": {"q": [1.0, 0.0, 1.0]}, "final": {"q": ["free", "free", 0.6]},      # burn down to 60 % mass
    "horizon": {"T_min": 0.05, "T_max": 1.0, "T_guess": 0.2},                      # free final time
    "limits": {"tau_min": [0.0], "tau_max": [3.5], "q_min": [1.0, 0.0, 0.6], "q_max": [None, None, 1.0]},
    "cost": {"final_value": {"component": "h", "sense": "max"}},                   # maximize h(T)
    "transcription": {"method": "trapezoidal", "N": 100, "coarse_start": "off"},
    "solver": {"tol": 1e-10},
})
assert solution.status.ok, solution.message
h, v, _ = solution.knots.q.T
drag_knots = drag(h, v, PARAMS, exp=np.exp)
print(f"h(T) = {h[-1]:.6f} with drag <= {D_MAX} (COPS optimum without the limit: 1.01284), "
      f"T = {solution.final_time:.4f}, max drag at the knots {drag_knots.max():.6f}")
assert drag_knots.max() <= D_MAX + 1e-6        # the path constraint holds where it is imposed
assert drag_knots.max() >= D_MAX - 1e-3        # ... and it is active
assert 1.0 < h[-1] < 1.01284                   # the limit costs altitude
assert solution.verification.passed, solution.verification.notes
