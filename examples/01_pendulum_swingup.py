"""01: swing a torque-limited pendulum up in minimum time plus effort, from a problem file."""

from pathlib import Path

import planner

ROOT = Path(__file__).resolve().parent.parent

problem = planner.load_problem(ROOT / "problems" / "pendulum_mintime.toml")
solution = planner.solve(problem)

print(f"status {solution.status.value}, T = {solution.final_time:.4f} s, J = {solution.objective:.4f}")
print(f"{solution.stats.iterations} IPOPT iterations, solve {solution.stats.solve_time:.3f} s")
v = solution.verification
print(f"verification passed: {v.passed}; forward-simulated final-state error {v.final_state_error:.2e}")
tr = solution.trajectory
print(f"{len(tr)} samples at dt = {problem.output.dt} s; peak |tau| = {abs(tr.tau).max():.3f} N m (limit 3)")
assert solution.ok and v.passed
