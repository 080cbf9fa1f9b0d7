"""collocate's planner: dynamics, problem schema, direct collocation, retiming, verification.

Python API::

    import planner
    problem = planner.load_problem("problems/acrobot_swingup.toml")
    solution = planner.solve(problem)          # always a Solution, never None
    solution.status, solution.trajectory.q
"""

import logging

from planner.errors import CollocateError, ModelError, ProblemError, UnknownModelError
from planner.problem import Problem, bind, load_problem, parse_problem, problem_json_schema
from planner.results.solution import Solution, Status, Trajectory
from planner.solve import solve

__all__ = ["CollocateError", "ModelError", "ProblemError", "UnknownModelError", "Problem", "bind", "load_problem",
           "parse_problem", "problem_json_schema", "Solution", "Status", "Trajectory", "solve"]
__version__ = "0.1.0"

# a library logs through logging.getLogger("planner.<module>") and leaves the handlers to the application
logging.getLogger("planner").addHandler(logging.NullHandler())
