"""Custom path constraints ``g(t, x, u, p) <= 0`` registered on a model from Python.

The registry only: the ``path`` constraint block of :mod:`planner.terms.constraints` imposes them at
every collocation point (and re-exports these names).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import casadi as ca

from planner.terms.costs import param_table


@dataclass(frozen=True)
class PathConstraint:
    """``g(t, x, u, p) <= 0`` at every collocation point of a model's problems (SX vector of any length)."""

    name: str
    g: Callable


_PATH: dict[str, dict[str, PathConstraint]] = {}


def register_path_constraint(model_name: str, name: str, g: Callable) -> PathConstraint:
    """Impose ``g(t, x, u, p) <= 0`` (elementwise) in every collocation problem of a model.

    Args:
        model_name: the registered model (``model.name``).
        name: the constraint's name.
        g: ``g(t, x, u, p) -> SX (k, 1)`` with ``t`` SX scalar (s), ``x`` (nx, 1), ``u`` (nu, 1) and
            ``p`` the model parameters by name (dict of SX).  Held at the collocation points (not
            between them).
    """
    items = _PATH.setdefault(model_name, {})
    if name in items:
        raise ValueError(f"model {model_name!r} already has a path constraint named {name!r}")
    items[name] = PathConstraint(name, g)
    return items[name]


def path_constraints(model_name: str) -> tuple[PathConstraint, ...]:
    """The path constraints registered on a model."""
    return tuple(_PATH.get(model_name, {}).values())


def path_function(model) -> ca.Function | None:
    """``g(t, x, u, p) -> (k, 1)``: every registered path constraint of a model stacked (None without)."""
    items = path_constraints(model.name)
    if not items:
        return None
    t, x, u = ca.SX.sym("t"), ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu)
    p, table = param_table(model)
    return ca.Function("path", [t, x, u, p], [ca.vertcat(*[ca.vec(c.g(t, x, u, table)) for c in items])])


__all__ = ["PathConstraint", "register_path_constraint", "path_constraints", "path_function"]
