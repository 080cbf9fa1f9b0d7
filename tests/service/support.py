"""Shared helpers of the service tests that run in this process: request data, the fuzzers' value
strategy, and the scheduler's stand-in pool (no Zenoh, no processes; the helpers that start an
instance are in :mod:`tests.service.instances`)."""

from __future__ import annotations

import json

from hypothesis import strategies as st

from service.protocol import ServiceError

# --- request data -----------------------------------------------------------------------------------

POINT_MASS = {"model": {"name": "point_mass"}, "initial": {"q": [0], "qd": [0]}, "final": {"q": [1], "qd": [0]},
              "horizon": {"T": 1}, "cost": {"effort": 1}, "transcription": {"method": "trapezoidal", "N": 20}}


def with_changes(**changes) -> dict:
    """:data:`POINT_MASS` with ``section__field=value`` changes (a deep copy; ``__`` separates the levels)."""
    data = json.loads(json.dumps(POINT_MASS))
    for dotted, value in changes.items():
        node = data
        *parents, last = dotted.split("__")
        for part in parents:
            node = node.setdefault(part, {})
        node[last] = value
    return data


# the memory bomb: a 30-link chain on 2000 intervals over 600 s
BOMB = {"model": {"name": "planar_chain", "params": {"masses": [1.0] * 30, "lengths": [0.3] * 30}},
        "initial": {"q": [0.0] * 30, "qd": [0.0] * 30}, "final": {"q": [0.1] * 30, "qd": [0.0] * 30},
        "horizon": {"T": 600}, "cost": {"effort": 1}, "transcription": {"N": 2000}, "output": {"dt": 0.01}}


PENDULUM = {"model": {"name": "pendulum", "params": {"m": 1.0, "l": 0.5, "b": 0.1}},
            "initial": {"q": [-1.5707963267948966], "qd": [0.0]}, "final": {"q": [1.5707963267948966], "qd": [0.0]},
            "horizon": {"T": 3.0}, "limits": {"tau_max": [3.0]}, "cost": {"effort": 1.0},
            "transcription": {"method": "hermite_simpson", "N": 30, "tol": 1e-3}, "output": {"dt": 0.05}}


def moved(data: dict, dq: float = 0.05) -> dict:
    """``data`` (a deep copy) with every initial joint position moved by ``dq`` (rad or m): a neighbouring query."""
    out = json.loads(json.dumps(data))
    out["initial"]["q"] = [q + dq for q in out["initial"]["q"]]
    return out


# --- fuzzing: any JSON value, and the top-level keys a request may carry ------------------------------

# a JSON value of at most 20 leaves: None, booleans, integers, floats, short text, lists and objects
FUZZ_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
                         lambda kids: st.lists(kids, max_size=4) | st.dictionaries(st.text(max_size=8), kids, max_size=4),
                         max_leaves=20)

FUZZ_KEYS = ["model", "initial", "final", "horizon", "limits", "cost", "transcription", "solver", "output", "name",
             "method", "request_id", "deadline", "encoding", "problem", "sweep", "initial_guess", "path"]


# --- the scheduler's stand-in pool ------------------------------------------------------------------


class Reply:
    """Stands in for a query's :class:`~service.answer.Answer`: records its one answer."""

    key = "collocate/v1/unit/plan"

    def __init__(self) -> None:
        self.done = False
        self.replies: list = []

    def ok(self, payload, encoding, attachment=None):
        self.done = True
        self.replies.append(("ok", payload, encoding, attachment))

    def err(self, error):
        self.done = True
        self.replies.append(("err", error))

    @property
    def error(self) -> ServiceError:
        ((kind, err),) = self.replies
        assert kind == "err"
        return err


class FakeWorker:
    def __init__(self, index: int, since: float) -> None:
        self.index, self.pid, self.state, self.since = index, 1000 + index, "idle", since
        self.job_id = self.request_id = self.hard_deadline = None
        self.jobs_done = 0


class FakePool:
    """The scheduler's view of :class:`~service.pool.WorkerPool`, with idle workers and a log."""

    def __init__(self, size: int) -> None:
        self._workers = [FakeWorker(i, since=float(i)) for i in range(size)]
        self.assigned: list[tuple] = []
        self.killed: list[int] = []
        self.respawn_at: float | None = None

    def workers(self):
        return list(self._workers)

    def idle(self):
        return sorted((w for w in self._workers if w.state == "idle"), key=lambda w: w.since)

    def assign(self, worker, job_id, job, *, request_id, hard_deadline):
        worker.state, worker.job_id, worker.request_id, worker.hard_deadline = "busy", job_id, request_id, hard_deadline
        self.assigned.append((worker.pid, job_id, job, hard_deadline))

    def kill(self, worker):
        worker.state, worker.job_id = "killed", None
        self.killed.append(worker.pid)

    def next_respawn(self):
        return self.respawn_at


# --- URDF texts (tests/service/test_urdf_validation.py, test_hardening_round2.py) -----------------

def link(name: str, mass="1", inertia=("0.01", "0", "0", "0.01", "0", "0.01"), com="0.25 0 0") -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia
    return (f'<link name="{name}"><inertial><origin xyz="{com}"/><mass value="{mass}"/>'
            f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>')


def joint(name: str, parent: str, child: str, axis="0 0 1", kind="revolute", xyz="0.5 0 0") -> str:
    return (f'<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{xyz}"/><axis xyz="{axis}"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>')


def arm(*, l1: str | None = None, j1: str | None = None, prolog: str = "") -> str:
    """A two-link arm; ``l1``/``j1`` replace the first link/joint."""
    return (f'{prolog}<robot name="arm"><link name="base"/>{l1 or link("l1")}{link("l2")}'
            f'{j1 or joint("j1", "base", "l1", xyz="0 0 0")}{joint("j2", "l1", "l2")}</robot>')
