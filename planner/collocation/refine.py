"""Mesh refinement to a tolerance (``transcription.tol``): solve, estimate the error, re-mesh, repeat.

The error estimate is the verification's own (:mod:`planner.verify`): the largest dynamics
defect of the returned trajectory between collocation points, relative to the effort scale, per
mesh interval, and the objective's estimated error (:mod:`planner.collocation.estimate`).  A
round ends the refinement when every interval is within ``tol``, the objective's estimate within
``objective_tol`` and every switch and junction bracketed.  Otherwise the next round's mesh is
made from this round's errors:

1. **The next mesh** (:mod:`planner.collocation.mesh`): the defect equidistributed
   (h-refinement and merging in one step), the objective's budget, via-point pins.
2. **Switches and junctions** (:mod:`planner.collocation.events`): bang-bang switches and the
   junctions of limit arcs get bracketing mesh points, since the error model does not apply there.
3. **p-refinement** (Radau, :mod:`planner.collocation.degree`): raise the degree, re-mesh, or both.
4. Each round starts from the previous round's trajectory evaluated on the new mesh (and degree),
   with its multipliers when it was near the tolerance (:mod:`planner.collocation.transfer`).

A problem whose constraint blocks or cost terms assume a uniform mesh
(:func:`planner.nlp.key.uniform_only`) refines by raising N uniformly.  Via-points pin mesh
points (:func:`planner.nlp.key.mesh_pins`): each round holds them and equidistributes the
defect between them (:func:`planner.collocation.mesh.pinned_mesh`), without switch or junction brackets.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from planner.collocation.degree import choose_degree, degree_decay
from planner.collocation.events import EVENT_WIDTH, junction_brackets, switch_brackets
from planner.collocation.mesh import (MAX_GROWTH, N_STEP, SAFETY, defect_rate, next_mesh, objective_lengths, objective_rate,
                                      pinned_mesh, unresolved)
from planner.nlp.builder import obtain
from planner.nlp.key import mesh_pins, scheme_of, uniform_only, variables_per_interval
from planner.collocation.one_mesh import solve_once
from planner.collocation.guess import guess_from_warm_start
from planner.collocation.transfer import transferred_duals
from planner.problem import Bound
from planner.results.solution import Round, Solution
from planner.results.trajectory import TimeFunction

SETTLED = 0.1      # a switch the rounds cannot pin closer ends them once the objective changes < SETTLED tol
DUALS_WITHIN = 10.0  # a round's multipliers start the next one when its defect is within this many tol
CARRIED_LIMITS = ("transcription.max_rounds", "transcription.max_intervals")  # a re-plan keeps these stops
OBJECTIVE_GROWTH = 4.0  # refining for the objective alone stops at this many times the defect's intervals
STALLED, STALL_GROWTH = 0.5, 1.5  # a round on the same N whose defect fell less than 2x: grow N 1.5x
MAX_VARIABLES = 200_000  # transcription.max_intervals null: the refined NLP's size it aims at
MIN_CAP, MAX_CAP = 1000, 5000  # ... within these intervals
MAX_DEGREE = 9     # radau's highest degree (transcription.max_degree null)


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
    per = variables_per_interval(bound, scheme_of(bound))
    return int(np.clip(MAX_VARIABLES // max(per, 1), MIN_CAP, MAX_CAP))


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
        brackets = ([(x / T, a / T, b / T) for x, a, b in switch_brackets(bound, fn, v._dense_efforts)]
                    if free_mesh else [])
        switches = [x for x, _, _ in brackets]
        width = max(tol if otol is None else min(tol, otol), EVENT_WIDTH)  # a bracket the objective cannot see
        junc, note = junction_brackets(bound, sol, br, brackets, width, on_mesh) if free_mesh else ([], None)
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


__all__ = ["refine", "warm_mesh", "warm_degree", "interval_cap"]
