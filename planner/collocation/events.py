"""Where a refinement round's mesh needs points it cannot get from the defect: bang-bang
switches and the junctions of limit arcs (:mod:`planner.collocation.refine`).

A bang-bang effort (from one limit to the other within a few dense points) is not a resolution
problem: a polynomial cannot jump, so the error model does not apply there.  Its switching time is
estimated (the crossing of mid-range) and bracketed (:func:`planner.collocation.mesh.next_mesh`).
Where an arc on a limit begins or ends (a junction, :func:`planner.collocation.estimate.junctions`)
the mesh is cut finer around it.
"""

from __future__ import annotations

import numpy as np

from planner.collocation.estimate import junctions
from planner.nlp.builder import obtain
from planner.problem import Bound
from planner.results.solution import Solution
from planner.results.trajectory import TimeFunction
from planner.verify import dense_grid

SATURATED = 0.01   # an effort within 1 % of its range from a limit is at that limit
SWITCH_GAP = 3.0   # a switch crosses the range within SWITCH_GAP mesh intervals (else: a smooth arc)
EVENT_WIDTH = 1e-4  # a switch's or a junction's bracket is no narrower than this fraction of T (conditioning)
MAX_JUNCTIONS = 12  # more junctions than this: a chattering (singular) arc, left to the error estimates


def switch_brackets(bound: Bound, fn: TimeFunction, dense=None) -> list[tuple[float, float, float]]:
    """Bang-bang switches: ``(time, start, end)`` in s, where an effort jumps from one finite limit to
    the other, ``start`` and ``end`` the last dense point at the first limit and the first at the other.

    On the verification's dense grid, an effort is *at* a limit within ``SATURATED`` of its range;
    a switch is a passage from one limit to the other within ``SWITCH_GAP`` times the longest mesh
    interval it crosses or neighbours (a bracket cut into short intervals is still one switch), and its
    time is where the effort crosses mid-range (linear interpolation between dense points), or the
    mesh point where the effort jumps (Radau's efforts are discontinuous there; start = end = it).
    ``dense``: ``(t, tau)`` already evaluated on ``fn``'s dense grid (``Verification._dense_efforts``).
    """
    if dense is None:
        t = dense_grid(fn)
        dense = (t, fn.evaluate(t)[3])
    t, tau = dense
    br = np.asarray(fn.breakpoints, dtype=float)
    out: list[tuple[float, float, float]] = []
    for a in range(tau.shape[1]):
        lo, hi = float(bound.tau_min[a]), float(bound.tau_max[a])
        if not (np.isfinite(lo) and np.isfinite(hi)) or hi <= lo:
            continue
        band = SATURATED * (hi - lo)
        side = np.where(tau[:, a] >= hi - band, 1, np.where(tau[:, a] <= lo + band, -1, 0))
        idx = np.flatnonzero(side)
        for i, j in zip(idx[:-1], idx[1:]):
            if side[i] == side[j]:
                continue
            k0, k1 = (int(np.clip(np.searchsorted(br, x) - 1, 0, len(br) - 2)) for x in (t[i], t[j]))
            nearby = np.diff(br[max(k0 - 1, 0):min(k1 + 3, len(br))])  # its intervals and a neighbour each side
            if t[j] - t[i] > SWITCH_GAP * float(np.max(nearby)):
                continue
            at = br[(br > t[i]) & (br <= t[j])]
            if j == i + 1 and at.size:  # a jump at a mesh point (Radau: efforts may jump there)
                out.append((float(at[0]), float(at[0]), float(at[0])))
                continue
            seg = tau[i:j + 1, a] - 0.5 * (lo + hi)
            m = int(np.flatnonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))[0]) if np.any(
                np.sign(seg[:-1]) != np.sign(seg[1:])) else 0
            t0, t1, v0, v1 = t[i + m], t[i + m + 1], seg[m], seg[m + 1]
            out.append((float(t0 + (t1 - t0) * v0 / (v0 - v1)) if v0 != v1 else float(t0), float(t[i]), float(t[j])))
    out.sort()
    merged: list[tuple[float, float, float]] = []
    for s in out:  # several actuators switching at once: one bracket
        if not merged or s[0] - merged[-1][0] > 1e-9 * max(1.0, fn.final_time):
            merged.append(s)
        else:
            merged[-1] = (merged[-1][0], min(merged[-1][1], s[1]), max(merged[-1][2], s[2]))
    return merged



def switching_times(bound: Bound, fn: TimeFunction) -> list[float]:
    """Times (s) where an effort jumps from one finite limit to the other (:func:`switch_brackets`)."""
    return [s for s, _, _ in switch_brackets(bound, fn)]



def junction_brackets(bound: Bound, sol: Solution, br: np.ndarray, switches: list[tuple[float, float, float]],
               width: float, on_mesh: bool) -> tuple[list[tuple[float, float]], str | None]:
    """The junction brackets (fractions of T) wider than ``width``, leaving out those of a bang-bang
    switch, and a note when there are too many to be junctions (a chattering singular arc)."""
    nlp, _ = obtain(bound, mesh=on_mesh)
    found = junctions(bound, nlp, sol, np.diff(br) if nlp.key.mesh else None)
    for s, a, b in switches:  # an effort leaves its limit where it starts to ramp across a switch
        k0, k1 = (int(np.clip(np.searchsorted(br, x) - 1, 0, len(br) - 2)) for x in (a, b))
        reach = SWITCH_GAP * float(np.max(np.diff(br[max(k0 - 1, 0):min(k1 + 3, len(br))])))
        found = [(ja, jb) for ja, jb in found if jb < a - reach or ja > b + reach]
    found = [(a, b) for a, b in found if b - a > width]
    if len(found) > MAX_JUNCTIONS:
        return [], (f"{len(found)} limit-arc junctions (a chattering, singular arc?) were left to the error "
                    "estimates, not given finer mesh points")
    return found, None


__all__ = ["switch_brackets", "switching_times", "junction_brackets"]
