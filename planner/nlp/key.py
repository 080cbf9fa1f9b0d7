"""What makes two problems share one compiled NLP: the :class:`StructureKey` of a bound problem.

The structure is everything that changes the symbolic graph: the model's structure, the scheme,
``N``, the dynamics form, which limit families exist, the constraint blocks and compiled cost
terms, and the solver options.  Everything else (boundary states, limit values, final-time
bounds, cost weights, model parameters, and with ``StructureKey.mesh`` the interval fractions of
a refined mesh) enters as variable bounds, constraint bounds or NLP parameters.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from planner.problem import Bound
from planner.terms.constraints import mesh_dependent, pinning_blocks, structure_extras
from planner.terms.costs import compiled_terms
from planner.transcription import Scheme, get_scheme


GRAPH_STAGES = ("transcription", "terms", "nlp")  # the stages whose code writes an NLP's graph


def _source_digest() -> str:
    """A hash of the code that writes the graph: every module of :data:`GRAPH_STAGES` (the schemes,
    the cost terms and constraint blocks, this stage), found by folder, so that no list of files
    is kept by hand.  The model's dynamics enter a disk entry's name through its serialized
    per-point function (:func:`planner.nlp.builder.entry_of`)."""
    planner_dir = Path(__file__).resolve().parent.parent
    h = hashlib.sha256()
    for stage in GRAPH_STAGES:
        for f in sorted((planner_dir / stage).rglob("*.py")):
            h.update(f.relative_to(planner_dir).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


SOURCE_DIGEST = _source_digest()


@dataclass(frozen=True)
class StructureKey:
    """What makes two problems share one compiled NLP."""

    model: tuple
    scheme: str
    N: int
    dynamics: str
    q_limited: tuple[bool, ...]
    qd_limited: tuple[bool, ...]
    qdd_limited: tuple[bool, ...]
    tau_limited: bool
    solver: str
    options: tuple
    compressed: bool = False  # Hermite–Simpson with the midpoint states eliminated
    extras: tuple = ()  # the constraint blocks used (planner.terms.constraints.structure_extras)
    cost_terms: tuple = ()  # the cost terms compiled into the graph (planner.terms.costs.compiled_terms)
    mesh: bool = False  # the interval fractions are NLP parameters (a refinable, non-uniform mesh)

    def digest(self) -> str:
        """A short stable name of the structure (and of the code that writes its graph)."""
        return hashlib.sha256((repr(self) + SOURCE_DIGEST).encode()).hexdigest()[:16]


QAMD_FROM = 5000  # an NLP of this many variables or more (estimated: variables_per_interval) is ordered by QAMD


def variables_per_interval(bound: Bound, scheme: Scheme) -> int:
    """About how many NLP variables one mesh interval adds: states at the scheme's state points,
    efforts and implicit accelerations at its collocation points."""
    model, tr = bound.model, bound.problem.transcription
    nz = model.nq if model.mechanical and tr.dynamics == "implicit" else 0
    return scheme.new_points_per_interval * model.nx + scheme.n_points * (model.nu + nz)


def solver_options(problem, variables: int = 0) -> tuple[str, dict, tuple]:
    """``(solver name, nlpsol options, the options as a hashable key)`` of an NLP of about
    ``variables`` variables.

    From ``QAMD_FROM`` variables on, MUMPS orders the KKT system by QAMD (the approximate minimum
    degree that detects quasi-dense rows, such as a free final time's column) instead of its
    automatic choice. Measured (docs/engineering/performance.md): the acrobot at N = 800 took 976
    iterations at 147 ms under the automatic choice against 149 at 52 ms, and its 610-interval round
    2.8x less time; the UR5 paid 6-17 % more an iteration there; below, QAMD took 1.23x the
    automatic choice's time on the UR5 and 1.30x on the Panda, so the automatic choice stays.
    """
    s = problem.solver
    if s.name == "fatrop":  # planner.nlp.stagewise: fatrop's own options
        opts = {"tol": s.tol, "max_iter": s.max_iter, "print_level": s.print_level}
        return s.name, opts, tuple(sorted(opts.items()))
    opts = {"ipopt.tol": s.tol, "ipopt.max_iter": s.max_iter, "ipopt.print_level": s.print_level,
            "ipopt.sb": "yes", "print_time": False, "ipopt.linear_solver": "mumps",
            "ipopt.acceptable_tol": max(1e-6, 100 * s.tol), "ipopt.acceptable_iter": 15}
    if variables >= QAMD_FROM:
        opts["ipopt.mumps_pivot_order"] = 6
    # solver.max_wall_time is enforced by the NLP's iteration callback, not compiled in
    return s.name, opts, tuple(sorted((k, v) for k, v in opts.items()))


def structure_key(bound: Bound, scheme: Scheme, mesh: bool = False) -> tuple[StructureKey, dict]:
    """The cache key of a bound problem, and the solver options.

    Args:
        mesh: the interval fractions are NLP parameters (a refinement round on a non-uniform mesh;
            ignored where :func:`uniform_only`); else the uniform mesh's structure, the one a
            fixed-mesh solve and a refinement's first round share.
    """
    pr = bound.problem
    model = bound.model
    solver, opts, opts_key = solver_options(pr, pr.transcription.N * variables_per_interval(bound, scheme))
    dynamics = pr.transcription.dynamics if model.mechanical else "explicit"
    nqd = model.nq if model.mechanical else 0
    key = StructureKey(
        model=model.structure, scheme=scheme.name, N=pr.transcription.N, dynamics=dynamics,
        q_limited=tuple(bool(np.isfinite(a) or np.isfinite(b)) for a, b in zip(bound.q_min, bound.q_max)),
        qd_limited=tuple(bool(np.isfinite(v)) for v in bound.qd_max[:nqd]),
        qdd_limited=tuple(bool(np.isfinite(v)) for v in bound.qdd_max[:nqd]),
        tau_limited=bool(np.isfinite(bound.tau_max).any() or np.isfinite(bound.tau_min).any()),
        solver=solver, options=opts_key,
        compressed=scheme.name == "hermite_simpson" and pr.transcription.variant == "compressed",
        extras=structure_extras(bound, scheme), cost_terms=compiled_terms(pr.cost, model),
        mesh=mesh and uniform_only(bound) is None)
    return key, opts


def uniform_only(bound: Bound) -> str | None:
    """Why a problem's mesh must stay uniform (``None``: it may be refined non-uniformly).

    Every cost term and constraint block takes each interval's length and time from the graph
    (:class:`planner.terms.costs.Totals`), but for the blocks that say their rows assume the uniform
    mesh (:attr:`planner.terms.constraints.ConstraintBlock.uniform_mesh`; none of the shipped ones:
    via-points pin mesh points instead, :func:`mesh_pins`); their problems refine by raising N
    uniformly.
    """
    blocks = mesh_dependent(structure_extras(bound, scheme_of(bound)))
    return f"the {blocks[0]} constraint block assumes a uniform mesh" if blocks else None


def mesh_pins(bound: Bound):
    """The mesh points a refined mesh of a problem must hold, as a rule ``(N, N0) -> [(knot,
    fraction)] | None`` (:attr:`planner.terms.constraints.ConstraintBlock.mesh_pins` of every
    block, with the ends ``(0, 0)`` and ``(N, 1)``, sorted; ``None`` from the rule: two pins
    disagree, or a later knot is not at a later fraction, so the round raises N uniformly), or
    ``None`` when no block pins any."""
    scheme = scheme_of(bound)
    blocks = pinning_blocks(structure_extras(bound, scheme))
    if not blocks:
        return None

    def rule(N: int, N0: int):
        merged: dict[int, float] = {0: 0.0, N: 1.0}
        for block in blocks:
            for knot, frac in block.mesh_pins(bound, scheme, N, N0):
                if knot in merged and abs(merged[knot] - frac) > 1e-12:
                    return None
                merged[knot] = frac
        out = sorted(merged.items())
        if any(f1 <= f0 or k1 <= k0 for (k0, f0), (k1, f1) in zip(out[:-1], out[1:])):
            return None
        return out

    return rule


def scheme_of(bound: Bound) -> Scheme:
    """The collocation scheme a problem asks for."""
    tr = bound.problem.transcription
    return get_scheme(tr.method, tr.degree)


__all__ = ["GRAPH_STAGES", "SOURCE_DIGEST", "StructureKey", "solver_options", "structure_key", "uniform_only", "mesh_pins",
           "scheme_of", "variables_per_interval", "QAMD_FROM"]
