"""Re-plans: the answers an instance keeps so that a later request can start from one of them.

A controller that re-plans from where its robot now is asks for nearly the same problem again.
Started from the previous answer's primal-dual point (``planner.solve(..., warm_start=)``), the
solver needs a handful of iterations instead of a cold solve.  Over the service, a request names
the answer to start from by its ``request_id`` (the envelope key ``warm_start``); the instance
that gave that answer keeps its warm point (:meth:`planner.results.solution.Solution.warm_point`:
knots, multipliers, mesh rounds) in a :class:`WarmStore`.

The store is bounded twice, by entries and by bytes (``--warm-starts``, ``--warm-start-memory``),
and forgets the least recently used entry first; an entry larger than the whole byte budget is
not kept.  A request whose ``warm_start`` this instance does not hold (never answered here, not
converged, or forgotten) is solved cold and its reply says so (``extra["warm_start"]``): a warm
start only ever changes how fast the answer comes, never whether it comes.
"""

from __future__ import annotations

import pickle
import threading
from collections import OrderedDict

from planner.results.solution import Solution

USED = "used"  # extra["warm_start"] of a reply: the named answer started the solve
UNKNOWN = "unknown"  # this instance does not hold it: solved cold


def pack(solution: Solution) -> bytes | None:
    """The warm point of a solution as bytes for the store, or ``None`` when it has none."""
    point = solution.warm_point()
    return pickle.dumps(point, protocol=pickle.HIGHEST_PROTOCOL) if point is not None else None


def unpack(blob: bytes) -> Solution:
    """A packed warm point (from a worker of this instance: trusted bytes)."""
    return pickle.loads(blob)


class WarmStore:
    """The last answers' warm points, by request id, least recently used forgotten first.

    Args:
        entries: most answers kept (0: keep none).
        max_bytes: most bytes kept, over all entries.

    Thread-safe (the scheduler thread writes, the health snapshot reads).
    """

    def __init__(self, entries: int, max_bytes: int) -> None:
        self.entries = int(entries)
        self.max_bytes = int(max_bytes)
        self._items: OrderedDict[str, bytes] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()

    @property
    def enabled(self) -> bool:
        """True when the store keeps anything (workers then pack their answers)."""
        return self.entries > 0 and self.max_bytes > 0

    def put(self, request_id: str, blob: bytes) -> bool:
        """Keep ``blob`` under ``request_id`` (replacing an older one); False when it is not kept."""
        with self._lock:
            old = self._items.pop(request_id, None)
            if old is not None:
                self._bytes -= len(old)
            if not self.enabled or len(blob) > self.max_bytes:
                return False
            self._items[request_id] = blob
            self._bytes += len(blob)
            while len(self._items) > self.entries or self._bytes > self.max_bytes:
                _, dropped = self._items.popitem(last=False)
                self._bytes -= len(dropped)
            return True

    def get(self, request_id: str) -> bytes | None:
        """The blob kept under ``request_id`` (now the most recently used), or ``None``."""
        with self._lock:
            blob = self._items.get(request_id)
            if blob is not None:
                self._items.move_to_end(request_id)
            return blob

    def snapshot(self) -> dict:
        """``{"entries", "bytes", "max_entries", "max_bytes"}`` for the health key."""
        with self._lock:
            return {"entries": len(self._items), "bytes": self._bytes, "max_entries": self.entries,
                    "max_bytes": self.max_bytes}


__all__ = ["USED", "UNKNOWN", "WarmStore", "pack", "unpack"]
