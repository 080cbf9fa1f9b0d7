"""Legendre–Gauss–Radau collocation of configurable degree (Radau IIA): order 2d - 1.

The points are the roots of the Radau polynomial on (0, 1], ending at 1; the state is the
degree-d polynomial through the interval start and the points, the control the degree-(d-1)
polynomial through the points.
"""

from functools import lru_cache

import casadi as ca

from planner.transcription.base import Scheme


@lru_cache(maxsize=16)
def radau(degree: int) -> Scheme:
    """The LGR scheme with ``degree`` points per interval (1 <= degree <= 9)."""
    if not 1 <= degree <= 9:
        raise ValueError("radau degree must be in [1, 9]")
    points = tuple(float(c) for c in ca.collocation_points(degree, "radau"))
    return Scheme(f"radau{degree}", points, includes_start=False, order=2 * degree - 1,
                  interpolation=f"radau{degree}: degree-{degree} state, degree-{degree - 1} control (Lagrange)")
