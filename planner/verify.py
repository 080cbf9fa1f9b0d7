"""Independent checks of a returned trajectory.

1. **Limits** on a dense grid: every torque, joint, velocity and acceleration limit, and the jerk
   of a collocation trajectory's acceleration polynomial (every interval, both ends).
2. **Dynamics defect** on the dense grid: ``|M qdd + c + g + D qd - B tau|`` of the returned
   trajectory itself (zero at collocation points, the scheme's error in between), divided by an
   **effort scale** per joint (the actuator limit where finite, else the largest effort
   magnitude), per mesh interval.  This is the accuracy check: a relative defect of 0.39 means a
   controller fed this feed-forward torque is missing 39 % of the actuator's range somewhere.
3. **Local state error** per interval: from the returned state at the interval's start, the
   returned efforts are integrated over that interval only (fixed-step RK4 whose step is halved
   until its step-doubling error estimate is below 1e-9 or 0.1 % of the error it measures, on every
   interval; CVODES at tolerances 1e-11 when that does not settle) and compared with the
   returned state at the interval's interior dense points and its end.  Local,
   so it measures the interpolant and not the system's stability.
4. **Open-loop drift**: the returned efforts applied from the returned initial state over the
   whole horizon.  An unstable system (a swing-up held upright) diverges open-loop however
   accurate the trajectory is, so the drift is reported and never decides ``passed``.

``passed`` = the answer is a converged solve, every limit holds and the largest relative defect
is at most ``defect_tol`` (``transcription.tol`` when the problem sets one, else
:data:`DEFAULT_DEFECT_TOL`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np
from planner import cache
from planner.constraints import dense_checks
from planner.numeric import Repeated, call
from planner.problem import Bound
from planner.solution import Verification
from planner.trajectory import TimeFunction

LIMIT_RTOL = 1e-6  # a limit counts as held within LIMIT_RTOL * max(1, |limit|)
DENSE_PER_INTERVAL = 10
MIN_DENSE = 2001
# Largest dynamics defect between collocation points, relative to the effort scale, that passes:
# 0.1 % of an actuator's range.  Measured on the shipped problems (docs/testing.md): 1e-15 to 8e-4
# for the accurate meshes, 1.2e-3 to 1.6e-2 for four coarse ones, 0.39 for the Drake-benchmark
# acrobot at N = 100.
DEFAULT_DEFECT_TOL = 1e-3
DRIFT_NOTE = ("open-loop drift (the efforts replayed from the initial state over the whole horizon) is reported, "
              "not judged: an unstable system diverges open-loop however accurate the trajectory is")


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


def limit_violations(bound: Bound, q, qd, qdd, tau) -> dict[str, float]:
    """Largest violation of each limit (0 where it holds), over rows of samples.

    Args:
        bound: the problem bound to its model.
        q, qd, qdd: shape (m, nq); tau: shape (m, nu).

    Returns:
        ``{limit name: largest excess beyond LIMIT_RTOL * max(1, |limit|)}``: ``tau_max``,
        ``tau_min``, ``q_max``, ``q_min`` and, for mechanical models, ``qd_max``, ``qdd_max``
        (both on the magnitude).
    """
    def over(values, limit, sign):
        lim = np.broadcast_to(limit, values.shape[1:])
        finite = np.isfinite(lim)
        if not finite.any() or values.shape[0] == 0:
            return 0.0
        excess = sign * (values[:, finite] - lim[finite])
        tol = LIMIT_RTOL * np.maximum(1.0, np.abs(lim[finite]))
        return float(max(0.0, np.max(excess - tol)))

    out = {
        "tau_max": over(tau, bound.tau_max, 1.0), "tau_min": over(tau, bound.tau_min, -1.0),
        "q_max": over(q, bound.q_max, 1.0), "q_min": over(q, bound.q_min, -1.0),
    }
    if bound.model.kind == "mechanical":
        out["qd_max"] = over(np.abs(qd), bound.qd_max, 1.0)
        out["qdd_max"] = over(np.abs(qdd), bound.qdd_max, 1.0)
    return out


def effort_scale(bound: Bound, tau: np.ndarray, forces: np.ndarray | None = None) -> np.ndarray:
    """The size of generalized force each joint's defect is measured against, shape (nq,).

    Per actuator: the larger finite magnitude of its limits, else the largest ``|tau|`` it applies.
    A joint driven by actuators (``B[j, a] != 0``) takes ``sum_a |B[j, a]| * scale_a``; an
    unactuated joint the largest actuated joint's scale.  Where that is 0 (no limit, no effort),
    the largest generalized force ``forces`` of the motion on that joint, else 1.

    Args:
        bound: the problem bound to a mechanical model.
        tau: efforts on the dense grid, shape (m, nu).
        forces: ``ID(q, qd, qdd)`` on the dense grid, shape (m, nq), for the last fallback.
    """
    lim = np.vstack([np.abs(bound.tau_max), np.abs(bound.tau_min)])
    lim = np.where(np.isfinite(lim), lim, np.nan)
    per_act = np.nanmax(np.where(np.isnan(lim).all(axis=0), np.inf, lim), axis=0)
    used = np.max(np.abs(tau), axis=0) if tau.size else np.zeros(bound.model.nu)
    per_act = np.where(np.isfinite(per_act), per_act, used)
    B = np.abs(np.asarray(bound.model.B, dtype=float))
    scale = B @ per_act
    actuated = B.any(axis=1)
    if actuated.any():
        scale = np.where(actuated, scale, np.max(scale[actuated]))
    if forces is not None and forces.size:
        scale = np.where(scale > 0, scale, np.max(np.abs(forces), axis=0))
    return np.where(scale > 0, scale, 1.0)


def defect_tolerance(bound: Bound) -> float:
    """``transcription.tol`` when the problem has such a field and sets it, else DEFAULT_DEFECT_TOL."""
    tol = getattr(bound.problem.transcription, "tol", None)
    return float(tol) if tol is not None else DEFAULT_DEFECT_TOL


@dataclass
class _Dense:
    """The returned trajectory on the dense grid and its defect."""

    t: np.ndarray
    x: np.ndarray            # (m, nx) state samples
    residual: np.ndarray     # (m, rows): dynamics residual per row (force units, or state rates)
    scale: np.ndarray        # (rows,): what each residual row is measured against
    per: int                 # dense points per interval

    def relative_defect_per_interval(self) -> np.ndarray:
        """Max of ``|residual| / scale`` over each interval's dense points ``[t_k, t_k+1)`` (the last
        interval also at T): each point is evaluated on its own interval's polynomial."""
        rel = np.max(np.abs(self.residual) / self.scale[None, :], axis=1)
        n = (len(self.t) - 1) // self.per
        out = rel[:-1].reshape(n, self.per).max(axis=1)
        out[-1] = max(out[-1], rel[-1])
        return out


def _dense(bound: Bound, fn: TimeFunction):
    model = bound.model
    t = dense_grid(fn)
    q, qd, qdd, tau = fn.evaluate(t)
    if model.kind == "mechanical":
        lib = _library_for(model, fn)
        forces = model.inverse_dynamics_rows(q, qd, qdd, mapped=lib["verify_id_rows"] if lib else None)
        residual = forces - tau @ np.asarray(model.B, dtype=float).T
        scale = effort_scale(bound, tau, forces)
        x = np.hstack([q, qd])
    else:
        rhs = np.array(model.f_ode.map(len(t))(q.T, tau.T, model.param_values), dtype=float).T
        residual = qd - rhs
        big = float(np.max(np.abs(rhs))) if rhs.size else 0.0
        scale = np.full(residual.shape[1], big if big > 0 else 1.0)
        x = q
    return _Dense(t, x, residual, scale, _per_interval(np.asarray(fn.breakpoints, dtype=float))), (q, qd, qdd, tau)


def verify(bound: Bound, fn: TimeFunction, simulate: bool = True) -> Verification:
    """Run every check on a time function.

    Args:
        bound: the problem bound to its model.
        fn: the returned trajectory.
        simulate: the answer is a converged solution: integrate it (locally and open-loop).  An
            unconverged iterate is checked but not simulated, and never passes.

    Returns:
        The :class:`Verification` (see the module docstring for what ``passed`` means).
    """
    notes: list[str] = []
    dense, (q, qd, qdd, tau) = _dense(bound, fn)
    viol = limit_violations(bound, q, qd, qdd, tau)
    for check in dense_checks(bound, dense.t, q):  # the constraint blocks' own (task-space goals, obstacles)
        viol[check.name] = check.violation
        if check.note:
            notes.append(check.note)
    jerk = polynomial_jerk(fn)
    if jerk is not None and np.isfinite(bound.jerk_max).any():
        excess = jerk - bound.jerk_max - LIMIT_RTOL * np.maximum(1.0, bound.jerk_max)
        viol["jerk_max"] = float(max(0.0, np.max(excess)))
    max_viol = max(viol.values()) if viol else 0.0
    per_interval = dense.relative_defect_per_interval()
    rel_defect = float(np.max(per_interval)) if per_interval.size else 0.0
    tol = defect_tolerance(bound)
    final_err = dev = local = None
    local_per: list[float] = []
    if not simulate:
        notes.append("not simulated: the solve did not converge, so this is the last iterate (not a solution)")
    else:
        sims = _simulate(bound, fn, dense)
        if sims.note:
            notes.append(sims.note)
        final_err, dev = sims.final_error, sims.max_deviation
        if sims.local is not None:
            local_per = [float(v) for v in sims.local]
            local = float(np.max(sims.local)) if len(local_per) else 0.0
        notes.append(DRIFT_NOTE)
    failed = [k for k, v in viol.items() if v > 0]
    if failed:
        notes.append("limits exceeded on the dense grid: " + ", ".join(f"{k} by {viol[k]:.3g}" for k in failed))
    if rel_defect > tol:
        worst = int(np.argmax(per_interval))
        notes.append(f"dynamics defect {rel_defect:.3g} of the effort scale exceeds defect_tol = {tol:.3g} "
                     f"(worst on interval {worst} of {len(per_interval)}): refine the mesh (a larger N)")
    return Verification(
        passed=bool(simulate and max_viol <= 0 and rel_defect <= tol),
        final_state_error=final_err, max_state_deviation=dev,
        max_defect=float(np.max(np.abs(dense.residual))) if dense.residual.size else 0.0,
        max_relative_defect=rel_defect, defect_tol=tol, effort_scale=[float(v) for v in dense.scale],
        interval_defects=[float(v) for v in per_interval], max_local_state_error=local,
        interval_state_errors=local_per, breakpoints=[float(v) for v in np.asarray(fn.breakpoints, dtype=float)],
        max_limit_violation=max_viol, limit_violations=viol, dense_points=len(dense.t), notes=notes)


@dataclass
class _Sims:
    final_error: float | None = None
    max_deviation: float | None = None
    local: np.ndarray | None = None
    note: str | None = None
    method: str | None = None  # how the local integration was made


def polynomial_jerk(fn: TimeFunction, per: int = DENSE_PER_INTERVAL) -> np.ndarray | None:
    """Largest |d qdd/dt| per joint of a collocation trajectory, shape (nq,) (``None`` for others).

    Each interval's velocity polynomial is differentiated twice and evaluated at ``per + 1``
    points of its own closed interval, so both one-sided values at every mesh point count.
    """
    poly = getattr(fn, "qd_poly", None)
    if poly is None or not getattr(fn, "second_order", False):
        return None
    c = poly.coeffs  # (N, deg + 1, nq), in local time s
    for _ in range(2):
        c = c[:, 1:, :] * np.arange(1, c.shape[1])[None, :, None]
    if c.shape[1] == 0:
        return np.zeros(c.shape[2])
    s = np.linspace(0.0, 1.0, per + 1)
    vals = np.einsum("sp,npd->nsd", s[:, None] ** np.arange(c.shape[1])[None, :], c)
    h = np.diff(poly.breaks)[:, None, None]
    return np.max(np.abs(vals) / h**2, axis=(0, 1))


# Fixed-step RK4 for the simulations: substeps per dense point start at RK4_SUBSTEPS and double
# (step doubling: the error of the finer result is about |x_2M - x_M| / 15) until that estimate is
# at most SIM_ATOL or SIM_RTOL of the local state error being reported on every interval, at most
# RK4_MAX_SUBSTEPS; past that (a stiff or fast system) the CVODES path at 1e-11 is used instead.
RK4_SUBSTEPS = 1
RK4_MAX_SUBSTEPS = 16
SIM_ATOL = 1e-9
SIM_RTOL = 1e-3


@lru_cache(maxsize=32)
def _interval_rhs(ode: ca.Function, nx: int, nu: int, degree: int) -> ca.Function:
    """One interval's dynamics in local time s in [0, 1]: ``(x (nx), s, p) -> dx/ds = h f(x, u(s))``.

    ``p = [vec(c) (nu * (degree + 1)), h, model parameters]``: the effort is the interval's
    polynomial ``u(s) = sum_k c_k s^k`` and the interval lasts ``h`` seconds, so a simulation
    applies exactly the returned torque profile.
    """
    x, s = ca.SX.sym("x", nx), ca.SX.sym("s")
    c = ca.SX.sym("c", nu, degree + 1)
    h = ca.SX.sym("h")
    p_model = ca.SX.sym("p_model", ode.size1_in(2))
    u = sum(c[:, k] * s**k for k in range(degree + 1))
    return ca.Function("interval_rhs", [x, s, ca.vertcat(ca.vec(c), h, p_model)], [h * ode(x, u, p_model)])


@lru_cache(maxsize=32)
def _rk4_step(ode: ca.Function, nx: int, nu: int, degree: int) -> ca.Function:
    """One RK4 step in local time: ``(x (nx), s, ds, p) -> x(s + ds)``, ``p`` as in :func:`_interval_rhs`."""
    f = _interval_rhs(ode, nx, nu, degree)
    x, s, ds = ca.SX.sym("x", nx), ca.SX.sym("s"), ca.SX.sym("ds")
    p = ca.SX.sym("p", f.size1_in(2))
    k1 = f(x, s, p)
    k2 = f(x + ds / 2 * k1, s + ds / 2, p)
    k3 = f(x + ds / 2 * k2, s + ds / 2, p)
    k4 = f(x + ds * k3, s + ds, p)
    return ca.Function("rk4_step", [x, s, ds, p], [x + ds / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


@lru_cache(maxsize=32)
def _interval_integrator(ode: ca.Function, nx: int, nu: int, degree: int, per: int, substeps: int = 0) -> ca.Function:
    """One interval in local time s in [0, 1]: ``(x0 (nx), p) -> xf (nx, per)``, the state at ``per``
    equally spaced points after the start (the last is the interval's end).

    ``substeps = 0``: CVODES at tolerances 1e-11 (``x0``, ``p`` -> ``xf`` as a CasADi integrator);
    else fixed-step RK4 with ``substeps`` steps per output point.  ``p`` as in :func:`_interval_rhs`.
    """
    if substeps == 0:
        f = _interval_rhs(ode, nx, nu, degree)
        x, s, p = ca.SX.sym("x", nx), ca.SX.sym("s"), ca.SX.sym("p", f.size1_in(2))
        dae = {"x": x, "t": s, "p": p, "ode": f(x, s, p)}
        grid = np.linspace(0.0, 1.0, per + 1)[1:].tolist()
        return ca.integrator("verify_sim", "cvodes", dae, 0.0, grid,
                             {"abstol": 1e-11, "reltol": 1e-11, "max_num_steps": 100000})
    step = _rk4_step(ode, nx, nu, degree)
    m = per * substeps
    x0 = ca.MX.sym("x0", nx)
    p = ca.MX.sym("p", step.size1_in(3))
    s_grid = ca.DM(np.arange(m) / m).T
    X = step.mapaccum("rk4_steps", m)(x0, s_grid, 1.0 / m, ca.repmat(p, 1, m))  # (nx, m)
    return ca.Function("verify_rk4", [x0, p], [X[:, substeps - 1::substeps]], ["x0", "p"], ["xf"])


@lru_cache(maxsize=32)
def _mapped(F: ca.Function, n: int) -> ca.Function:
    """``F`` over n intervals side by side (building a map costs about a call: made once)."""
    return F.map(n)


LIBRARY_FORMAT = 1  # bump when the compiled verification functions change (part of their key)
_libraries: dict[tuple, tuple] = {}  # (model, degree, per) -> (the key parts, the library or None)


def library(model, degree: int, per: int, wait: bool = False) -> dict[str, ca.Function] | None:
    """The compiled verification functions of a structure, or ``None`` (use the in-memory ones).

    One disk-cache entry (:func:`planner.cache.function_library`) per model structure, effort
    degree and dense points per interval: the RK4 interval integrators of every substep count the
    step doubling may use (``verify_rk4_<M>``) and, for a mechanical model, the inverse dynamics
    mapped over ``ROWS_CHUNK`` samples (``verify_id_rows``).  The same functions as in memory, compiled:
    verification of a cached structure then costs milliseconds.  A missing entry is compiled in
    the background (``auto``) or now (``sync``, ``wait``); meanwhile the in-memory functions run.
    """
    from planner.dynamics.models import ROWS_CHUNK

    if cache.mode() == "off":
        return None
    key = (model.name, id(model.functions), degree, per)
    parts, found = _libraries.get(key, (None, None))
    if found is not None:
        return found
    subs = tuple(m for m in (RK4_SUBSTEPS * 2**k for k in range(16)) if m <= RK4_MAX_SUBSTEPS)  # the doubling's
    mech = model.kind == "mechanical"
    names = tuple(f"verify_rk4_{m}" for m in subs) + (("verify_id_rows",) if mech else ())
    if parts is None:
        ode = model.f_ode
        parts = ("verify", str(LIBRARY_FORMAT), ode.serialize(), str((model.nx, model.nu, degree, per, subs)),
                 model.rows_function().serialize() if mech else "", str(ROWS_CHUNK))

    def make() -> list[ca.Function]:
        out = []
        for m in subs:
            F = _interval_integrator(model.f_ode, model.nx, model.nu, degree, per, m)
            x0, p = ca.MX.sym("x0", model.nx), ca.MX.sym("p", F.sparsity_in("p").size1())
            out.append(ca.Function(f"verify_rk4_{m}", [x0, p], [F(x0=x0, p=p)["xf"]], ["x0", "p"], ["xf"]))
        if mech:
            rows = model.rows_function()
            args = [ca.MX.sym(f"a{i}", rows.sparsity_in(i)) for i in range(rows.n_in())]
            out.append(ca.Function("verify_id_rows", args, [rows(*args)]))
        return out

    found = cache.function_library(parts, names, make, wait=wait)
    _libraries[key] = (parts, found)
    return found


def prepare(model, degree: int, intervals: int) -> bool:
    """Compile (or find) the verification library of a structure now; True when it is there.

    Args:
        degree: the effort polynomials' degree (the scheme's collocation points per interval - 1).
        intervals: the mesh's interval count (it sets the dense points per interval).
    """
    return library(model, degree, _per_interval(np.linspace(0.0, 1.0, intervals + 1)), wait=True) is not None


def _library_for(model, fn: TimeFunction) -> dict[str, ca.Function] | None:
    """:func:`library` of a time function's structure (``None`` off, or without usable effort pieces:
    the simulation reports those itself)."""
    pieces = getattr(fn, "tau_pieces", None)
    if pieces is None:
        return None
    try:
        degree = pieces()[1].shape[1] - 1
    except Exception:  # noqa: BLE001 - no library then; _simulate reports why the pieces fail
        return None
    return library(model, degree, _per_interval(np.asarray(fn.breakpoints, dtype=float)))


def _integrator(model, degree: int, per: int, substeps: int) -> ca.Function:
    """The interval integrator of ``substeps`` RK4 steps per dense point: compiled when cached."""
    lib = library(model, degree, per)
    name = f"verify_rk4_{substeps}"
    if lib is not None and name in lib:
        return lib[name]
    return _interval_integrator(model.f_ode, model.nx, model.nu, degree, per, substeps)


def _is_rk4(F: ca.Function) -> bool:
    """True for an RK4 interval integrator, ``(x0, p) -> xf``; a CasADi integrator (CVODES) has more inputs."""
    return F.n_in() == 2


def _open_loop(F: ca.Function, x0: np.ndarray, P: np.ndarray) -> np.ndarray:
    """The interval integrator chained over every interval from ``x0``: states (n * per + 1, nx).

    A loop of calls with bound buffers (about 5 us each beyond the integration), not a CasADi
    ``mapaccum``: that one unrolls n calls into a graph, 7 ms to build for n = 100 in every fresh
    process and again for every new interval count.
    """
    x = np.asarray(x0, dtype=float).copy()
    n = P.shape[1]
    blocks = [x[None, :]]
    if not _is_rk4(F):  # CVODES, rarely used: one ordinary call per interval
        for k in range(n):
            xs = np.array(F(x0=x, p=P[:, k])["xf"]).T  # (per, nx)
            blocks.append(xs)
            x = xs[-1].copy()
        return np.vstack(blocks)
    step = Repeated(F)  # (x0, p) -> xf (nx, per), i.e. inputs (1, nx), (1, n_p) and output (per, nx)
    x_in, p_in, xs = step.inputs[0], step.inputs[1], step.outputs[0]
    Pt = np.ascontiguousarray(P.T)
    x_in[0] = x
    for k in range(n):
        p_in[0] = Pt[k]
        step.evaluate()
        blocks.append(xs.copy())
        x_in[0] = xs[-1]
    return np.vstack(blocks)


@dataclass
class _Local:
    """The local integrations of every interval and how they were made."""

    x: np.ndarray            # (nx, n, per) simulated states
    F: ca.Function           # the interval integrator used
    method: str


def _local(model, P: np.ndarray, starts: np.ndarray, ref: np.ndarray, degree: int, per: int) -> _Local:
    """Integrate every interval from its returned start state, accurate enough for what is measured.

    RK4 with step doubling (see RK4_SUBSTEPS); CVODES when the doubling does not settle.

    Args:
        P: interval parameters, shape (n_p, n); starts: (n, nx); ref: returned states (nx, n, per).
    """
    n = P.shape[1]

    def run(F):
        mapped = _mapped(F, n)
        if _is_rk4(F):
            (xf,) = call(mapped, starts.T, P)  # (nx, n * per)
        else:
            xf = np.array(mapped(x0=starts.T, p=P)["xf"])
        return xf.reshape(model.nx, n, per)

    M = RK4_SUBSTEPS
    F = _integrator(model, degree, per, M)
    coarse = run(F)
    while 2 * M <= RK4_MAX_SUBSTEPS:
        M *= 2
        F = _integrator(model, degree, per, M)
        fine = run(F)
        with np.errstate(invalid="ignore"):
            est = np.max(np.abs(fine - coarse), axis=(0, 2)) / 15.0  # per interval
            err = np.max(np.abs(fine - ref), axis=(0, 2))
        if np.all(np.isfinite(fine)) and np.all(est <= np.maximum(SIM_ATOL, SIM_RTOL * err)):
            return _Local(fine, F, f"RK4, {M} steps per dense point")
        coarse = fine
    F = _interval_integrator(model.f_ode, model.nx, model.nu, degree, per)
    return _Local(run(F), F, "CVODES")


def _simulate(bound: Bound, fn: TimeFunction, dense: _Dense) -> _Sims:
    """Local (per interval, from the returned state) and open-loop (whole horizon) integrations."""
    model = bound.model
    x_ref = dense.x
    pieces = getattr(fn, "tau_pieces", None)
    out = _Sims()
    try:
        if pieces is None:
            sim = _simulate_generic(model, fn, dense.t, x_ref[0])
            out.note = "no local state error: this time function has no effort pieces to integrate per interval"
        else:
            breaks, coeffs = pieces()
            n = len(breaks) - 1
            per = (len(dense.t) - 1) // n
            # one column per interval: vec of its (nu, deg + 1) coefficients, h, the model parameters
            P = np.vstack([coeffs.reshape(n, -1).T, np.diff(breaks)[None, :],
                           np.repeat(np.asarray(model.param_values, dtype=float)[:, None], n, axis=1)])
            starts = x_ref[:-1:per]  # (n, nx): the returned state at each interval's start
            ref = x_ref[1:].reshape(n, per, model.nx).transpose(2, 0, 1)
            local = _local(model, P, starts, ref, coeffs.shape[1] - 1, per)
            out.method = local.method
            out.local = np.max(np.abs(local.x - ref), axis=(0, 2))
            if not np.all(np.isfinite(out.local)):
                out.local = None
                out.note = "local integration failed (non-finite states)"
            sim = _open_loop(local.F, x_ref[0], P)
    except Exception as exc:  # noqa: BLE001 - report, do not crash the solve
        out.note = f"forward simulation failed: {exc}"
        return out
    if sim.shape != x_ref.shape or not np.all(np.isfinite(sim)):
        out.note = "open-loop simulation diverged or stopped early (reported, not judged)"
        return out
    err = np.abs(sim - x_ref)
    out.final_error, out.max_deviation = float(np.max(err[-1])), float(np.max(err))
    return out


def _simulate_generic(model, fn: TimeFunction, t: np.ndarray, x0: np.ndarray) -> np.ndarray:
    from scipy.integrate import solve_ivp  # heavy import, only needed for time functions without pieces

    ode, p = model.f_ode, model.param_values

    def rhs(ti, xi):
        u = fn.evaluate(np.array([ti]))[3][0]
        return np.asarray(ode(xi, u, p), dtype=float).ravel()

    sol = solve_ivp(rhs, (0.0, fn.final_time), x0, method="DOP853", t_eval=t, rtol=1e-10, atol=1e-10)
    if not sol.success:
        raise RuntimeError(sol.message)
    return sol.y.T
