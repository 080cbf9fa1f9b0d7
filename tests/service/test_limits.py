"""Strict input and one limit per field: what the service refuses before any worker sees a request."""

from __future__ import annotations

import json

import pytest

from planner.problem import parse_problem
from service.config import ConfigError, ServiceConfig, parse_size
from service.limits import GiB, RequestLimits, check_limits, estimate_memory
from service.protocol import ServiceError, parse_request
from tests.service.support import BOMB, POINT_MASS, with_changes

pytestmark = pytest.mark.timeout(60)


def _refusal(data, limits: RequestLimits = RequestLimits()) -> ServiceError:
    payload = data if isinstance(data, (bytes, str)) else json.dumps(data)
    with pytest.raises(ServiceError) as info:
        parse_request(payload, limits)
    return info.value


@pytest.mark.parametrize("changes, fieldname", [
    ({"transcription__N": "20"}, "transcription.N"),
    ({"transcription__N": True}, "transcription.N"),
    ({"transcription__N": 20.0}, "transcription.N"),
    ({"horizon__T": True}, "horizon.T"),
    ({"horizon__T": "1"}, "horizon.T"),
    ({"initial__q": ["0.5"]}, "initial.q[0]"),
    ({"initial__q": [False]}, "initial.q[0]"),
    ({"cost__effort": "1"}, "cost.effort"),
    ({"solver__tol": "1e-6"}, "solver.tol"),
    ({"model__params": {"m": "2"}}, "model.params.m"),
])
def test_strings_and_booleans_are_never_taken_for_numbers(changes, fieldname):
    err = _refusal(with_changes(**changes))
    assert (err.code, err.field, err.retryable) == ("BAD_REQUEST", fieldname, False)
    assert "got a string" in str(err) or "got a boolean" in str(err) or "got a number" in str(err)
    # the planner's own Python entry point stays lenient (files and callers are typed already)
    assert parse_problem(with_changes(transcription__N=20)).transcription.N == 20


@pytest.mark.parametrize("n", [2001, 3000, 5000, 5001, 10 ** 9, 10 ** 15])
def test_one_limit_on_N_with_one_code(n):
    err = _refusal(with_changes(transcription__N=n))
    assert (err.code, err.field) == ("TOO_LARGE", "transcription.N")
    shown = f"a {len(str(n))}-digit number" if n >= 10 ** 15 else f"{n:g}"  # huge ints are described
    assert err.reason == f"{shown} exceeds this service's limit of 2000"


def test_a_service_limit_above_the_schemas_bound_is_refused_at_start_up():
    with pytest.raises(ConfigError, match="--max-N"):
        ServiceConfig(limits=RequestLimits(max_N=6000)).validate()
    with pytest.raises(ConfigError, match="--max-grid-points"):
        ServiceConfig(limits=RequestLimits(max_grid_points=200_000)).validate()
    with pytest.raises(ConfigError, match="--max-worker-memory"):
        ServiceConfig(limits=RequestLimits(max_worker_memory=100 * 1024 ** 2)).validate()


@pytest.mark.parametrize("where", ["name", "description", "model.name", "cost.\ud800"])
def test_text_that_is_not_unicode_is_a_bad_request_naming_the_field(where):
    data = json.loads(json.dumps(POINT_MASS))
    if where == "cost.\ud800":
        data["cost"]["\ud800"] = 1.0
        expected = "cost"
    else:
        node = data
        *parents, last = where.split(".")
        for part in parents:
            node = node[part]
        node[last] = "a\ud800b"
        expected = where
    err = _refusal(json.dumps(data))  # json.dumps escapes the surrogate: the payload itself is valid UTF-8
    assert (err.code, err.field) == ("BAD_REQUEST", expected)
    json.loads(err.to_bytes())  # and the error body encodes


def test_a_request_that_leaves_the_wall_time_out_is_not_refused_by_the_schema_default():
    limits = RequestLimits(max_solve_time=30)
    request = parse_request(json.dumps(POINT_MASS), limits)  # the schema's default is 60 s
    assert request.problem.solver.max_wall_time == 60 and "max_wall_time" not in request.problem.solver.model_fields_set
    err = _refusal(with_changes(solver__max_wall_time=60), limits)
    assert (err.code, err.field) == ("TOO_LARGE", "solver.max_wall_time")
    check_limits(parse_problem(POINT_MASS), limits)  # a Problem object: the same rule


def test_the_memory_bomb_is_refused_before_it_is_built_naming_N():
    size, fieldname, _ = estimate_memory(parse_problem(BOMB))
    assert fieldname == "transcription.N" and size > 10 * GiB
    err = _refusal(BOMB)
    assert (err.code, err.field, err.retryable) == ("TOO_LARGE", "transcription.N", False)
    assert "worker memory" in str(err)
    # the same chain on a small grid fits
    small = json.loads(json.dumps(BOMB))
    small["transcription"]["N"], small["horizon"]["T"], small["model"]["params"] = 20, 2, {
        "masses": [1.0] * 3, "lengths": [0.3] * 3}
    small["initial"], small["final"] = {"q": [0.0] * 3}, {"q": [0.1] * 3}
    assert estimate_memory(parse_problem(small))[0] < RequestLimits().max_worker_memory


def test_the_memory_estimate_grows_with_the_grid_and_the_square_of_the_joints():
    def size(n: int, N: int) -> int:
        data = json.loads(json.dumps(BOMB))
        data["model"]["params"] = {"masses": [1.0] * n, "lengths": [0.3] * n}
        data["initial"], data["final"] = {"q": [0.0] * n}, {"q": [0.1] * n}
        data["transcription"]["N"], data["horizon"]["T"] = N, 1
        return estimate_memory(parse_problem(data))[0] - estimate_memory(parse_problem({**data, "transcription": {
            "N": 2}}))[0]
    assert size(4, 801) / size(4, 401) == pytest.approx(2.0, rel=0.01)
    assert size(8, 401) / size(4, 401) == pytest.approx(4.0, rel=0.01)


@pytest.mark.parametrize("text, value", [("4G", 4 * GiB), ("1500M", 1500 * 1024 ** 2), ("512k", 512 * 1024),
                                         ("2GiB", 2 * GiB), ("123", 123)])
def test_sizes_read_binary_units(text, value):
    assert parse_size(text) == value


def test_a_bad_size_is_refused():
    with pytest.raises(ValueError, match="4G"):
        parse_size("lots")


@pytest.mark.parametrize("target, fieldname, code", [
    ('"N": 20', "transcription.N", "TOO_LARGE"), ('"T": 1', "horizon.T", "TOO_LARGE"),
    ('"effort": 1', "cost.effort", "BAD_REQUEST"), ('"deadline": 0', "deadline", "TOO_LARGE")])
def test_an_integer_of_hundreds_of_digits_is_refused_naming_its_field(target, fieldname, code):
    digits = "1" + "0" * 400  # valid JSON, beyond any float
    text = json.dumps({**POINT_MASS, "deadline": 0} if "deadline" in target else POINT_MASS)
    key = target.split(":")[0]
    err = _refusal(text.replace(target, f"{key}: {digits}", 1))
    assert (err.code, err.field) == (code, fieldname)
    assert len(str(err)) < 200  # the number is described, not echoed


def _problem(**changes):
    return parse_problem(with_changes(**changes))


# (limits, the problem at the limit, the problem one step over it, the field, the message's start)
AT_AND_OVER = {
    "knots": (dict(max_knots=40), dict(transcription__method="hermite_simpson", transcription__N=20),
              dict(transcription__method="hermite_simpson", transcription__N=21), "transcription.N",
              "21 intervals x 2 points = 42 collocation points exceed this service's limit of 40"),
    "horizon.T": (dict(max_horizon=2.0), dict(horizon__T=2.0), dict(horizon__T=2.001), "horizon.T",
                  "2.001 s exceeds this service's limit of 2 s"),
    "samples": (dict(max_samples=100), dict(output__dt=0.01), dict(output__dt=0.0099), "output.dt",
                "a 1 s trajectory sampled every 0.0099 s has 101 samples, above this service's limit of 100"),
    "dof": (dict(max_dof=3), dict(model__params={"masses": [1.0] * 3}), dict(model__params={"masses": [1.0] * 4}),
            "model.params.masses", "4 entries exceed this service's limit of 3"),
    "wall time": (dict(max_solve_time=5.0), dict(solver__max_wall_time=5.0), dict(solver__max_wall_time=5.5),
                  "solver.max_wall_time", "5.5 s exceeds this service's limit of 5 s"),
}


@pytest.mark.parametrize("name", AT_AND_OVER)
def test_each_limit_admits_its_own_value_and_refuses_the_next_naming_the_field(name):
    """At the limit a problem is admitted; just over it, TOO_LARGE naming the field with both
    numbers.  Rules out ``>=`` for ``>`` (refusing what the limit allows), a check that is never
    made, and a message naming the wrong field or figure."""
    limits, at, over, fieldname, message = AT_AND_OVER[name]
    limits = RequestLimits(**limits)
    check_limits(_problem(**at), limits)
    with pytest.raises(ServiceError) as info:
        check_limits(_problem(**over), limits)
    assert (info.value.code, info.value.field, info.value.retryable) == ("TOO_LARGE", fieldname, False)
    assert info.value.reason == message


def test_the_free_final_time_bound_is_the_horizon_checked():
    """A minimum-time problem's horizon is ``T_max``: refused naming ``horizon.T_max`` above the
    limit.  Rules out checking only a fixed ``T``."""
    data = with_changes()
    data["horizon"] = {"T_min": 0.5, "T_max": 3.0}
    data["cost"] = {"time": 1.0}
    check_limits(parse_problem(data), RequestLimits(max_horizon=3.0))
    with pytest.raises(ServiceError) as info:
        check_limits(parse_problem(data), RequestLimits(max_horizon=2.5))
    assert (info.value.field, info.value.reason) == ("horizon.T_max", "3 s exceeds this service's limit of 2.5 s")


def test_a_sweep_is_refused_as_a_bad_request_not_too_large():
    """Rules out a service that solves a whole sweep in one query (or calls it too large)."""
    with pytest.raises(ServiceError) as info:
        check_limits(parse_problem({**POINT_MASS, "sweep": {"transcription.N": [10, 20]}}), RequestLimits())
    assert (info.value.code, info.value.field, info.value.retryable) == ("BAD_REQUEST", "sweep", False)


def test_the_memory_estimate_of_a_collocation_problem_is_its_documented_formula():
    """Point mass (1 joint), trapezoidal N = 20, 1 s at dt = 0.01: 21 points x (4 variables)^2 x
    2 kB, plus 102 samples x 5 values x 32 B, plus the worker's 0.5 GiB base.  Rules out a
    miscounted grid (the +1 end point), variables per point, or samples."""
    size, fieldname, how = estimate_memory(parse_problem(POINT_MASS))
    assert size == GiB // 2 + 2000 * 21 * 4 ** 2 + 32 * 102 * 5
    assert fieldname == "transcription.N" and how == "21 collocation points x 4 variables per point (1 joints)"


def test_the_memory_estimate_of_a_retiming_is_its_samples():
    """A toppra retiming builds no NLP: the estimate is the base and the samples, named by
    ``output.dt``.  Rules out charging a retiming the collocation grid."""
    data = with_changes()
    data["method"], data["limits"] = "toppra", {"qd_max": [1.0], "qdd_max": [1.0]}
    data["horizon"] = None
    data.pop("cost")
    problem = parse_problem({k: v for k, v in data.items() if v is not None})
    size, fieldname, how = estimate_memory(problem)
    assert (size, fieldname) == (GiB // 2, "output.dt")


def test_toppra_grid_points_above_the_limit_are_too_large_naming_the_field():
    """Rules out the grid-point limit refused with another code (or admitted) at 51 of 50."""
    data = {k: v for k, v in with_changes().items() if k not in ("cost", "horizon", "transcription")}
    data["method"], data["limits"] = "toppra", {"qd_max": [1.0], "qdd_max": [1.0]}
    data["path"] = {"grid_points": 50}
    check_limits(parse_problem(data), RequestLimits(max_grid_points=50))
    data["path"] = {"grid_points": 51}
    with pytest.raises(ServiceError) as info:
        check_limits(parse_problem(data), RequestLimits(max_grid_points=50))
    assert (info.value.code, info.value.field, info.value.reason) == (
        "TOO_LARGE", "path.grid_points", "51 exceeds this service's limit of 50")
