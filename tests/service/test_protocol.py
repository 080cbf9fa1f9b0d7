"""The service's wire contract, configuration and CLI wiring, without a Zenoh session."""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from planner.results.solution import Knots, Solution, Status, Stats, Trajectory, Verification
from service.config import (ConfigError, ServiceConfig, endpoints_of, validate_instance, validate_prefix,
                            zenoh_config)
from service.protocol import (ErrorCode, Keys, ReplyMeta, RequestLimits, ServiceError, check_limits,
                              decode_solution, encode_solution, make_request, parse_request)
from tests.service.support import FUZZ_JSON, FUZZ_KEYS, POINT_MASS, with_changes

pytestmark = pytest.mark.timeout(60)


def _err(payload, limits: RequestLimits = RequestLimits()) -> ServiceError:
    with pytest.raises(ServiceError) as info:
        parse_request(payload if isinstance(payload, (bytes, str)) else json.dumps(payload), limits)
    return info.value


# --- requests -------------------------------------------------------------------------------------

def test_flat_and_envelope_forms_parse_to_the_same_request():
    flat = parse_request(json.dumps({**POINT_MASS, "request_id": "r1", "deadline": 5, "encoding": "binary"}))
    env = parse_request(make_request(POINT_MASS, request_id="r1", deadline=5, encoding="binary"))
    assert flat == env
    assert (flat.request_id, flat.deadline, flat.encoding) == ("r1", 5.0, "binary")
    bare = parse_request(json.dumps(POINT_MASS))
    assert (bare.request_id, bare.deadline, bare.encoding) == (None, None, "json")
    assert bare.problem.transcription.N == 20


def test_a_field_assigned_after_parsing_reaches_the_server():
    """Rules out sending only the sections that were set when parsed: ``solver.starts = 3``
    assigned to a problem without a [solver] section was sent as starts = 1 (the default)."""
    problem = parse_request(json.dumps(POINT_MASS)).problem
    assert "solver" not in POINT_MASS
    problem.solver.starts = 3
    problem.solver.max_wall_time = None  # an explicit null differs from the default (60 s) and is sent
    received = parse_request(make_request(problem)).problem
    assert received.solver.starts == 3 and received.solver.max_wall_time is None
    assert received == problem


def test_make_request_accepts_a_problem_object():
    req = parse_request(make_request(parse_request(json.dumps(POINT_MASS)).problem))
    assert req.problem.model.name == "point_mass"
    with pytest.raises(TypeError):
        make_request(["not", "a", "problem"])


def test_make_request_sends_what_was_set_including_explicit_nulls():
    problem = parse_request(json.dumps(with_changes(solver__max_wall_time=None))).problem
    sent = json.loads(make_request(problem))["problem"]
    assert sent["solver"] == {"max_wall_time": None}  # unlimited, not the default 60 s
    assert "output" not in sent and "limits" not in sent
    assert parse_request(make_request(problem)).problem.solver.max_wall_time is None
    problem.transcription.N = 30  # assignment counts as set
    assert json.loads(make_request(problem))["problem"]["transcription"]["N"] == 30


def test_integer_request_id_is_echoed_as_text():
    assert parse_request(json.dumps({**POINT_MASS, "request_id": 42})).request_id == "42"


@pytest.mark.parametrize("payload, fieldname, code", [
    (b"", None, "BAD_REQUEST"),
    (b"{", None, "BAD_REQUEST"),
    (b"\xff\xfe", None, "BAD_REQUEST"),
    (b"[1, 2]", None, "BAD_REQUEST"),
    (b"[" * 100_000, None, "BAD_REQUEST"),
    ({"problem": POINT_MASS, "colour": "red"}, "colour", "BAD_REQUEST"),
    ({"problem": [1]}, "problem", "BAD_REQUEST"),
    ({"problem": POINT_MASS, "schema_version": 9}, "schema_version", "BAD_REQUEST"),
    ({**POINT_MASS, "request_id": ["x"]}, "request_id", "BAD_REQUEST"),
    ({**POINT_MASS, "request_id": "x" * 129}, "request_id", "BAD_REQUEST"),
    ({**POINT_MASS, "deadline": 0}, "deadline", "BAD_REQUEST"),
    ({**POINT_MASS, "deadline": True}, "deadline", "BAD_REQUEST"),
    ({**POINT_MASS, "deadline": 1e9}, "deadline", "TOO_LARGE"),
    ({**POINT_MASS, "encoding": "xml"}, "encoding", "BAD_REQUEST"),
    (with_changes(transcription__N=2001), "transcription.N", "TOO_LARGE"),
    (with_changes(transcription__method="radau", transcription__degree=5, transcription__N=1700), "transcription.N",
     "TOO_LARGE"),
    (with_changes(horizon__T=601), "horizon.T", "TOO_LARGE"),
    (with_changes(horizon={"T_min": 1, "T_max": 1e4}), "horizon.T_max", "TOO_LARGE"),
    (with_changes(output__dt=1e-6), "output.dt", "TOO_LARGE"),
    (with_changes(solver__max_wall_time=1e4), "solver.max_wall_time", "TOO_LARGE"),
    (with_changes(sweep={"horizon.T": [1, 2]}), "sweep", "BAD_REQUEST"),
    (with_changes(horizon__T=float("nan")), "horizon.T", "BAD_REQUEST"),
    (with_changes(transcription__N="many"), "transcription.N", "BAD_REQUEST"),
])
def test_bad_requests_name_their_field(payload, fieldname, code):
    err = _err(payload)
    assert err.code == code
    assert err.field == fieldname
    assert err.retryable is False
    body = err.to_dict()
    assert set(body) >= {"code", "message", "field", "retryable"}
    if fieldname:
        assert body["message"].startswith(f"{fieldname}: ")


def test_oversized_payload_is_too_large():
    err = _err(b" " * 101, RequestLimits(max_payload_bytes=100))
    assert (err.code, err.field) == ("TOO_LARGE", None)
    assert "101 bytes" in str(err)


def test_planar_chain_link_count_is_limited():
    data = {"model": {"name": "planar_chain", "params": {"masses": [1.0] * 31, "lengths": [1.0] * 31}},
            "horizon": {"T": 1}}
    err = _err(data)
    assert (err.code, err.field) == ("TOO_LARGE", "model.params.masses")


def test_limits_accept_the_defaults_of_a_problem():
    check_limits(parse_request(json.dumps(POINT_MASS)).problem, RequestLimits())


# --- errors ---------------------------------------------------------------------------------------

def test_service_error_round_trips_and_defaults_retryable_by_code():
    err = ServiceError(ErrorCode.BUSY, None, "full", request_id="r", instance="a")
    again = ServiceError.from_bytes(err.to_bytes())
    assert again.to_dict() == err.to_dict()
    assert again.retryable and again.code == "BUSY"
    assert ServiceError("TIMEOUT", "deadline", "late").retryable
    assert not ServiceError("BAD_REQUEST", "x", "no").retryable
    named = ServiceError.from_bytes(ServiceError("BAD_REQUEST", "limits.tau_max", "too many").to_bytes())
    assert (named.field, named.reason, str(named)) == ("limits.tau_max", "too many", "limits.tau_max: too many")


def test_foreign_error_bodies_become_internal_errors():
    err = ServiceError.from_bytes(b"segfault in the cloud")
    assert err.code == "INTERNAL" and "segfault" in str(err)


def test_reply_meta_tolerates_missing_and_foreign_attachments():
    meta = ReplyMeta(request_id="r", instance="a", solve_s=0.5, worker=7)
    assert ReplyMeta.from_bytes(meta.to_bytes()) == meta
    assert ReplyMeta.from_bytes(None) == ReplyMeta()
    assert ReplyMeta.from_bytes(b"\x00\x01") == ReplyMeta()
    assert ReplyMeta.from_bytes(b'{"instance": "b", "unknown": 1}').instance == "b"


# --- encodings ------------------------------------------------------------------------------------

def _solution(m: int, nq: int = 4, nu: int = 2) -> Solution:
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 2.0, m)
    traj = Trajectory(t=t, q=rng.normal(size=(m, nq)), qd=rng.normal(size=(m, nq)), qdd=rng.normal(size=(m, nq)),
                      tau=rng.normal(size=(m, nu)), interpolation="hermite")
    knots = Knots(t=t[::10], q=traj.q[::10], qd=traj.qd[::10], qdd=traj.qdd[::10], tau=traj.tau[::10],
                  interval_starts=list(range(0, len(t[::10]), 2)), scheme="hermite_simpson")
    return Solution(problem="p", model="arm2", status=Status.OPTIMAL, message="ok", objective=1.5, final_time=2.0,
                    trajectory=traj, knots=knots, verification=Verification(passed=True, max_defect=1e-9,
                                                                            notes=["n"]),
                    stats=Stats(solver="ipopt", iterations=12), extra={"a": [1, 2]}, spec={"name": "p"})


@pytest.mark.parametrize("m", [1, 2, 1001])
def test_binary_encoding_round_trips_exactly(m):
    sol = _solution(m)
    back = decode_solution(encode_solution(sol, "binary"))
    assert back.model_dump(exclude={"trajectory", "knots"}) == sol.model_dump(exclude={"trajectory", "knots"})
    for part in ("trajectory", "knots"):
        for name in ("t", "q", "qd", "qdd", "tau"):
            a, b = getattr(getattr(sol, part), name), getattr(getattr(back, part), name)
            assert a.shape == b.shape and np.array_equal(a, b)
    assert back.knots.interval_starts == sol.knots.interval_starts
    assert back.trajectory.interpolation == "hermite"
    assert back.trajectory.q.flags.writeable


def test_json_encoding_is_solution_json_and_decoding_detects_the_form():
    sol = _solution(5)
    assert encode_solution(sol, "json") == sol.to_json().encode()
    assert decode_solution(encode_solution(sol, "json")).final_time == 2.0
    failed = Solution.failure(Status.INFEASIBLE, "no")
    assert decode_solution(encode_solution(failed, "binary")).status is Status.INFEASIBLE
    with pytest.raises(ValueError):
        encode_solution(sol, "xml")
    with pytest.raises(ValueError):
        decode_solution(encode_solution(sol, "binary")[:-8])


def test_binary_is_much_smaller_than_json_for_long_trajectories():
    sol = _solution(10_000, nq=2, nu=2)  # 10k samples x 10 values (t + q, qd, qdd, tau...)
    assert len(encode_solution(sol, "binary")) < 0.6 * len(encode_solution(sol, "json"))


def test_nan_survives_the_binary_encoding():
    sol = _solution(3)
    sol.trajectory.q[1, 1] = math.nan
    sol.verification.final_state_error = math.inf
    back = decode_solution(encode_solution(sol, "binary"))
    assert math.isnan(back.trajectory.q[1, 1]) and back.verification.final_state_error == math.inf


# --- keys and configuration -----------------------------------------------------------------------

def test_keys():
    k = Keys("collocate/v1", "a")
    assert (k.plan, k.plan_on("a"), k.models, k.problems, k.schema, k.health, k.health_of("*"), k.alive("a")) == (
        "collocate/v1/plan", "collocate/v1/a/plan", "collocate/v1/models", "collocate/v1/problems",
        "collocate/v1/schema", "collocate/v1/health", "collocate/v1/*/health", "collocate/v1/alive/a")
    assert k.instance_of_alive("collocate/v1/alive/host-1") == "host-1"
    assert k.instance_of_alive("other/alive/x") is None
    assert k.instance_of_alive("collocate/v1/alive/x/y") is None


def test_default_zenoh_configs_are_loopback_peers_without_multicast():
    server = zenoh_config()
    assert json.loads(server.get_json("mode")) == "peer"
    assert json.loads(server.get_json("scouting/multicast/enabled")) is False
    assert endpoints_of(server, "listen") == ["tcp/127.0.0.1:17447"]
    client = zenoh_config(role="client")
    assert endpoints_of(client, "listen") == []
    assert endpoints_of(client, "connect") == ["tcp/127.0.0.1:17447"]
    joining = zenoh_config(mode="client", connect=["tcp/127.0.0.1:7447"])  # a server joining a router
    assert endpoints_of(joining, "listen") == [] and json.loads(joining.get_json("mode")) == "client"
    custom = zenoh_config(mode="client", listen=[], connect=["tcp/127.0.0.1:9999"])
    assert json.loads(custom.get_json("mode")) == "client"
    assert endpoints_of(custom, "connect") == ["tcp/127.0.0.1:9999"]


def test_a_config_file_is_authoritative_and_flags_override_it(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "client", // a comment\n connect: { endpoints: ["tcp/127.0.0.1:7000"] },\n'
                    ' scouting: { multicast: { enabled: false } } }')
    conf = zenoh_config(config_file=path)
    assert json.loads(conf.get_json("mode")) == "client"
    assert endpoints_of(conf, "connect") == ["tcp/127.0.0.1:7000"]
    conf = zenoh_config(config_file=path, connect=["tcp/127.0.0.1:7001"])
    assert endpoints_of(conf, "connect") == ["tcp/127.0.0.1:7001"]


@pytest.mark.parametrize("kwargs, option", [
    ({"mode": "satellite"}, "--mode"),
    ({"listen": ["7447"]}, "--listen"),
    ({"connect": ["/tmp/x"]}, "--connect"),
    ({"config_file": "/nonexistent/zenoh.json5"}, "--config"),
])
def test_bad_zenoh_settings_name_the_option(kwargs, option):
    with pytest.raises(ConfigError, match=option):
        zenoh_config(**kwargs)


def test_every_zenoh_configuration_in_the_service_docs_is_valid():
    import zenoh

    text = (Path(__file__).resolve().parents[2] / "docs" / "service.md").read_text()
    blocks = re.findall(r"```json5\n(.*?)```", text, re.S)
    assert len(blocks) >= 4
    for block in blocks:
        zenoh.Config.from_json5(block)  # raises on an unknown key or a malformed value


def test_invalid_config_file_is_reported(tmp_path):
    path = tmp_path / "bad.json5"
    path.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="--config"):
        zenoh_config(config_file=path)


@pytest.mark.parametrize("prefix", ["", "a/*", "a//b", "a/$x", "a b"])
def test_bad_prefixes(prefix):
    with pytest.raises(ConfigError, match="--prefix"):
        validate_prefix(prefix)


@pytest.mark.parametrize("instance", ["", "a/b", "x*", "plan", "health", "a" * 65])
def test_bad_instance_ids(instance):
    with pytest.raises(ConfigError, match="--instance"):
        validate_instance(instance)


def test_service_config_validation():
    assert ServiceConfig(instance="a", workers=2, max_queue=0).validate().capacity == 2
    for bad in ({"workers": 0}, {"max_queue": -1}, {"drain_timeout": -1.0},
                {"limits": RequestLimits(max_N=0)}):
        with pytest.raises(ConfigError):
            ServiceConfig(instance="a", **bad).validate()


def test_cli_registers_serve_and_query():
    from service.cli import register

    parser = argparse.ArgumentParser(prog="collocate")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["serve", "--listen", "tcp/127.0.0.1:1", "--workers", "2", "--plugin", "m",
                              "--mode", "router", "--max-N", "100"])
    assert (args.listen, args.workers, args.plugin, args.mode, args.max_N) == (["tcp/127.0.0.1:1"], 2, ["m"],
                                                                                 "router", 100)
    assert callable(args.func)
    args = parser.parse_args(["query", "p.toml", "--out", "x.json", "--connect", "tcp/127.0.0.1:1",
                              "--encoding", "binary"])
    assert (str(args.problem), str(args.out), args.encoding) == ("p.toml", "x.json", "binary")
    assert callable(args.func)


def test_query_without_problem_or_info_is_an_error(capsys):
    from service.cli import main

    assert main(["query"]) == 2
    assert "give a problem file or --info" in capsys.readouterr().err


def test_query_with_a_bad_problem_file_names_the_field(tmp_path, capsys):
    from service.cli import main

    path = tmp_path / "p.toml"
    path.write_text('[model]\nname = "point_mass"\n[horizon]\nT = -1\n')
    assert main(["query", str(path), "--connect", "tcp/127.0.0.1:1"]) == 2
    assert "horizon.T" in capsys.readouterr().err


def test_serve_with_a_bad_option_exits_2(capsys):
    from service.cli import main

    assert main(["serve", "--instance", "a/b"]) == 2
    assert "--instance" in capsys.readouterr().err


# --- fuzzing ----------------------------------------------------------------------------------------


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(max_size=200) | FUZZ_JSON.map(lambda v: json.dumps(v).encode()))
def test_any_payload_parses_or_is_a_service_error(payload):
    try:
        parse_request(payload)
    except ServiceError as exc:
        assert exc.code in ("BAD_REQUEST", "TOO_LARGE") and str(exc)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(FUZZ_KEYS), FUZZ_JSON)
def test_any_mutation_of_a_good_problem_parses_or_names_a_field(key, value):
    data = {**POINT_MASS, key: value}
    try:
        parse_request(json.dumps(data))
    except ServiceError as exc:
        assert exc.code in ("BAD_REQUEST", "TOO_LARGE")
        if key != "problem":  # (a "problem" key turns the payload into an envelope)
            assert exc.field, f"no field named for {key} = {value!r}: {exc}"
            assert str(exc).startswith(f"{exc.field}: ")
