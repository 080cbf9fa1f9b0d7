"""The ``serve`` and ``query`` subcommands (hooked into ``collocate`` by :func:`register`).

Exit codes of ``query``: 0 an answer with a converged status that passed its verification, 1 an
answer with a failed status (infeasible, max_iterations, timeout, error), 2 an invalid request or
problem file, 3 no instance answered (unavailable, timeout) or the service failed, 4 a converged
answer that failed its verification (0 with ``--allow-unverified``; the ros encoding carries no
verification, so there only the status counts).  ``serve`` returns 0 after a
clean shutdown and 2 when it cannot start.
"""

from __future__ import annotations

import argparse
import json
import logging
import signal
import sys
import threading
from pathlib import Path
from typing import Sequence

import zenoh

from planner.errors import CollocateError
from planner.problem import inline_files, load_problem
from planner.registry import plugin_spec
from planner.results.hints import unverified, unverified_hint
from planner.results.output import format_of, parse_formats, strip_format, suffix_of, write_formats
from service.client import PlannerClient
from service.config import (DEFAULT_ENDPOINT, MODES, ConfigError, ServiceConfig, default_instance_id, default_workers,
                            parse_size, zenoh_config)
from service.protocol import DEFAULT_PREFIX, ENCODINGS, ErrorCode, RequestLimits, ServiceError
from service.ros2 import cli as ros2_cli
from service.server import PlannerServer

_LIMIT_DEFAULTS = RequestLimits()
EXIT_UNVERIFIED = 4  # an answer that failed its verification (collocate.commands.EXIT_UNVERIFIED, the same)


def _size(text: str) -> int:
    try:
        return parse_size(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _add_zenoh_args(p: argparse.ArgumentParser, role: str) -> None:
    g = p.add_argument_group("zenoh")
    g.add_argument("--mode", choices=MODES, default=None,
                   help="Zenoh mode (default: peer)")
    g.add_argument("--listen", action="append", metavar="ENDPOINT", default=None,
                   help=f"endpoint to listen on, repeatable (default: {DEFAULT_ENDPOINT})" if role == "server"
                   else "endpoint to listen on, repeatable (default: none)")
    g.add_argument("--connect", action="append", metavar="ENDPOINT", default=None,
                   help="endpoint to connect to, repeatable" + (f" (default: {DEFAULT_ENDPOINT})" if role == "client"
                                                                else " (default: none)"))
    g.add_argument("--config", dest="zenoh_config", metavar="FILE.json5", default=None,
                   help="Zenoh configuration file (routers, TLS, access control); it replaces the embedded "
                        "defaults, and --mode/--listen/--connect given explicitly override it")
    g.add_argument("--prefix", default=DEFAULT_PREFIX, help=f"key prefix (default: {DEFAULT_PREFIX})")


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``serve`` and ``query`` subcommands to a ``collocate`` argument parser."""
    serve = subparsers.add_parser("serve", help="run the planning service over Zenoh",
                                  description="Serve planning requests over Zenoh (see docs/service.md).")
    _add_zenoh_args(serve, "server")
    s = serve.add_argument_group("service")
    s.add_argument("--instance", default=None, help="instance id (default: <host>-<pid>)")
    s.add_argument("--workers", type=int, default=None, help=f"solver processes (default: one per core, "
                                                                f"{default_workers()} here)")
    s.add_argument("--max-queue", type=int, default=16, help="requests that may wait for a worker (default: 16)")
    s.add_argument("--plugin", action="append", default=[], metavar="MODULE|FILE.py", type=plugin_spec,
                   help="module (by name, from the Python path or the current directory) or .py file imported at "
                        "start-up (server and workers) to register custom models; repeatable")
    s.add_argument("--prewarm", action="append", type=Path, default=[], metavar="PATH",
                   help="problem file, or directory of *.toml, whose NLPs every worker compiles at start-up "
                        "(repeatable)")
    s.add_argument("--problems", type=Path, default=None, metavar="DIR",
                   help="problem files served as templates (default: the repository's problems/)")
    s.add_argument("--drain-timeout", type=float, default=10.0,
                   help="seconds running solves may finish on shutdown (default: 10)")
    s.add_argument("--hard-timeout-grace", type=float, default=10.0, metavar="SECONDS",
                   help="a solve still running this long after its budget (deadline or max solve time) has its "
                        "worker killed and is answered TIMEOUT (default: 10)")
    s.add_argument("--warm-starts", type=int, default=64, metavar="N",
                   help="answers kept so that a later request can start from one by naming its request_id "
                        "(warm_start); 0 keeps none (default: 64)")
    s.add_argument("--warm-start-memory", type=_size, default=64 * 1024 ** 2, metavar="SIZE",
                   help="memory those answers may take together, e.g. 64M (default: 64M)")
    s.add_argument("--log-level", default="INFO", choices=("DEBUG", "INFO", "WARNING", "ERROR"))
    ros2_cli.add_arguments(serve)
    lim = serve.add_argument_group("limits")
    lim.add_argument("--max-payload", type=int, default=_LIMIT_DEFAULTS.max_payload_bytes, metavar="BYTES")
    lim.add_argument("--max-N", dest="max_N", type=int, default=_LIMIT_DEFAULTS.max_N)
    lim.add_argument("--max-knots", type=int, default=_LIMIT_DEFAULTS.max_knots)
    lim.add_argument("--max-horizon", type=float, default=_LIMIT_DEFAULTS.max_horizon, metavar="SECONDS")
    lim.add_argument("--max-samples", type=int, default=_LIMIT_DEFAULTS.max_samples)
    lim.add_argument("--max-solve-time", type=float, default=_LIMIT_DEFAULTS.max_solve_time, metavar="SECONDS",
                     help="cap of solver.max_wall_time and what a request that leaves it out gets; a solve still "
                          "running --hard-timeout-grace after it has its worker killed (default: %(default)g)")
    lim.add_argument("--max-worker-memory", type=_size, default=_LIMIT_DEFAULTS.max_worker_memory, metavar="SIZE",
                     help="address space of each worker process (RLIMIT_AS), e.g. 4G or 1500M; requests estimated "
                          "above it are refused TOO_LARGE before they are built (default: 4G)")
    lim.add_argument("--max-joints", type=int, default=_LIMIT_DEFAULTS.max_joints,
                     help="most joints of a request's model, a URDF's counted in one pass over its text")
    lim.add_argument("--max-obstacles", type=int, default=_LIMIT_DEFAULTS.max_obstacles)
    lim.add_argument("--max-server-memory", type=_size, default=_LIMIT_DEFAULTS.max_server_memory, metavar="SIZE",
                     help="memory the server process may hold for the answers in flight (a fanned-out "
                          "solver.starts query holds every start's result until its gather), e.g. 1G")
    s.add_argument("--parse-workers", type=int, default=1,
                   help="processes that read large payloads off the scheduler thread (default: 1; 0: none)")
    serve.set_defaults(func=run_serve)

    query = subparsers.add_parser(
        "query", help="send a problem (or an information query) to the service",
        description="Solve a problem file on a running `collocate serve` (a URDF file it names is sent as its "
                    "text). Exit status 0 for a converged answer that passed its verification, 1 for a failed "
                    f"solve, 2 for an invalid request or file, 3 when no instance answered, {EXIT_UNVERIFIED} "
                    "for an answer that failed its verification (unless --allow-unverified).")
    query.add_argument("problem", nargs="?", type=Path, help="problem file (.toml or .json)")
    query.add_argument("--out", "-o", type=Path, default=None,
                       help="write the solution here, in the format its suffix names (.json, .csv, .npz, "
                            ".ros.json) unless --format is given (with --info: the information, as JSON)")
    query.add_argument("--format", "-f", action="append", default=None, metavar="FMT",
                       help="format(s) of --out, as for collocate solve: json, csv, npz, ros (a JSON shaped like "
                            "ROS 2 trajectory_msgs/JointTrajectory); repeat or give a comma list")
    query.add_argument("--timeout", type=float, default=120.0, help="seconds, retries included (default: 120)")
    query.add_argument("--encoding", choices=ENCODINGS, default="json",
                       help="reply encoding on the wire (default: json): json or binary (the Solution), ros (only "
                            "the JointTrajectory-shaped trajectory, as a ROS node gets it: no verification, so the "
                            "exit status says only whether the solve converged)")
    query.add_argument("--allow-unverified", action="store_true",
                       help=f"exit 0 for a converged answer that fails its verification (default: {EXIT_UNVERIFIED})")
    query.add_argument("--instance", default=None, help="send to this instance only")
    query.add_argument("--request-id", default=None, help="the request's id (default: a random one)")
    query.add_argument("--warm-start", default=None, metavar="REQUEST_ID",
                       help="start from an earlier answer of the instance that gave it (a re-plan; with "
                            "--instance, that instance), with --warm-token; an answer the instance does not "
                            "hold for this caller is solved cold")
    query.add_argument("--warm-token", default=None, metavar="TOKEN",
                       help="the warm-start token the earlier answer's summary printed (its reply's secret)")
    query.add_argument("--info", choices=("models", "problems", "schema", "health"), default=None,
                       help="print an information key instead of solving")
    _add_zenoh_args(query, "client")
    query.set_defaults(func=run_query)


# --- serve ---------------------------------------------------------------------------------------

def _setup_logging(level: str) -> None:
    root = logging.getLogger()
    if not root.handlers:
        logging.basicConfig(level=level, stream=sys.stderr,
                            format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    else:
        root.setLevel(level)


def _prewarm_files(paths: list[Path]) -> tuple[Path, ...]:
    """Files and directories (their *.toml) given to --prewarm, as files.

    Raises:
        ConfigError: a path that does not exist.
    """
    files: list[Path] = []
    for path in paths:
        if path.is_dir():
            files.extend(sorted(path.glob("*.toml")))
        elif path.is_file():
            files.append(path)
        else:
            raise ConfigError(f"--prewarm {path}: no such file or directory")
    return tuple(files)


def run_serve(args: argparse.Namespace) -> int:
    """``collocate serve``: start, print a ``ready`` line, serve until SIGINT/SIGTERM, shut down."""
    _setup_logging(args.log_level)
    zenoh.try_init_log_from_env()
    try:
        limits = RequestLimits(max_payload_bytes=args.max_payload, max_N=args.max_N, max_knots=args.max_knots,
                               max_horizon=args.max_horizon, max_samples=args.max_samples,
                               max_solve_time=args.max_solve_time, max_worker_memory=args.max_worker_memory,
                               max_joints=args.max_joints, max_obstacles=args.max_obstacles,
                               max_server_memory=args.max_server_memory)
        config = ServiceConfig(prefix=args.prefix, instance=args.instance or default_instance_id(),
                               workers=args.workers if args.workers is not None else default_workers(),
                               max_queue=args.max_queue, limits=limits, drain_timeout=args.drain_timeout,
                               hard_timeout_grace=args.hard_timeout_grace,
                               problems_dir=args.problems, plugins=tuple(args.plugin),
                               prewarm=_prewarm_files(args.prewarm), warm_starts=args.warm_starts,
                               warm_start_memory=args.warm_start_memory, parse_workers=args.parse_workers)
        zconf = zenoh_config(role="server", mode=args.mode, listen=args.listen, connect=args.connect,
                             config_file=args.zenoh_config)
        ros2 = ros2_cli.make_adapter(ros2_cli.options_from_args(args), limits)
        server = PlannerServer(config, zconf, on_answer=ros2.on_answer if ros2 else None)
    except ConfigError as exc:
        print(f"collocate serve: error: {exc}", file=sys.stderr)
        return 2
    stop = threading.Event()

    def on_signal(signum: int, _frame) -> None:
        if stop.is_set():
            server.hurry()  # a second signal: stop waiting for running solves
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            server.start()
            if ros2 is not None:
                ros2.start(server.submit)
        except RuntimeError as exc:
            print(f"collocate serve: error: {exc}", file=sys.stderr)
            server.close(drain=False)
            return 2
        print(f"collocate serve: ready instance={config.instance} prefix={config.prefix} "
              f"listen={','.join(server.listen) or '-'} workers={config.workers}"
              + (f" ros2 {ros2.describe()}" if ros2 is not None else ""), flush=True)
        server.serve_forever(stop)
        if ros2 is not None:
            ros2.stop_admitting()
        server.close()
        print(f"collocate serve: stopped instance={config.instance}", flush=True)
        return 0
    finally:
        server.close(drain=False)
        if ros2 is not None:
            ros2.close()
        for s, handler in previous.items():
            signal.signal(s, handler)


# --- query ---------------------------------------------------------------------------------------

def summarize(result) -> str:
    """A few readable lines about a :class:`~service.client.PlanResult`."""
    sol = result.solution
    warm = result.meta.extra.get("warm_start")
    token = result.meta.extra.get("warm_token")
    lines = [f"{sol.problem or '(problem)'}: {sol.status.value} on instance {result.instance} "
             f"({result.attempts} attempt{'s' if result.attempts != 1 else ''}, "
             f"round trip {result.round_trip_s:.3f} s, solve {result.meta.solve_s:.3f} s)",
             f"  request id {result.request_id}" + (f"; warm start: {warm}" if warm else "")
             + (f"; warm token {token} (re-plan: --warm-start {result.request_id} --warm-token {token})"
                if token else "")]
    if sol.message:
        lines.append(f"  {sol.message}")
    facts = []
    if sol.objective is not None:
        facts.append(f"objective {sol.objective:.6g}")
    if sol.final_time is not None:
        facts.append(f"final time {sol.final_time:.4g} s")
    if sol.stats.iterations is not None:
        facts.append(f"{sol.stats.iterations} iterations")
    if sol.trajectory is not None:
        facts.append(f"{len(sol.trajectory)} samples")
    if facts:
        lines.append("  " + ", ".join(facts))
    lines.append("  " + sol.verification.summary())
    return "\n".join(lines)


def _query_targets(args: argparse.Namespace) -> tuple[Path | None, list[str]]:
    """The output stem and formats of ``collocate query`` (``collocate solve``'s rule: ``--format``,
    else the suffix of ``--out``, else json).

    Raises:
        ValueError: an unknown format, or one the ros encoding cannot give.
    """
    formats = parse_formats(args.format, default="") if args.format else []
    formats = [f for f in formats if f]
    if args.out is None:
        if formats:
            raise ValueError("--format names the formats of --out: give --out too")
        return None, []
    stem = strip_format(args.out)
    formats = formats or [format_of(args.out)]
    if args.encoding == "ros" and formats != ["ros"] and formats != ["json"]:
        raise ValueError(f"--encoding ros replies with the trajectory alone: it can be written as ros (JSON), not "
                         f"{', '.join(formats)}; leave --encoding at json to write {', '.join(formats)}")
    return stem, formats


def _write_reply(result, stem: Path, formats: list[str], encoding: str) -> list[Path]:
    """Write a reply: a Solution in each format, a ros reply as its JSON (``STEM.ros.json``)."""
    if encoding == "ros":
        path = stem.with_name(stem.name + suffix_of("ros"))
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result.solution, indent=1) + "\n")
        return [path]
    return write_formats(result.solution, stem, formats)


def _summarize_ros(result) -> str:
    points = result.solution.get("points") or []
    end = points[-1]["time_from_start"] if points else {"sec": 0, "nanosec": 0}
    status = result.meta.extra.get("status") or "?"
    return (f"(ros reply): {status} on instance {result.instance} ({result.attempts} attempt"
            f"{'s' if result.attempts != 1 else ''}, round trip {result.round_trip_s:.3f} s, solve "
            f"{result.meta.solve_s:.3f} s)\n  request id {result.request_id}\n  {len(points)} points of "
            f"{', '.join(result.solution.get('joint_names') or [])}, final time {end['sec'] + end['nanosec'] * 1e-9:.4g} s"
            "\n  (the ros encoding carries no verification)")


def run_query(args: argparse.Namespace) -> int:
    """``collocate query``: solve a problem file remotely (or print an information key)."""
    if (args.problem is None) == (args.info is None):
        print("collocate query: error: give a problem file or --info (not both)", file=sys.stderr)
        return 2
    stem, formats = None, []
    if args.info is None:
        try:
            stem, formats = _query_targets(args)
        except ValueError as exc:
            print(f"collocate query: error: {exc}", file=sys.stderr)
            return 2
    problem = None
    if args.problem is not None:
        try:
            problem = inline_files(load_problem(args.problem))  # the service reads no files: send the URDF's text
        except CollocateError as exc:
            print(f"collocate query: error: {args.problem}: {exc}", file=sys.stderr)
            return 2
    try:
        client = PlannerClient(args.connect, mode=args.mode, listen=args.listen, config_file=args.zenoh_config,
                               prefix=args.prefix)
    except ConfigError as exc:
        print(f"collocate query: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # noqa: BLE001 - zenoh cannot open (bad endpoint...)
        print(f"collocate query: error: cannot open the Zenoh session: {exc}", file=sys.stderr)
        return 3
    try:
        if args.info is not None:
            data = getattr(client, args.info)(timeout=min(args.timeout, 10.0))
            text = json.dumps(data, indent=2)
            if args.out is not None:
                args.out.parent.mkdir(parents=True, exist_ok=True)
                args.out.write_text(text + "\n")
                print(f"wrote {args.out}")
            else:
                print(text)
            return 0
        result = client.plan_detailed(problem, args.timeout, encoding=args.encoding, instance=args.instance,
                                      request_id=args.request_id, warm_start=args.warm_start,
                                      warm_token=args.warm_token)
    except ServiceError as exc:
        print(f"collocate query: error: {exc.code}: {exc}", file=sys.stderr)
        transient = exc.code in (ErrorCode.UNAVAILABLE.value, ErrorCode.TIMEOUT.value, ErrorCode.BUSY.value,
                                 ErrorCode.INTERNAL.value)
        return 3 if transient else 2
    finally:
        client.close()
    if args.encoding == "ros":
        print(_summarize_ros(result))
    else:
        print(summarize(result))
    if stem is not None:
        try:
            for path in _write_reply(result, stem, formats, args.encoding):
                print(f"wrote {path}")
        except (OSError, CollocateError) as exc:
            print(f"collocate query: error: {exc}", file=sys.stderr)
            return 1
    if args.encoding == "ros":
        return 0 if result.meta.extra.get("status") in ("optimal", "acceptable") else 1
    sol = result.solution
    if not sol.ok:
        return 1
    if unverified(sol):
        print(f"  hint: {unverified_hint(sol)}" + (" (--allow-unverified: exit status 0)" if args.allow_unverified
                                                    else f" (exit status {EXIT_UNVERIFIED}; --allow-unverified "
                                                         "exits 0)"), file=sys.stderr)
        return 0 if args.allow_unverified else EXIT_UNVERIFIED
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m service serve|query ...`` (the same subcommands as ``collocate``)."""
    parser = argparse.ArgumentParser(prog="python -m service", description="collocate planning service")
    sub = parser.add_subparsers(dest="command", required=True)
    register(sub)
    args = parser.parse_args(argv)
    return int(args.func(args))


__all__ = ["register", "run_serve", "run_query", "summarize", "main"]
