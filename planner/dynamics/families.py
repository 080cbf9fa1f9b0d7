"""Model families and their parameters: what a family declares (names, defaults, bounds, how to
build its chain) and how a given value is checked against a parameter's bound."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np

from planner.errors import ModelError

Bound = Literal["any", "positive", "nonnegative"]


@dataclass(frozen=True)
class Param:
    """One scalar parameter of a model family.

    Attributes:
        name: parameter name as used in problem files.
        default: default value.
        doc: meaning and unit.
        bound: ``positive`` (> 0), ``nonnegative`` (>= 0) or ``any`` (finite).
    """

    name: str
    default: float
    doc: str
    bound: Bound = "any"


@dataclass(frozen=True)
class ListParam:
    """A per-link list parameter (``planar_chain``); its length fixes the number of links."""

    name: str
    default: tuple[float, ...]
    doc: str
    bound: Bound = "any"
    optional: bool = False  # when left out: zeros of the chain's length


@dataclass(frozen=True)
class Family:
    """A registered model family.

    Attributes:
        name: registry name.
        description: one line for listings.
        params: parameter specifications, in parameter-vector order.
        kind: ``mechanical`` (a chain) or ``ode`` (explicit ``xdot = f(x, u, p)``).
        build: mechanical: ``build(p, structure) -> (Chain, actuated joint indices)`` where ``p``
            maps names to SX; ode: ``f(x, u, p) -> xdot``.
        nx, nu: state and input size of an ``ode`` family.
        state_names, input_names: labels of an ``ode`` family.
        joint_names: names of a mechanical family's joints, base to tip (default ``joint1..n``);
            an actuator takes the name of the joint it drives.
    """

    name: str
    description: str
    params: tuple[Param | ListParam, ...]
    kind: Literal["mechanical", "ode"]
    build: Callable
    nx: int = 0
    nu: int = 0
    state_names: tuple[str, ...] = ()
    input_names: tuple[str, ...] = ()
    options: tuple[str, ...] = ()  # structural, non-numeric parameters (e.g. ``actuated``)
    check: Callable[[dict], None] | None = None  # physical consistency of the values; raises ModelError
    joint_names: tuple[str, ...] = ()


def check_value(fieldname: str, value, bound: Bound) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ModelError(fieldname, f"expected a number, got {type(value).__name__}")
    v = float(value)
    if not math.isfinite(v):
        raise ModelError(fieldname, f"must be finite, got {v}")
    if bound == "positive" and not v > 0:
        raise ModelError(fieldname, f"must be > 0, got {v}")
    if bound == "nonnegative" and not v >= 0:
        raise ModelError(fieldname, f"must be >= 0, got {v}")
    return v


__all__ = ["Bound", "Param", "ListParam", "Family", "check_value"]
