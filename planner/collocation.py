"""Direct collocation: a bound problem -> compiled NLP -> IPOPT -> verified Solution."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np

from planner.errors import ProblemError
from planner.nlp import CACHE, COST_TERMS, CompiledNLP, StructureKey, build_nlp
from planner.problem import Bound
from planner.solution import Knots, Solution, Stats, Status
from planner.trajectory import CollocationTrajectory, PiecewisePolynomial, TimeFunction, polynomial_from_basis, sample
from planner.transcription import Scheme, get_scheme
from planner.verify import verify

_IPOPT_STATUS = {
    "Solve_Succeeded": (Status.OPTIMAL, "converged to the requested tolerance"),
    "Solved_To_Acceptable_Level": (Status.ACCEPTABLE, "converged to the acceptable tolerance only"),
    "Infeasible_Problem_Detected": (Status.INFEASIBLE, "the constraints cannot be satisfied (locally infeasible)"),
    "Maximum_Iterations_Exceeded": (Status.MAX_ITERATIONS, "solver.max_iter reached before convergence"),
    "Maximum_WallTime_Exceeded": (Status.TIMEOUT, "solver.max_wall_time ran out before convergence"),
    "Maximum_CpuTime_Exceeded": (Status.TIMEOUT, "the CPU time limit ran out before convergence"),
    "Restoration_Failed": (Status.ERROR, "IPOPT's feasibility restoration failed"),
    "Search_Direction_Becomes_Too_Small": (Status.ERROR, "the search direction became too small"),
    "Diverging_Iterates": (Status.ERROR, "the iterates diverged"),
    "Invalid_Number_Detected": (Status.ERROR, "NaN or Inf in the problem functions"),
    "Not_Enough_Degrees_Of_Freedom": (Status.INFEASIBLE, "more equality constraints than free variables"),
}


def _options(problem) -> tuple[str, dict, tuple]:
    s = problem.solver
    if s.name == "fatrop":
        # fatrop needs the decision vector interleaved stage by stage (x0, u0, x1, ...) with no
        # global variable such as a free final time; this transcription keeps named blocks.
        raise ProblemError("solver.name", "fatrop is not supported by this transcription yet "
                                          "(it needs stage-interleaved variables); use ipopt")
    opts = {"ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter, "ipopt.print_level": s.print_level,
            "ipopt.sb": "yes", "print_time": False, "ipopt.linear_solver": "mumps",
            "ipopt.acceptable_tol": max(1e-6, 100 * s.tol), "ipopt.acceptable_iter": 15}
    # solver.max_wall_time is enforced by the NLP's iteration callback, not compiled in
    return s.name, opts, tuple(sorted((k, v) for k, v in opts.items()))


def structure_key(bound: Bound, scheme: Scheme) -> tuple[StructureKey, dict]:
    """The cache key of a bound problem, and the solver options."""
    pr = bound.problem
    model = bound.model
    solver, opts, opts_key = _options(pr)
    dynamics = pr.transcription.dynamics if model.kind == "mechanical" else "explicit"
    nqd = model.nq if model.kind == "mechanical" else 0
    key = StructureKey(
        model=model.structure, scheme=scheme.name, N=pr.transcription.N, dynamics=dynamics,
        q_limited=tuple(bool(np.isfinite(a) or np.isfinite(b)) for a, b in zip(bound.q_min, bound.q_max)),
        qd_limited=tuple(bool(np.isfinite(v)) for v in bound.qd_max[:nqd]),
        qdd_limited=tuple(bool(np.isfinite(v)) for v in bound.qdd_max[:nqd]),
        tau_limited=bool(np.isfinite(bound.tau_max).any() or np.isfinite(bound.tau_min).any()),
        solver=solver, options=opts_key,
        compressed=scheme.name == "hermite_simpson" and pr.transcription.variant == "compressed")
    return key, opts


def _check_output(bound: Bound) -> None:
    pr = bound.problem
    hz = pr.horizon
    T_max = hz.T if hz.T is not None else hz.T_max
    samples = int(T_max / pr.output.dt) + 2
    if samples > pr.output.max_samples:
        raise ProblemError("output.dt", f"{pr.output.dt} s over up to {T_max} s gives {samples} samples "
                                        f"(output.max_samples = {pr.output.max_samples})")


def _check_costs(bound: Bound) -> None:
    c = bound.problem.cost
    if bound.model.kind != "mechanical":
        for name in ("velocity", "acceleration"):
            if getattr(c, name):
                raise ProblemError(f"cost.{name}", f"not defined for the explicit-ODE model {bound.model.name}")


# --- bounds and guesses ------------------------------------------------------------------------

def _bounds(bound: Bound, nlp: CompiledNLP, T_bounds: tuple[float, float]):
    model, lay, grid = bound.model, nlp.layout, nlp.grid
    nq, nx = model.nq, model.nx
    mech = model.kind == "mechanical"
    x_lo = np.concatenate([bound.q_min, -bound.qd_max if mech else np.zeros(0)])
    x_hi = np.concatenate([bound.q_max, bound.qd_max if mech else np.zeros(0)])
    X_lo = np.repeat(x_lo[:, None], grid.M, axis=1)
    X_hi = np.repeat(x_hi[:, None], grid.M, axis=1)
    for col, xb in ((0, bound.x0), (-1, bound.xf)):
        fixed = ~np.isnan(xb)
        X_lo[fixed, col] = xb[fixed]
        X_hi[fixed, col] = xb[fixed]
    Mf = len(grid.f_grid)
    lo = lay.pack(X=X_lo, U=np.repeat(bound.tau_min[:, None], Mf, axis=1), T=[[T_bounds[0]]])
    hi = lay.pack(X=X_hi, U=np.repeat(bound.tau_max[:, None], Mf, axis=1), T=[[T_bounds[1]]])
    if "Z" in lay.blocks:
        lo = np.where(_mask(lay, "Z"), lay.pack(Z=np.repeat(-bound.qdd_max[:nq, None], Mf, axis=1)), lo)
        hi = np.where(_mask(lay, "Z"), lay.pack(Z=np.repeat(bound.qdd_max[:nq, None], Mf, axis=1)), hi)
    lbg = np.zeros(nlp.n_g)
    ubg = np.zeros(nlp.n_g)

    def fill(name: str, low: np.ndarray, high: np.ndarray) -> None:
        """Bounds of a limit block: its rows are (components x intervals), components fastest."""
        if name in nlp.g_blocks:
            sl = nlp.g_blocks[name]
            reps = (sl.stop - sl.start) // len(low)
            lbg[sl] = np.tile(low, reps)
            ubg[sl] = np.tile(high, reps)

    x_comps = [i for i in range(nx) if np.isfinite(x_lo[i]) or np.isfinite(x_hi[i])]
    a_comps = [i for i in range(nq) if np.isfinite(bound.qdd_max[i])]
    fill("tau_between", bound.tau_min, bound.tau_max)
    fill("state_between", x_lo[x_comps], x_hi[x_comps])
    fill("qdd_between", -bound.qdd_max[a_comps], bound.qdd_max[a_comps])
    return lo, hi, lbg, ubg


def _mask(lay, name: str) -> np.ndarray:
    start, (r, c) = lay.blocks[name]
    m = np.zeros(lay.size, dtype=bool)
    m[start:start + r * c] = True
    return m


def _fill_nan(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = np.where(np.isnan(a), np.where(np.isnan(b), 0.0, b), a)
    b = np.where(np.isnan(b), a, b)
    return a, b


def _linear_guess(bound: Bound, nlp: CompiledNLP, T: float) -> np.ndarray:
    """Straight line between the boundary states, efforts that hold the line's inverse dynamics
    where the limits allow (see :func:`_linear_arrays`), packed."""
    X, U, Z = _linear_arrays(bound, nlp)
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


def _linear_arrays(bound: Bound, nlp: CompiledNLP) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """States on every grid point, efforts and accelerations on every collocation point."""
    model, grid = bound.model, nlp.grid
    x0, xf = _fill_nan(bound.x0.copy(), bound.xf.copy())
    s = grid.grid_s / grid.grid_s[-1]
    X = x0[:, None] + (xf - x0)[:, None] * s[None, :]
    nq = model.nq
    Mf = len(grid.f_grid)
    U = np.zeros((model.nu, Mf))
    Z = np.zeros((nq, Mf))
    if model.kind == "mechanical":
        Xf = X[:, grid.f_grid]
        Q = model.inverse_dynamics_rows(Xf[:nq].T, Xf[nq:].T, Z.T).T
        U = np.linalg.lstsq(model.B, Q, rcond=None)[0]
        U = np.clip(U, bound.tau_min[:, None], bound.tau_max[:, None])
    X = np.clip(X, *_state_box(bound))
    return X, U, Z


def _state_box(bound: Bound):
    mech = bound.model.kind == "mechanical"
    lo = np.concatenate([bound.q_min, -bound.qd_max if mech else np.zeros(0)])[:, None]
    hi = np.concatenate([bound.q_max, bound.qd_max if mech else np.zeros(0)])[:, None]
    return lo, hi


def _guess_from_function(bound: Bound, nlp: CompiledNLP, fn: TimeFunction, T: float) -> np.ndarray:
    """Evaluate a previous trajectory on this grid, its time axis stretched to ``T``."""
    grid, model = nlp.grid, bound.model
    t_grid = grid.grid_s / grid.grid_s[-1]
    q, qd, qdd, tau = fn.evaluate(t_grid * fn.final_time)
    scale = fn.final_time / T
    if model.kind == "mechanical":
        X = np.vstack([q.T, (qd * scale).T])
    else:
        X = q.T
    f = grid.f_grid
    return nlp.layout.pack(X=X, U=tau[f].T, Z=(qdd[f] * scale**2).T, T=[[T]])


def _guess_from_problem(bound: Bound, nlp: CompiledNLP, T: float) -> np.ndarray | None:
    g = bound.problem.initial_guess
    if g is None or g.t is None:
        return None
    t_src = np.asarray(g.t, dtype=float)
    T = g.T or float(t_src[-1])
    grid, model = nlp.grid, bound.model
    tg = grid.grid_s / grid.grid_s[-1] * T
    interp = lambda rows: np.array([np.interp(tg, t_src, col) for col in np.asarray(rows, dtype=float).T])
    X, U, Z = _linear_arrays(bound, nlp)
    if g.q is not None:
        X[: model.nq] = interp(g.q)
    if g.qd is not None and model.kind == "mechanical":
        X[model.nq:] = interp(g.qd)
    if g.tau is not None:
        U = interp(g.tau)[:, grid.f_grid]
    return nlp.layout.pack(X=X, U=U, Z=Z, T=[[T]])


# --- reading the solution ------------------------------------------------------------------------

def _unpack(bound: Bound, nlp: CompiledNLP, w: np.ndarray, p: np.ndarray):
    lay = nlp.layout
    X = np.array(nlp.x_full(w, p))
    U = lay.view(w, "U")
    T = float(lay.view(w, "T")[0, 0])
    model = bound.model
    Mf = len(nlp.grid.f_grid)
    p = model.param_values
    if model.kind == "mechanical":
        if "Z" in lay.blocks:
            A = lay.view(w, "Z")
        else:
            Xf = X[:, nlp.grid.f_grid]
            A = np.array(model.f_forward_dynamics.map(Mf)(Xf[: model.nq], Xf[model.nq:], U, p))
        F = np.vstack([X[model.nq:, nlp.grid.f_grid], A])
    else:
        F = np.array(model.f_ode.map(Mf)(X[:, nlp.grid.f_grid], U, p))
    return X, U, F, T


def _build_function(bound: Bound, scheme: Scheme, N: int, X: np.ndarray, U: np.ndarray, F: np.ndarray,
                    T: float) -> CollocationTrajectory:
    from planner.nlp import Grid
    grid = Grid.make(scheme, N)
    h = T / N
    breaks = np.linspace(0.0, T, N + 1)
    fvals = np.stack([F[:, grid.f_idx[k]].T for k in range(N)])  # (N, s, nx)
    uvals = np.stack([U[:, grid.f_idx[k]].T for k in range(N)])  # (N, s, nu)
    xc = polynomial_from_basis(scheme.integrated_basis, fvals) * h  # (N, s+1, nx)
    xc[:, 0, :] += X[:, grid.state_idx[:, 0]].T
    uc = polynomial_from_basis(scheme.basis, uvals)
    model = bound.model
    mech = model.kind == "mechanical"
    nq = model.nq
    q_poly = PiecewisePolynomial(breaks, xc[:, :, :nq])
    qd_poly = PiecewisePolynomial(breaks, xc[:, :, nq:]) if mech else q_poly
    return CollocationTrajectory(final_time=T, breakpoints=breaks, interpolation=scheme.interpolation,
                                 q_poly=q_poly, qd_poly=qd_poly, tau_poly=PiecewisePolynomial(breaks, uc),
                                 second_order=mech)


def _knots(bound: Bound, scheme: Scheme, nlp: CompiledNLP, X, U, F, T, fn: CollocationTrajectory) -> Knots:
    grid = nlp.grid
    model = bound.model
    t = grid.grid_s / grid.grid_s[-1] * T
    nq = model.nq
    M = grid.M
    tau = np.zeros((M, model.nu))
    acc = np.zeros((M, F.shape[0] - (nq if model.kind == "mechanical" else 0)))
    tau[grid.f_grid] = U.T
    if model.kind == "mechanical":
        acc[grid.f_grid] = F[nq:].T
        qd = X[nq:].T
    else:
        acc = np.zeros((M, model.nq))
        qd = np.zeros((M, model.nq))
        qd[grid.f_grid] = F.T
    if not scheme.includes_start:  # Radau: the start is not a collocation point; extrapolate
        q0, qd0, qdd0, tau0 = fn.evaluate(np.array([0.0]))
        tau[0] = tau0[0]
        if model.kind == "mechanical":
            acc[0] = qdd0[0]
        else:
            qd[0] = qd0[0]
    starts = grid.state_idx[:, 0].tolist() + [M - 1]
    q = X[:nq].T
    return Knots(t=t, q=q, qd=qd, qdd=acc, tau=tau, interval_starts=starts, scheme=scheme.name)


def trajectory_from_knots(bound: Bound, knots: Knots) -> CollocationTrajectory:
    """Rebuild the exact collocation trajectory of saved knots (for re-verification)."""
    scheme = get_scheme(knots.scheme)
    N = len(knots.interval_starts) - 1
    from planner.nlp import Grid
    grid = Grid.make(scheme, N)
    model = bound.model
    q, qd, qdd, tau = (np.asarray(a, dtype=float) for a in (knots.q, knots.qd, knots.qdd, knots.tau))
    if model.kind == "mechanical":
        X = np.hstack([q, qd]).T
        F = np.hstack([qd, qdd]).T[:, grid.f_grid]
    else:
        X = q.T
        F = qd.T[:, grid.f_grid]
    U = tau.T[:, grid.f_grid]
    return _build_function(bound, scheme, N, X, U, F, float(knots.t[-1]))


# --- the solve ---------------------------------------------------------------------------------

def _status(return_status: str, success: bool) -> tuple[Status, str]:
    if return_status in _IPOPT_STATUS:
        return _IPOPT_STATUS[return_status]
    if success:
        return Status.OPTIMAL, f"converged ({return_status})"
    return Status.ERROR, f"solver stopped: {return_status}"


def _run(nlp: CompiledNLP, w0, lo, hi, lbg, ubg, p, deadline: float):
    started = time.perf_counter()
    nlp.deadline.deadline = deadline
    nlp.deadline.expired = False
    res = nlp.solver(x0=w0, lbx=lo, ubx=hi, lbg=lbg, ubg=ubg, p=p)
    st = dict(nlp.solver.stats())
    if nlp.deadline.expired or st.get("return_status") == "User_Requested_Stop":
        st["return_status"] = "Maximum_WallTime_Exceeded"
        st["success"] = False
    return res, st, time.perf_counter() - started


@dataclass
class _Attempt:
    label: str
    w0: np.ndarray
    T_bounds: tuple[float, float]
    weights: np.ndarray
    then_fix: bool = False  # a relaxation: re-solve the real problem from its answer


def _attempts(bound: Bound, nlp: CompiledNLP, first: np.ndarray, T_bounds, weights):
    """The initializations tried in turn until one converges (a multi-start).

    1. the given start (problem guess, warm start, or the straight line);
    2. the straight line with passive (zero) efforts;
    3. free final time: the straight line stretched to T_max, then to the middle of the range;
       fixed final time: a time relaxation, T free in [T/2, 2T] with a time cost added, whose
       answer then starts the real problem (waiting or stretching is cheap to undo).
    """
    T_lo, T_hi = T_bounds
    T0 = float(nlp.layout.view(first, "T")[0, 0])
    yield _Attempt("initial guess", first, T_bounds, weights)
    passive = _linear_guess(bound, nlp, T0)
    passive[_mask(nlp.layout, "U")] = 0.0
    yield _Attempt("passive efforts", passive, T_bounds, weights)
    if T_lo < T_hi:
        for T in (T_hi, 0.5 * (T_lo + T_hi)):
            if abs(T - T0) > 1e-9 * T_hi:
                yield _Attempt(f"straight line over T = {T:.4g} s", _linear_guess(bound, nlp, T), T_bounds, weights)
    else:
        relaxed = weights.copy()
        relaxed[COST_TERMS.index("time")] = max(relaxed[COST_TERMS.index("time")], 1.0)
        yield _Attempt("time relaxation", _linear_guess(bound, nlp, T_lo), (0.5 * T_lo, 2.0 * T_lo), relaxed, then_fix=True)


COARSE_MIN_N = 80  # transcription.coarse_start = "auto" solves on N / 4 (>= 20 intervals) first from this N on


def _coarse_start(bound: Bound, nlp: CompiledNLP, T_bounds, deadline: float):
    """Solve the problem on N / 4 intervals and evaluate its answer on this grid.

    Mesh continuation: the coarse NLP has a quarter of the variables, so the exploratory
    iterations of a nonconvex swing-up are cheap, and the fine solve then starts close.  The
    coarse solve makes one attempt; when it fails the fine grid's own multi-start follows.

    Returns:
        ``(w0 or None, label, iterations, build_time, solve_time)``.
    """
    pr = bound.problem.model_copy(deep=True)
    pr.transcription.N = max(10, bound.problem.transcription.N // 4)
    pr.transcription.coarse_start = "off"
    coarse = dataclasses.replace(bound, problem=pr)
    sol = solve_collocation(coarse, deadline_at=deadline, _verify=False, _multistart=False)
    label = f"coarse start on N = {pr.transcription.N}: {sol.status.value}"
    st = sol.stats
    if not sol.ok or sol.knots is None:
        return None, label, st.iterations or 0, st.build_time, st.solve_time
    prev = trajectory_from_knots(coarse, sol.knots)
    T = float(np.clip(prev.final_time, *T_bounds))
    return _guess_from_function(bound, nlp, prev, T), label, st.iterations or 0, st.build_time, st.solve_time


def _uses_coarse_start(problem) -> bool:
    mode = problem.transcription.coarse_start
    return problem.initial_guess is None and (mode == "on" or (mode == "auto" and problem.transcription.N >= COARSE_MIN_N))


def prebuild(bound: Bound) -> int:
    """Compile the NLPs a solve of ``bound`` will use (its own and its coarse start's), no solve.

    A service worker calls it at start-up so that the first query of a known structure only
    solves.

    Returns:
        How many NLPs were built (0 when all were cached already).
    """
    built = 0
    bounds = [bound]
    if _uses_coarse_start(bound.problem):
        pr = bound.problem.model_copy(deep=True)
        pr.transcription.N = max(10, bound.problem.transcription.N // 4)
        pr.transcription.coarse_start = "off"
        bounds.append(dataclasses.replace(bound, problem=pr))
    for b in bounds:
        scheme = get_scheme(b.problem.transcription.method, b.problem.transcription.degree)
        key, opts = structure_key(b, scheme)
        built += not CACHE.get(key, lambda: build_nlp(key, b.model, scheme, opts))[1]
    return built


def solve_collocation(bound: Bound, warm_start: Solution | None = None, deadline_at: float | None = None,
                      _verify: bool = True, _multistart: bool = True) -> Solution:
    """Transcribe, solve and verify a collocation problem.

    The NLP is taken from the per-process cache when its structure was built before.  Without a
    guess or warm start, a problem with N >= ``COARSE_MIN_N`` is first solved on N / 4 intervals
    (``transcription.coarse_start``).  A solve that fails from its first guess is restarted from
    other initializations (:func:`_attempts`) while ``solver.max_wall_time`` (and
    ``deadline_at``, a ``time.monotonic()`` instant) allow.

    Returns:
        A :class:`Solution`; a failed solve carries its status and message.
    """
    pr = bound.problem
    started_at = time.monotonic()
    _check_costs(bound)
    _check_output(bound)
    scheme = get_scheme(pr.transcription.method, pr.transcription.degree)
    key, opts = structure_key(bound, scheme)
    nlp, hit = CACHE.get(key, lambda: build_nlp(key, bound.model, scheme, opts))
    hz = pr.horizon
    T_bounds = (hz.T, hz.T) if hz.T is not None else (hz.T_min, hz.T_max)
    T_guess = hz.guess()
    weights = np.array([getattr(pr.cost, k) for k in COST_TERMS])
    p = np.concatenate([bound.model.param_values, weights])
    lo, hi, lbg, ubg = _bounds(bound, nlp, T_bounds)
    budget = pr.solver.max_wall_time
    deadline = started_at + budget if budget is not None else float("inf")  # the build counts too
    if deadline_at is not None:
        deadline = min(deadline, deadline_at)
    w0 = _guess_from_problem(bound, nlp, T_guess)
    if w0 is None and warm_start is not None and warm_start.ok and warm_start.knots is not None:
        try:
            prev = trajectory_from_knots(bound, warm_start.knots)
            T_ws = float(np.clip(prev.final_time, *T_bounds)) if hz.T is None else hz.T
            w0 = _guess_from_function(bound, nlp, prev, T_ws)
        except Exception:  # noqa: BLE001 - an unusable warm start falls back to the default guess
            w0 = None
    solve_time = 0.0
    iterations = 0
    coarse_build = 0.0
    tried: list[str] = []
    if w0 is None and _uses_coarse_start(pr):
        w0, label, its, coarse_build, coarse_solve = _coarse_start(bound, nlp, T_bounds, deadline)
        iterations += its
        solve_time += coarse_solve
        tried.append(label)
    if w0 is None:
        w0 = _linear_guess(bound, nlp, T_guess)
    res = st = None
    status, message = Status.ERROR, "no attempt was made"
    for attempt in _attempts(bound, nlp, w0, T_bounds, p[len(bound.model.param_values):]):
        if time.monotonic() > deadline:
            break
        pa = np.concatenate([bound.model.param_values, attempt.weights])
        lo_a, hi_a, _, _ = _bounds(bound, nlp, attempt.T_bounds) if attempt.T_bounds != T_bounds else (lo, hi, 0, 0)
        r, s_, dt = _run(nlp, np.clip(attempt.w0, lo_a, hi_a), lo_a, hi_a, lbg, ubg, pa, deadline)
        solve_time += dt
        iterations += int(s_.get("iter_count", 0) or 0)
        if attempt.then_fix and s_.get("success"):
            r, s_, dt = _run(nlp, np.clip(np.array(r["x"]).ravel(), lo, hi), lo, hi, lbg, ubg, p, deadline)
            solve_time += dt
            iterations += int(s_.get("iter_count", 0) or 0)
        st_a, msg_a = _status(s_.get("return_status", ""), bool(s_.get("success")))
        tried.append(f"{attempt.label}: {st_a.value}")
        if res is None or st_a.ok or st_a == Status.TIMEOUT:
            res, st, status, message = r, s_, st_a, msg_a
        if st_a.ok or st_a == Status.TIMEOUT or not _multistart:
            break
    if len(tried) > 1:
        message += " (attempts: " + "; ".join(tried) + ")"
    if res is None:  # the budget ran out before the first iteration (e.g. during the build)
        stats = Stats(solver=key.solver, build_time=0.0 if hit else nlp.build_time, cache_hit=hit,
                      return_status="not started", n_variables=nlp.layout.size, n_constraints=nlp.n_g)
        return Solution.failure(Status.TIMEOUT, f"solver.max_wall_time ({budget} s) ran out before the solve "
                                f"started (NLP build took {nlp.build_time:.3g} s)", problem=pr.name,
                                model=bound.model.name, stats=stats, spec=pr.to_data())
    stats = Stats(solver=key.solver, iterations=iterations, build_time=(0.0 if hit else nlp.build_time) + coarse_build,
                  solve_time=solve_time, cache_hit=hit, return_status=str(st.get("return_status", "")),
                  n_variables=nlp.layout.size, n_constraints=nlp.n_g)
    spec = pr.to_data()
    common = dict(problem=pr.name, method="collocation", model=bound.model.name, stats=stats, spec=spec)
    w = np.array(res["x"]).ravel()
    objective = float(res["f"])
    if not np.all(np.isfinite(w)) or not math.isfinite(objective):
        return Solution.failure(Status.ERROR, "the solver returned non-finite values", **common)
    X, U, F, T = _unpack(bound, nlp, w, p)
    fn = _build_function(bound, scheme, pr.transcription.N, X, U, F, T)
    knots = _knots(bound, scheme, nlp, X, U, F, T, fn)
    if not _verify:  # an inner solve (coarse start): the knots are all the caller needs
        return Solution(status=status, message=message, objective=objective, final_time=T, knots=knots, **common)
    started = time.perf_counter()
    try:
        traj = sample(fn, pr.output.dt, pr.output.max_samples)
    except ValueError as exc:
        raise ProblemError("output.dt", str(exc)) from None
    verification = verify(bound, fn) if status.ok else verify(bound, fn, simulate=False)
    stats.verify_time = time.perf_counter() - started
    return Solution(status=status, message=message, objective=objective, final_time=T, trajectory=traj,
                    knots=knots, verification=verification, **common)
