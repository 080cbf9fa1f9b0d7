"""Problems in: the schema, reading files and JSON, binding to the model, and the method registry.

- :mod:`~planner.problem.schema`: :class:`Problem` and its sections (one pydantic model for TOML
  files, JSON queries and Python callers);
- :mod:`~planner.problem.reading`: :func:`parse_problem`, :func:`load_problem`, :func:`inline_files`, the JSON Schema,
  the shipped problem files (:func:`shipped_problems_dir`, package data);
- :mod:`~planner.problem.binding`: :func:`bind`, the problem checked against its model as arrays;
- :mod:`~planner.problem.feedback`: the ``[feedback]`` section checked against the model (weights, mismatch);
- :mod:`~planner.problem.methods`: the methods and what each supports;
- :mod:`~planner.problem.reference`: docs/problem_reference.md, generated from the schema and the registries.
"""

from planner.problem.binding import Bound, bind, model_from_spec, validate
from planner.problem.reading import (inline_files, load_problem, parse_problem, problem_json_schema, shipped_problems_dir,
                                     with_overrides)
from planner.problem.schema import (FREE, SCHEMA_VERSION, Boundary, Cost, Feedback, Horizon, InitialGuess, Limits,
                                    ModelSpec, Output, PathSpec, Problem, Solver, Transcription)

__all__ = ["Problem", "ModelSpec", "Boundary", "Horizon", "Limits", "Cost", "Transcription", "Solver",
           "InitialGuess", "PathSpec", "Output", "Feedback", "Bound", "bind", "validate", "parse_problem", "load_problem", "inline_files",
           "problem_json_schema", "with_overrides", "model_from_spec", "shipped_problems_dir", "SCHEMA_VERSION", "FREE"]
