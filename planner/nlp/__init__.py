"""The NLP stage: a collocation problem's nonlinear program, built once per structure and kept.

- :mod:`~planner.nlp.layout`: the decision vector's named blocks and the grid;
- :mod:`~planner.nlp.key`: :class:`StructureKey`, what makes two problems share one NLP;
- :mod:`~planner.nlp.graph`: the symbolic NLP of a structure (SX, or an MX graph of mapped functions);
- :mod:`~planner.nlp.compiled`: the built solver, its deadline callback, the per-process cache;
- :mod:`~planner.nlp.store`: the disk cache's directory, entries and compiler;
- :mod:`~planner.nlp.builder`: :func:`obtain`, load or build or compile, as acados_template does;
- :mod:`~planner.nlp.blas`: the threads of the BLAS under IPOPT's MUMPS (one, set on import).
"""

from planner.nlp import blas
from planner.nlp.compiled import CACHE, CompiledNLP
from planner.nlp.key import StructureKey, structure_key
from planner.nlp.builder import obtain

blas.apply()

__all__ = ["obtain", "CompiledNLP", "StructureKey", "structure_key", "CACHE"]
