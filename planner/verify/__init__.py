"""Verification: independent checks of a returned trajectory, and of a saved one.

- :mod:`~planner.verify.grid`: the dense grid every check runs on;
- :mod:`~planner.verify.dense`: limits, the dynamics defect and its effort scale on that grid;
- :mod:`~planner.verify.integrators`: the interval integrators and their compiled library;
- :mod:`~planner.verify.simulate`: each interval integrated from its own start, and the open loop;
- :mod:`~planner.verify.verdict`: :func:`verify`, all of them together and the ``passed`` rule;
- :mod:`~planner.verify.sampled`: the tail every method shares (sample at ``output.dt``, verify);
- :mod:`~planner.verify.saved`: re-checking a saved Solution (``collocate check``).
"""

from planner.verify.dense import (DEFAULT_DEFECT_TOL, LIMIT_RTOL, defect_tolerance, effort_scale, limit_violations,
                                  polynomial_jerk)
from planner.verify.grid import dense_grid
from planner.verify.integrators import library, prepare
from planner.verify.verdict import verify

__all__ = ["verify", "prepare", "library", "dense_grid", "limit_violations", "effort_scale", "defect_tolerance",
           "polynomial_jerk", "DEFAULT_DEFECT_TOL", "LIMIT_RTOL"]
