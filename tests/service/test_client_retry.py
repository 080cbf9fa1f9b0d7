"""The client's retry, failover, back-off and choice rules, against scripted replies (no network).

:class:`~service.client.PlannerClient` is built on a stand-in Zenoh session (liveliness is fed by
hand) and its one-query method ``_query`` answers from a script: per key, a list of outcomes
(``ok`` with a solution, a :class:`ServiceError`, ``empty`` for an instance that answered
nothing, ``timeout``).  Every decision of ``plan_detailed`` is then checked exactly: which key was
asked, how often, with which deadline, and what was raised.  ``tests/service/test_client.py``
drives the same paths through real Zenoh stand-ins; these tests pin the counts and boundaries.
Each says which wrong answer it rules out.
"""

from __future__ import annotations

import json
import time
import threading
from types import SimpleNamespace

import pytest
import zenoh

import service.client as client_module
from planner.results.solution import Solution, Status
from service.client import LOAD_TTL, SUSPECT_SECONDS, PlannerClient
from service.protocol import DEFAULT_PREFIX, ErrorCode, ReplyMeta, ServiceError, encode_solution
from tests.service.support import POINT_MASS

PLAN = f"{DEFAULT_PREFIX}/{{}}/plan"


class FakeSession:
    """Enough of a Zenoh session for the client's constructor, ``close`` and ``health``."""

    def __init__(self) -> None:
        self.closed = False

    def liveliness(self):
        return SimpleNamespace(declare_subscriber=lambda *a, **k: SimpleNamespace(undeclare=lambda: None))

    def get(self, *args, **kwargs):
        return []  # no health replies: loads come from the test only

    def close(self) -> None:
        self.closed = True


def _solved(message: str) -> tuple:
    return "ok", (encode_solution(Solution.failure(Status.INFEASIBLE, message)), None)


def _error(code: ErrorCode, reason: str, retryable: bool) -> tuple:
    return "err", ServiceError(code, None, reason, retryable=retryable)


class Scripted(PlannerClient):
    """A client whose queries are answered from ``script[key]`` (the last outcome repeats)."""

    def __init__(self, instances, script, **kwargs) -> None:
        super().__init__(**kwargs)
        self.script = {k: list(v) for k, v in script.items()}
        self.sent: list[tuple[str, dict, float]] = []
        self._lock = threading.Lock()
        for name in instances:
            self._on_alive(SimpleNamespace(key_expr=f"{DEFAULT_PREFIX}/alive/{name}", kind=zenoh.SampleKind.PUT))

    def _query(self, key, payload, timeout):
        with self._lock:
            self.sent.append((key, json.loads(payload), timeout))
            outcomes = self.script[key]
            kind, value = outcomes.pop(0) if len(outcomes) > 1 else outcomes[0]
        if kind == "err":  # a fresh copy: the client writes the instance into it
            value = ServiceError(value.code, value.field, value.reason, retryable=value.retryable)
        return kind, value, (timeout if kind == "timeout" else 0.001)

    @property
    def keys_asked(self) -> list[str]:
        return [key for key, _, _ in self.sent]


@pytest.fixture(autouse=True)
def no_network(monkeypatch):
    monkeypatch.setattr(client_module.zenoh, "open", lambda conf: FakeSession())


def test_retryable_errors_fail_over_once_per_instance_until_max_attempts_and_the_last_is_raised():
    """Three instances answering a retryable error, ``max_attempts = 2``: two queries, to two
    different instances, and the second one's error is raised, naming its instance.  Rules out
    no retry, a retry on the same instance, one attempt too many or too few, and raising the
    first error."""
    names = ("a", "b", "c")
    c = Scripted(names, {PLAN.format(n): [_error(ErrorCode.INTERNAL, f"died on {n}", True)] for n in names},
                 max_attempts=2)
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 30)
    asked = c.keys_asked
    assert len(asked) == 2 and len(set(asked)) == 2
    second = asked[1].split("/")[-2]
    assert (info.value.code, info.value.reason, info.value.instance) == ("INTERNAL", f"died on {second}", second)
    assert len({r["request_id"] for _, r, _ in c.sent}) == 1  # one request, two attempts


def test_a_non_retryable_error_is_raised_after_one_query():
    """Rules out retrying an error that retrying cannot fix (the other instance would refuse too)."""
    c = Scripted(("a", "b"), {PLAN.format(n): [_error(ErrorCode.BAD_REQUEST, "no", False)] for n in "ab"},
                 max_attempts=5)
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 30)
    assert len(c.sent) == 1 and info.value.code == "BAD_REQUEST" and info.value.instance in ("a", "b")


def test_success_after_a_failure_reports_the_instance_and_the_attempt_count():
    """The first instance fails (retryable), the second solves: attempts = 2 and the answering
    instance is the second.  Rules out counting attempts wrong or reporting the failed one."""
    c = Scripted(("a", "b"), {PLAN.format("a"): [_error(ErrorCode.INTERNAL, "died", True)],
                              PLAN.format("b"): [_solved("from b")]})
    c.note_load("b", {"in_flight": 3, "workers": 1})  # a is chosen first
    result = c.plan_detailed(POINT_MASS, 30)
    assert c.keys_asked == [PLAN.format("a"), PLAN.format("b")]
    assert (result.instance, result.attempts, result.solution.message) == ("b", 2, "from b")


def test_busy_answers_are_retried_without_counting_as_failed_attempts():
    """Pinned to one instance, ``max_attempts = 1``: BUSY, BUSY, then a solution.  Rules out
    raising BUSY, and BUSY answers using up ``max_attempts``."""
    c = Scripted(("a",), {PLAN.format("a"): [_error(ErrorCode.BUSY, "full", True)] * 2 + [_solved("third")]},
                 max_attempts=1)
    result = c.plan_detailed(POINT_MASS, 30, instance="a")
    assert c.keys_asked == [PLAN.format("a")] * 3 and result.attempts == 3 and result.solution.message == "third"


def test_when_every_instance_is_busy_the_client_backs_off_then_asks_them_again():
    """Two instances, both BUSY once, then both free: four queries at most, each instance asked
    twice at most, answered by one of them.  Rules out giving up when all are busy, and asking a
    busy instance again before the others were tried."""
    script = {PLAN.format(n): [_error(ErrorCode.BUSY, "full", True), _solved(f"from {n}")] for n in "ab"}
    c = Scripted(("a", "b"), script, max_attempts=1)
    result = c.plan_detailed(POINT_MASS, 30)
    first_round = c.keys_asked[:2]
    assert sorted(first_round) == [PLAN.format("a"), PLAN.format("b")]
    assert len(c.sent) == 3 and result.solution.message == f"from {result.instance}"


def _still_clock(monkeypatch) -> None:
    """The client's clock stands still (at 1000 s): no time passes between two of its looks, on any machine."""
    monkeypatch.setattr(client_module, "time", SimpleNamespace(monotonic=lambda: 1000.0, sleep=time.sleep))


def test_an_instance_that_answers_nothing_is_avoided_for_a_while_and_the_other_asked(monkeypatch):
    """An empty reply set (a killed instance whose token has not expired yet): the client marks it
    suspect for ``SUSPECT_SECONDS`` and asks the other.  A second request then avoids it although
    it reports the lower load.  Rules out raising on the empty reply and asking the dead instance
    first again."""
    _still_clock(monkeypatch)
    c = Scripted(("dead", "live"), {PLAN.format("dead"): [("empty", None)], PLAN.format("live"): [_solved("live")]})
    c.note_load("live", {"in_flight": 3, "workers": 1})
    assert c.plan_detailed(POINT_MASS, 30).attempts == 2
    assert c.keys_asked == [PLAN.format("dead"), PLAN.format("live")]
    assert c._suspect["dead"] - client_module.time.monotonic() == SUSPECT_SECONDS
    c.note_load("live", {"in_flight": 3, "workers": 1})
    assert c.plan(POINT_MASS, 30).message == "live" and c.keys_asked[2] == PLAN.format("live")


def test_a_timeout_that_used_the_whole_budget_is_raised_as_timeout_at_once():
    """Zenoh's own timeout on an attempt that had all the remaining time: TIMEOUT, no failover
    (there is no time left for one).  Rules out trying another instance with no time left, or
    reporting UNAVAILABLE."""
    c = Scripted(("a", "b"), {PLAN.format(n): [("timeout", None)] for n in "ab"})
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 5)
    assert info.value.code == "TIMEOUT" and len(c.sent) == 1 and "within 5 s" in info.value.reason


def test_an_attempt_timeout_moves_a_hanging_request_to_the_next_instance():
    """With ``attempt_timeout = 2`` of a 30 s request, a hanging instance costs one 2 s attempt,
    whose deadline sent is 2 - 0.2 s; then the other instance gets the rest.  Rules out waiting
    the whole timeout on the first instance, and a deadline that leaves no margin."""
    c = Scripted(("hang", "ok"), {PLAN.format("hang"): [("timeout", None)], PLAN.format("ok"): [_solved("ok")]})
    c.note_load("ok", {"in_flight": 3, "workers": 1})
    result = c.plan_detailed(POINT_MASS, 30, attempt_timeout=2.0)
    (k1, r1, t1), (k2, r2, t2) = c.sent
    assert (k1, t1) == (PLAN.format("hang"), 2.0) and r1["deadline"] == pytest.approx(1.8)
    assert k2 == PLAN.format("ok") and t2 == 2.0 and result.attempts == 2


def test_the_deadline_sent_leaves_a_margin_of_a_tenth_at_most_a_second(monkeypatch):
    """A 5 s request is sent with deadline 4.5 s; a 30 s one with 29 s (the margin caps at 1 s):
    the instance must answer before the client stops listening.  Rules out sending the whole
    timeout (the answer would arrive after the client gave up) or no margin cap.  The client's
    clock stands still here, so the values are exact on any machine (no time passes between the
    call and the send)."""
    _still_clock(monkeypatch)
    for timeout, deadline in ((5.0, 4.5), (30.0, 29.0)):
        c = Scripted(("a",), {PLAN.format("a"): [_solved("ok")]})
        c.plan(POINT_MASS, timeout)
        ((_, request, budget),) = c.sent
        assert budget == pytest.approx(timeout, rel=1e-12) and request["deadline"] == pytest.approx(deadline, rel=1e-12)


def test_without_liveliness_the_any_instance_key_is_asked_once_then_unavailable():
    """No token seen: one query to ``<prefix>/plan``; when that answers nothing, UNAVAILABLE
    naming the prefix.  Rules out giving up without trying the fallback key, and asking it in a
    loop until the timeout."""
    c = Scripted((), {f"{DEFAULT_PREFIX}/plan": [("empty", None)]}, discovery_timeout=0.05)
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 10)
    assert c.keys_asked == [f"{DEFAULT_PREFIX}/plan"]
    assert info.value.code == "UNAVAILABLE" and f"none alive under {DEFAULT_PREFIX}/alive/*" in info.value.reason
    assert "answered nothing" in info.value.reason


def test_a_malformed_reply_is_an_internal_error_naming_the_instance():
    """Rules out a decoding exception escaping as something other than ServiceError."""
    c = Scripted(("a",), {PLAN.format("a"): [("ok", (b"not a solution", ReplyMeta(instance="a").to_bytes()))]})
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 10)
    assert (info.value.code, info.value.instance) == ("INTERNAL", "a") and "malformed reply from a" in info.value.reason


def test_the_least_loaded_instance_per_worker_is_chosen_and_a_stale_report_is_ignored():
    """a: 4 in flight on 4 workers (1 per worker), b: 3 on 1 worker: a is chosen.  A report older
    than ``LOAD_TTL`` counts as 0 (b then wins when a's report is fresh and b's is stale).  Rules
    out comparing raw counts instead of per-worker load, and trusting old reports forever."""
    c = Scripted(("a", "b"), {})
    c.note_load("a", {"in_flight": 4, "workers": 4})
    c.note_load("b", {"in_flight": 3, "workers": 1})
    assert c._choose(set()) == "a"
    c._release("a")
    in_flight, workers, when = c._load["b"]
    c._load["b"] = (in_flight, workers, when - LOAD_TTL - 0.1)
    assert c._score("b", client_module.time.monotonic()) == 0.0
    assert c._choose(set()) == "b"
    assert c._outstanding == {"b": 1}
    c._release("b")
    assert not c._outstanding


def test_plan_many_turns_each_failure_into_its_own_error_or_timeout_solution_in_order():
    """Four problems: solved, refused (BAD_REQUEST), timed out, solved; one solution each, in
    order, the refusal an ``error`` and the timeout a ``timeout`` solution carrying the error body.
    Rules out one failure failing the batch, lost order, and a timeout reported as an error."""
    outcomes = {"p0": _solved("p0"), "p1": _error(ErrorCode.BAD_REQUEST, "refused p1", False),
                "p2": ("timeout", None), "p3": _solved("p3")}

    class ByName(Scripted):
        def _query(self, key, payload, timeout):
            name = json.loads(payload)["problem"]["name"]
            self.script[key] = [outcomes[name]]
            return super()._query(key, payload, timeout)

    c = ByName(("a",), {PLAN.format("a"): [_solved("unused")]})
    problems = [{**POINT_MASS, "name": f"p{i}"} for i in range(4)]
    sols = c.plan_many(problems, timeout=5, concurrency=2)
    assert [s.status for s in sols] == [Status.INFEASIBLE, Status.ERROR, Status.TIMEOUT, Status.INFEASIBLE]
    assert [sols[0].message, sols[3].message] == ["p0", "p3"]
    assert sols[1].extra["error"]["code"] == "BAD_REQUEST" and sols[2].extra["error"]["code"] == "TIMEOUT"


def test_close_closes_the_session_once_and_a_closed_client_refuses_to_plan():
    """Rules out a leaked session and a closed client silently doing nothing."""
    c = Scripted(("a",), {})
    session = c._session
    c.close()
    c.close()
    assert session.closed and c._session is None
    with pytest.raises(RuntimeError):
        PlannerClient._query(c, PLAN.format("a"), b"{}", 1.0)


def test_instances_that_answer_nothing_exhaust_max_attempts_with_unavailable():
    """Two instances whose reply sets are empty.  With ``max_attempts = 2`` the second's
    UNAVAILABLE ("answered nothing") is raised; with more attempts than instances, the client
    asks each once, then the any-instance key once, and says which instances it tried.  Rules
    out an error without a code, a retry loop until the timeout, and a message that does not
    name the instances."""
    script = {PLAN.format(n): [("empty", None)] for n in "ab"}
    script[f"{DEFAULT_PREFIX}/plan"] = [("empty", None)]
    c = Scripted(("a", "b"), script, max_attempts=2)
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 10)
    second = c.keys_asked[1].split("/")[-2]
    assert (info.value.code, info.value.reason) == ("UNAVAILABLE", f"instance {second} answered nothing")
    c = Scripted(("a", "b"), script, max_attempts=5)
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 10)
    assert sorted(c.keys_asked[:2]) == [PLAN.format("a"), PLAN.format("b")]
    assert c.keys_asked[2:] == [f"{DEFAULT_PREFIX}/plan"]
    assert info.value.code == "UNAVAILABLE" and info.value.reason.startswith(
        "no planning-service instance answered (tried: a, b); last: ")


def test_a_finished_request_releases_its_count_and_reports_a_round_trip_within_its_timeout():
    """After a request (one failed attempt, one answer) the client counts nothing outstanding,
    and the round trip it reports lies between 0 and the request's timeout.  Rules out leaking
    an instance's count (the client would avoid it forever) and a garbled round-trip time."""
    c = Scripted(("a", "b"), {PLAN.format("a"): [("empty", None)], PLAN.format("b"): [_solved("b")]})
    c.note_load("b", {"in_flight": 3, "workers": 1})
    result = c.plan_detailed(POINT_MASS, 30)
    assert result.attempts == 2 and not c._outstanding
    assert 0.0 <= result.round_trip_s <= 30.0


def test_a_malformed_reply_error_carries_the_request_id():
    """Rules out an error the caller cannot match to its request."""
    c = Scripted(("a",), {PLAN.format("a"): [("ok", (b"not a solution", None))]})
    with pytest.raises(ServiceError) as info:
        c.plan(POINT_MASS, 10, request_id="m-1")
    assert (info.value.code, info.value.request_id, info.value.instance) == ("INTERNAL", "m-1", "a")


def test_a_re_plan_goes_to_the_instance_that_gave_its_warm_start_and_fails_over_cold():
    """A ``warm_start`` PlanResult from b sends the re-plan to b although b is the busier, with
    b's request id as ``warm_start``; when b fails (retryable) the request moves on, still naming
    it (solved cold there).  A plain request id goes wherever the load says.  Rules out a
    re-plan sent to an instance that cannot hold its warm start, and a warm start that pins the
    request to a dead instance."""
    c = Scripted(("a", "b"), {PLAN.format("a"): [_solved("from a")], PLAN.format("b"): [_solved("from b")]})
    c.note_load("b", {"in_flight": 5, "workers": 1})
    first = c.plan_detailed(POINT_MASS, 30)
    assert first.instance == "a"
    earlier = client_module.PlanResult(solution=first.solution, instance="b", request_id="from-b", attempts=1,
                                       round_trip_s=0.1, meta=ReplyMeta(instance="b"))
    again = c.plan_detailed(POINT_MASS, 30, warm_start=earlier)
    assert again.instance == "b" and c.sent[-1][1]["warm_start"] == "from-b"
    by_id = c.plan_detailed(POINT_MASS, 30, warm_start="from-b")
    assert by_id.instance == "a" and c.sent[-1][1]["warm_start"] == "from-b"
    c.script[PLAN.format("b")] = [_error(ErrorCode.INTERNAL, "died", True)]
    moved = c.plan_detailed(POINT_MASS, 30, warm_start=earlier)
    assert c.keys_asked[-2:] == [PLAN.format("b"), PLAN.format("a")] and moved.instance == "a"
    assert c.sent[-1][1]["warm_start"] == "from-b"
    with pytest.raises(TypeError, match="warm_start"):
        c.plan(POINT_MASS, 30, warm_start=3)
