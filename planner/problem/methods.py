"""The method registry: what each method supports, how it solves a problem and rebuilds a saved answer.

A :class:`Method` (collocation, toppra, ruckig, collocation+toppra) registers itself from its own
module and declares its capabilities, as Drake's solvers do: which problem features it honours
(:data:`FEATURES`), whether it needs a horizon, whether it transcribes the problem into a
collocation NLP (so ``transcription.*`` sizes it), whether its ``solver.starts`` may be spread
over a service's workers, and how to compile its structure ahead of time.  The schema, the
binding, the service and the application ask the method (:func:`get_method`); nothing else
branches on a method's name (``tests/test_layering.py`` checks it), and adding a method
touches its own module only.

This module imports nothing of the planner but its errors and the registry shape: the schema
validates ``method`` against the registry, and the implementations import the schema.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from planner.errors import ProblemError
from planner.registry import Registry

# What a problem may ask for beyond boundary states, limits and costs, and the field that asks for it.
FEATURES = {
    "waypoints": "via-points (waypoints) at times along the motion",
    "boundary_acceleration": "boundary accelerations (initial.qdd, final.qdd)",
    "goal_tolerance": "goal tolerances (final.q_tolerance, final.qd_tolerance)",
    "goals": "task-space goals (goals)",
    "obstacles": "obstacle avoidance (obstacles)",
    "feedback": "time-varying LQR gains and a closed-loop check (feedback)",
}


@dataclass(frozen=True)
class Method:
    """One way of answering a problem, and what it can do.

    Attributes:
        name: the ``method`` field's value.
        doc: one line for listings and the JSON Schema.
        solve: ``solve(bound, warm_start, deadline_at) -> Solution`` for a
            :class:`planner.problem.Bound`; never ``None``.
        rebuild: ``rebuild(bound, solution) -> TimeFunction | None``: the exact time function of a
            saved solution of this method (``None`` when it cannot be rebuilt), for re-verification;
            :func:`planner.verify.saved.rebuilt_time_function` checks that it reproduces the saved samples.
        needs_horizon: the problem must give ``horizon``.
        features: the :data:`FEATURES` it honours; a problem using another is refused naming its field.
        transcribes: it solves a collocation NLP of ``transcription.N`` intervals (its size, memory
            and compile time grow with N; its answer has knots and a mesh).
        fans_out: its ``solver.starts`` are independent solves a service may spread over workers.
        prebuild: ``prebuild(bound) -> int`` compiles the problem's structures ahead of a query
            (the service's ``--prewarm``), or ``None`` when there is nothing to compile.
    """

    name: str
    doc: str
    solve: Callable[..., Any]
    rebuild: Callable[..., Any]
    needs_horizon: bool = False
    features: frozenset[str] = frozenset()
    transcribes: bool = False
    fans_out: bool = False
    prebuild: Callable[[Any], int] | None = None

    def __post_init__(self) -> None:
        unknown = set(self.features) - set(FEATURES)
        if unknown:
            raise ValueError(f"method {self.name!r}: unknown features {sorted(unknown)} (known: {', '.join(FEATURES)})")


_METHODS: Registry[Method] = Registry("method", "method")


def register_method(method: Method) -> Method:
    """Add a method (names are unique)."""
    return _METHODS.register(method)


def get_method(name: str) -> Method:
    """The registered method ``name``.

    Raises:
        ProblemError: field ``method``, naming the known methods.
    """
    return _METHODS.get(name)


def method_names() -> tuple[str, ...]:
    """The registered methods' names, in registration order."""
    return _METHODS.names()


def methods_with(feature: str) -> tuple[str, ...]:
    """The names of the methods that honour ``feature``."""
    return tuple(m.name for m in _METHODS if feature in m.features)


def require_feature(method_name: str, feature: str, field: str) -> None:
    """Refuse a problem that asks its method for a feature the method does not honour.

    Raises:
        ProblemError: naming ``field``, the feature and the methods that honour it.
    """
    if feature in get_method(method_name).features:
        return
    others = " or ".join(f'"{name}"' for name in methods_with(feature)) or "no registered method"
    raise ProblemError(field, f"{FEATURES[feature]} need method = {others}; method {method_name!r} does not "
                              "honour them")


__all__ = ["FEATURES", "Method", "register_method", "get_method", "method_names", "methods_with", "require_feature"]
