"""The terms of an optimal-control problem, as registries the schema, the NLP and the checks read.

- :mod:`~planner.terms.costs` and :mod:`~planner.terms.cost_specs`: the named, weighted cost terms;
- :mod:`~planner.terms.constraints`: the constraint blocks (jerk, via-points, boundary accelerations, ...);
- :mod:`~planner.terms.path_constraints`: custom path constraints registered on a model;
- :mod:`~planner.terms.task_space`: task-space goals, obstacle clearance and pose costs of URDF robots.
"""
