"""One collocation solve's fixed parts: the compiled NLP of its structure, its bounds and parameters."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np

from planner.cache import load_or_build, refreshed
from planner.constraints import fill_bounds, mesh_dependent, structure_extras
from planner.costs import check_terms, compiled_terms, cost_terms, parameter_slices, weights
from planner.errors import ProblemError
from planner.nlp import CACHE, CompiledNLP, StructureKey
from planner.problem import Bound, Problem, bind
from planner.transcription import Scheme, get_scheme

# a primal-dual warm start: start at the given point and multipliers, barrier nearly closed
WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_bound_frac": 1e-9,
                "ipopt.warm_start_slack_bound_push": 1e-9, "ipopt.warm_start_slack_bound_frac": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9}
COARSE_MIN_N = 80  # transcription.coarse_start = "auto" solves on N / 4 (>= 10 intervals) first from this N on


def solver_options(problem) -> tuple[str, dict, tuple]:
    """``(solver name, nlpsol options, the options as a hashable key)``."""
    s = problem.solver
    opts = {"ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter, "ipopt.print_level": s.print_level,
            "ipopt.sb": "yes", "print_time": False, "ipopt.linear_solver": "mumps",
            "ipopt.acceptable_tol": max(1e-6, 100 * s.tol), "ipopt.acceptable_iter": 15}
    # solver.max_wall_time is enforced by the NLP's iteration callback, not compiled in
    return s.name, opts, tuple(sorted((k, v) for k, v in opts.items()))


def structure_key(bound: Bound, scheme: Scheme) -> tuple[StructureKey, dict]:
    """The cache key of a bound problem, and the solver options."""
    pr = bound.problem
    model = bound.model
    solver, opts, opts_key = solver_options(pr)
    dynamics = pr.transcription.dynamics if model.kind == "mechanical" else "explicit"
    nqd = model.nq if model.kind == "mechanical" else 0
    key = StructureKey(
        model=model.structure, scheme=scheme.name, N=pr.transcription.N, dynamics=dynamics,
        q_limited=tuple(bool(np.isfinite(a) or np.isfinite(b)) for a, b in zip(bound.q_min, bound.q_max)),
        qd_limited=tuple(bool(np.isfinite(v)) for v in bound.qd_max[:nqd]),
        qdd_limited=tuple(bool(np.isfinite(v)) for v in bound.qdd_max[:nqd]),
        tau_limited=bool(np.isfinite(bound.tau_max).any() or np.isfinite(bound.tau_min).any()),
        solver=solver, options=opts_key,
        compressed=scheme.name == "hermite_simpson" and pr.transcription.variant == "compressed",
        extras=structure_extras(bound, scheme), cost_terms=compiled_terms(pr.cost, model),
        mesh=pr.transcription.tol is not None and uniform_only(bound) is None)
    return key, opts


def uniform_only(bound: Bound) -> str | None:
    """Why a problem's mesh must stay uniform (``None``: it may be refined non-uniformly).

    The constraint blocks that are not pointwise (:attr:`planner.constraints.ConstraintBlock.pointwise`:
    jerk, waypoints, boundary accelerations, custom path rows) and the cost terms flagged
    :attr:`planner.costs.CostTerm.uniform_mesh` (torque rate, jerk, custom) are written in the uniform
    interval ``T / N``; their problems refine by raising N uniformly.
    """
    model = bound.model
    blocks = mesh_dependent(structure_extras(bound, scheme_of(bound)))
    if blocks:
        return f"the {blocks[0]} constraint block assumes a uniform mesh"
    w = weights(bound.problem.cost, model)
    uniform = {term.name for term in cost_terms() if term.uniform_mesh}
    for name, sl in parameter_slices(model).items():
        if name in uniform and np.any(w[sl] != 0):
            return f"the {name} cost term assumes a uniform mesh"
    return None


def scheme_of(bound: Bound) -> Scheme:
    """The collocation scheme a problem asks for."""
    tr = bound.problem.transcription
    return get_scheme(tr.method, tr.degree)


def compiled_nlp(bound: Bound, wait: bool = False) -> tuple[CompiledNLP, bool]:
    """The compiled NLP of a problem's structure, from the caches or built now: ``(nlp, cache hit)``.

    The per-process cache first, then the disk cache (:func:`planner.cache.load_or_build`); an NLP
    solved in memory while its library was compiling is swapped for the library once it exists.

    Args:
        wait: compile a missing disk entry now instead of in the background (prewarm).
    """
    scheme = scheme_of(bound)
    key, opts = structure_key(bound, scheme)
    nlp, hit = CACHE.get(key, lambda: load_or_build(key, bound.model, scheme, opts, wait=wait,
                                                    background=lambda: _compile_elsewhere(bound.problem)))
    if hit and nlp.pending is not None:
        newer = refreshed(nlp, bound.model)
        if newer is not nlp:
            CACHE.put(key, newer)
            nlp = newer
    return nlp, hit


def _compile_elsewhere(problem) -> bool:
    """Start a detached process that compiles this problem's structure into the disk cache.

    It outlives this process; a model registered only in this process's Python is unknown there,
    so its structure is not compiled (the service's prewarm compiles such models in-process).
    """
    env = dict(os.environ, COLLOCATE_COMPILE="sync")
    code = "from planner.collocation.setup import compile_from_stdin; compile_from_stdin()"
    try:
        proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, env=env, start_new_session=True)
        proc.stdin.write(json.dumps(problem.to_data()).encode())
        proc.stdin.close()
    except OSError:
        return False
    return True


def compile_from_stdin() -> None:
    """The detached compile: read a problem's JSON from stdin and compile its structure (no solve)."""
    bound = bind(Problem.model_validate_json(sys.stdin.read()))
    compiled_nlp(bound, wait=True)


def uses_coarse_start(problem) -> bool:
    """True when the solve starts from a solve on N / 4 intervals (``transcription.coarse_start``)."""
    mode = problem.transcription.coarse_start
    return problem.initial_guess is None and (mode == "on" or (mode == "auto" and problem.transcription.N >= COARSE_MIN_N))


def coarse_bound(bound: Bound) -> Bound:
    """The same problem on N / 4 (at least 10) intervals, without a coarse start of its own."""
    pr = bound.problem.model_copy(deep=True)
    pr.transcription.N = max(10, bound.problem.transcription.N // 4)
    pr.transcription.coarse_start = "off"
    return dataclasses.replace(bound, problem=pr)


def check_output(bound: Bound) -> None:
    """Refuse an output rate that would exceed ``output.max_samples`` at the longest horizon."""
    pr = bound.problem
    hz = pr.horizon
    T_max = hz.T if hz.T is not None else hz.T_max
    samples = int(T_max / pr.output.dt) + 2
    if samples > pr.output.max_samples:
        raise ProblemError("output.dt", f"{pr.output.dt} s over up to {T_max} s gives {samples} samples "
                                        f"(output.max_samples = {pr.output.max_samples})")


@dataclass
class Setup:
    """What every solve attempt of one problem shares.

    Attributes:
        bound: the problem bound to its model.
        scheme: its collocation scheme.
        nlp: the compiled NLP of its structure; ``cache_hit`` says whether it was built before.
        T_bounds: ``(T_min, T_max)`` of the final time (equal when fixed).
        weights: cost weights in registry order (planner.costs).
        lo, hi, lbg, ubg: variable and constraint bounds.
        deadline: the ``time.monotonic()`` instant the solve must end by (the build counted).
        mesh: the interval fractions, shape (N,), summing to 1 (``None``: uniform, no mesh parameters).
    """

    bound: Bound
    scheme: Scheme
    nlp: CompiledNLP
    cache_hit: bool
    T_bounds: tuple[float, float]
    weights: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    lbg: np.ndarray
    ubg: np.ndarray
    deadline: float
    mesh: np.ndarray | None = None

    @property
    def params(self) -> np.ndarray:
        """The NLP parameter vector: model parameters, cost weights, then the mesh fractions."""
        return self.params_with(self.weights)

    def params_with(self, weights: np.ndarray) -> np.ndarray:
        """The parameter vector with other cost weights (a relaxation)."""
        mesh = self.mesh if self.mesh is not None else np.zeros(0)
        return np.concatenate([self.bound.model.param_values, weights, mesh])

    @property
    def breaks(self) -> np.ndarray:
        """The mesh points as fractions of the final time, shape (N + 1,), from 0 to 1."""
        N = self.nlp.key.N
        if self.mesh is None:
            return np.linspace(0.0, 1.0, N + 1)
        out = np.concatenate([[0.0], np.cumsum(self.mesh)])
        out[-1] = 1.0
        return out

    def bounds_for(self, T_bounds: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
        """Variable bounds with other final-time bounds."""
        if T_bounds == self.T_bounds:
            return self.lo, self.hi
        lo, hi, _, _ = variable_bounds(self.bound, self.nlp, T_bounds)
        return lo, hi


def make_setup(bound: Bound, deadline_at: float | None = None, mesh: np.ndarray | None = None) -> Setup:
    """Check the problem, get its compiled NLP and fill its bounds.

    Args:
        bound: the problem bound to its model.
        deadline_at: a ``time.monotonic()`` instant (in addition to ``solver.max_wall_time``, which
            counts from now, so the build counts too).
        mesh: interval fractions, shape (transcription.N,), summing to 1, for a structure with mesh
            parameters (default: uniform).
    """
    started_at = time.monotonic()
    pr = bound.problem
    check_terms(bound.model, pr.cost)
    check_output(bound)
    nlp, hit = compiled_nlp(bound)
    hz = pr.horizon
    T_bounds = (hz.T, hz.T) if hz.T is not None else (hz.T_min, hz.T_max)
    budget = pr.solver.max_wall_time
    deadline = started_at + budget if budget is not None else float("inf")
    if deadline_at is not None:
        deadline = min(deadline, deadline_at)
    lo, hi, lbg, ubg = variable_bounds(bound, nlp, T_bounds)
    N = pr.transcription.N
    if nlp.key.mesh:
        mesh = np.full(N, 1.0 / N) if mesh is None else np.asarray(mesh, dtype=float)
        if mesh.shape != (N,) or np.any(mesh <= 0) or abs(mesh.sum() - 1.0) > 1e-9:
            raise ValueError(f"a mesh of {N} intervals needs {N} positive fractions summing to 1")
    elif mesh is not None and not np.allclose(mesh, 1.0 / N, rtol=1e-12, atol=1e-15):
        raise ValueError("this structure has a uniform mesh (transcription.tol is not set)")
    else:
        mesh = None
    return Setup(bound=bound, scheme=nlp.scheme, nlp=nlp, cache_hit=hit, T_bounds=T_bounds,
                 weights=weights(pr.cost, bound.model), lo=lo, hi=hi, lbg=lbg, ubg=ubg, deadline=deadline,
                 mesh=mesh)


def state_box(bound: Bound) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper state bounds ``[q; qd]`` (``q`` only for an ODE model), shape (nx,)."""
    mech = bound.model.kind == "mechanical"
    lo = np.concatenate([bound.q_min, -bound.qd_max if mech else np.zeros(0)])
    hi = np.concatenate([bound.q_max, bound.qd_max if mech else np.zeros(0)])
    return lo, hi


def block_mask(lay, name: str) -> np.ndarray:
    """Boolean mask of a layout block in the flat decision vector."""
    start, (r, c) = lay.blocks[name]
    m = np.zeros(lay.size, dtype=bool)
    m[start:start + r * c] = True
    return m


def variable_bounds(bound: Bound, nlp: CompiledNLP, T_bounds: tuple[float, float]):
    """``(lbx, ubx, lbg, ubg)`` of the NLP for a problem and final-time bounds."""
    model, lay, grid = bound.model, nlp.layout, nlp.grid
    nq, nx = model.nq, model.nx
    x_lo, x_hi = state_box(bound)
    X_lo = np.repeat(x_lo[:, None], grid.M, axis=1)
    X_hi = np.repeat(x_hi[:, None], grid.M, axis=1)
    for col, xb, tol in ((0, bound.x0, np.zeros_like(bound.x0)), (-1, bound.xf, bound.final_tolerance)):
        fixed = ~np.isnan(xb)  # a given entry: exact, or within its goal tolerance (final.q_tolerance)
        X_lo[fixed, col] = np.maximum(xb[fixed] - tol[fixed], x_lo[fixed])
        X_hi[fixed, col] = np.minimum(xb[fixed] + tol[fixed], x_hi[fixed])
    Mf = len(grid.f_grid)
    lo = lay.pack(X=X_lo, U=np.repeat(bound.tau_min[:, None], Mf, axis=1), T=[[T_bounds[0]]])
    hi = lay.pack(X=X_hi, U=np.repeat(bound.tau_max[:, None], Mf, axis=1), T=[[T_bounds[1]]])
    if "Z" in lay.blocks:
        z = block_mask(lay, "Z")
        lo = np.where(z, lay.pack(Z=np.repeat(-bound.qdd_max[:nq, None], Mf, axis=1)), lo)
        hi = np.where(z, lay.pack(Z=np.repeat(bound.qdd_max[:nq, None], Mf, axis=1)), hi)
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
    fill_bounds(bound, nlp, lo, hi, lbg, ubg)  # planner.constraints' blocks
    return lo, hi, lbg, ubg


__all__ = ["Setup", "make_setup", "structure_key", "uniform_only", "solver_options", "scheme_of", "compiled_nlp",
           "coarse_bound", "uses_coarse_start", "variable_bounds", "state_box", "block_mask", "COARSE_MIN_N", "WARM_OPTIONS"]
