"""The next mesh of a refinement round, from this round's errors (:mod:`planner.collocation.refine`).

1. **Equidistribution** (h-refinement and merging in one step).  On each interval the defect is
   modelled as ``d_k = c_k h_k^r`` (``r``: :func:`defect_rate` of the scheme), so the interval
   length that meets ``SAFETY * tol`` is ``(SAFETY * tol / c_k)^(1/r)``.  The new mesh places its
   points at equal steps of the integral of ``1 / h_required``: intervals are split where the
   defect is large and merged where it is far below ``tol``.  The new N is the predicted need,
   rounded up to a multiple of ``N_STEP``, and never below the current N, so a round that only
   moves the points keeps N and reuses the compiled NLP (the fractions are NLP parameters).
2. **Switches and junctions** (:mod:`planner.collocation.events` finds them) are bracketed by mesh
   points: a switch ``SWITCH_SHRINK`` times closer than the previous interval around it, a
   junction's bracket cut into ``JUNCTION_SPLIT`` intervals, so the switch, and with it the
   minimum time, converges geometrically with the rounds.
3. **The objective's budget**: the lengths the objective's error estimate asks for
   (:func:`objective_lengths`), the shorter of these and the defect's winning.
4. **Via-points** hold their mesh points; the defect is equidistributed between them
   (:func:`pinned_mesh`).
"""

from __future__ import annotations

import math

import numpy as np

from planner.transcription import Scheme

SAFETY = 0.5       # aim at SAFETY * tol, so that the prediction's error does not cost a round
MAX_GROWTH = 4.0   # a round at most multiplies N by this
MAX_SPLIT = 8.0    # a round divides an interval into at most this many
MAX_COARSE = 2.0   # an interval never becomes longer than MAX_COARSE / N0 of the horizon
MAX_MERGE = 1.5    # ... nor more than MAX_MERGE times longer in one round (a coarse region invites new optima)
N_STEP = 10        # a grown N is a multiple of this (fewer distinct compiled structures)
SWITCH_SHRINK = 10.0
JUNCTION_SPLIT = 8  # a junction's bracket is cut into this many intervals a round
LIMIT_RATE = 2  # a conservative limit's cost falls as h^(1 + LIMIT_RATE) per interval (multiplier ~ h, room ~ h^2)


def defect_rate(scheme: Scheme) -> int:
    """The power of h the relative defect between collocation points falls with on smooth arcs.

    Trapezoidal 2, Hermite–Simpson 3, Radau of degree d: d (the degree of its effort polynomial + 1).
    """
    if scheme.name == "trapezoidal":
        return 2
    if scheme.name == "hermite_simpson":
        return 3
    return scheme.n_points



def from_neighbours(c: np.ndarray, skip: np.ndarray) -> np.ndarray:
    """``c`` with each ``skip`` interval's value replaced by the larger of its two nearest others'."""
    c = np.array(c, dtype=float)
    if skip.any() and (~skip).any():
        good = np.flatnonzero(~skip)
        for k in np.flatnonzero(skip):
            near = good[np.argsort(np.abs(good - k))[:2]]
            c[k] = float(np.max(c[near]))
    return c



def required_lengths(h: np.ndarray, d: np.ndarray, tol: float, rate: int, longest: float,
                      skip: np.ndarray, clip: bool = True) -> np.ndarray:
    """The interval length that meets ``SAFETY * tol`` under ``d = c h^rate``, per interval
    (``skip``: intervals whose defect is a switch's, which take their neighbours' constant;
    ``clip``: at most ``MAX_SPLIT`` parts and ``MAX_MERGE`` merged a round, else the bare need)."""
    c = from_neighbours(d / h ** rate, skip)
    with np.errstate(divide="ignore"):
        req = np.where(c > 0, (SAFETY * tol / np.maximum(c, 1e-300)) ** (1.0 / rate), longest)
    if not clip:
        return np.minimum(req, longest)
    return np.clip(req, h / MAX_SPLIT, np.minimum(longest, MAX_MERGE * h))



def next_mesh(breaks: np.ndarray, defects: np.ndarray, tol: float, rate: int, N0: int,
              switches: list[float] = (), max_intervals: int = 5000, *, required: np.ndarray | None = None,
              junctions: list[tuple[float, float]] = (), continuous: bool = False,
              switch_tol: float | None = None, ramps: list[tuple[float, float, float]] = (),
              min_intervals: int = 0) -> np.ndarray:
    """The next mesh (interval fractions, summing to 1) from this one's per-interval errors.

    Args:
        breaks: this mesh's points as fractions of T, shape (N + 1,), 0 to 1.
        defects: relative defect per interval, shape (N,).
        tol: the target (``transcription.tol``).
        rate: :func:`defect_rate` of the scheme.
        N0: the problem's ``transcription.N`` (the coarsest interval is ``MAX_COARSE / N0``).
        switches: switching times as fractions of T, each bracketed by two mesh points ``s -
            eps`` and ``s + eps``: an unresolved one (its interval longer than the bracket width
            ``switch_tol``) with ``eps`` the shorter of its interval and the new mesh's shortest
            interval over ``SWITCH_SHRINK``, at least ``switch_tol / 4``; a resolved one as close
            as now (``eps`` half its interval).
        max_intervals: the most intervals the mesh may have.
        required: further interval lengths each interval needs (fractions, shape (N,)), from the
            objective's error estimate; the shorter of these and the defect's wins.
        junctions: brackets ``(a, b)`` (fractions) where a limit's arc begins or ends; each is cut
            into ``JUNCTION_SPLIT`` intervals (the knots inside make way), so that the next round
            finds the junction in one of them.
        switch_tol: the bracket width (fraction of T) a switch is resolved at (default ``tol``).
        ramps: switches of continuous efforts ``(time, start, end)`` (fractions;
            :func:`planner.collocation.events.switch_brackets`):
            mesh points at the passage's start and end and ``SWITCH_SHRINK`` times closer around
            the estimated time, so the next passage is inside one of the three, whichever the
            estimate's error.
        min_intervals: at least this many intervals (a round that moved points without reducing
            the defect grows the mesh instead).
        continuous: the scheme's efforts are continuous at mesh points (Lobatto: trapezoidal,
            Hermite–Simpson), so a switch on a mesh point is bracketed like any other; else (Radau)
            that mesh point is kept, since the efforts may jump there.
    """
    br = np.asarray(breaks, dtype=float)
    h = np.diff(br)
    N = len(h)
    sw = np.asarray(sorted(switches), dtype=float)
    holder = holders(br, sw) if sw.size else np.zeros(0, dtype=int)
    skip = np.zeros(N, dtype=bool)
    skip[holder] = True
    req = required_lengths(h, np.asarray(defects, dtype=float), tol, rate, MAX_COARSE / N0, skip)
    if required is not None:
        req = np.minimum(req, np.maximum(np.asarray(required, dtype=float), h / MAX_SPLIT))
    need = int(math.ceil(float(np.sum(h / req))))
    cum = np.concatenate([[0.0], np.cumsum(h / req)])
    width = tol if switch_tol is None else switch_tol

    def build(n_eq: int) -> np.ndarray:
        knots = np.interp(np.linspace(0.0, cum[-1], max(1, n_eq) + 1), cum, br)
        for a, b in junctions:  # a limit's arc begins or ends in (a, b): cut it finer
            step = (b - a) / JUNCTION_SPLIT
            # this mesh's own points in the bracket stay (one may already be the junction, where a
            # Radau effort jumps); the equidistributed ones make way for the cuts
            own = br[(br > a - 0.5 * step) & (br < b + 0.5 * step)]
            cuts = a + step * np.arange(JUNCTION_SPLIT + 1)
            cuts = cuts[np.min(np.abs(cuts[:, None] - own[None, :]), axis=1) > 0.25 * step] if own.size else cuts
            inner = (knots > a - 0.5 * step) & (knots < b + 0.5 * step) & (knots > 0) & (knots < 1)
            knots = np.sort(np.concatenate([knots[~inner], own, cuts]))
        for s, a, b in ramps:  # a continuous effort ramps across (a, b): pin its ends, bracket the estimate
            eps = max(min(s - a, b - s, (b - a) / (2 * SWITCH_SHRINK)), 1e-12)
            # the equidistributed points stay (the defect inside and beside the ramp still needs
            # them: dropping them left the pendulum's saturated arcs at 1.2e-2 for 12 rounds); only
            # those in the estimate's bracket or crowding a pinned end make way
            keep = ~((knots > s - 3 * eps) & (knots < s + 3 * eps))
            for end in (a, b):
                lower, upper = knots[knots < end], knots[knots > end]
                if lower.size and upper.size:
                    keep &= np.abs(knots - end) >= 0.25 * (upper.min() - lower.max())
            pins = [x for x in (a, s - eps, s + eps, b) if 1e-12 < x < 1 - 1e-12]
            knots = np.sort(np.concatenate([knots[keep | (knots <= 0) | (knots >= 1)], pins]))
        for s, k in zip(sw, holder):  # shrink an unresolved switch's bracket, keep a resolved one's
            if on_knot(br, s) and not continuous:  # an effort that may jump at a mesh point: keep that point
                knots = np.sort(np.append(knots, s))
                continue
            eps = (max(min(h[k], float(np.min(np.diff(knots)))) / SWITCH_SHRINK, 0.25 * width) if h[k] > width
                   else 0.5 * h[k])
            inner = (knots > s - 3 * eps) & (knots < s + 3 * eps) & (knots > 0) & (knots < 1)
            knots = np.sort(np.concatenate([knots[~inner], np.clip([s - eps, s + eps], 1e-12, 1 - 1e-12)]))
        return np.unique(np.concatenate([[0.0], knots[(knots > 1e-12) & (knots < 1 - 1e-12)], [1.0]]))

    # the interval count: this mesh's N while the need fits (the compiled NLP is reused), else the
    # need rounded up to N_STEP (fewer distinct structures), at most MAX_GROWTH N and max_intervals
    extra = 2 * len(sw) + JUNCTION_SPLIT * len(junctions) + 4 * len(ramps)
    target = N if need + extra <= N else int(math.ceil(min(need + extra, MAX_GROWTH * N) / N_STEP) * N_STEP)
    if min_intervals > target:
        target = int(math.ceil(min_intervals / N_STEP) * N_STEP)
    target = max(1, min(target, max_intervals))
    n_eq = target - extra
    for _ in range(4):  # brackets and junction points replace a varying number of knots
        knots = build(n_eq)
        if len(knots) - 1 == target or n_eq <= 1:
            break
        n_eq += target - (len(knots) - 1)
    return np.diff(knots)



def pinned_mesh(breaks: np.ndarray, defects: np.ndarray, tol: float, rate: int, N0: int, pins_for,
                max_intervals: int, min_intervals: int = 0, required: np.ndarray | None = None) -> np.ndarray | None:
    """The next mesh (interval fractions) when mesh points are pinned: ``pins_for(N, N0)`` gives
    the ``(knot, fraction)`` pairs a mesh of N intervals must hold (:func:`planner.nlp.key.mesh_pins`).

    Between two pins the knots equidistribute the intervals' required lengths (the defect's error
    model of :func:`next_mesh`); N is this mesh's while every stretch between pins has the
    intervals it needs, else grown by ``N_STEP`` (at most ``MAX_GROWTH`` N and ``max_intervals``)
    until each has.  ``required``: further interval lengths from the objective's error estimate, as
    in :func:`next_mesh`.  ``None`` when no N has consistent pins (the caller raises N uniformly).
    """
    br = np.asarray(breaks, dtype=float)
    h = np.diff(br)
    N = len(h)
    req = required_lengths(h, np.asarray(defects, dtype=float), tol, rate, MAX_COARSE / N0, np.zeros(N, dtype=bool))
    if required is not None:
        req = np.minimum(req, np.maximum(np.asarray(required, dtype=float), h / MAX_SPLIT))
    cum = np.concatenate([[0.0], np.cumsum(h / req)])  # the intervals needed from 0 to each mesh point

    def need(f: float) -> float:
        return float(np.interp(f, br, cum))

    target = N if cum[-1] <= N else int(math.ceil(min(cum[-1], MAX_GROWTH * N) / N_STEP) * N_STEP)
    target = max(target, int(math.ceil(min_intervals / N_STEP) * N_STEP))
    limit = max(1, min(max_intervals, int(math.ceil(MAX_GROWTH * N / N_STEP) * N_STEP)))
    target = min(target, limit)
    chosen = None
    for n in range(target, limit + 1, N_STEP) if target < limit else [target]:
        pins = pins_for(n, N0)
        if pins is None:
            continue
        chosen = (n, pins)
        if all(kb - ka >= need(fb) - need(fa) - 1e-9 for (ka, fa), (kb, fb) in zip(pins[:-1], pins[1:])):
            break
    if chosen is None:
        return None
    n, pins = chosen
    knots = []
    for (ka, fa), (kb, fb) in zip(pins[:-1], pins[1:]):
        part = np.interp(np.linspace(need(fa), need(fb), kb - ka + 1), cum, br)
        part[0], part[-1] = fa, fb
        knots.append(part[:-1])
    return np.diff(np.concatenate(knots + [[1.0]]))



def holders(br: np.ndarray, switches) -> np.ndarray:
    """The interval of a mesh (points ``br``, fractions) that holds each switch."""
    return np.clip(np.searchsorted(br, np.asarray(switches, dtype=float)) - 1, 0, len(br) - 2).astype(int)



def unresolved(br: np.ndarray, switches, tol: float, continuous: bool = False) -> list[float]:
    """The switches (fractions of T) whose interval is longer than ``tol`` of the horizon.

    A switch inside an interval is where the answer is feasible but not optimal: the defect does
    not see it (the trajectory is consistent), the objective does (a minimum time too long).  A
    switch on a mesh point is resolved where the efforts may jump there (Radau), not where they
    are continuous (``continuous``: trapezoidal, Hermite–Simpson ramp across the neighbouring
    intervals, so the double integrator's minimum time at an even N is 3.4e-5 too long).
    """
    if not len(switches):
        return []
    k = holders(br, switches)
    if continuous:  # the longer of the two intervals that meet at a switch on a knot
        k = [kk + 1 if on_knot(br, s) and kk + 1 < len(br) - 1 and br[kk + 2] - br[kk + 1] > br[kk + 1] - br[kk]
             else kk for s, kk in zip(switches, k)]
    return [float(s) for s, kk in zip(switches, k)
            if br[kk + 1] - br[kk] > tol and (continuous or not on_knot(br, s))]



def on_knot(br: np.ndarray, s: float) -> bool:
    return bool(np.min(np.abs(br - s)) < 1e-12)



def objective_rate(scheme: Scheme) -> int:
    """The power of h the objective's error per unit length falls with on smooth arcs: trapezoidal 2,
    Hermite–Simpson 4, Radau of degree d 2d - 1 (their objectives' orders; measured on the
    Drake-benchmark acrobot, Hermite–Simpson: 34x from N = 400 to 800)."""
    if scheme.name == "trapezoidal":
        return 2
    if scheme.name == "hermite_simpson":
        return 4
    return 2 * scheme.n_points - 1



def objective_lengths(br: np.ndarray, est, objective_tol: float, N0: int, rate: int) -> np.ndarray:
    """The interval lengths (fractions of T) the objective's error estimate asks for, shape (N,).

    Each interval's estimate (:class:`planner.collocation.estimate.ObjectiveError`) is modelled as
    ``e_k = c_k h_k^(1 + r)``, r = ``rate`` (:func:`objective_rate`) for the quadrature and the
    dynamics and ``LIMIT_RATE`` for the conservative limits, and the whole budget
    ``SAFETY * objective_tol * max(1, |J|)`` is shared in proportion to length, so an interval
    needs ``h <= (budget / c_k)^(1 / r)``.
    """
    h = np.diff(np.asarray(br, dtype=float))
    budget = SAFETY * objective_tol * est.scale
    out = np.full(len(h), MAX_COARSE / N0)
    for e, r in ((est.quadrature, rate), (est.limits, LIMIT_RATE), (np.abs(est.dynamics), rate)):
        c = np.asarray(e, dtype=float) / h ** (1 + r)
        with np.errstate(divide="ignore"):
            out = np.minimum(out, np.where(c > 0, (budget / np.maximum(c, 1e-300)) ** (1.0 / r), np.inf))
    return out


__all__ = ["defect_rate", "next_mesh", "pinned_mesh", "unresolved", "holders", "on_knot", "required_lengths",
           "from_neighbours", "objective_rate", "objective_lengths"]
