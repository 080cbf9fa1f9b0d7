"""Trapezoidal collocation (Lobatto IIIA, 2 points): second order; linear control, quadratic state."""

from planner.transcription.base import Scheme

TRAPEZOIDAL = Scheme("trapezoidal", (0.0, 1.0), includes_start=True, order=2,
                     interpolation="trapezoidal: quadratic state, linear control (Kelly 2017)")
