"""Mesh refinement to a tolerance (``transcription.tol``): solve, estimate the error, re-mesh, repeat.

The error estimate is the verification's own (:mod:`planner.verify`): the largest dynamics
defect of the returned trajectory between collocation points, relative to the effort scale, per
mesh interval.  A round ends the refinement when every interval is within ``tol``.  Otherwise:

1. **Equidistribution** (h-refinement and merging in one step).  On each interval the defect is
   modelled as ``d_k = c_k h_k^r`` (``r``: :func:`defect_rate` of the scheme), so the interval
   length that meets ``SAFETY * tol`` is ``(SAFETY * tol / c_k)^(1/r)``.  The new mesh places its
   points at equal steps of the integral of ``1 / h_required``: intervals are split where the
   defect is large and merged where it is far below ``tol``.  The new N is the predicted need,
   rounded up to a multiple of ``N_STEP``, and never below the current N, so a round that only
   moves the points keeps N and reuses the compiled NLP (the fractions are NLP parameters).
2. **Switches.**  A bang-bang effort (from one limit to the other within a few dense points) is
   not a resolution problem: a polynomial cannot jump, so the error model does not apply there.
   Its switching time is estimated (the crossing of mid-range) and bracketed by two mesh points
   ``SWITCH_SHRINK`` times closer than the previous interval around it, so the switch, and with it
   the minimum time, converges geometrically with the rounds.
3. **p-refinement (Radau).**  The collocation NLP has one degree for all intervals, so the choice
   is global: raise the degree, re-mesh, or both.  On each interval the error is modelled as that
   of a degree-p approximation of an analytic function, ``d_k(h, p) = A_k (h / rho_k)^p``:
   ``sigma_k = h_k / rho_k`` is how much one more degree gains, estimated from the decay of the
   Legendre coefficients of the interval's state polynomial (:func:`degree_decay`: fast on a
   smooth arc, slow at a kink).  For every degree from the current one to
   ``transcription.max_degree`` (at most ``MAX_RAISE`` up a round) the mesh that meets
   ``SAFETY * tol`` is predicted by the same equidistribution (:func:`choose_degree`); the degree
   whose mesh has the fewest collocation points (N p, which the NLP's variables are proportional
   to) wins, a higher one only when it saves at least ``1 - P_GAIN`` of them.  Only a round whose
   defect exceeds ``tol`` and whose efforts show no bang-bang switch raises the degree: a switch is
   a non-smoothness the mesh must bracket (degree changes while the brackets shrank cost the
   bang-bang arm of bench/bench_refine.py its convergence: 8 rounds ending at 1.7e-4 > tol 1e-4,
   against 4 rounds to 6.7e-5 with h only).
4. Each round starts from the previous round's trajectory evaluated on the new mesh (and degree).

A problem whose constraint blocks or cost terms assume a uniform mesh
(:func:`planner.nlp.key.uniform_only`) refines by raising N uniformly.  Via-points pin mesh
points (:func:`planner.nlp.key.mesh_pins`): each round holds them and equidistributes the
defect between them (:func:`pinned_mesh`), without switch or junction brackets.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from numpy.polynomial import legendre
from numpy.polynomial import polynomial as P

from planner.collocation.estimate import junctions
from planner.nlp.builder import obtain
from planner.nlp.key import mesh_pins, scheme_of, uniform_only
from planner.collocation.one_mesh import solve_once
from planner.collocation.guess import guess_from_warm_start
from planner.collocation.transfer import transferred_duals
from planner.problem import Bound
from planner.results.solution import Round, Solution
from planner.results.trajectory import TimeFunction
from planner.transcription import Scheme
from planner.verify import dense_grid

SAFETY = 0.5       # aim at SAFETY * tol, so that the prediction's error does not cost a round
MAX_GROWTH = 4.0   # a round at most multiplies N by this
MAX_SPLIT = 8.0    # ... and divides an interval into at most this many
MAX_COARSE = 2.0   # an interval never becomes longer than MAX_COARSE / N0 of the horizon
MAX_MERGE = 1.5    # ... nor more than MAX_MERGE times longer in one round (a coarse region invites new optima)
N_STEP = 10        # a grown N is a multiple of this (fewer distinct compiled structures)
SATURATED = 0.01   # an effort within 1 % of its range from a limit is at that limit
SWITCH_SHRINK = 10.0
SETTLED = 0.1      # a switch the rounds cannot pin closer ends them once the objective changes < SETTLED tol
SWITCH_GAP = 3.0   # a switch crosses the range within SWITCH_GAP mesh intervals (else: a smooth arc)
JUNCTION_SPLIT = 8  # a junction's bracket is cut into this many intervals a round
EVENT_WIDTH = 1e-4  # ... and a switch's or a junction's bracket no narrower than this fraction of T (conditioning)
DUALS_WITHIN = 10.0  # a round's multipliers start the next one when its defect is within this many tol
CARRIED_LIMITS = ("transcription.max_rounds", "transcription.max_intervals")  # a re-plan keeps these stops
OBJECTIVE_GROWTH = 4.0  # refining for the objective alone stops at this many times the defect's intervals
STALLED, STALL_GROWTH = 0.5, 1.5  # a round on the same N whose defect fell less than 2x: grow N 1.5x
MAX_JUNCTIONS = 12  # more junctions than this: a chattering (singular) arc, left to the error estimates
MAX_VARIABLES = 200_000  # transcription.max_intervals null: the refined NLP's size it aims at
MIN_CAP, MAX_CAP = 1000, 5000  # ... within these intervals
LIMIT_RATE = 2  # a conservative limit's cost falls as h^(1 + LIMIT_RATE) per interval (multiplier ~ h, room ~ h^2)
MAX_DEGREE = 9     # radau's highest degree (transcription.max_degree null)
MAX_RAISE = 3      # a round raises the degree by at most this (the decay estimate is an extrapolation)
P_GAIN = 0.8       # ... and only when the predicted collocation points fall below P_GAIN of h-refinement's
SIGMA_MIN = 1e-3   # the decay estimate's range: [SIGMA_MIN, 1]
COEFF_FLOOR = 1e-13  # Legendre coefficients below this (relative to the component's scale) are round-off


def defect_rate(scheme: Scheme) -> int:
    """The power of h the relative defect between collocation points falls with on smooth arcs.

    Trapezoidal 2, Hermite–Simpson 3, Radau of degree d: d (the degree of its effort polynomial + 1).
    """
    if scheme.name == "trapezoidal":
        return 2
    if scheme.name == "hermite_simpson":
        return 3
    return scheme.n_points


def switch_brackets(bound: Bound, fn: TimeFunction) -> list[tuple[float, float, float]]:
    """Bang-bang switches: ``(time, start, end)`` in s, where an effort jumps from one finite limit to
    the other, ``start`` and ``end`` the last dense point at the first limit and the first at the other.

    On the verification's dense grid, an effort is *at* a limit within ``SATURATED`` of its range;
    a switch is a passage from one limit to the other within ``SWITCH_GAP`` times the longest mesh
    interval it crosses or neighbours (a bracket cut into short intervals is still one switch), and its
    time is where the effort crosses mid-range (linear interpolation between dense points), or the
    mesh point where the effort jumps (Radau's efforts are discontinuous there; start = end = it).
    """
    t = dense_grid(fn)
    tau = fn.evaluate(t)[3]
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


def _from_neighbours(c: np.ndarray, skip: np.ndarray) -> np.ndarray:
    """``c`` with each ``skip`` interval's value replaced by the larger of its two nearest others'."""
    c = np.array(c, dtype=float)
    if skip.any() and (~skip).any():
        good = np.flatnonzero(~skip)
        for k in np.flatnonzero(skip):
            near = good[np.argsort(np.abs(good - k))[:2]]
            c[k] = float(np.max(c[near]))
    return c


def _required_lengths(h: np.ndarray, d: np.ndarray, tol: float, rate: int, longest: float,
                      skip: np.ndarray, clip: bool = True) -> np.ndarray:
    """The interval length that meets ``SAFETY * tol`` under ``d = c h^rate``, per interval
    (``skip``: intervals whose defect is a switch's, which take their neighbours' constant;
    ``clip``: at most ``MAX_SPLIT`` parts and ``MAX_MERGE`` merged a round, else the bare need)."""
    c = _from_neighbours(d / h ** rate, skip)
    with np.errstate(divide="ignore"):
        req = np.where(c > 0, (SAFETY * tol / np.maximum(c, 1e-300)) ** (1.0 / rate), longest)
    if not clip:
        return np.minimum(req, longest)
    return np.clip(req, h / MAX_SPLIT, np.minimum(longest, MAX_MERGE * h))


def _legendre_of_monomials(degree: int) -> np.ndarray:
    """``L`` with ``L @ a`` the Legendre coefficients (on [-1, 1]) of the polynomial whose monomial
    coefficients in ``s = (x + 1) / 2`` are ``a``, shape (degree + 1, degree + 1)."""
    out = np.zeros((degree + 1, degree + 1))
    for j in range(degree + 1):
        leg = legendre.poly2leg(P.polypow([0.5, 0.5], j))
        out[: len(leg), j] = leg
    return out


def degree_decay(fn: TimeFunction) -> np.ndarray:
    """Per mesh interval, the factor one more polynomial degree would shrink its error by (0 to 1].

    The state polynomials of each interval (``q`` and ``qd``, or an ODE model's state) are written
    in Legendre polynomials on the interval; their coefficients' envelope over the components (each
    relative to its largest coefficient sum over the mesh) is fitted by ``exp(slope * j)``, j >= 1.
    A smooth (analytic) arc's coefficients fall geometrically, by about ``h / rho`` a degree
    (``rho``: how far the solution's singularities are); at a kink or switch they fall slowly.

    Returns:
        ``sigma``, shape (N,), clipped to ``[SIGMA_MIN, 1]`` (1 also for a degree below 2, where one
        coefficient cannot show a decay).
    """
    polys = [fn.q_poly.coeffs] + ([fn.qd_poly.coeffs] if fn.second_order else [])
    c = np.concatenate([np.asarray(p, dtype=float) for p in polys], axis=2)  # (N, d + 1, n)
    degree = c.shape[1] - 1
    if degree < 2:
        return np.ones(c.shape[0])
    a = np.abs(np.einsum("ij,kjc->kic", _legendre_of_monomials(degree), c))
    scale = np.maximum(a.sum(axis=1).max(axis=0), 1e-300)  # (n,)
    b = np.maximum(np.max(a / scale, axis=2)[:, 1:], COEFF_FLOOR)  # (N, d): the envelope, j = 1..d
    j = np.arange(1, degree + 1, dtype=float)
    jc = j - j.mean()
    slope = (np.log(b) - np.log(b).mean(axis=1, keepdims=True)) @ jc / float(jc @ jc)
    return np.clip(np.exp(slope), SIGMA_MIN, 1.0)


def choose_degree(breaks: np.ndarray, defects: np.ndarray, sigma: np.ndarray, tol: float, degree: int,
                  max_degree: int, N0: int, switches=()) -> tuple[int, np.ndarray]:
    """The Radau degree of the next round, and the defects predicted at it on this mesh.

    Under ``d_k(h, p) = d_k sigma_k^(p - degree) (h / h_k)^degree`` the mesh that meets
    ``SAFETY * tol`` at degree p needs ``n_p = sum_k h_k / h_req,k`` intervals (no fewer than now);
    the degree with the fewest collocation points ``n_p p`` is chosen, a higher one only below
    ``P_GAIN`` of the current degree's.  The h-rate is the current degree's, not p: an analytic arc
    would converge at rate p, a kink (``sigma`` near 1) would not, and the decision should not
    credit a higher degree with a rate the solution may not have.  Once p is chosen, the next mesh
    is equidistributed with rate p (the decay said the arc is smooth); the next round re-estimates.

    Args:
        breaks: mesh points as fractions of T, shape (N + 1,); defects: relative defect per
            interval, shape (N,); sigma: :func:`degree_decay`, shape (N,).
        tol: ``transcription.tol``; degree: the current degree; max_degree: the cap.
        N0: ``transcription.N``; switches: switching times (fractions of T), their intervals take
            their neighbours' decay.

    Returns:
        ``(p, predicted defects at p, shape (N,))``; ``p == degree`` means h-refinement only.
    """
    br = np.asarray(breaks, dtype=float)
    h = np.diff(br)
    d = np.asarray(defects, dtype=float)
    skip = np.zeros(len(h), dtype=bool)
    if len(switches):
        skip[_holders(br, switches)] = True
    sig = _from_neighbours(sigma, skip)
    floor = max(1, len(h) - 2 * len(switches))
    costs = {}
    for p in range(degree, min(max_degree, degree + MAX_RAISE) + 1):
        pred = d * sig ** (p - degree)
        need = float(np.sum(h / _required_lengths(h, pred, tol, degree, MAX_COARSE / N0, skip, clip=False)))
        costs[p] = max(floor, int(math.ceil(need))) * p
    best = min(costs, key=lambda p: (costs[p], p))
    if costs[best] >= P_GAIN * costs[degree]:
        best = degree
    return best, d * sig ** (best - degree)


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
        ramps: switches of continuous efforts ``(time, start, end)`` (fractions; :func:`switch_brackets`):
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
    holder = _holders(br, sw) if sw.size else np.zeros(0, dtype=int)
    skip = np.zeros(N, dtype=bool)
    skip[holder] = True
    req = _required_lengths(h, np.asarray(defects, dtype=float), tol, rate, MAX_COARSE / N0, skip)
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
            if _on_knot(br, s) and not continuous:  # an effort that may jump at a mesh point: keep that point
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
    req = _required_lengths(h, np.asarray(defects, dtype=float), tol, rate, MAX_COARSE / N0, np.zeros(N, dtype=bool))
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


def _holders(br: np.ndarray, switches) -> np.ndarray:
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
    k = _holders(br, switches)
    if continuous:  # the longer of the two intervals that meet at a switch on a knot
        k = [kk + 1 if _on_knot(br, s) and kk + 1 < len(br) - 1 and br[kk + 2] - br[kk + 1] > br[kk + 1] - br[kk]
             else kk for s, kk in zip(switches, k)]
    return [float(s) for s, kk in zip(switches, k)
            if br[kk + 1] - br[kk] > tol and (continuous or not _on_knot(br, s))]


def _on_knot(br: np.ndarray, s: float) -> bool:
    return bool(np.min(np.abs(br - s)) < 1e-12)


def _change(rounds: list[Round]) -> float | None:
    """The last two rounds' objectives' difference relative to ``max(1, |J|)`` (``None`` before two)."""
    if len(rounds) < 2 or rounds[-1].objective is None or rounds[-2].objective is None:
        return None
    a, b = rounds[-1].objective, rounds[-2].objective
    return abs(a - b) / max(1.0, abs(a))


def _round_of(sol: Solution, seconds: float, switches: list[float], degree: int | None,
              junctions: list[float] = ()) -> Round:
    v = sol.verification
    return Round(intervals=len(v.interval_defects) if v.interval_defects else 0,
                 max_defect=v.max_relative_defect, objective=sol.objective, final_time=sol.final_time,
                 iterations=int(sol.stats.iterations or 0), time=seconds,
                 status=sol.status.value, switches=switches, junctions=list(junctions), degree=degree,
                 objective_error=sol.stats.objective_error)


def interval_cap(bound: Bound) -> int:
    """``transcription.max_intervals``, or scaled to the problem when it is null: as many intervals
    as keep the NLP near ``MAX_VARIABLES`` variables (states at the scheme's state points, efforts
    and implicit accelerations at its collocation points), between ``MIN_CAP`` and ``MAX_CAP``."""
    tr = bound.problem.transcription
    if tr.max_intervals is not None:
        return int(tr.max_intervals)
    scheme, model = scheme_of(bound), bound.model
    nz = model.nq if model.mechanical and tr.dynamics == "implicit" else 0
    per = (len(scheme.state_points) - 1) * model.nx + scheme.n_points * (model.nu + nz)
    return int(np.clip(MAX_VARIABLES // max(per, 1), MIN_CAP, MAX_CAP))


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


def _junctions(bound: Bound, sol: Solution, br: np.ndarray, switches: list[tuple[float, float, float]],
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


def _radau_degree(bound: Bound) -> int | None:
    """The problem's Radau degree (``None`` for the other schemes)."""
    tr = bound.problem.transcription
    return tr.degree if scheme_of(bound).name.startswith("radau") else None


def warm_mesh(bound: Bound, warm_start: Solution | None) -> np.ndarray | None:
    """The final mesh of a refined warm start (interval fractions), to start this solve on
    (``None`` when the warm start was not refined, or its mesh is not this problem's kind).

    A neighbouring query then starts where the refinement ended, with the warm start's
    multipliers (same structure), and usually needs one round.
    """
    if (warm_start is None or not warm_start.ok or warm_start.knots is None or len(warm_start.stats.rounds) < 2
            or warm_start.model != bound.model.name or uniform_only(bound) is not None
            or mesh_pins(bound) is not None  # its pins are the warm start's problem's
            or warm_start.knots.scheme != scheme_of(bound).name):
        return None
    t = np.asarray(warm_start.knots.t, dtype=float)
    br = t[np.asarray(warm_start.knots.interval_starts, dtype=int)] / t[-1]
    mesh = np.diff(br)
    return mesh / mesh.sum() if np.all(mesh > 0) else None


def warm_degree(bound: Bound, warm_start: Solution | None) -> int | None:
    """The Radau degree a p-refined warm start ended on, when this problem may use it (between
    ``transcription.degree`` and its cap), else ``None``."""
    own = _radau_degree(bound)
    if own is None or warm_start is None or warm_start.knots is None or not warm_start.stats.rounds:
        return None
    name = warm_start.knots.scheme  # the degree of the answer kept (a failed last round's is not)
    last = int(name[5:]) if name.startswith("radau") and name[5:].isdigit() else None
    return last if last is not None and own < last <= _degree_cap(bound) else None


def _degree_cap(bound: Bound) -> int:
    tr = bound.problem.transcription
    return tr.max_degree if tr.max_degree is not None else MAX_DEGREE


# what a problem's data says besides the continuous optimal-control problem: its discretization,
# the solver, the start, the output and feedback, and names
NOT_THE_PROBLEM = frozenset({"name", "description", "transcription", "solver", "initial_guess", "output",
                             "feedback", "allowed_planning_time"})


def _same_problem(spec: dict | None, data: dict) -> bool:
    """Whether a warm start's ``spec`` posed the same continuous problem as ``data``: then the
    change from its objective measures this answer's error; a neighbouring query's optimum
    differs by the change of the problem itself."""
    if spec is None:
        return False
    keys = (set(spec) | set(data)) - NOT_THE_PROBLEM
    return all(spec.get(k) == data.get(k) for k in keys)


def refine(bound: Bound, sol: Solution, fn: TimeFunction | None, deadline_at: float | None,
           started: float, on_mesh: bool = False, previous: Solution | None = None) -> Solution:
    """Refine the mesh of a first solve until the defect is within ``transcription.tol`` and the
    objective's estimated error within ``transcription.objective_tol``.

    A round ends the refinement when every interval's defect is within ``tol``, the objective's
    estimate (:mod:`planner.collocation.estimate`) within ``objective_tol`` of ``max(1, |J|)``,
    and every bang-bang switch and limit-arc junction is bracketed (or the objective changed by
    less than ``objective_tol`` in the round that last bracketed them).

    Args:
        bound: the problem bound to its model.
        sol, fn: the first solve's solution and time function (on the problem's uniform N).
        deadline_at: ``time.monotonic()`` instant the whole refinement ends by.
        started: ``time.perf_counter()`` when the first solve started (its round's time).
        on_mesh: the first solve was on a given mesh (a refined warm start's), so its structure
            takes the interval fractions as parameters; else it is the uniform mesh's.
        previous: the answer whose final mesh the first solve is on (a refined warm start): the
            first round's change is measured against its objective when it posed the same problem
            (``Solution.spec``; a neighbouring query's change is the problem's), and its refinement's limits
            carry over (one that stopped at the objective's budget is at it), so a re-plan that
            lands where that refinement ended needs no further round.

    Returns:
        The last converged round's Solution, its ``stats.rounds`` listing every round and its
        iterations and times summing them; ``stats.objective_error`` its objective's estimated
        error; a message, a verification note and ``stats.stopped_by`` say which limit stopped the
        refinement when the tolerances were not met.
    """
    tr = bound.problem.transcription
    tol = float(tr.refine_tol)
    otol = tr.objective_tolerance
    uniform = uniform_only(bound)
    pins = mesh_pins(bound) if uniform is None else None
    free_mesh = uniform is None and pins is None  # switches, junctions and degrees move the mesh freely
    continuous = scheme_of(bound).includes_start
    degree = _radau_degree(bound)
    cap = _degree_cap(bound) if degree is not None and free_mesh else degree
    max_n = interval_cap(bound)
    rounds = [_round_of(sol, time.perf_counter() - started, [], degree)]
    attempts = sol.message[sol.message.find(" (attempts: "):] if " (attempts: " in sol.message else ""
    totals = [sol.stats.iterations or 0, sol.stats.build_time, sol.stats.solve_time, sol.stats.verify_time]
    why = stopped = note = n_defect = None  # n_defect: the intervals of the first round within tol
    bracketed = False  # the last round cut switches or junctions: its objective change is an error estimate
    same_problem = previous is not None and _same_problem(previous.spec, bound.problem.to_data())
    while True:
        v = sol.verification
        if not sol.ok or fn is None:
            if len(rounds) == 1:
                why, stopped = "the first solve did not converge, so its mesh was not refined", "status"
            break
        T = fn.final_time
        br = np.asarray(fn.breakpoints, dtype=float) / T
        brackets = [(x / T, a / T, b / T) for x, a, b in switch_brackets(bound, fn)] if free_mesh else []
        switches = [x for x, _, _ in brackets]
        width = max(tol if otol is None else min(tol, otol), EVENT_WIDTH)  # a bracket the objective cannot see
        junc, note = _junctions(bound, sol, br, brackets, width, on_mesh) if free_mesh else ([], None)
        est = sol._estimate
        change = _change(rounds) if bracketed else None
        if change is None and len(rounds) == 1 and same_problem and previous.objective is not None \
                and sol.objective is not None:
            change = abs(sol.objective - previous.objective) / max(1.0, abs(sol.objective))
        objective_error = max(est.relative if est is not None else 0.0, change or 0.0)
        rounds[-1].objective_error = sol.stats.objective_error = objective_error
        objective_ok = otol is None or est is None or est.relative <= otol
        open_switches = unresolved(br, switches, width, continuous)
        open_events = open_switches or junc
        settled = change is not None and change <= SAFETY * (otol if otol is not None else SETTLED * tol)
        defect_ok = v.max_relative_defect is not None and v.max_relative_defect <= tol
        if defect_ok and n_defect is None:
            n_defect = len(v.interval_defects)
            if previous is not None and previous.stats.stopped_by == "transcription.objective_tol":
                n_defect = int(n_defect / OBJECTIVE_GROWTH)  # that refinement was at the objective's budget
        events_done = not open_events or settled
        if defect_ok and objective_ok and events_done:
            break
        budget = int(min(max_n, OBJECTIVE_GROWTH * n_defect)) if n_defect is not None else max_n
        if defect_ok and events_done and len(v.interval_defects) >= budget:
            why = (f"the objective's estimated error {est.relative:.2g} is above transcription.objective_tol = {otol:g}, "
                   f"and meeting it would take more than {OBJECTIVE_GROWTH:g}x the {n_defect} intervals the defect "
                   "needed (a higher-order scheme gets there sooner)")
            stopped = "transcription.objective_tol"
            break
        if len(rounds) >= tr.max_rounds:
            why, stopped = f"transcription.max_rounds = {tr.max_rounds} reached", "transcription.max_rounds"
            break
        if (len(rounds) == 1 and previous is not None and previous.stats.stopped_by in CARRIED_LIMITS
                and defect_ok and change is not None and change <= SAFETY * (otol if otol is not None else tol)):
            # a re-plan that lands where a refinement ended at its limit: the same answer, the same limit
            why, stopped = f"the warm start's refinement had stopped at {previous.stats.stopped_by}", \
                previous.stats.stopped_by
            break
        if deadline_at is not None and time.monotonic() >= deadline_at:
            why, stopped = "solver.max_wall_time ran out", "solver.max_wall_time"
            break
        d = np.asarray(v.interval_defects, dtype=float)
        N = len(d)
        if N >= max_n:
            scaled = " (scaled to this problem)" if tr.max_intervals is None else ""
            why = (f"transcription.max_intervals = {max_n}{scaled} reached at {N} intervals with defect "
                   f"{v.max_relative_defect:.2g} and objective error {objective_error:.2g}; raise it or loosen "
                   "transcription.tol / objective_tol")
            stopped = "transcription.max_intervals"
            break
        rate = defect_rate(scheme_of(bound))
        p = degree
        if degree is not None and cap > degree and float(np.max(d)) > tol and not switches:
            p, d = choose_degree(br, d, degree_decay(fn), tol, degree, cap, tr.N, switches)
            rate = p
        mesh = None
        if pins is not None:  # via-points hold their mesh points; the defect is equidistributed between them
            required = (objective_lengths(br, est, otol, tr.N, objective_rate(scheme_of(bound)))
                        if not objective_ok and defect_ok else None)
            mesh = pinned_mesh(br, d, tol, rate, tr.N, pins, budget if defect_ok else max_n, required=required)
        if free_mesh:
            # the objective's estimate steers the mesh once the defect is within tol: before, it is
            # the defect's error it mostly measures (the acrobot at N = 100: 1.9 estimated, 0.48 true)
            required = (objective_lengths(br, est, otol, tr.N, objective_rate(scheme_of(bound)))
                        if not objective_ok and defect_ok else None)
            if continuous:  # efforts ramp across a switch: cut the ramp like a junction's bracket
                ramps = [(x, a, b) for x, a, b in brackets if x in open_switches and b - a > width]
                kept = [x for x in switches if x not in open_switches]
            else:
                ramps, kept = [], switches
            # the last round kept N and the defect hardly fell: the error model is off here (a
            # singular arc chatters), so grow the mesh, assuming the defect falls only as h
            stalled = (len(rounds) >= 2 and rounds[-1].intervals == rounds[-2].intervals and not defect_ok
                       and rounds[-1].max_defect is not None and rounds[-2].max_defect is not None
                       and rounds[-1].max_defect > STALLED * rounds[-2].max_defect)
            mesh = next_mesh(br, d, tol, 1 if stalled else rate, tr.N, kept, budget if defect_ok else max_n,
                             required=required,
                             junctions=junc, continuous=continuous, switch_tol=width, ramps=ramps,
                             min_intervals=int(math.ceil(STALL_GROWTH * N)) if stalled else 0)
            bracketed = bool(open_events)
        elif mesh is None:
            worst = max(float(np.max(d)) / (SAFETY * tol), 1.0)
            if otol is not None and est is not None and est.relative > otol:
                worst = max(worst, (est.relative / (SAFETY * otol)) ** (rate / objective_rate(scheme_of(bound))))
            grow = worst ** (1.0 / rate)
            n = int(math.ceil(min(MAX_GROWTH, max(grow, 1.25)) * N / N_STEP) * N_STEP)
            mesh = np.full(min(n, max_n), 1.0 / min(n, max_n))
        pr = bound.problem.model_copy(deep=True)
        pr.transcription.N = len(mesh)
        pr.transcription.coarse_start = "off"
        if p is not None:
            pr.transcription.degree = degree = p
        at = time.perf_counter()
        rounds_bound, bound = bound, dataclasses.replace(bound, problem=pr)
        previous_nlp = obtain(rounds_bound, mesh=on_mesh)[0]

        near = rounds[-1].max_defect is not None and rounds[-1].max_defect <= DUALS_WITHIN * tol

        def start(setup, fn=fn, sol=sol, nlp=previous_nlp, fractions=np.diff(br), near=near):
            """The previous round's trajectory on this mesh; its multipliers carried over (a barrier
            started nearly closed) only when that round was near the tolerance, so that the answer
            will move little (from far off, IPOPT's own barrier start: the acrobot from N = 50,
            717 iterations in all against 1753)."""
            return guess_from_warm_start(setup, fn), (transferred_duals(nlp, sol, fractions, setup) if near else None)

        new, new_fn = solve_once(bound, None, deadline_at, mesh=mesh if uniform is None else None, start=start)
        rounds.append(_round_of(new, time.perf_counter() - at, [s * T for s in switches], degree,
                                [0.5 * (a + b) * T for a, b in junc]))
        totals = [totals[0] + (new.stats.iterations or 0), totals[1] + new.stats.build_time,
                  totals[2] + new.stats.solve_time, totals[3] + new.stats.verify_time]
        if not new.ok or new_fn is None:
            why = f"round {len(rounds)} on {len(mesh)} intervals ended {new.status.value}; the previous round is kept"
            stopped = "status"
            break
        sol, fn, on_mesh = new, new_fn, uniform is None
    st = sol.stats
    st.iterations, st.build_time, st.solve_time, st.verify_time = totals
    st.rounds = rounds
    st.stopped_by = stopped
    if attempts and attempts not in sol.message:  # how the first round got its start
        sol.message += attempts
    v = sol.verification
    if v.max_relative_defect is not None and sol.ok:
        verdict = "<=" if v.max_relative_defect <= tol else ">"
        raised = (f" of radau degree {rounds[0].degree} -> {sol.knots.scheme[5:]}"
                  if sol.knots is not None and rounds[0].degree is not None
                  and sol.knots.scheme != f"radau{rounds[0].degree}" else "")
        objective = f", objective error {st.objective_error:.1e}" if st.objective_error is not None else ""
        sol.message += (f"; mesh refinement: {len(rounds)} round(s), {len(v.interval_defects)} intervals{raised}, "
                        f"max defect {v.max_relative_defect:.2e} {verdict} tol {tol:.0e}{objective}")
    if why is not None:
        sol.message += f" ({why})"
        if sol.ok and not v.passed:
            v.notes.append(f"mesh refinement stopped before tol: {why}")
    if note is not None:
        v.notes.append(note)
    if uniform is not None and len(rounds) > 1:
        v.notes.append(f"refined uniformly: {uniform}")
    return sol


__all__ = ["refine", "warm_mesh", "warm_degree", "next_mesh", "interval_cap", "objective_lengths", "objective_rate", "switching_times", "switch_brackets", "unresolved", "defect_rate",
           "degree_decay", "choose_degree"]
