"""The dense grid verification checks on: at least ``DENSE_PER_INTERVAL`` points in every interval."""

from __future__ import annotations

import numpy as np

from planner.results.trajectory import TimeFunction


DENSE_PER_INTERVAL = 10


MIN_DENSE = 2001


def dense_grid(fn: TimeFunction) -> np.ndarray:
    """``per`` points in every interval between breakpoints (``per >= DENSE_PER_INTERVAL``, >= MIN_DENSE
    overall), starting at each breakpoint, plus the final time: shape (N * per + 1,)."""
    br = np.asarray(fn.breakpoints, dtype=float)
    per = _per_interval(br)
    s = np.linspace(0.0, 1.0, per + 1)[:-1]
    t = (br[:-1, None] + (br[1:] - br[:-1])[:, None] * s[None, :]).ravel()
    return np.append(t, fn.final_time)


def _per_interval(br: np.ndarray) -> int:
    return max(DENSE_PER_INTERVAL, int(np.ceil(MIN_DENSE / max(1, len(br) - 1))))


__all__ = ["DENSE_PER_INTERVAL", "MIN_DENSE", "dense_grid"]
