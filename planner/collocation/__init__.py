"""Direct collocation: a bound problem -> compiled NLP -> IPOPT -> verified Solution.

The pipeline, one module a step: :mod:`~planner.collocation.setup` (the compiled NLP of the
problem's structure and its bounds), :mod:`~planner.collocation.guess` (where the solve starts),
:mod:`~planner.collocation.attempts` (IPOPT runs and the multi-start),
:mod:`~planner.collocation.readout` (knots and the scheme's polynomials) and
:mod:`~planner.collocation.one_mesh` (the three put together: one solve on one mesh),
:mod:`~planner.collocation.starts` (``solver.starts``: the best of K diverse starts),
:mod:`~planner.collocation.refine` (``transcription.tol``: mesh refinement's rounds, with
:mod:`~planner.collocation.mesh`, :mod:`~planner.collocation.events` and
:mod:`~planner.collocation.degree` making each next mesh) and
:mod:`~planner.collocation.method` (the method's entry).
"""

from planner.collocation.readout import trajectory_from_knots
from planner.collocation.setup import COARSE_MIN_N
from planner.nlp.key import structure_key
from planner.collocation.method import prebuild, solve_collocation
from planner.collocation.one_mesh import rebuild_collocation
from planner.problem.methods import FEATURES, Method, register_method

register_method(Method("collocation", "direct collocation of the optimal-control problem (CasADi + IPOPT)",
                       solve=solve_collocation, rebuild=rebuild_collocation, needs_horizon=True,
                       features=frozenset(FEATURES), transcribes=True, fans_out=True, prebuild=prebuild))

__all__ = ["solve_collocation", "prebuild", "rebuild_collocation", "trajectory_from_knots", "structure_key",
           "COARSE_MIN_N"]
