"""03: a custom model given as an explicit ODE, and a check against its closed-form optimum.

xdot = -a x + u from x(0) = 1 to x(T) = 0 with minimum integral of u^2 has J* = 2a / (exp(2aT) - 1).
"""

import math

import planner
from planner.dynamics import list_models, register_ode_model

if "decay" not in list_models():
    register_ode_model("decay", lambda x, u, p: -p["a"] * x + u, nx=1, nu=1, params={"a": 1.0},
                       description="first-order decay with an additive input")

a, T = 0.5, 2.0
solution = planner.solve({
    "model": {"name": "decay", "params": {"a": a}},
    "initial": {"q": [1.0]}, "final": {"q": [0.0]},                # an ODE model's state is q
    "horizon": {"T": T}, "cost": {"effort": 1.0},
    "transcription": {"method": "radau", "degree": 4, "N": 10},
    "solver": {"tol": 1e-12},
})
exact = 2 * a / (math.exp(2 * a * T) - 1)
print(f"collocation J = {solution.objective:.12f}, closed form J* = {exact:.12f}")
assert abs(solution.objective - exact) < 1e-8
