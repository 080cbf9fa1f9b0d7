"""The commands of ``collocate``: solve, batch, plot, check, problems, schema, models.

Each ``cmd_*`` takes the parsed arguments and returns the exit status; a user error raises
:class:`CliError` with its one-line message and exit code (see :mod:`collocate.cli`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tomllib
from pathlib import Path
from typing import Any, Sequence

from collocate import render
from collocate.batch import (Result, ProblemFile, default_jobs, expand_paths, load_tasks, member_stem, output_stem,
                             reject_solution_file, run_local, run_remote, run_sweep, sweep_members)
from planner.verify.saved import check_saved
from planner.dynamics import model_catalog
from planner.dynamics.urdf import ROBOTS_COMMAND
from planner.errors import CollocateError
from planner.nlp import store
from planner.results.output import TEXT_FORMATS, format_of, read_solution, strip_format, to_text, write_formats
from planner.results.plots import DEFAULT_ANIMATION_SIZE, DEFAULT_PLOT_SIZE, animate_solution, plot_solution
from planner.problem import load_problem, problem_json_schema, shipped_problems_dir
from planner.results.solution import Solution, solution_json_schema
from service.client import PlannerClient

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNAVAILABLE, EXIT_INTERRUPTED, EXIT_BROKEN_PIPE = 0, 1, 2, 3, 130, 141
EXIT_UNVERIFIED = 4  # a converged answer that failed its verification (service.cli.EXIT_UNVERIFIED, the same)
DISCOVERY_SECONDS = 5.0  # --remote: how long to wait for a first service instance


class CliError(Exception):
    """A user error the CLI reports in one line (no traceback) before exiting with ``code``."""

    def __init__(self, message: str, code: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.code = code


def flat_formats(groups: list[list[str]] | None) -> list[str] | None:
    """The formats of repeated ``--format`` flags, each once, in order (``None`` when none given)."""
    if not groups:
        return None
    out: list[str] = []
    for group in groups:
        out.extend(f for f in group if f not in out)
    return out


# --- solve ------------------------------------------------------------------------------------

def _write(solution: Solution, stem: Path, formats: Sequence[str]) -> list[str]:
    return [str(p) for p in write_formats(solution, stem, formats)]


def _solve_targets(args: argparse.Namespace, source: Path) -> tuple[Path | None, list[str]]:
    """The output stem (``None``: JSON to stdout) and formats of ``collocate solve``."""
    formats = flat_formats(args.format)
    if args.out == "-":
        if formats and (len(formats) > 1 or formats[0] not in TEXT_FORMATS):
            raise CliError("--out - writes one text format to stdout (" + ", ".join(TEXT_FORMATS)
                           + "), not --format " + ",".join(formats))
        return None, formats or ["json"]
    if args.out is None:
        return Path(f"{source.stem}.solution"), formats or ["json"]
    out = Path(args.out)
    if strip_format(out) != out:
        return strip_format(out), formats or [format_of(out)]
    return out, formats or ["json"]


def cmd_solve(args: argparse.Namespace) -> int:
    """``collocate solve PROBLEM``."""
    source = Path(args.problem)
    stem, formats = _solve_targets(args, source)
    console = render.make_console(stderr=stem is None)
    try:
        reject_solution_file(source)
        problem = load_problem(source)
        members = sweep_members(problem)
    except CollocateError as exc:
        raise CliError(render.file_error(source, exc)) from None

    def report(result: Result) -> None:
        if len(members) > 1:
            console.print(render.text(f"[{(result.index or 0) + 1}/{len(members)}] ", "dim") + render.text(result.name)
                          + render.text(f"  {result.status}", render.status_style(result.ok)))

    if len(members) > 1:
        console.print(render.text(f"{source}: sweep of {len(members)} problems, each warm-started from the previous one",
                            "dim"))
    results = run_sweep(members, on_result=report, source=str(source))
    if len(results) == 1 and results[0].invalid:
        raise CliError(results[0].error)
    if len(results) == 1 and results[0].solution is None:  # a bug, not the user's fault
        error = results[0].error
        if not args.debug:
            error = error.splitlines()[0] + " (run with --debug for the traceback)"
        raise CliError(error, EXIT_FAILED)
    for result in results:
        if result.solution is None:
            continue
        if stem is None:
            sys.stdout.write(to_text(result.solution, formats[0]).rstrip("\n") + "\n")
            continue
        target = stem if result.index is None else stem.with_name(member_stem(stem.name, result.index))
        try:
            result.outputs = _write(result.solution, target, formats)
        except CollocateError as exc:
            raise CliError(str(exc), EXIT_FAILED) from None
    if len(results) == 1:
        render.solution_summary(results[0], console, results[0].outputs)
    else:
        render.results_table(results, console)
        render.failures(results, console, args.debug)
    render.unverified(results, console, args.allow_unverified, EXIT_UNVERIFIED)
    if any(r.invalid for r in results):
        return EXIT_USAGE
    return _exit_status(results, args.allow_unverified)


def _exit_status(results: Sequence[Result], allow_unverified: bool) -> int:
    """1 when a solve failed, else :data:`EXIT_UNVERIFIED` when an answer failed its verification
    (0 with ``--allow-unverified``), else 0."""
    if not all(r.ok for r in results):
        return EXIT_FAILED
    if not allow_unverified and any(r.unverified for r in results):
        return EXIT_UNVERIFIED
    return EXIT_OK


# --- batch ------------------------------------------------------------------------------------

def _make_client(args: argparse.Namespace):
    """The service client for ``--remote``."""
    kwargs: dict[str, Any] = {}
    if args.connect:
        kwargs["connect"] = list(args.connect)
    if args.prefix:
        kwargs["prefix"] = args.prefix
    try:
        return PlannerClient(**kwargs)
    except (CollocateError, ValueError) as exc:  # service.config.ConfigError is a ValueError
        raise CliError(f"--remote: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - zenoh's own errors: the session could not open
        raise CliError(f"--remote: cannot open a Zenoh session: {type(exc).__name__}: {exc}",
                       EXIT_UNAVAILABLE) from None


def cmd_batch(args: argparse.Namespace) -> int:
    """``collocate batch PATH...``."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)


    formats = flat_formats(args.format) or ["json"]
    if not args.remote and (args.connect or args.prefix or args.timeout):
        raise CliError("--connect, --prefix and --timeout apply to remote solving: add --remote")
    files, missing = expand_paths(args.paths)
    if not files:
        raise CliError("no problem files to solve:\n  " + "\n  ".join(f"{a}: {why}" for a, why in missing))
    out_dir = Path(args.out)
    console, err = render.make_console(), render.make_console(stderr=True)
    tasks = load_tasks(files)
    total = sum(t.size for t in tasks)
    jobs = args.jobs or default_jobs(len(tasks))
    failed = 0
    progress = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TextColumn("[red]failed {task.fields[failed]}"), TimeElapsedColumn(),
                        TextColumn("ETA"), TimeRemainingColumn(), console=err, transient=False)

    def on_done(task: ProblemFile, results: list[Result]) -> None:
        nonlocal failed
        for r in results:
            if r.solution is not None:
                try:
                    r.outputs = _write(r.solution, out_dir / output_stem(task, r), formats)
                except CollocateError as exc:
                    r.error = str(exc)
            failed += not r.ok
            progress.console.print(render.text("  ok    " if r.ok else "  FAIL  ", render.status_style(r.ok))
                                   + render.text(r.name) + render.text(f"  {r.status}", "dim"))
        progress.update(bar, advance=len(results), failed=failed)

    client = _make_client(args) if args.remote else None
    try:
        if client is not None and not client.wait_for_instances(1, DISCOVERY_SECONDS):
            where = ", ".join(args.connect or ["the default endpoint"])
            raise CliError(f"--remote: no planning-service instance found under prefix {client.keys.prefix} "
                           f"through {where} within {DISCOVERY_SECONDS:g} s (is 'collocate serve' running?)",
                           EXIT_UNAVAILABLE)
        where = "remotely" if client is not None else f"with {jobs} worker{'s' if jobs != 1 else ''}"
        with progress:
            bar = progress.add_task(f"solving {total} problem{'s' if total != 1 else ''} {where}", total=total,
                                    failed=0)
            if client is not None:
                results = run_remote(tasks, client, args.jobs or 4, args.timeout, on_done)
            else:
                results = run_local(tasks, jobs, on_done, plugins=args.plugins)
    finally:
        if client is not None:
            client.close()
    results = [Result(name=a, source=a, error=f"{a}: {why}", invalid=True) for a, why in missing] + results
    render.results_table(results, console, title=f"{len(results)} problems, {sum(r.ok for r in results)} solved")
    if results and any(r.outputs for r in results):
        console.print(render.text(f"outputs: {out_dir}/ ({', '.join(formats)})", "dim"))
    render.failures(results, console, args.debug)
    render.unverified(results, console, args.allow_unverified, EXIT_UNVERIFIED)
    if args.report:
        report = {"results": [r.summary() for r in results], "formats": formats, "out": str(out_dir),
                  "failed": sum(not r.ok for r in results), "unverified": sum(r.unverified for r in results)}
        try:
            Path(args.report).parent.mkdir(parents=True, exist_ok=True)
            Path(args.report).write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CliError(f"{args.report}: cannot write: {exc.strerror or exc}", EXIT_FAILED) from None
    return _exit_status(results, args.allow_unverified)


# --- plot and check ---------------------------------------------------------------------------

def _read(path: str) -> Solution:
    try:
        return read_solution(path)
    except CollocateError as exc:
        raise CliError(str(exc)) from None


def cmd_plot(args: argparse.Namespace) -> int:
    """``collocate plot SOLUTION.json``."""
    solution = _read(args.solution)
    source = Path(args.solution)
    out = Path(args.out) if args.out else source.with_suffix(".gif" if args.animate else ".png")
    try:
        if args.animate:
            path = animate_solution(solution, out, fps=args.fps, max_frames=args.max_frames,
                                    size=args.size or DEFAULT_ANIMATION_SIZE)
        else:
            runs = _closed_loop_runs(solution, source) if getattr(args, "closed_loop", False) else ()
            path = plot_solution(solution, out, size=args.size or DEFAULT_PLOT_SIZE, runs=runs)
    except CollocateError as exc:
        raise CliError(f"{source}: {exc}", EXIT_FAILED) from None
    render.make_console().print(render.text(f"wrote {path}"))
    return EXIT_OK


def _closed_loop_runs(solution: Solution, source: Path) -> list:
    """The closed-loop runs of a saved solution's gains, re-simulated (``collocate plot --closed-loop``)."""
    from planner.problem import bind
    from planner.verify.closed_loop import run_traces
    from planner.verify.saved import saved_time_function

    if solution.gains is None or solution.spec is None or solution.trajectory is None:
        raise CliError(f"{source}: --closed-loop needs a solution with feedback gains (solve a problem with a "
                       "[feedback] section)", EXIT_FAILED)
    bound = bind(solution.spec)
    if bound.feedback is None:
        raise CliError(f"{source}: --closed-loop needs the problem's [feedback] section in the solution's spec",
                       EXIT_FAILED)
    try:
        return run_traces(bound, saved_time_function(bound, solution), solution.gains)
    except ValueError as exc:
        raise CliError(f"{source}: the saved gains cannot be simulated: {exc}", EXIT_FAILED) from None


def cmd_check(args: argparse.Namespace) -> int:
    """``collocate check SOLUTION.json``."""
    solution = _read(args.solution)
    try:
        ver = check_saved(solution)
    except CollocateError as exc:
        raise CliError(f"{args.solution}: {exc}", EXIT_FAILED) from None
    console = render.make_console()
    console.print(render.text(f"{solution.problem or args.solution}", "bold") + render.text(f"  ({args.solution})", "dim"))
    render.verification_block(ver, console)
    return EXIT_OK if ver.passed else EXIT_FAILED


# --- listings ---------------------------------------------------------------------------------

def problems_dir() -> Path | None:
    """The shipped problems: ``$COLLOCATE_PROBLEMS``, the package's own (the checkout's ``problems/``,
    or the files an installed wheel holds), or ``problems/`` in the current directory."""
    env = os.environ.get("COLLOCATE_PROBLEMS")
    candidates = [Path(env)] if env else []
    candidates += [shipped_problems_dir(), Path.cwd() / "problems"]
    for c in candidates:
        if c.is_dir():
            return c
    return None


def cmd_problems(args: argparse.Namespace) -> int:
    """``collocate problems``."""
    from rich.table import Table

    folder = Path(args.dir) if args.dir else problems_dir()
    if folder is None or not folder.is_dir():
        raise CliError(f"no problems folder found{f' at {folder}' if folder else ''} "
                       "(set COLLOCATE_PROBLEMS or pass --dir)", EXIT_FAILED)
    if args.path:
        print(folder)
        return EXIT_OK
    files = sorted(folder.glob("*.toml"))
    table = Table(title=f"{len(files)} problems in {folder}", title_justify="left")
    for col in ("file", "model", "method", "description"):
        table.add_column(col, overflow="fold")
    for f in files:
        try:
            data = tomllib.loads(f.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
            table.add_row(render.text(f.name), "-", "-", render.text(f"unreadable: {exc}", "red"))
            continue
        model = data.get("model", {}).get("name", "-") if isinstance(data.get("model"), dict) else "-"
        desc = str(data.get("description", "")).strip().splitlines()
        table.add_row(render.text(f.name), render.text(model), render.text(data.get("method", "collocation")),
                      render.text(desc[0] if desc else ""))
    render.make_console().print(table)
    return EXIT_OK


def cmd_cache(args: argparse.Namespace) -> int:
    """``collocate cache info|clear``: the disk cache of compiled NLPs (:mod:`planner.nlp.store`)."""
    if args.cache_action == "clear":
        print(f"removed {store.clear()} entries from {store.cache_dir()}")
        return 0
    info = store.info()
    running = info.pop("pending")
    bound = info.pop("max_bytes")
    for k, v in info.items():
        print(f"{k}: {v}")
    print(f"max_bytes: {bound if bound is not None else 'none'} ("
          + (f"{bound / 1024 ** 2:.0f} MiB, COLLOCATE_CACHE_MAX; the least recently used entries are deleted first"
             if bound is not None else "unbounded: COLLOCATE_CACHE_MAX=none") + ")")
    print(f"pending: {len(running)} background compile{'s' if len(running) != 1 else ''} running")
    for job in running:
        print(f"  {job['entry']}  {job['what']}  (pid {job['pid']}, {job['seconds']:.0f} s so far)")
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    """``collocate schema``."""
    text = json.dumps(solution_json_schema() if args.solution else problem_json_schema(), indent=2) + "\n"
    if args.out:
        try:
            Path(args.out).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise CliError(f"{args.out}: cannot write: {exc.strerror or exc}", EXIT_FAILED) from None
    else:
        sys.stdout.write(text)
    return EXIT_OK


_OPTION_DOCS = {"actuated": "0-based indices of the actuated joints (default: all); changes the NLP structure"}


def cmd_models(args: argparse.Namespace) -> int:
    """``collocate models [NAME...]``."""
    from rich.table import Table

    families = model_catalog()
    names = args.names or sorted(families)
    unknown = [n for n in names if n not in families]
    if unknown:
        raise CliError(f"unknown model{'s' if len(unknown) > 1 else ''} {', '.join(map(repr, unknown))} "
                       f"(known: {', '.join(sorted(families))})")
    console = render.make_console()
    for name in names:
        fam = families[name]
        table = Table(title=f"{name}  ({fam['kind']}): {fam['description']}", title_justify="left",
                      title_style="bold")
        table.add_column("parameter", no_wrap=True)
        table.add_column("default", justify="right")
        table.add_column("bound")
        table.add_column("meaning", overflow="fold")
        for p in fam["params"]:
            if p.get("list"):
                default = "[" + ", ".join(f"{v:g}" for v in p["default"]) + "]"
                doc = p["doc"] + (" (optional: zeros when left out)" if p["optional"] else "")
            else:
                default, doc = f"{p['default']:g}", p["doc"]
            table.add_row(render.text(p["name"]), render.text(default), render.text(p["bound"]), render.text(doc))
        for opt in fam.get("options", ()):
            table.add_row(render.text(opt), "-", "option", render.text(_OPTION_DOCS.get(opt, "structural option")))
        console.print(table)
        if fam.get("joint_names"):
            console.print(render.text(f"  joints {', '.join(fam['joint_names'])} (actuators are named after the "
                                      "joints they drive)", "dim"))
        if fam["kind"] == "ode":
            console.print(render.text(f"  state {fam['nx']}, inputs {fam['nu']}", "dim"))
        if fam["kind"] == "robot":
            console.print(render.text(_robot_line(fam["robot"]), "dim"))
    return EXIT_OK


def _robot_line(robot: dict) -> str:
    """Where a shipped robot comes from and its URDF limits (``[model] robot = NAME``)."""
    where = f"  URDF {robot['urdf']} ({robot['source']})"
    if not robot.get("installed"):
        return where + f": not installed ({ROBOTS_COMMAND} in the checkout adds it)"

    def values(key: str) -> str:
        return ", ".join("-" if v is None else f"{v:g}" for v in robot[key])

    def ranges() -> str:
        return ", ".join("-" if lo is None or hi is None else f"[{lo:g}, {hi:g}]"
                         for lo, hi in zip(robot["q_min"], robot["q_max"]))

    return (where + f", chain {robot['base']} -> {robot['tip']}; URDF tau_max {values('tau_max')} (N m or N), "
            f"qd_max {values('qd_max')} (rad/s or m/s), q_min..q_max {ranges()} (rad or m; - none)")


__all__ = ["CliError", "EXIT_BROKEN_PIPE", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_UNAVAILABLE", "EXIT_INTERRUPTED",
           "EXIT_UNVERIFIED", "flat_formats",
           "cmd_solve", "cmd_batch", "cmd_plot", "cmd_check", "cmd_problems", "cmd_schema", "cmd_models",
           "problems_dir"]
