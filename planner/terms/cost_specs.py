"""The structured ``[cost]`` entries: their schemas and the coefficients they give the NLP.

A structured term's value is ``c . features`` (see :mod:`planner.terms.costs`); this module turns an
entry such as ``[cost.final_state] weight = [10, 1], target = [0.5, 0]`` into ``c``:
``sum w_i (x_i - r_i)^2`` over features ``[x^2, x, 1]`` has ``c = [w, -2 w r, sum w r^2]``.
"""

from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from planner.dynamics import Model
from planner.errors import ProblemError

Number = Annotated[float, Field(allow_inf_nan=False)]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def nonnegative(v):
    values = v if isinstance(v, list) else [v]
    for k, x in enumerate(values):
        if x < 0:
            where = f" (entry {k})" if isinstance(v, list) else ""
            raise ValueError(f"must be >= 0{where}, got {x}: a squared term cannot take a negative weight "
                             "(only linear terms such as time and final_value can)")
    return v


Weight = Annotated[Number | list[Number], AfterValidator(nonnegative)]


class StateTracking(_Spec):
    """``integral of sum_i w_i (x_i - r_i)^2``: running state tracking."""

    weight: Weight = Field(default=1.0, description="w: one weight for every state component, or one per component")
    target: list[Number] | None = Field(default=None, description="r: the reference state (default 0), shape (nx,)")


class FinalState(_Spec):
    """``sum_i w_i (x_i(T) - r_i)^2``: weighted squared distance of the final state to a target."""

    weight: Weight = Field(default=1.0, description="w: one weight for every state component, or one per component")
    target: list[Number] | None = Field(default=None, description="r: the target state (default 0), shape (nx,)")


class FinalValue(_Spec):
    """``-/+ weight * x_c(T)``: maximize (sense = \"max\") or minimize a final-state component (or the
    sum of several)."""

    component: str | Annotated[list[str], Field(min_length=1)] = Field(
        description='the state component: "q[i]", "qd[i]", "x[i]" or a state name; a list sums its components '
                    '(e.g. catalyst mixing\'s x1 + x2)')
    sense: Literal["max", "min"] = Field(default="min", description="maximize or minimize it")
    weight: Number = Field(default=1.0, description="scale of the term (linear, so any sign)")


def _check_len(field_: str, values: list, n: int, model: Model) -> np.ndarray:
    if len(values) != n:
        raise ProblemError(field_, f"expected {n} value{'s' if n != 1 else ''} for model {model.name} "
                                   f"({n} state components), got {len(values)}")
    return np.asarray(values, dtype=float)


def quadratic_coefficients(name: str):
    """Coefficients ``[w, -2 w r, sum w r^2]`` of ``sum w (x - r)^2`` over features ``[x^2, x, 1]``."""
    def make(entry, model: Model) -> np.ndarray:
        nx = model.nx
        w = entry.weight
        w = _check_len(f"cost.{name}.weight", w, nx, model) if isinstance(w, list) else np.full(nx, float(w))
        r = np.zeros(nx) if entry.target is None else _check_len(f"cost.{name}.target", entry.target, nx, model)
        return np.concatenate([w, -2.0 * w * r, [float(np.sum(w * r * r))]])
    return make


def state_component(field_: str, text: str, model: Model) -> int:
    """The state index of ``q[i]`` / ``qd[i]`` / ``x[i]`` / a state name.

    Raises:
        ProblemError: ``field_``, naming what exists.
    """
    nq, nx = model.nq, model.nx
    mech = model.mechanical
    text = text.strip()
    for prefix, offset, size in (("qd[", nq, nq if mech else 0), ("q[", 0, nq), ("x[", 0, nx)):
        if text.startswith(prefix) and text.endswith("]"):
            inner = text[len(prefix):-1]
            if not inner.isdigit() or int(inner) >= size:
                break
            return offset + int(inner)
    names = list(model.state_names) if not mech else []
    if text in names:
        return names.index(text)
    known = (f"q[0..{nq - 1}]" + (f", qd[0..{nq - 1}]" if mech else "") + f", x[0..{nx - 1}]"
             + (", " + ", ".join(names) if names else ""))
    raise ProblemError(field_, f"unknown state component {text!r} for model {model.name} (known: {known})")


def final_value_coefficients(entry, model: Model) -> np.ndarray:
    c = np.zeros(model.nx)
    sign = -1.0 if entry.sense == "max" else 1.0
    names = [entry.component] if isinstance(entry.component, str) else entry.component
    for i, name in enumerate(names):
        where = "cost.final_value.component" + ("" if isinstance(entry.component, str) else f"[{i}]")
        c[state_component(where, name, model)] += sign * entry.weight
    return c


__all__ = ["StateTracking", "FinalState", "FinalValue", "Weight", "nonnegative", "quadratic_coefficients",
           "final_value_coefficients", "state_component"]
