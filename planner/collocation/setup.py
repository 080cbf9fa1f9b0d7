"""One collocation solve's fixed parts: the compiled NLP of its structure, its bounds and parameters."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np

from planner.nlp.builder import obtain
from planner.terms.constraints import fill_bounds
from planner.terms.costs import check_terms, weights
from planner.errors import ProblemError
from planner.nlp.compiled import CompiledNLP
from planner.problem import Bound
from planner.transcription import Scheme

# a primal-dual warm start: start at the given point and multipliers, barrier nearly closed
WARM_OPTIONS = {"ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-6,
                "ipopt.warm_start_bound_push": 1e-9, "ipopt.warm_start_bound_frac": 1e-9,
                "ipopt.warm_start_slack_bound_push": 1e-9, "ipopt.warm_start_slack_bound_frac": 1e-9,
                "ipopt.warm_start_mult_bound_push": 1e-9}
COARSE_MIN_N = 80  # transcription.coarse_start = "auto" solves on N / 4 (>= 10 intervals) first from this N on


def uses_coarse_start(problem) -> bool:
    """True when the solve starts from a solve on N / 4 intervals (``transcription.coarse_start``)."""
    mode = problem.transcription.coarse_start
    given = problem.initial_guess is not None and problem.initial_guess.has_trajectory
    return not given and (mode == "on" or (mode == "auto" and problem.transcription.N >= COARSE_MIN_N))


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
        weights: cost weights in registry order (planner.terms.costs).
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
    nlp, hit = obtain(bound, mesh=mesh is not None)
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
        raise ValueError("this structure has a uniform mesh (transcription.tol is off)")
    else:
        mesh = None
    return Setup(bound=bound, scheme=nlp.scheme, nlp=nlp, cache_hit=hit, T_bounds=T_bounds,
                 weights=weights(pr.cost, bound.model), lo=lo, hi=hi, lbg=lbg, ubg=ubg, deadline=deadline,
                 mesh=mesh)


def state_box(bound: Bound) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper state bounds ``[q; qd]`` (``q`` only for an ODE model), shape (nx,)."""
    mech = bound.model.mechanical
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
    fill_bounds(bound, nlp, lo, hi, lbg, ubg)  # planner.terms.constraints' blocks
    return lo, hi, lbg, ubg


__all__ = ["Setup", "make_setup", "coarse_bound", "uses_coarse_start", "variable_bounds", "state_box", "block_mask", "COARSE_MIN_N", "WARM_OPTIONS"]
