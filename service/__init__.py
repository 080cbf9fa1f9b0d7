"""The collocate planning service over Eclipse Zenoh.

Modules: :mod:`service.protocol` (the wire contract), :mod:`service.config` (Zenoh and service
settings), :mod:`service.server` (queryables, admission, worker processes),
:mod:`service.client` (discovery, load spreading, retries), :mod:`service.cli` (``serve`` and
``query``).  Importing this package imports nothing else; use e.g.
``from service.client import PlannerClient``.
"""

__all__ = ["protocol", "config", "server", "client", "cli"]
