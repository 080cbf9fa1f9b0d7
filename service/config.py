"""Configuration of the planning service: the Zenoh session and the service's own settings.

The embedded default works on a fresh machine with nothing else running: the server is a Zenoh
*peer* listening on ``tcp/127.0.0.1:17447`` (:data:`DEFAULT_ENDPOINT`; not Zenoh's own 7447, which
a router such as ROS 2's ``rmw_zenohd`` takes) with multicast scouting off, and a client is a peer
that listens nowhere and connects to that endpoint.  A server in client mode (``--mode client
--connect ROUTER``: joining an existing router) listens nowhere unless ``--listen`` says so.  Deployments pass a real Zenoh
configuration file (JSON5: routers, TLS, access control); the file is then authoritative and
only the options given explicitly on the command line (``--mode``, ``--listen``, ``--connect``)
override it.  See ``docs/service.md``.
"""

from __future__ import annotations

import errno
import json
import os
import re
import socket
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Sequence

import zenoh

from planner.problem import shipped_problems_dir
from service.limits import GiB, SCHEMA_BOUNDED, RequestLimits, schema_upper_bound
from service.protocol import DEFAULT_PREFIX

DEFAULT_ENDPOINT = "tcp/127.0.0.1:17447"  # 7447 is Zenoh routers' port (rmw_zenohd's too)
Mode = Literal["peer", "client", "router"]
MODES = ("peer", "client", "router")
_INSTANCE_RE = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")
_CHUNK_RE = re.compile(r"^[A-Za-z0-9_.-]+$")
_RESERVED_INSTANCES = {"plan", "models", "problems", "schema", "health", "alive"}


MIN_WORKER_MEMORY = GiB


def parse_size(text: str) -> int:
    """Bytes from ``4G``, ``1500M``, ``512k`` or a plain number of bytes (binary units).

    Raises:
        ValueError: not a size.
    """
    match = re.fullmatch(r"\s*(\d+(?:\.\d+)?)\s*([kKmMgGtT]?)i?[bB]?\s*", str(text))
    if match is None:
        raise ValueError(f"expected a size such as 4G or 1500M, got {text!r}")
    scale = {"": 1, "k": 1024, "m": 1024 ** 2, "g": 1024 ** 3, "t": 1024 ** 4}[match.group(2).lower()]
    return int(float(match.group(1)) * scale)


class ConfigError(ValueError):
    """An invalid service or Zenoh setting (the message names the option)."""


def zenoh_config(*, role: Literal["server", "client"] = "server", mode: Mode | None = None,
                 listen: Sequence[str] | None = None, connect: Sequence[str] | None = None,
                 config_file: str | Path | None = None) -> zenoh.Config:
    """Build the Zenoh configuration of a server or a client.

    Args:
        role: ``server`` (default: peer listening on :data:`DEFAULT_ENDPOINT`; in client mode,
            listening nowhere) or ``client`` (default: peer listening nowhere, connecting to
            :data:`DEFAULT_ENDPOINT`).
        mode: ``peer``, ``client`` or ``router``; ``None`` keeps the default (or the file's).
        listen: endpoints to listen on, e.g. ``["tcp/127.0.0.1:17447"]``; ``None`` keeps the default.
        connect: endpoints to connect to; ``None`` keeps the default.
        config_file: a Zenoh JSON5 configuration file; when given, the embedded defaults are not
            applied and only ``mode``/``listen``/``connect`` given here override the file.

    Returns:
        The :class:`zenoh.Config`.

    Raises:
        ConfigError: unreadable or invalid file, unknown mode, malformed endpoint.
    """
    if mode is not None and mode not in MODES:
        raise ConfigError(f"--mode: expected one of {', '.join(MODES)}, got {mode!r}")
    for option, endpoints in (("--listen", listen), ("--connect", connect)):
        for endpoint in endpoints or ():
            if not isinstance(endpoint, str) or "/" not in endpoint or endpoint.startswith("/"):
                raise ConfigError(f"{option}: expected an endpoint such as tcp/127.0.0.1:17447, got {endpoint!r}")
    if config_file is not None:
        path = Path(config_file)
        if not path.is_file():
            raise ConfigError(f"--config: no such file: {path}")
        try:
            conf = zenoh.Config.from_file(str(path))
        except Exception as exc:  # noqa: BLE001 - zenoh raises its own ZError with the parser's message
            raise ConfigError(f"--config: {path}: {exc}") from None
    else:
        conf = zenoh.Config()
        conf.insert_json5("mode", json.dumps("peer"))
        conf.insert_json5("scouting/multicast/enabled", "false")
        if role == "server":  # a client of a router reaches everything through it: no listener of its own
            conf.insert_json5("listen/endpoints", json.dumps([] if mode == "client" else [DEFAULT_ENDPOINT]))
        else:
            conf.insert_json5("listen/endpoints", json.dumps([]))
            conf.insert_json5("connect/endpoints", json.dumps([DEFAULT_ENDPOINT]))
    try:
        if mode is not None:
            conf.insert_json5("mode", json.dumps(mode))
        if listen is not None:
            conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
        if connect is not None:
            conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    except Exception as exc:  # noqa: BLE001 - zenoh's own ZError for a setting it refuses
        raise ConfigError(f"invalid Zenoh setting: {exc}") from None
    return conf


def endpoints_of(conf: zenoh.Config, key: Literal["listen", "connect"]) -> list[str]:
    """The endpoints a configuration will listen on or connect to (for messages and health)."""
    try:
        value = json.loads(conf.get_json(f"{key}/endpoints"))
    except Exception:  # noqa: BLE001 - informational only
        return []
    if isinstance(value, dict):  # per-mode form {"router": [...], "peer": [...]}
        out: list[str] = []
        for endpoints in value.values():
            out.extend(endpoints or [])
        return out
    return list(value or [])


_RUST_SOURCE = re.compile(r"\s+at \S+\.rs:\d+\.?")
_HOST_PORT = re.compile(r"^(?P<proto>tcp|udp|tls|quic|ws)/(?:\[(?P<v6>[^\]]+)\]|(?P<host>[^:/\[\]]+)):(?P<port>\d+)$")


def zenoh_message(exc: BaseException) -> str:
    """Zenoh's error text without the Rust source locations it appends (``at /.../unicast.rs:338``)."""
    return _RUST_SOURCE.sub("", str(exc)).strip()


def taken_endpoints(endpoints: Sequence[str]) -> list[str]:
    """The ``tcp``/``udp``/``tls``/``quic``/``ws`` endpoints whose address something already listens
    on (a bind probe, released at once), so that a server can refuse them before it starts anything.

    Port 0 and endpoints of other protocols (``unixsock-stream``...) are not probed.
    """
    taken = []
    for endpoint in endpoints:
        match = _HOST_PORT.match(endpoint.split("#", 1)[0].split("?", 1)[0])
        if match is None or int(match["port"]) == 0:
            continue
        kind = socket.SOCK_DGRAM if match["proto"] in ("udp", "quic") else socket.SOCK_STREAM
        try:
            infos = socket.getaddrinfo(match["v6"] or match["host"], int(match["port"]), type=kind)
        except OSError:
            continue  # an unresolvable host: Zenoh says so itself
        for family, socktype, proto, _, address in infos[:1]:
            with socket.socket(family, socktype, proto) as probe:
                probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # what a listener does: TIME_WAIT is free
                try:
                    probe.bind(address)
                except OSError as exc:
                    if exc.errno == errno.EADDRINUSE:
                        taken.append(endpoint)
    return taken


def validate_prefix(prefix: str) -> str:
    """Check a key prefix: one or more ``/``-separated chunks of ``[A-Za-z0-9_.-]``, no wildcards.

    Raises:
        ConfigError: naming ``--prefix``.
    """
    chunks = prefix.split("/") if isinstance(prefix, str) else [""]
    if not prefix or any(not _CHUNK_RE.match(c) for c in chunks):
        raise ConfigError(f"--prefix: expected chunks of letters, digits, '_', '.', '-' separated by '/', "
                          f"got {prefix!r}")
    return prefix


def validate_instance(instance: str) -> str:
    """Check an instance id (one key chunk of 1 to 64 ``[A-Za-z0-9_.-]``, not a reserved key).

    Raises:
        ConfigError: naming ``--instance``.
    """
    if not isinstance(instance, str) or not _INSTANCE_RE.match(instance):
        raise ConfigError(f"--instance: expected 1 to 64 letters, digits, '_', '.', '-', got {instance!r}")
    if instance in _RESERVED_INSTANCES:
        raise ConfigError(f"--instance: {instance!r} is a reserved key name")
    return instance


def default_instance_id() -> str:
    """``<host>-<pid>``, with characters outside ``[A-Za-z0-9_.-]`` replaced by ``_``."""
    host = re.sub(r"[^A-Za-z0-9_.-]", "_", socket.gethostname() or "host")[:40] or "host"
    return f"{host}-{os.getpid()}"


def default_workers() -> int:
    """One worker per usable core."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


def default_problems_dir() -> Path:
    """The shipped ``problems/`` (package data, so an installed wheel serves them too)."""
    return shipped_problems_dir()


def pick_free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that was free a moment ago on ``host`` (for tests, benchmarks and the demo)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


@dataclass
class ServiceConfig:
    """Settings of one service instance (everything but the Zenoh session).

    Attributes:
        prefix: key prefix, default ``collocate/v1``.
        instance: instance id (a key chunk), default ``<host>-<pid>``.
        workers: solver processes, default one per core.
        max_queue: requests that may wait for a worker; beyond ``workers + max_queue`` in flight
            a query is answered ``BUSY``.
        limits: per-request limits.
        drain_timeout: on shutdown, seconds to let running solves finish before erroring them.
        hard_timeout_grace: a solve still running this many seconds after its budget (deadline or
            ``max_solve_time``) has its worker killed and is answered ``TIMEOUT``.
        problems_dir: where the ``problems`` templates come from.
        plugins: modules imported at start-up (in the server and in every worker) to register
            custom models, e.g. with ``planner.dynamics.register_ode_model``.
        prewarm: problem files whose NLPs every worker compiles at start-up, so that the first
            query of those structures only solves.
        startup_timeout: seconds to wait for the workers to come up.
        warm_starts: answers kept for re-plans that name them (``warm_start``, :mod:`service.warm`);
            0 keeps none.
        warm_start_memory: bytes those answers may take together.
        parse_workers: processes that read payloads larger than
            :data:`service.intake.INLINE_PARSE_BYTES` off the scheduler thread (0: the scheduler
            thread reads every payload).
    """

    prefix: str = DEFAULT_PREFIX
    instance: str = field(default_factory=default_instance_id)
    workers: int = field(default_factory=default_workers)
    max_queue: int = 16
    limits: RequestLimits = field(default_factory=RequestLimits)
    drain_timeout: float = 10.0
    hard_timeout_grace: float = 10.0
    problems_dir: Path | None = None
    plugins: tuple[str, ...] = ()
    prewarm: tuple[Path, ...] = ()
    startup_timeout: float = 120.0
    warm_starts: int = 64
    warm_start_memory: int = 64 * 1024 ** 2
    parse_workers: int = 1

    def validate(self) -> "ServiceConfig":
        """Check every setting; return ``self``.

        Raises:
            ConfigError: naming the option.
        """
        validate_prefix(self.prefix)
        validate_instance(self.instance)
        if not isinstance(self.workers, int) or not 1 <= self.workers <= 256:
            raise ConfigError(f"--workers: expected 1 to 256, got {self.workers!r}")
        if not isinstance(self.max_queue, int) or not 0 <= self.max_queue <= 100_000:
            raise ConfigError(f"--max-queue: expected 0 to 100000, got {self.max_queue!r}")
        if isinstance(self.parse_workers, bool) or not isinstance(self.parse_workers, int) or not 0 <= self.parse_workers <= 64:
            raise ConfigError(f"--parse-workers: expected 0 to 64, got {self.parse_workers!r}")
        if isinstance(self.warm_starts, bool) or not isinstance(self.warm_starts, int) or not 0 <= self.warm_starts <= 100_000:
            raise ConfigError(f"--warm-starts: expected 0 to 100000, got {self.warm_starts!r}")
        if (isinstance(self.warm_start_memory, bool) or not isinstance(self.warm_start_memory, int)
                or self.warm_start_memory < 0):
            raise ConfigError(f"--warm-start-memory: expected a size >= 0, got {self.warm_start_memory!r}")
        for name in ("drain_timeout", "hard_timeout_grace", "startup_timeout"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or not value >= 0:
                raise ConfigError(f"--{name.replace('_', '-')}: expected a number >= 0, got {value!r}")
        for name, value in self.limits.to_dict().items():
            if not value > 0:
                raise ConfigError(f"--{name.replace('_', '-')}: expected a number > 0, got {value!r}")
        for name, model, schema_field in SCHEMA_BOUNDED:  # one limit per field: the service's
            bound = schema_upper_bound(model, schema_field)
            value = getattr(self.limits, name)
            if bound is not None and value > bound:
                raise ConfigError(f"--{name.replace('_', '-')}: {value:g} exceeds the schema's own bound of {bound:g}")
        if self.limits.max_worker_memory < MIN_WORKER_MEMORY:
            raise ConfigError(f"--max-worker-memory: at least {MIN_WORKER_MEMORY // GiB} GiB (a worker's libraries "
                              f"alone take ~0.5 GiB of address space), got {self.limits.max_worker_memory}")
        return self

    @property
    def capacity(self) -> int:
        """How many plan requests may be in flight (running or waiting) before ``BUSY``."""
        return self.workers + self.max_queue


__all__ = ["DEFAULT_ENDPOINT", "MODES", "ConfigError", "ServiceConfig", "zenoh_config", "endpoints_of",
           "taken_endpoints", "zenoh_message",
           "validate_prefix", "validate_instance", "parse_size", "default_instance_id", "default_workers", "default_problems_dir",
           "pick_free_port"]
