"""The ``collocate`` command line: the argument parser and the entry point ``collocate.cli:main``.

Exit status: 0 on success, 1 when a solve (or a check) fails, 2 for a usage error or an invalid
input file (the message names the file and the field), 3 when no service instance answers
(``--remote``, ``collocate query``), 4 when a converged answer fails its verification (``solve``,
``batch``, ``query``; ``--allow-unverified`` exits 0 instead), 130 when interrupted, 141 (128 +
SIGPIPE, as a shell reports a process its pipe closed) when the reader of stdout went away
(``| head``).  The commands live in
:mod:`collocate.commands`, what they print in :mod:`collocate.render`; the service's ``serve``
and ``query`` commands are added by :func:`service.cli.register`.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from typing import Callable, Sequence

import planner
from collocate import commands
from collocate.batch import import_plugins
from planner.errors import CollocateError
from planner.registry import plugin_spec
from planner.results.output import parse_formats
from service.cli import register as register_service_commands

PROG = "collocate"


# --- argument types ---------------------------------------------------------------------------

def _formats_arg(value: str) -> list[str]:
    try:
        return parse_formats(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _positive_int(value: str) -> int:
    try:
        n = int(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value!r}") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {n}")
    return n


def _positive_float(value: str) -> float:
    try:
        x = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value!r}") from None
    if not x > 0 or x == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {value}")
    return x


def _size_arg(value: str) -> tuple[int, int]:
    parts = value.lower().split("x")
    try:
        w, h = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels such as 1200x900, got {value!r}") from None
    if w < 50 or h < 50 or w > 10000 or h > 10000:
        raise argparse.ArgumentTypeError(f"expected a size between 50x50 and 10000x10000 pixels, got {value}")
    return w, h


# --- parser -----------------------------------------------------------------------------------

def _add_format(p: argparse.ArgumentParser, what: str) -> None:
    p.add_argument("--format", "-f", action="append", type=_formats_arg, metavar="FMT",
                   help=f"{what}: json (the Solution), csv, npz, or ros (a JSON shaped like ROS 2 "
                        "trajectory_msgs/JointTrajectory, suffix .ros.json); repeat the flag or give a comma "
                        "list (json,csv,npz) for several")


def _add_allow_unverified(p: argparse.ArgumentParser) -> None:
    p.add_argument("--allow-unverified", action="store_true",
                   help=f"exit 0 for a converged answer that fails its verification (default: exit "
                        f"{commands.EXIT_UNVERIFIED}, with a hint naming transcription.tol)")
    p.add_argument("--strict", action="store_true", help=argparse.SUPPRESS)  # the default now; kept for old scripts


class _Parser(argparse.ArgumentParser):
    """argparse, except that help and usage written to a reader that went away raise
    :class:`BrokenPipeError` (exit 141) where argparse would swallow the error and exit 0."""

    def _print_message(self, message: str, file=None) -> None:
        if message:
            (file or sys.stderr).write(message)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every command, the service's ``serve`` and ``query`` included."""
    parser = _Parser(
        prog=PROG,
        description="Trajectory optimization by direct collocation: solve problem files, batches and "
                    "sweeps, plot and check solutions.",
        epilog="Exit status: 0 success, 1 a solve or check failed, 2 usage error or invalid input, "
               "3 no service instance answered (--remote, query), 4 an answer failed its verification "
               "(solve, batch, query; --allow-unverified gives 0), 130 interrupted, 141 stdout closed "
               "by its reader (| head). "
               "Run 'collocate COMMAND --help' for each command.")
    parser.add_argument("--version", action="version", version=f"{PROG} {planner.__version__}")
    parser.add_argument("--debug", action="store_true", help="show Python tracebacks of internal errors")
    parser.add_argument("--plugin", dest="plugins", action="append", default=[], metavar="MODULE|FILE.py",
                        type=plugin_spec,
                        help="import a module (by name, from the Python path or the current directory) or a .py "
                             "file first, to register custom models (repeatable); every command (and serve's "
                             "workers, batch's workers) sees them")
    parser.add_argument("--verbose", "-v", action="count", default=0,
                        help="log to stderr: -v what each solve did (INFO), -vv everything (DEBUG)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("solve", help="solve one problem file and write its solution",
                       description="Solve one problem file (TOML or JSON), print a summary (status, objective, "
                                   "T, iterations, times, verification) and write the solution. A file with "
                                   "a 'sweep' is solved once per sweep value, each solve warm-started from the "
                                   "previous one. Exit status 0 when every solve converged (optimal or "
                                   "acceptable) and passed its verification, 1 when a solve failed, 2 for an "
                                   f"invalid file, {commands.EXIT_UNVERIFIED} when an answer failed its "
                                   "verification (unless --allow-unverified).")
    p.add_argument("problem", metavar="PROBLEM", help="problem file (.toml or .json)")
    p.add_argument("--out", "-o", metavar="PATH",
                   help="output file; its suffix (.json, .csv, .npz, .ros.json) picks the format unless --format "
                        "is given; '-' writes one text format (json by default, csv or ros) to stdout (default: PROBLEM_STEM.solution.json "
                        "in the current directory; sweep members get _0, _1, ... before the suffix)")
    _add_format(p, "output format")
    _add_allow_unverified(p)
    p.set_defaults(func=commands.cmd_solve)

    p = sub.add_parser("batch", help="solve many problem files in parallel",
                       description="Solve every problem file given (files, directories of *.toml/*.json, "
                                   "glob patterns) in a pool of worker processes, with a progress bar, then "
                                   "print a summary table. A broken file is reported with its error and the "
                                   "rest still solve. A file with a 'sweep' runs in one worker, each member "
                                   "warm-started from the previous. Exit status 1 when any problem failed, "
                                   f"{commands.EXIT_UNVERIFIED} when every solve converged but an answer failed its "
                                   "verification (unless --allow-unverified).")
    p.add_argument("paths", nargs="+", metavar="PATH", help="problem files, directories or glob patterns")
    p.add_argument("--jobs", "-j", type=_positive_int, metavar="K",
                   help="worker processes (default: one per CPU core, at most one per file; "
                        "with --remote: concurrent requests, default 4)")
    p.add_argument("--out", "-o", metavar="DIR", default="out",
                   help="directory for the solutions, one file per problem and format, named after the "
                        "problem file (sweep members: STEM_0, STEM_1, ...) (default: out)")
    _add_format(p, "output formats")
    p.add_argument("--report", metavar="FILE", help="also write the summary as JSON to FILE")
    _add_allow_unverified(p)
    remote = p.add_argument_group("remote solving (through running 'collocate serve' instances)")
    remote.add_argument("--remote", action="store_true",
                        help="send the problems to service instances found through Zenoh instead of "
                             "solving locally")
    remote.add_argument("--connect", action="append", metavar="ENDPOINT",
                        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:17447 (repeatable)")
    remote.add_argument("--prefix", metavar="PREFIX", help="service key prefix (default: the client's, collocate/v1)")
    remote.add_argument("--timeout", type=_positive_float, metavar="S", default=None,
                        help="seconds to wait for each remote solve (default: the client's)")
    p.set_defaults(func=commands.cmd_batch)

    p = sub.add_parser("plot", help="plot or animate a saved solution",
                       description="Plot joint positions, velocities and efforts of a saved Solution JSON "
                                   "against time, with the problem's limits (dashed) and the knots (dots); "
                                   "or, with --animate, draw the mechanism moving into a GIF.")
    p.add_argument("solution", metavar="SOLUTION", help="a Solution JSON file")
    p.add_argument("--out", "-o", metavar="FILE",
                   help="image file (default: SOLUTION with .png, or .gif with --animate)")
    p.add_argument("--animate", action="store_true", help="write an animated GIF of the mechanism instead")
    p.add_argument("--closed-loop", action="store_true",
                   help="also draw the closed-loop runs of the solution's feedback gains (a solve with "
                        "[feedback]), re-simulated from its perturbed starts, dotted beside the nominal")
    p.add_argument("--size", type=_size_arg, metavar="WxH",
                   help="image size in pixels (default: 1200x900 for plots, 640x480 for animations)")
    p.add_argument("--fps", type=_positive_float, default=20.0,
                   help="animation frames per second of trajectory time (default: 20)")
    p.add_argument("--max-frames", type=_positive_int, default=200,
                   help="at most this many animation frames; longer motions play faster (default: 200)")
    p.set_defaults(func=commands.cmd_plot)

    p = sub.add_parser("check", help="re-run the verification of a saved solution",
                       description="Re-run the independent verification (forward simulation, dense limit and "
                                   "defect checks) of a saved Solution JSON and print it. Exit status 1 when "
                                   "it fails.")
    p.add_argument("solution", metavar="SOLUTION", help="a Solution JSON file")
    p.set_defaults(func=commands.cmd_check)

    p = sub.add_parser("problems", help="list the shipped problem files",
                       description="List the shipped problems (problems/*.toml) with their model, method "
                                   "and description.")
    p.add_argument("--dir", metavar="DIR", help="list this folder instead (default: $COLLOCATE_PROBLEMS, or "
                                                "the shipped problems of the installed package, or problems/ in "
                                                "the current directory)")
    p.add_argument("--path", action="store_true",
                   help="print the folder only, e.g. to copy a template: cp \"$(collocate problems --path)/"
                        "acrobot_swingup.toml\" .")
    p.set_defaults(func=commands.cmd_problems)

    p = sub.add_parser("schema", help="print the JSON Schema of a problem (or of a Solution)",
                       description="Print the JSON Schema (draft 2020-12) of a problem: the same for TOML files, "
                                   "JSON queries and Python callers; with --solution, of the Solution a solve "
                                   "writes and the service replies. Both ship in planner/schemas/.")
    p.add_argument("--solution", action="store_true", help="the Solution's schema instead of the problem's")
    p.add_argument("--out", "-o", metavar="FILE", help="write it to FILE instead of stdout")
    p.set_defaults(func=commands.cmd_schema)

    p = sub.add_parser("models", help="list the models and their parameters",
                       description="List the registered models with their parameters, defaults, bounds "
                                   "and meanings.")
    p.add_argument("names", nargs="*", metavar="NAME", help="only these models (default: all)")
    p.set_defaults(func=commands.cmd_models)

    p = sub.add_parser("cache", help="the disk cache of compiled NLPs: info or clear",
                       description="The disk cache of compiled NLPs (docs/performance.md): info shows its "
                                   "directory, entries, size and bound (COLLOCATE_CACHE_MAX, least recently used "
                                   "first) and the background compiles still running; clear deletes the entries.")
    p.add_argument("cache_action", choices=["info", "clear"], help="show the cache, or delete its entries")
    p.set_defaults(func=commands.cmd_cache)

    register_service_commands(sub)
    return parser


def _silence_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's final flush raises nothing more."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError, AttributeError):
        pass


def setup_logging(verbosity: int) -> None:
    """With ``-v``, log the ``planner``, ``service`` and ``collocate`` loggers to stderr (never to
    stdout, which may carry a Solution): INFO with ``-v``, DEBUG with ``-vv``.  Without it nothing
    is configured, and Python prints warnings and errors to stderr as it always does."""
    if verbosity <= 0:
        return
    level = logging.INFO if verbosity == 1 else logging.DEBUG
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
    handler.set_name("collocate-cli")
    for name in ("planner", "service", "collocate"):
        logger = logging.getLogger(name)
        for old in [h for h in logger.handlers if h.get_name() == "collocate-cli"]:  # main() run again
            logger.removeHandler(old)
        logger.setLevel(level)
        logger.addHandler(handler)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    Args:
        argv: arguments without the program name (default: ``sys.argv[1:]``).
    """
    parser = build_parser()
    try:
        try:
            args = parser.parse_args(argv)
        except SystemExit:  # --help, --version, a usage error: what argparse printed must reach its reader
            sys.stdout.flush()
            raise
    except BrokenPipeError:  # ... which went away
        _silence_stdout()
        return commands.EXIT_BROKEN_PIPE
    setup_logging(args.verbose)
    if hasattr(args, "plugin"):  # serve has its own --plugin: its workers import both
        args.plugin = list(args.plugins) + [p for p in args.plugin if p not in args.plugins]
    func: Callable[[argparse.Namespace], int | None] = args.func
    try:
        import_plugins(args.plugins)
        code = func(args)
        sys.stdout.flush()  # a reader gone away shows here, not as an ignored error at exit
    except commands.CliError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return exc.code
    except CollocateError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return commands.EXIT_USAGE
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return commands.EXIT_INTERRUPTED
    except BrokenPipeError:  # the reader went away (``| head``): not a failed solve
        _silence_stdout()
        return commands.EXIT_BROKEN_PIPE
    except Exception as exc:  # noqa: BLE001 - a bug: say so plainly, trace only on request
        if args.debug or os.environ.get("COLLOCATE_DEBUG"):
            traceback.print_exc()
        print(f"{PROG}: internal error: {type(exc).__name__}: {exc} (run with --debug for the traceback)",
              file=sys.stderr)
        return commands.EXIT_FAILED
    return commands.EXIT_OK if code is None else int(code)


if __name__ == "__main__":
    sys.exit(main())
