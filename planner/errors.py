"""Typed errors shared by the planner, the CLI and the service.

Every error that a user can cause names the offending field (a dotted path such as
``limits.tau_max`` or ``model.params.m1``) and the reason, so that a CLI user, a
Python caller and a remote Zenoh client all see the same message.
"""

from __future__ import annotations

from typing import Iterable

LISTED = 10  # names a message lists before it counts the rest


def listing(names: Iterable[object], first: int = LISTED) -> str:
    """Names for a message, bounded: the first ``first`` (sorted) and how many more there are.

    ``listing(["c", "a", "b"])`` is ``"a, b, c"``; 25 names give the first 10 and ``"... and 15
    more (25 in all)"``, so an error about a URDF of 100,000 links stays a line long.
    """
    items = sorted(str(n) for n in names)
    if len(items) <= first:
        return ", ".join(items)
    return f"{', '.join(items[:first])}, ... and {len(items) - first} more ({len(items)} in all)"


class CollocateError(Exception):
    """Base class of every error raised on purpose by collocate.

    Attributes:
        code: machine-readable category (``BAD_REQUEST``, ``UNKNOWN_MODEL``, ...).
        field: dotted path of the offending input field, or ``None``.
        reason: human-readable reason, without the field name.
    """

    code = "BAD_REQUEST"

    def __init__(self, field: str | None, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}" if field else reason)

    def to_dict(self) -> dict:
        """JSON-ready description ``{code, message, field}``."""
        return {"code": self.code, "message": str(self), "field": self.field}


class ModelError(CollocateError):
    """A model's name or parameters are invalid."""


class UnknownModelError(ModelError):
    """No model of that name is registered."""

    code = "UNKNOWN_MODEL"


class ProblemError(CollocateError):
    """A problem description is invalid (schema or consistency with its model)."""
