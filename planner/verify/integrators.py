"""The interval integrators of verification (fixed-step RK4, CVODES) and their compiled library.

Every interval is integrated in local time from its returned start state, with the returned
effort polynomial applied exactly; :func:`library` keeps the RK4 integrators and the mapped
inverse dynamics of a structure compiled in the disk cache (:mod:`planner.nlp.store`).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from planner.nlp import store
from planner.results.trajectory import TimeFunction
from planner.verify.grid import _per_interval


# Fixed-step RK4 for the simulations: substeps per dense point start at RK4_SUBSTEPS and double
# (step doubling: the error of the finer result is about |x_2M - x_M| / 15) until that estimate is
# at most SIM_ATOL or SIM_RTOL of the local state error being reported on every interval, at most
# RK4_MAX_SUBSTEPS; past that (a stiff or fast system) the CVODES path at 1e-11 is used instead.
RK4_SUBSTEPS = 1


RK4_MAX_SUBSTEPS = 16


@lru_cache(maxsize=32)
def _interval_rhs(ode: ca.Function, nx: int, nu: int, degree: int, loop: tuple[int, int] | None = None) -> ca.Function:
    """One interval's dynamics in local time s in [0, 1]: ``(x (nx), s, p) -> dx/ds = h f(x, u(s))``.

    ``p = [vec(c) (nu * (degree + 1)), h, model parameters]``: the effort is the interval's
    polynomial ``u(s) = sum_k c_k s^k`` and the interval lasts ``h`` seconds, so a simulation
    applies exactly the returned torque profile.

    ``loop = (dx, dk)``: the closed loop of a feedback instead (:mod:`planner.verify.closed_loop`),
    ``u = min(max(u(s) - K(s) (x - x_ref(s)), lo), hi)`` with the state ``x_ref(s)`` and the gain
    ``K(s)`` (row-major, nu x nx) polynomials of degrees ``dx`` and ``dk``; ``p`` continues with
    ``vec(Xc) (nx (dx + 1)), vec(Kc) (nu nx (dk + 1)), lo (nu), hi (nu)`` after the open loop's.
    """
    x, s = ca.SX.sym("x", nx), ca.SX.sym("s")
    c = ca.SX.sym("c", nu, degree + 1)
    h = ca.SX.sym("h")
    p_model = ca.SX.sym("p_model", ode.size1_in(2))
    u = sum(c[:, k] * s**k for k in range(degree + 1))
    p = [ca.vec(c), h, p_model]
    if loop is not None:
        dx, dk = loop
        Xc, Kc = ca.SX.sym("Xc", nx, dx + 1), ca.SX.sym("Kc", nu * nx, dk + 1)
        lo, hi = ca.SX.sym("lo", nu), ca.SX.sym("hi", nu)
        x_ref = sum(Xc[:, k] * s**k for k in range(dx + 1))
        K = ca.reshape(sum(Kc[:, k] * s**k for k in range(dk + 1)), nx, nu).T  # row-major (nu, nx)
        u = ca.fmin(ca.fmax(u - K @ (x - x_ref), lo), hi)
        p += [ca.vec(Xc), ca.vec(Kc), lo, hi]
    return ca.Function("interval_rhs", [x, s, ca.vertcat(*p)], [h * ode(x, u, p_model)])


@lru_cache(maxsize=32)
def _rk4_step(ode: ca.Function, nx: int, nu: int, degree: int, loop: tuple[int, int] | None = None) -> ca.Function:
    """One RK4 step in local time: ``(x (nx), s, ds, p) -> x(s + ds)``, ``p`` as in :func:`_interval_rhs`."""
    f = _interval_rhs(ode, nx, nu, degree, loop)
    x, s, ds = ca.SX.sym("x", nx), ca.SX.sym("s"), ca.SX.sym("ds")
    p = ca.SX.sym("p", f.size1_in(2))
    k1 = f(x, s, p)
    k2 = f(x + ds / 2 * k1, s + ds / 2, p)
    k3 = f(x + ds / 2 * k2, s + ds / 2, p)
    k4 = f(x + ds * k3, s + ds, p)
    return ca.Function("rk4_step", [x, s, ds, p], [x + ds / 6 * (k1 + 2 * k2 + 2 * k3 + k4)])


@lru_cache(maxsize=32)
def _interval_integrator(ode: ca.Function, nx: int, nu: int, degree: int, per: int, substeps: int = 0,
                         loop: tuple[int, int] | None = None) -> ca.Function:
    """One interval in local time s in [0, 1]: ``(x0 (nx), p) -> xf (nx, per)``, the state at ``per``
    equally spaced points after the start (the last is the interval's end).

    ``substeps = 0``: CVODES at tolerances 1e-11 (``x0``, ``p`` -> ``xf`` as a CasADi integrator);
    else fixed-step RK4 with ``substeps`` steps per output point.  ``p`` and ``loop`` as in
    :func:`_interval_rhs`.
    """
    if substeps == 0:
        f = _interval_rhs(ode, nx, nu, degree, loop)
        x, s, p = ca.SX.sym("x", nx), ca.SX.sym("s"), ca.SX.sym("p", f.size1_in(2))
        dae = {"x": x, "t": s, "p": p, "ode": f(x, s, p)}
        grid = np.linspace(0.0, 1.0, per + 1)[1:].tolist()
        return ca.integrator("verify_sim", "cvodes", dae, 0.0, grid,
                             {"abstol": 1e-11, "reltol": 1e-11, "max_num_steps": 100000})
    step = _rk4_step(ode, nx, nu, degree, loop)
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

    One disk-cache entry (:func:`planner.nlp.store.function_library`) per model structure, effort
    degree and dense points per interval: the RK4 interval integrators of every substep count the
    step doubling may use (``verify_rk4_<M>``) and, for a mechanical model, the inverse dynamics
    mapped over ``ROWS_CHUNK`` samples (``verify_id_rows``).  The same functions as in memory, compiled:
    verification of a cached structure then costs milliseconds.  A missing entry is compiled in
    the background (``auto``) or now (``sync``, ``wait``); meanwhile the in-memory functions run.
    """
    from planner.dynamics.models import ROWS_CHUNK

    if store.mode() == "off":
        return None
    key = (model.name, id(model.functions), degree, per)
    parts, found = _libraries.get(key, (None, None))
    if found is not None:
        return found
    subs = tuple(m for m in (RK4_SUBSTEPS * 2**k for k in range(16)) if m <= RK4_MAX_SUBSTEPS)  # the doubling's
    mech = model.mechanical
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

    found = store.function_library(parts, names, make, wait=wait)
    _libraries[key] = (parts, found)
    return found


_closed_libraries: dict[tuple, tuple] = {}  # (ode, dims, loop) -> (the key parts, the library or None)


def closed_loop_integrator(ode: ca.Function, nx: int, nu: int, degree: int, per: int, substeps: int,
                           loop: tuple[int, int]) -> ca.Function:
    """The closed-loop interval integrator (:func:`_interval_integrator` with ``loop``): compiled when cached.

    One disk-cache entry per ODE, sizes, effort and loop degrees and output points: the RK4
    integrators of every substep count the step doubling may use (``closed_rk4_<M>``), compiled
    in the background like :func:`library`'s (``substeps = 0``, CVODES, is never compiled).
    """
    if substeps == 0 or store.mode() == "off":
        return _interval_integrator(ode, nx, nu, degree, per, substeps, loop)
    key = (id(ode), nx, nu, degree, per, loop)
    parts, found = _closed_libraries.get(key, (None, None))
    subs = tuple(m for m in (RK4_SUBSTEPS * 2**k for k in range(16)) if m <= RK4_MAX_SUBSTEPS)
    names = tuple(f"closed_rk4_{m}" for m in subs)
    if found is None:
        if parts is None:
            parts = ("verify-closed-loop", str(LIBRARY_FORMAT), ode.serialize(), str((nx, nu, degree, per, loop, subs)))

        def make() -> list[ca.Function]:
            out = []
            for m in subs:
                F = _interval_integrator(ode, nx, nu, degree, per, m, loop)
                x0, p = ca.MX.sym("x0", nx), ca.MX.sym("p", F.sparsity_in("p").size1())
                out.append(ca.Function(f"closed_rk4_{m}", [x0, p], [F(x0=x0, p=p)["xf"]], ["x0", "p"], ["xf"]))
            return out

        found = store.function_library(parts, names, make)
        _closed_libraries[key] = (parts, found)
    name = f"closed_rk4_{substeps}"
    if found is not None and name in found:
        return found[name]
    return _interval_integrator(ode, nx, nu, degree, per, substeps, loop)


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


__all__ = ["RK4_SUBSTEPS", "RK4_MAX_SUBSTEPS", "LIBRARY_FORMAT", "library", "prepare", "closed_loop_integrator"]
