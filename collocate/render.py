"""What the ``collocate`` command prints: consoles, one-solve summaries, result tables, failures.

Tables come from ``rich`` (imported lazily, so ``collocate --help`` stays quick), which honours
``NO_COLOR`` and writes plain text to pipes and files.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any, Sequence

from collocate.batch import Result
from planner.errors import CollocateError
from planner.problem.methods import get_method, method_names
from planner.results.solution import Verification

if TYPE_CHECKING:
    from rich.console import Console

# --- consoles and formatting ------------------------------------------------------------------

def make_console(stderr: bool = False) -> "Console":
    """A rich console; pipes and files get plain text, wide enough for the tables.

    A reader that went away (``collocate models | head -1``) raises :class:`BrokenPipeError` to
    the entry point, which exits 141, where rich's own handling would exit 1.
    """
    from rich.console import Console

    class _Console(Console):
        def on_broken_pipe(self) -> None:
            self.quiet = True
            raise BrokenPipeError

    stream = sys.stderr if stderr else sys.stdout
    width = None
    if not stream.isatty() and not os.environ.get("COLUMNS"):
        width = 160
    return _Console(file=stream, width=width, highlight=False, soft_wrap=False)


def text(value: Any, style: str = ""):
    """User-supplied text for rich, never parsed as markup (names contain brackets)."""
    from rich.text import Text

    return Text("" if value is None else str(value), style=style)


def num(value: float | None, spec: str = ".6g", unit: str = "") -> str:
    """``value`` formatted by ``spec`` with ``unit`` appended; ``-`` for a missing number."""
    if value is None:
        return "-"
    return f"{value:{spec}}{unit}"


def status_style(ok: bool) -> str:
    """The rich style of a status: green when converged, red otherwise."""
    return "bold green" if ok else "bold red"


def file_error(path: str | Path, exc: CollocateError) -> str:
    """``path: field: reason``, without repeating a file name the message already starts with."""
    message = str(exc)
    name = Path(path).name
    for prefix in (f"{path}: ", f"{name}: "):
        if message.startswith(prefix):
            message = message[len(prefix):]
    return f"{path}: {message}"


def solution_summary(result: Result, console: "Console", outputs: Sequence[str] = ()) -> None:
    """The one-screen summary of one solve."""
    from rich.table import Table

    sol = result.solution
    head = Table.grid(padding=(0, 1))
    head.add_row(text(result.name, "bold"), text(result.status, status_style(result.ok)),
                 text(f"({result.source})" if result.source else "", "dim"))
    console.print(head)
    if sol is None:
        console.print(text(f"  {result.reason}", "red"))
        return
    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="dim", no_wrap=True)
    grid.add_column()
    spec = sol.spec or {}
    tr = spec.get("transcription") or {}
    how = sol.method
    if sol.method in method_names() and get_method(sol.method).transcribes and tr:
        rounds = sol.stats.rounds
        tol = tr.get("tol")
        refined = (f" -> {rounds[-1].intervals} (refined to tol {tol:.0e})"
                   if rounds and isinstance(tol, (int, float)) else "")
        how += f" ({tr.get('method', '?')}, N = {tr.get('N', '?')}{refined})"
    grid.add_row("message", text(sol.message or "-"))
    grid.add_row("method", text(f"{how}, model {sol.model or (spec.get('model') or {}).get('name', '?')}"))
    objective_error = (f"  (estimated error {sol.stats.objective_error:.1e} of max(1, |J|))"
                       if sol.stats.objective_error is not None else "")
    grid.add_row("objective", num(sol.objective, ".8g") + objective_error)
    grid.add_row("T", num(sol.final_time, ".6g", " s"))
    solver = sol.stats.solver or "-"
    grid.add_row("iterations", num(sol.stats.iterations, "d") + ("" if solver in ("ipopt", "-") else f" ({solver})"))
    grid.add_row("build / solve", f"{sol.stats.build_time:.3f} s / {sol.stats.solve_time:.3f} s"
                 + (" (cached NLP)" if sol.stats.cache_hit else ""))
    for i, r in enumerate(sol.stats.rounds):
        switches = f", switches at {', '.join(f'{t:.4g}' for t in r.switches)} s" if r.switches else ""
        switches += f", junctions at {', '.join(f'{t:.4g}' for t in r.junctions)} s" if r.junctions else ""
        grid.add_row("mesh rounds" if i == 0 else "",
                     f"{i + 1}: {r.intervals} intervals, defect {num(r.max_defect, '.2e')}, objective "
                     f"{num(r.objective, '.8g')}, {r.iterations} iterations, {r.time:.2f} s{switches}")
    if sol.stats.starts:
        listed = ", ".join(("*" if s.chosen else "") + (num(s.objective, ".6g") if s.objective is not None else s.status)
                           + ("" if s.passed else " (not passed)") for s in sol.stats.starts)
        grid.add_row("starts", f"{len(sol.stats.starts)}: {listed}  (* chosen)")
    if result.warm_start:
        grid.add_row("start", "warm (from the previous sweep member)")
    console.print(grid)
    verification_block(sol.verification, console,
                        note="" if sol.ok else "of the last iterate: the solve did not converge")
    for path in outputs:
        console.print(text("  written  ", "dim") + text(path))


def verification_block(ver: Verification, console: "Console", note: str = "") -> None:
    from rich.table import Table

    grid = Table.grid(padding=(0, 2))
    grid.add_column(style="dim", no_wrap=True)
    grid.add_column()
    verdict = text("passed" if ver.passed else "FAILED", status_style(ver.passed))
    if note:
        verdict.append(f"  ({note})", style="dim")
    grid.add_row("verification", verdict)
    if ver.max_relative_defect is not None:
        ok = ver.defect_tol is None or ver.max_relative_defect <= ver.defect_tol
        tol = f" (tol {ver.defect_tol:.0e})" if ver.defect_tol is not None else ""
        grid.add_row("  relative defect", text(f"{ver.max_relative_defect:.3e}{tol}", status_style(ok)))
    grid.add_row("  max defect", num(ver.max_defect, ".3e"))
    grid.add_row("  local state error", num(ver.max_local_state_error, ".3e"))
    grid.add_row("  max limit violation", num(ver.max_limit_violation, ".3e"))
    for name, value in sorted(ver.limit_violations.items()):
        if value:
            grid.add_row(text(f"    {name}"), num(value, ".3e"))
    grid.add_row("  open-loop drift", text(f"{num(ver.final_state_error, '.3e')} (reported, not judged)"))
    grid.add_row("  max state deviation", num(ver.max_state_deviation, ".3e"))
    if ver.dense_points:
        grid.add_row("  dense points", str(ver.dense_points))
    for note in ver.notes:
        grid.add_row("  note", text(note))
    console.print(grid)


def results_table(results: Sequence[Result], console: "Console", title: str | None = None) -> None:
    from rich.table import Table

    sweep = any(r.index is not None for r in results)
    table = Table(title=title, title_justify="left", show_lines=False)
    table.add_column("name", overflow="fold")
    table.add_column("method")
    table.add_column("status")
    table.add_column("objective", justify="right")
    table.add_column("T [s]", justify="right")
    table.add_column("iter", justify="right")
    table.add_column("solve [s]", justify="right")
    table.add_column("final-state err", justify="right")
    table.add_column("verified")
    if sweep:
        table.add_column("start")
    for r in results:
        sol = r.solution
        ver = sol.verification if sol is not None else None
        row = [
            text(r.name),
            text(sol.method if sol is not None else "-"),
            text(r.status, status_style(r.ok)),
            num(sol.objective if sol else None, ".6g"),
            num(sol.final_time if sol else None, ".4g"),
            num(sol.stats.iterations if sol else None, "d"),
            num(sol.stats.solve_time if sol else None, ".3f"),
            num(ver.final_state_error if ver else None, ".2e"),
            text("-" if ver is None or sol is None or not sol.ok else ("yes" if ver.passed else "NO"),
                  "" if ver is None or ver.passed else "yellow"),
        ]
        if sweep:
            row.append(text("-" if r.index is None else "warm" if r.warm_start else "cold"))
        table.add_row(*row)
    console.print(table)


def failures(results: Sequence[Result], console: "Console", debug: bool = False) -> None:
    """List what failed and why (internal errors: one line, the traceback only with ``--debug``)."""
    failed = [r for r in results if not r.ok]
    if not failed:
        return
    console.print(text(f"{len(failed)} of {len(results)} failed:", "bold red"))
    for r in failed:
        reason = r.reason if debug else r.reason.splitlines()[0]
        if r.source and reason.startswith(r.source):
            console.print(text(f"  {reason}"))  # already names the file (and the field)
        else:
            where = f" ({r.source})" if r.source else ""
            console.print(text(f"  {r.name}{where}: ", "bold") + text(reason))


def unverified(results: Sequence[Result], console: "Console", allowed: bool, code: int) -> None:
    """Name each converged answer that failed its verification, with the hint that fixes it
    (:func:`planner.results.hints.unverified_hint`) and what the exit status will be."""
    from planner.results.hints import unverified_hint

    bad = [r for r in results if r.unverified]
    if not bad:
        return
    console.print(text(f"{len(bad)} answer{'s' if len(bad) != 1 else ''} failed verification"
                       + (" (--allow-unverified: exit status 0)" if allowed
                          else f" (exit status {code}; --allow-unverified exits 0)") + ":", "bold yellow"))
    for r in bad:
        console.print(text(f"  {r.name}: ", "bold") + text(f"hint: {unverified_hint(r.solution)}"))


__all__ = ["make_console", "text", "num", "status_style", "file_error", "solution_summary",
           "verification_block", "results_table", "failures", "unverified"]
