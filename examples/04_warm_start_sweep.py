"""04: a torque-limit sweep, each solve warm-started from its neighbour (fewer iterations)."""

from pathlib import Path

import planner
from planner.problem import with_overrides

ROOT = Path(__file__).resolve().parent.parent
base = planner.load_problem(ROOT / "problems" / "cartpole_swingup.toml")

previous = None
for limit in (12.0, 13.0, 14.0, 15.0):
    problem = with_overrides(base, {"limits.tau_max": [limit]})
    solution = planner.solve(problem, warm_start=previous)
    cold = planner.solve(problem) if previous is not None else solution
    print(f"|u| <= {limit:4.1f} N: J = {solution.objective:8.4f}, iterations warm {solution.stats.iterations:3d}"
          f" / cold {cold.stats.iterations:3d}, cache hit: {solution.stats.cache_hit}")
    assert solution.ok
    previous = solution
