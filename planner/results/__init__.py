"""What a solve returns and where it goes: the Solution, its time functions, files and plots.

- :mod:`~planner.results.solution`: :class:`Solution` and its parts (never ``None``);
- :mod:`~planner.results.piecewise` and :mod:`~planner.results.trajectory`: the scheme's own
  piecewise polynomials, time functions and sampling at ``output.dt``;
- :mod:`~planner.results.output`: JSON, CSV, NPZ and ROS-shaped files;
- :mod:`~planner.results.plots`: plots and animations (matplotlib, imported when used).
"""

from planner.results.solution import Solution, Stats, Status, Trajectory, Verification

__all__ = ["Solution", "Status", "Trajectory", "Verification", "Stats"]
