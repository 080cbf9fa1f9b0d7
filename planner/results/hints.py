"""What to do about an answer that failed its own verification: the one-line hint the CLI prints.

A converged solve whose trajectory fails :mod:`planner.verify` (a dynamics defect above the
tolerance between the collocation points, a limit exceeded on the dense grid) is an answer not
to be trusted as is; the fix is nearly always the mesh: ``transcription.tol`` refines it until
the defect is within the verification's tolerance, and when refinement ran but stopped early,
the limit that stopped it (``stats.stopped_by``: ``transcription.max_rounds``,
``transcription.max_intervals``, ``solver.max_wall_time``) is the one to raise.
"""

from __future__ import annotations

from planner.problem.methods import get_method, method_names
from planner.results.solution import Solution

REFINEMENT_LIMITS = ("transcription.max_rounds", "transcription.max_intervals", "solver.max_wall_time")


def unverified(solution: Solution) -> bool:
    """True for a converged answer that failed its verification."""
    return solution.ok and not solution.verification.passed


def _transcribes(solution: Solution) -> bool:
    return solution.method in method_names() and get_method(solution.method).transcribes


def unverified_hint(solution: Solution) -> str | None:
    """One line: what failed in the verification and which field fixes it (``None`` when it passed
    or the solve did not converge).

    Names ``transcription.tol`` for a transcribed answer and, when mesh refinement stopped before
    its tolerance, the limit that stopped it (``stats.stopped_by`` where the Solution carries it).
    """
    if not unverified(solution):
        return None
    ver = solution.verification
    failed = []
    if ver.max_relative_defect is not None and ver.defect_tol is not None and ver.max_relative_defect > ver.defect_tol:
        failed.append(f"relative dynamics defect {ver.max_relative_defect:.2e} > {ver.defect_tol:.0e}")
    exceeded = sorted(k for k, v in ver.limit_violations.items() if v > 0)
    if exceeded:
        failed.append(f"limits exceeded between the knots: {', '.join(exceeded)}")
    what = "; ".join(failed) or "see the verification notes"
    tol = ((solution.spec or {}).get("transcription") or {}).get("tol")
    refining = isinstance(tol, (int, float)) and not isinstance(tol, bool) and tol > 0
    stopped = getattr(solution.stats, "stopped_by", None)  # on Solutions whose refinement records it
    if stopped is None:  # else the verification note that says why the refinement stopped
        stopped = next((limit for note in ver.notes if note.startswith("mesh refinement stopped")
                        for limit in REFINEMENT_LIMITS if limit in note), None)
    if not _transcribes(solution):
        how = f"the {solution.method} answer does not hold; see the notes"
    elif stopped in REFINEMENT_LIMITS:
        how = (f"mesh refinement stopped at {stopped} before transcription.tol = {tol:g} was met: raise {stopped} "
               "(or loosen transcription.tol)" if refining else
               f"mesh refinement stopped at {stopped}: raise it (or loosen transcription.tol)")
    elif stopped == "status":
        how = ("a mesh-refinement round did not converge and the previous one was kept: try another "
               "transcription.N or solver.starts, or loosen transcription.tol")
    elif refining:
        how = (f"mesh refinement to transcription.tol = {tol:g} ended without meeting it: tighten transcription.tol "
               "or raise transcription.N")
    else:
        how = ("the mesh is fixed: set transcription.tol (e.g. 1e-3) to refine it until the defect is within the "
               "verification's tolerance")
    return f"{what}: {how}"


__all__ = ["REFINEMENT_LIMITS", "unverified", "unverified_hint"]
