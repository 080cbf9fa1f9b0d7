"""Collocation schemes behind one interface (:class:`~planner.transcription.base.Scheme`)."""

from planner.transcription.base import Scheme
from planner.transcription.hermite_simpson import HERMITE_SIMPSON
from planner.transcription.radau import radau
from planner.transcription.trapezoidal import TRAPEZOIDAL


def get_scheme(method: str, degree: int = 3) -> Scheme:
    """The scheme of a ``transcription.method`` (``degree`` for radau)."""
    if method == "trapezoidal":
        return TRAPEZOIDAL
    if method == "hermite_simpson":
        return HERMITE_SIMPSON
    if method == "radau":
        return radau(degree)
    if method.startswith("radau") and method[5:].isdigit():
        return radau(int(method[5:]))
    raise ValueError(f"unknown transcription {method!r}")


__all__ = ["Scheme", "get_scheme", "TRAPEZOIDAL", "HERMITE_SIMPSON", "radau"]
