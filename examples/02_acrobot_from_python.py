"""02: build a problem in Python (no file): the acrobot swing-up, then read its trajectory."""

import math

import numpy as np

import planner

problem = planner.parse_problem({
    "name": "acrobot_from_python",
    "model": {"name": "acrobot"},                                 # Spong's parameters by default
    "initial": {"q": [-math.pi / 2, 0.0], "qd": [0.0, 0.0]},      # hanging down
    "final": {"q": [math.pi / 2, 0.0], "qd": [0.0, 0.0]},         # balanced upright
    "horizon": {"T_min": 2.0, "T_max": 8.0, "T_guess": 4.0},
    "limits": {"tau_max": [10.0]},                                # the elbow's torque only
    "cost": {"effort": 1.0, "time": 10.0},
    "transcription": {"method": "hermite_simpson", "N": 100},
})
solution = planner.solve(problem)
tr = solution.trajectory
print(f"{solution.status.value}: T = {solution.final_time:.3f} s, J = {solution.objective:.3f}")
print(f"elbow torque stays within {np.abs(tr.tau).max():.4f} <= 10 N m on {len(tr)} samples")
print(f"final state {np.round(np.r_[tr.q[-1], tr.qd[-1]], 6)}")
assert solution.ok and np.abs(tr.tau).max() <= 10 + 1e-6
