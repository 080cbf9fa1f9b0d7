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
(:func:`planner.nlp.key.uniform_only`) refines by raising N uniformly.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
from numpy.polynomial import legendre
from numpy.polynomial import polynomial as P

from planner.nlp.key import scheme_of, uniform_only
from planner.collocation.one_mesh import solve_once
from planner.collocation.guess import guess_from_warm_start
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


def switching_times(bound: Bound, fn: TimeFunction) -> list[float]:
    """Times (s) where an effort jumps from one finite limit to the other (bang-bang switches).

    On the verification's dense grid, an effort is *at* a limit within ``SATURATED`` of its range;
    a switch is a passage from one limit to the other within ``SWITCH_GAP`` mesh intervals, and its
    time is where the effort crosses mid-range (linear interpolation between dense points), or the
    mesh point where the effort jumps (Radau's efforts are discontinuous there).
    """
    t = dense_grid(fn)
    tau = fn.evaluate(t)[3]
    br = np.asarray(fn.breakpoints, dtype=float)
    out: list[float] = []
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
            k = int(np.clip(np.searchsorted(br, 0.5 * (t[i] + t[j])) - 1, 0, len(br) - 2))
            if t[j] - t[i] > SWITCH_GAP * (br[k + 1] - br[k]):
                continue
            at = br[(br > t[i]) & (br <= t[j])]
            if j == i + 1 and at.size:  # a jump at a mesh point (Radau: efforts may jump there)
                out.append(float(at[0]))
                continue
            seg = tau[i:j + 1, a] - 0.5 * (lo + hi)
            m = int(np.flatnonzero(np.sign(seg[:-1]) != np.sign(seg[1:]))[0]) if np.any(
                np.sign(seg[:-1]) != np.sign(seg[1:])) else 0
            t0, t1, v0, v1 = t[i + m], t[i + m + 1], seg[m], seg[m + 1]
            out.append(float(t0 + (t1 - t0) * v0 / (v0 - v1)) if v0 != v1 else float(t0))
    out = sorted(out)
    merged: list[float] = []
    for s in out:  # several actuators switching at once: one bracket
        if not merged or s - merged[-1] > 1e-9 * max(1.0, fn.final_time):
            merged.append(s)
    return merged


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
              switches: list[float] = (), max_intervals: int = 5000) -> np.ndarray:
    """The next mesh (interval fractions, summing to 1) from this one's per-interval defects.

    Args:
        breaks: this mesh's points as fractions of T, shape (N + 1,), 0 to 1.
        defects: relative defect per interval, shape (N,).
        tol: the target (``transcription.tol``).
        rate: :func:`defect_rate` of the scheme.
        N0: the problem's ``transcription.N`` (the coarsest interval is ``MAX_COARSE / N0``).
        switches: switching times as fractions of T, each bracketed by two mesh points: an
            unresolved one (its interval longer than ``tol``) ``SWITCH_SHRINK`` times closer than
            its interval (no closer than ``tol / 2``), a resolved one as close as now.
        max_intervals: the most intervals the mesh may have.
    """
    br = np.asarray(breaks, dtype=float)
    h = np.diff(br)
    N = len(h)
    sw = np.asarray(sorted(switches), dtype=float)
    holder = _holders(br, sw) if sw.size else np.zeros(0, dtype=int)
    skip = np.zeros(N, dtype=bool)
    skip[holder] = True
    req = _required_lengths(h, np.asarray(defects, dtype=float), tol, rate, MAX_COARSE / N0, skip)
    need = float(np.sum(h / req))
    budget = max_intervals - 2 * len(sw)
    n_new = max(N - 2 * len(sw), min(int(math.ceil(need)), int(math.ceil(MAX_GROWTH * N))))
    if n_new > N:
        n_new = int(math.ceil(n_new / N_STEP) * N_STEP)
    n_new = max(1, min(n_new, budget))
    cum = np.concatenate([[0.0], np.cumsum(h / req)])
    knots = np.interp(np.linspace(0.0, cum[-1], n_new + 1), cum, br)
    for s, k in zip(sw, holder):  # shrink an unresolved switch's bracket, keep a resolved one's
        if _on_knot(br, s):  # a jump at a mesh point: keep that point
            knots = np.sort(np.append(knots, s))
            continue
        eps = max(min(h[k], float(np.min(np.diff(knots)))) / SWITCH_SHRINK, 0.25 * tol) if h[k] > tol else 0.5 * h[k]
        inner = (knots > s - 3 * eps) & (knots < s + 3 * eps) & (knots > 0) & (knots < 1)
        knots = np.sort(np.concatenate([knots[~inner], np.clip([s - eps, s + eps], 1e-12, 1 - 1e-12)]))
    knots = np.unique(np.concatenate([[0.0], knots[(knots > 1e-12) & (knots < 1 - 1e-12)], [1.0]]))
    return np.diff(knots)


def _holders(br: np.ndarray, switches) -> np.ndarray:
    """The interval of a mesh (points ``br``, fractions) that holds each switch."""
    return np.clip(np.searchsorted(br, np.asarray(switches, dtype=float)) - 1, 0, len(br) - 2).astype(int)


def unresolved(br: np.ndarray, switches, tol: float) -> list[float]:
    """The switches (fractions of T) whose interval is longer than ``tol`` of the horizon.

    A switch inside an interval is where the answer is feasible but not optimal: the defect does
    not see it (the trajectory is consistent), the objective does (a minimum time too long).
    """
    if not len(switches):
        return []
    k = _holders(br, switches)
    return [float(s) for s, kk in zip(switches, k) if br[kk + 1] - br[kk] > tol and not _on_knot(br, s)]


def _on_knot(br: np.ndarray, s: float) -> bool:
    return bool(np.min(np.abs(br - s)) < 1e-12)


def _settled(rounds: list[Round], tol: float) -> bool:
    """The last two rounds' objectives agree within ``SETTLED * tol`` (relative to max(1, |J|))."""
    if len(rounds) < 2 or rounds[-1].objective is None or rounds[-2].objective is None:
        return False
    a, b = rounds[-1].objective, rounds[-2].objective
    return abs(a - b) <= SETTLED * tol * max(1.0, abs(a))


def _round_of(sol: Solution, seconds: float, switches: list[float], degree: int | None) -> Round:
    v = sol.verification
    return Round(intervals=len(v.interval_defects) if v.interval_defects else 0,
                 max_defect=v.max_relative_defect, objective=sol.objective, final_time=sol.final_time,
                 iterations=int(sol.stats.iterations or 0), time=seconds,
                 status=sol.status.value, switches=switches, degree=degree)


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


def refine(bound: Bound, sol: Solution, fn: TimeFunction | None, deadline_at: float | None,
           started: float) -> Solution:
    """Refine the mesh of a first solve until its verification's defect is within ``transcription.tol``.

    Args:
        bound: the problem bound to its model.
        sol, fn: the first solve's solution and time function (on the problem's uniform N).
        deadline_at: ``time.monotonic()`` instant the whole refinement ends by.
        started: ``time.perf_counter()`` when the first solve started (its round's time).

    Returns:
        The last converged round's Solution, its ``stats.rounds`` listing every round and its
        iterations and times summing them; a message (and a verification note) says why the
        refinement stopped when the tolerance was not met.
    """
    tr = bound.problem.transcription
    tol = float(tr.tol)
    uniform = uniform_only(bound)
    degree = _radau_degree(bound)
    cap = _degree_cap(bound) if degree is not None and uniform is None else degree
    rounds = [_round_of(sol, time.perf_counter() - started, [], degree)]
    totals = [sol.stats.iterations or 0, sol.stats.build_time, sol.stats.solve_time, sol.stats.verify_time]
    why = None
    while True:
        v = sol.verification
        if not sol.ok or fn is None:
            why = "the first solve did not converge, so its mesh was not refined" if len(rounds) == 1 else None
            break
        T = fn.final_time
        br = np.asarray(fn.breakpoints, dtype=float) / T
        switches = [x / T for x in switching_times(bound, fn)] if uniform is None else []
        if v.max_relative_defect is not None and v.max_relative_defect <= tol and (
                not unresolved(br, switches, tol) or _settled(rounds, tol)):
            break
        if len(rounds) >= tr.max_rounds:
            why = f"transcription.max_rounds = {tr.max_rounds} reached"
            break
        if deadline_at is not None and time.monotonic() >= deadline_at:
            why = "solver.max_wall_time ran out"
            break
        d = np.asarray(v.interval_defects, dtype=float)
        N = len(d)
        if N >= tr.max_intervals:
            why = f"transcription.max_intervals = {tr.max_intervals} reached"
            break
        rate = defect_rate(scheme_of(bound))
        p = degree
        if degree is not None and cap > degree and float(np.max(d)) > tol and not switches:
            p, d = choose_degree(br, d, degree_decay(fn), tol, degree, cap, tr.N, switches)
            rate = p
        if uniform is None:
            mesh = next_mesh(br, d, tol, rate, tr.N, switches, tr.max_intervals)
        else:
            grow = float(np.max(d) / (SAFETY * tol)) ** (1.0 / rate)
            n = int(math.ceil(min(MAX_GROWTH, max(grow, 1.25)) * N / N_STEP) * N_STEP)
            mesh = np.full(min(n, tr.max_intervals), 1.0 / min(n, tr.max_intervals))
        pr = bound.problem.model_copy(deep=True)
        pr.transcription.N = len(mesh)
        pr.transcription.coarse_start = "off"
        if p is not None:
            pr.transcription.degree = degree = p
        at = time.perf_counter()
        bound = dataclasses.replace(bound, problem=pr)
        new, new_fn = solve_once(bound, None, deadline_at, mesh=mesh if uniform is None else None,
                                 start=lambda setup, fn=fn: guess_from_warm_start(setup, fn))
        rounds.append(_round_of(new, time.perf_counter() - at, [s * T for s in switches], degree))
        totals = [totals[0] + (new.stats.iterations or 0), totals[1] + new.stats.build_time,
                  totals[2] + new.stats.solve_time, totals[3] + new.stats.verify_time]
        if not new.ok or new_fn is None:
            why = f"round {len(rounds)} on {len(mesh)} intervals ended {new.status.value}; the previous round is kept"
            break
        sol, fn = new, new_fn
    st = sol.stats
    st.iterations, st.build_time, st.solve_time, st.verify_time = totals
    st.rounds = rounds
    v = sol.verification
    if v.max_relative_defect is not None and sol.ok:
        verdict = "<=" if v.max_relative_defect <= tol else ">"
        raised = (f" of radau degree {rounds[0].degree} -> {sol.knots.scheme[5:]}"
                  if sol.knots is not None and rounds[0].degree is not None
                  and sol.knots.scheme != f"radau{rounds[0].degree}" else "")
        sol.message += (f"; mesh refinement: {len(rounds)} round(s), {len(v.interval_defects)} intervals{raised}, "
                        f"max defect {v.max_relative_defect:.2e} {verdict} tol {tol:.0e}")
    if why is not None:
        sol.message += f" ({why})"
        if sol.ok and not v.passed:
            v.notes.append(f"mesh refinement stopped before tol: {why}")
    if uniform is not None and len(rounds) > 1:
        v.notes.append(f"refined uniformly: {uniform}")
    return sol


__all__ = ["refine", "warm_mesh", "warm_degree", "next_mesh", "switching_times", "unresolved", "defect_rate",
           "degree_decay", "choose_degree"]
