"""Many problems at once: path expansion, parameter sweeps, and a spawn-context process pool.

A problem file becomes one *task*: its plain problem, or the members of its ``sweep``, solved in
order inside one worker so that each member starts from its neighbour's solution.  Every task
ends with one :class:`Result` per member, whatever happens: an invalid file, a solver failure or
a crashed worker is a failed result with a readable message, never an exception.
"""

from __future__ import annotations

import ctypes
import glob
import json
import logging
import multiprocessing
import os
import sys
import time
import traceback
from contextlib import contextmanager
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable, Iterator, Mapping, Sequence

from planner.errors import CollocateError, ProblemError
from planner.registry import import_plugin
from planner.problem import Problem, load_problem, parse_problem, with_overrides
from planner.results.solution import Solution
from planner.solve import solve as planner_solve

PROBLEM_SUFFIXES = (".toml", ".json")
_NAME_MAX = 200
_log = logging.getLogger(__name__)


# --- solver output ----------------------------------------------------------------------------

def _flush_c_stdio() -> None:
    """Flush the C library's stdio buffers (IPOPT's log waits there when stdout is a pipe)."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library to reach (not a POSIX libc)
        pass


@contextmanager
def solver_output_to_stderr() -> Iterator[None]:
    """Send file descriptor 1 to file descriptor 2 for the duration.

    IPOPT (through CasADi) prints its iteration log on the C-level stdout, which no Python-level
    redirection reaches; with ``solver.print_level`` set it would land inside a Solution JSON
    written to stdout (``collocate solve ... -o -``) or a batch's summary table.  Python's own
    ``sys.stdout`` is flushed first and keeps its file descriptor, so what the CLI prints after
    the solve still goes to stdout.  Without a real file descriptor 1 (an embedding that replaced
    it), nothing changes.
    """
    try:
        sys.stdout.flush()
        saved = os.dup(1)
    except (OSError, ValueError, AttributeError):
        yield
        return
    try:
        os.dup2(2, 1)
        yield
    finally:
        _flush_c_stdio()
        os.dup2(saved, 1)
        os.close(saved)


# --- sweeps -----------------------------------------------------------------------------------

def _compact(value: Any) -> str:
    return json.dumps(value, separators=(",", ":"))


def sweep_members(problem: Problem) -> list[tuple[str, Problem]]:
    """Expand a problem's ``sweep`` into ``(label, problem)`` pairs, in order.

    ``sweep = {"limits.tau_max" = [[4], [6]]}`` gives two problems with ``limits.tau_max`` set to
    ``[4]`` and ``[6]``, labelled ``name[limits.tau_max=[4]]`` and so on (the label also becomes
    the member's ``name``, shortened to ``name#k`` when too long).  Several keys are zipped.

    Args:
        problem: a validated problem; without a sweep the result is ``[(problem.name, problem)]``.

    Returns:
        The members; none of them has a sweep.

    Raises:
        ProblemError: a sweep list is empty, the lists have different lengths (field
            ``sweep.<key>``), or a value is invalid for its field.
    """
    sweep = problem.sweep or {}
    if not sweep:
        return [(problem.name, problem)]
    keys = list(sweep)
    first = keys[0]
    n = len(sweep[first])
    for key in keys:
        if len(sweep[key]) == 0:
            raise ProblemError(f"sweep.{key}", "needs at least one value")
        if len(sweep[key]) != n:
            raise ProblemError(f"sweep.{key}", f"has {len(sweep[key])} values but sweep.{first} has {n}; "
                                               "the lists of a sweep are zipped, so they must have the same length")
    members = []
    for k in range(n):
        overrides = {key: sweep[key][k] for key in keys}
        label = problem.name + "[" + ", ".join(f"{key}={_compact(v)}" for key, v in overrides.items()) + "]"
        if len(label) > _NAME_MAX:
            label = f"{problem.name[:_NAME_MAX - 8]}#{k}"
        member = with_overrides(problem, overrides)
        members.append((label, member.model_copy(update={"name": label})))
    return members


def run_sweep(members: Sequence[tuple[str, Problem]], *, solve: Callable[..., Solution] | None = None,
              on_result: Callable[["Result"], None] | None = None, source: str = "") -> list["Result"]:
    """Solve sweep members in order, each warm-started from the last converged neighbour.

    Args:
        members: from :func:`sweep_members`.
        solve: ``solve(problem, warm_start=...) -> Solution`` (default :func:`planner.solve.solve`).
        on_result: called after each member (progress reporting).
        source: the file the members came from, for reports.

    Returns:
        One :class:`Result` per member, in order; failures included.
    """
    if solve is None:
        solve = planner_solve
    results = []
    previous: Solution | None = None
    for index, (label, problem) in enumerate(members):
        warm = previous is not None
        with solver_output_to_stderr():
            result = solve_one(problem, label=label, source=source, index=index if len(members) > 1 else None,
                               solve=solve, warm_start=previous)
        result.warm_start = warm
        if result.solution is not None and result.solution.ok and result.solution.trajectory is not None:
            previous = result.solution
        results.append(result)
        if on_result is not None:
            on_result(result)
    return results


# --- results ----------------------------------------------------------------------------------

@dataclass
class Result:
    """The outcome of one solve in a batch.

    Attributes:
        name: display name (with the sweep suffix).
        source: the problem file.
        index: position in its sweep (``None`` when the file has no sweep).
        solution: the solution, or ``None`` when the problem never reached the solver.
        error: why it failed before or outside the solver (file, field and reason), else ``""``.
        invalid: the failure is the input's fault (a bad file or field), not the solver's.
        warm_start: started from a neighbour's solution.
        elapsed: wall seconds of this solve, as seen by the worker.
        outputs: files written for it.
    """

    name: str
    source: str = ""
    index: int | None = None
    solution: Solution | None = None
    error: str = ""
    invalid: bool = False
    warm_start: bool = False
    elapsed: float = 0.0
    outputs: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Converged (``optimal`` or ``acceptable``)."""
        return not self.error and self.solution is not None and self.solution.ok

    @property
    def unverified(self) -> bool:
        """Converged, but the answer failed its verification."""
        return self.ok and not self.solution.verification.passed

    @property
    def status(self) -> str:
        """The solution status, or ``invalid`` / ``error`` when there is no solution."""
        if self.solution is not None:
            return self.solution.status.value
        return "invalid" if self.invalid else "error"

    @property
    def reason(self) -> str:
        """One line saying why it failed (empty when it did not)."""
        if self.error:
            return self.error
        if self.solution is not None and not self.solution.ok:
            return f"{self.solution.status.value}: {self.solution.message or 'no message'}"
        return ""

    def summary(self) -> dict[str, Any]:
        """JSON-ready row of the batch report."""
        sol = self.solution
        ver = sol.verification if sol is not None else None
        return {
            "name": self.name, "source": self.source, "index": self.index, "status": self.status, "ok": self.ok,
            "method": sol.method if sol is not None else None,
            "objective": sol.objective if sol is not None else None,
            "final_time": sol.final_time if sol is not None else None,
            "iterations": sol.stats.iterations if sol is not None else None,
            "solve_time": sol.stats.solve_time if sol is not None else None,
            "verification_passed": ver.passed if ver is not None else None,
            "final_state_error": ver.final_state_error if ver is not None else None,
            "warm_start": self.warm_start, "error": self.reason, "outputs": self.outputs,
        }


def describe_error(exc: BaseException, source: str = "") -> str:
    """``file: field: reason`` for a user error, ``file: internal error: ...`` otherwise."""
    if not isinstance(exc, CollocateError):
        return (f"{source}: " if source else "") + f"internal error: {type(exc).__name__}: {exc}"
    text = str(exc)
    if not source:
        return text
    for name in (source, Path(source).name):  # load_problem may already start with the file name
        if text.startswith(f"{name}: "):
            text = text[len(name) + 2:]
    return f"{source}: {text}"


_INPUT_CODES = {"BAD_REQUEST", "UNKNOWN_MODEL", "TOO_LARGE"}


def is_input_error(exc: BaseException) -> bool:
    """True when the input is at fault (a bad file or field), not the solver or the service."""
    return isinstance(exc, CollocateError) and str(getattr(exc, "code", "BAD_REQUEST")) in _INPUT_CODES


def error_result(exc: BaseException, *, name: str, source: str = "", index: int | None = None) -> Result:
    """A failed :class:`Result` for an exception (with a short traceback when it is a bug)."""
    result = Result(name=name, source=source, index=index, error=describe_error(exc, source),
                    invalid=is_input_error(exc))
    if not isinstance(exc, CollocateError):  # a bug: keep where it happened
        result.error += "\n" + traceback.format_exc(limit=4).rstrip()
    return result


def solve_one(problem: Problem | Mapping, *, label: str = "", source: str = "", index: int | None = None,
              solve: Callable[..., Solution] | None = None, warm_start: Solution | None = None) -> Result:
    """Solve one problem, turning every exception into a failed :class:`Result`."""
    if solve is None:
        solve = planner_solve
    started = time.perf_counter()
    name = label or getattr(problem, "name", "") or "problem"
    try:
        problem = parse_problem(problem)
        solution = solve(problem, warm_start=warm_start) if warm_start is not None else solve(problem)
        if solution.spec is None:
            solution = solution.model_copy(update={"spec": problem.model_dump(mode="json")})
        result = Result(name=name, source=source, index=index, solution=solution)
    except Exception as exc:  # noqa: BLE001 - one broken problem must not stop a batch
        result = error_result(exc, name=name, source=source, index=index)
    result.elapsed = time.perf_counter() - started
    _log.info("%s: %s in %.3f s%s", name, result.status, result.elapsed, f" ({result.reason.splitlines()[0]})"
              if result.reason else "")
    return result


# --- problem files ----------------------------------------------------------------------------

@dataclass
class ProblemFile:
    """One problem file: its members to solve in order, or the error that stops it."""

    source: str
    stem: str
    members: list[tuple[str, dict]] = field(default_factory=list)  # (label, problem as JSON data)
    error: str = ""
    invalid: bool = True

    @property
    def size(self) -> int:
        """How many results this file will give."""
        return max(1, len(self.members))


def expand_paths(paths: Iterable[str | Path]) -> tuple[list[Path], list[tuple[str, str]]]:
    """Problem files named by files, directories (their ``*.toml`` and ``*.json``) and globs.

    Returns:
        ``(files, missing)``: existing files in the order given (each once; directories and globs
        sorted), and ``(argument, reason)`` for each argument that matched nothing.
    """
    files: list[Path] = []
    missing: list[tuple[str, str]] = []
    seen: set[Path] = set()

    def add(p: Path) -> None:
        key = p.resolve()
        if key not in seen:
            seen.add(key)
            files.append(p)

    for arg in paths:
        arg = str(arg)
        p = Path(arg)
        if p.is_dir():
            found = sorted(c for c in p.iterdir() if c.is_file() and c.suffix.lower() in PROBLEM_SUFFIXES)
            if not found:
                missing.append((arg, "no *.toml or *.json problem files in this directory"))
            for c in found:
                add(c)
        elif p.is_file():
            add(p)
        elif glob.has_magic(arg):
            found = sorted(Path(m) for m in glob.glob(arg, recursive=True))
            found = [m for m in found if m.is_file() and m.suffix.lower() in PROBLEM_SUFFIXES]
            if not found:
                missing.append((arg, "the pattern matches no problem files"))
            for c in found:
                add(c)
        else:
            missing.append((arg, "no such file or directory"))
    return files, missing


def _unique_stems(files: Sequence[Path]) -> list[str]:
    """Output stems from file stems; clashes get their parent folder, then a counter."""
    stems = [f.stem for f in files]
    counts: dict[str, int] = {}
    for s in stems:
        counts[s] = counts.get(s, 0) + 1
    out, used = [], set()
    for f, s in zip(files, stems):
        stem = s if counts[s] == 1 else f"{f.parent.name}_{s}" if f.parent.name else s
        base, k = stem, 2
        while stem in used:
            stem, k = f"{base}-{k}", k + 1
        used.add(stem)
        out.append(stem)
    return out


def reject_solution_file(path: Path) -> None:
    """Refuse a saved Solution JSON given as a problem, with a message that says so."""
    if path.suffix.lower() != ".json":
        return
    try:
        data = json.loads(path.read_bytes())
    except (OSError, ValueError):
        return  # load_problem reports it
    if isinstance(data, dict) and {"status", "trajectory", "verification"} <= data.keys():
        raise ProblemError(None, "this is a saved Solution, not a problem file")


def load_tasks(files: Sequence[Path]) -> list[ProblemFile]:
    """Read and validate each file and expand its sweep; a broken file becomes a failed task."""
    tasks = []
    for path, stem in zip(files, _unique_stems(files)):
        task = ProblemFile(source=str(path), stem=stem)
        try:
            reject_solution_file(path)
            problem = load_problem(path)
            task.members = [(label, p.model_dump(mode="json")) for label, p in sweep_members(problem)]
        except Exception as exc:  # noqa: BLE001 - reported as this file's failure
            task.error = describe_error(exc, str(path))
            task.invalid = is_input_error(exc)
        tasks.append(task)
    return tasks


def output_stem(task: ProblemFile, result: Result) -> str:
    """File stem of a result: the file's stem, plus ``_k`` for a sweep member (no ``#``: it starts a
    URL fragment and a shell comment)."""
    return task.stem if result.index is None else member_stem(task.stem, result.index)


def member_stem(stem: str, index: int) -> str:
    """The file stem of sweep member ``index``: ``STEM_0``, ``STEM_1``, ..."""
    return f"{stem}_{index}"


def run_task(task: ProblemFile) -> list[Result]:
    """Solve one task (in a worker process): its members in order, warm-starting along a sweep."""
    if task.error:
        return [Result(name=task.stem, source=task.source, error=task.error, invalid=task.invalid)]
    members = []
    for label, data in task.members:
        try:
            members.append((label, parse_problem(data)))
        except CollocateError as exc:
            return [error_result(exc, name=label, source=task.source)]
    return run_sweep(members, source=task.source)


def default_jobs(n_tasks: int) -> int:
    """One worker per core, but no more than there are tasks."""
    return max(1, min(os.cpu_count() or 1, n_tasks))


def import_plugins(names: Sequence[str]) -> None:
    """Import the modules that register custom models (``--plugin``: a module name, or a ``.py``
    file, :func:`planner.registry.import_plugin`), in this process.

    Raises:
        CollocateError: a module cannot be imported (field ``--plugin``).
    """
    for name in names:
        try:
            import_plugin(name)
        except Exception as exc:  # noqa: BLE001 - any failure of a user's module is a usage error
            raise CollocateError("--plugin", f"cannot import {name!r}: {type(exc).__name__}: {exc}") from None


def run_local(tasks: Sequence[ProblemFile], jobs: int, on_done: Callable[[ProblemFile, list[Result]], None], *,
              runner: Callable[[ProblemFile], list[Result]] = run_task, plugins: Sequence[str] = ()) -> list[Result]:
    """Run tasks in a spawn-context process pool; failed files are reported without a worker.

    A worker that dies (a crash in native code, the OOM killer) breaks a
    ``ProcessPoolExecutor`` and with it every task still pending; those tasks are run again,
    each alone in a fresh one-worker pool, so only the task that kills its worker again is
    reported as failed.

    Args:
        tasks: from :func:`load_tasks`.
        jobs: worker processes.
        on_done: called in the parent as each task finishes, with its results.
        runner: the function a worker applies to a task (picklable; tests substitute one).
        plugins: modules every worker imports first (custom models registered from Python).

    Returns:
        All results, in task order.
    """
    by_task: dict[int, list[Result]] = {}
    runnable = [i for i, t in enumerate(tasks) if not t.error]
    for i, task in enumerate(tasks):
        if task.error:
            by_task[i] = run_task(task)
            on_done(task, by_task[i])
    broken = _run_pool(runnable, tasks, jobs, by_task, on_done, runner, plugins)
    for i in broken:  # one at a time, so a second death has exactly one suspect
        if _run_pool([i], tasks, 1, by_task, on_done, runner, plugins):
            by_task[i] = [Result(name=tasks[i].stem, source=tasks[i].source,
                                 error=f"{tasks[i].source}: internal error: the worker process died while "
                                       "solving this problem (a crash in native code, or out of memory)")]
            on_done(tasks[i], by_task[i])
    return [r for i in range(len(tasks)) for r in by_task[i]]


def _run_pool(indices: Sequence[int], tasks: Sequence[ProblemFile], jobs: int, by_task: dict[int, list[Result]],
              on_done: Callable[[ProblemFile, list[Result]], None], runner: Callable[[ProblemFile], list[Result]],
              plugins: Sequence[str] = ()) -> list[int]:
    """Run ``tasks[indices]`` in one pool; returns the indices lost to a broken pool."""
    if not indices:
        return []
    broken: list[int] = []
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(indices))), mp_context=ctx,
                             initializer=import_plugins, initargs=(tuple(plugins),)) as pool:
        pending = {pool.submit(runner, tasks[i]): i for i in indices}
        try:
            while pending:
                done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
                for fut in done:
                    i = pending.pop(fut)
                    try:
                        results = fut.result()
                    except BrokenProcessPool:
                        broken.append(i)
                        continue
                    except Exception as exc:  # noqa: BLE001 - e.g. a result that cannot be unpickled
                        results = [error_result(exc, name=tasks[i].stem, source=tasks[i].source)]
                    by_task[i] = results
                    on_done(tasks[i], results)
        except KeyboardInterrupt:
            pool.shutdown(wait=False, cancel_futures=True)
            raise
    return sorted(broken)


def run_remote(tasks: Sequence[ProblemFile], client: Any, jobs: int, timeout: float | None,
               on_done: Callable[[ProblemFile, list[Result]], None]) -> list[Result]:
    """Send every problem to running service instances (``client.plan(problem, timeout)``).

    Sweep members are independent requests (a remote solve has no warm start), sent ``jobs`` at a
    time from threads; the client spreads them over the instances it discovers.  ``timeout=None``
    keeps the client's default.
    """
    def remote_solve(problem: Problem, **_ignored) -> Solution:
        return client.plan(problem) if timeout is None else client.plan(problem, timeout)

    def plan(task: ProblemFile) -> list[Result]:
        if task.error:
            return run_task(task)
        results = []
        for index, (label, data) in enumerate(task.members):
            problem = parse_problem(data)
            results.append(solve_one(problem, label=label, source=task.source,
                                     index=index if len(task.members) > 1 else None,
                                     solve=remote_solve))
        return results

    by_task: dict[int, list[Result]] = {}
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        futures = {pool.submit(plan, task): i for i, task in enumerate(tasks)}
        pending = set(futures)
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                i = futures[fut]
                by_task[i] = fut.result()
                on_done(tasks[i], by_task[i])
    return [r for i in range(len(tasks)) for r in by_task[i]]


__all__ = ["Result", "ProblemFile", "import_plugins", "solver_output_to_stderr", "member_stem", "reject_solution_file", "sweep_members", "run_sweep", "solve_one", "expand_paths", "load_tasks", "run_task",
           "run_local", "run_remote", "output_stem", "default_jobs", "describe_error", "error_result", "is_input_error"]
