"""Generated bad plan requests for the service's fuzz test: every one is invalid by construction.

Each generator mutates a valid point-mass request (``POINT_MASS`` of the protocol tests) in one
way that the service must refuse: a wrong JSON type (strict: no string or boolean is a number),
a value out of the schema's range or above the service's limits, an integer of hundreds of
digits, an unknown key, model or
method, a vector of the wrong length, a non-finite number, broken or non-UTF-8 bytes, a lone
surrogate, a bad envelope option, deep nesting, a missing section or a sweep.
"""

from __future__ import annotations

import json
import random
import string
from typing import Callable

from tests.service.support import POINT_MASS

EXPECTED_CODES = ("BAD_REQUEST", "TOO_LARGE", "UNKNOWN_MODEL")
NUMERIC = [("transcription", "N"), ("horizon", "T"), ("cost", "effort"), ("solver", "tol"), ("solver", "max_iter"),
           ("output", "dt")]
VECTOR = [("initial", "q"), ("initial", "qd"), ("final", "q"), ("final", "qd")]


def _base() -> dict:
    return json.loads(json.dumps(POINT_MASS))


def _dump(data, **kw) -> bytes:
    return json.dumps(data, allow_nan=True, **kw).encode()


def _name(rng: random.Random, n: int = 8) -> str:
    return "x_" + "".join(rng.choice(string.ascii_lowercase) for _ in range(n))


def _set(data: dict, path: tuple, value) -> dict:
    node = data
    for part in path[:-1]:
        node = node.setdefault(part, {})
    node[path[-1]] = value
    return data


def wrong_type(rng: random.Random) -> bytes:
    data = _base()
    if rng.random() < 0.6:
        section, key = rng.choice(NUMERIC)
        current = data.get(section, {}).get(key, 1)
        value = rng.choice([str(current), str(rng.uniform(0.1, 10)), True, False, [current], {"v": current}, "",
                            20.5 if key in ("N", "max_iter") else "1"])
        return _dump(_set(data, (section, key), value))
    section, key = rng.choice(VECTOR)
    value = rng.choice([str(rng.random()), True, False, [0.5], {"v": 1}, "0"])
    return _dump(_set(data, (section, key), [value]))


def out_of_range(rng: random.Random) -> bytes:
    data = _base()
    path, value = rng.choice([(("transcription", "N"), rng.choice([-5, 0, 1])), (("horizon", "T"), rng.choice([0, -1.5])),
                              (("solver", "tol"), rng.choice([0, 1, 5, -1e-8])), (("output", "dt"), rng.choice([0, -0.01])),
                              (("cost", "effort"), -rng.uniform(0.1, 9)), (("solver", "max_iter"), rng.choice([0, -3])),
                              (("transcription", "degree"), rng.choice([0, 10, 99]))])
    return _dump(_set(data, path, value))


def too_large(rng: random.Random) -> bytes:
    data = _base()
    path, value = rng.choice([(("transcription", "N"), rng.randint(2001, 10 ** 12)),
                              (("horizon", "T"), rng.uniform(601, 1e12)),
                              (("output", "dt"), rng.uniform(1e-12, 1e-6)),
                              (("solver", "max_wall_time"), rng.uniform(301, 1e9))])
    return _dump(_set(data, path, value))


def huge_number(rng: random.Random) -> bytes:
    """An integer of hundreds of digits (valid JSON, beyond any float) where a number goes."""
    digits = "1" + "0" * rng.randint(309, 2000)
    good = _dump(_base())
    target = rng.choice([b'"N": 20', b'"T": 1', b'"effort": 1', b'"q": [0]'])
    key = target.split(b":")[0]
    value = digits.encode() if not target.endswith(b"]") else b"[" + digits.encode() + b"]"
    if rng.random() < 0.3:
        return _dump({"problem": _base(), "deadline": 0}).replace(b'"deadline": 0', b'"deadline": ' + digits.encode())
    return good.replace(target, key + b": " + value, 1)


def unknown_key(rng: random.Random) -> bytes:
    data = _base()
    section = rng.choice([None, "model", "initial", "horizon", "cost", "transcription", "solver", "output"])
    target = data if section is None else data.setdefault(section, {})
    target[_name(rng)] = rng.choice([1, "a", None, [1], {"b": 2}])
    return _dump(data)


def unknown_name(rng: random.Random) -> bytes:
    data = _base()
    path = rng.choice([("model", "name"), ("transcription", "method"), ("method",), ("solver", "name")])
    return _dump(_set(data, path, _name(rng)))


def wrong_length(rng: random.Random) -> bytes:
    section, key = rng.choice(VECTOR)
    return _dump(_set(_base(), (section, key), [0.0] * rng.randint(2, 6)))


def non_finite(rng: random.Random) -> bytes:
    data = _base()
    value = rng.choice([float("nan"), float("inf"), -float("inf")])
    if rng.random() < 0.5:
        return _dump(_set(data, rng.choice(NUMERIC), value))
    return _dump(_set(data, rng.choice(VECTOR), [value]))


def broken_bytes(rng: random.Random) -> bytes:
    good = _dump(_base())
    if rng.random() < 0.5:
        return good[:rng.randint(1, len(good) - 2)]  # truncated: braces never balance
    i = rng.randrange(len(good))
    return good[:i] + bytes([rng.choice([0xff, 0xfe, 0xc0])]) + good[i + 1:]  # never valid UTF-8


def not_an_object(rng: random.Random) -> bytes:
    return rng.choice([b"[]", b"[1, 2]", b"42", b'"plan"', b"null", b"true", b"", b"   "])


def surrogate(rng: random.Random) -> bytes:
    path = rng.choice([("name",), ("description",), ("model", "name")])
    return _dump(_set(_base(), path, "a\ud800" + _name(rng, 3)))


def bad_envelope(rng: random.Random) -> bytes:
    envelope = {"problem": _base()}
    key, value = rng.choice([("request_id", {"a": 1}), ("request_id", [1]), ("request_id", True),
                             ("request_id", "r" * rng.randint(129, 400)), ("request_id", ""),
                             ("encoding", _name(rng)), ("schema_version", rng.randint(2, 99)),
                             ("deadline", rng.choice([0, -1, "soon", True, 1e9])), (_name(rng), 1)])
    envelope[key] = value
    return _dump(envelope)


def deep(rng: random.Random) -> bytes:
    depth = rng.randint(1000, 60_000)
    return rng.choice([b"[" * depth, b'{"a":' * depth, b"[" * depth + b"]" * depth])


def missing(rng: random.Random) -> bytes:
    data = _base()
    del data[rng.choice(["model", "horizon"])]
    return _dump(data)


def sweep(rng: random.Random) -> bytes:
    return _dump({**_base(), "sweep": {"horizon.T": [1, rng.uniform(1.5, 3)]}})


def _urdf(rng: random.Random, mass: str = "1", inertia: str = "0.01 0 0 0.01 0 0.01", axis: str = "0 0 1",
          prolog: str = "", links: int = 1) -> str:
    ixx, ixy, ixz, iyy, iyz, izz = inertia.split()
    body = "".join(
        f'<link name="l{k}"><inertial><origin xyz="0.2 0 0"/><mass value="{mass if k == links - 1 else 1}"/>'
        f'<inertia ixx="{ixx}" ixy="{ixy}" ixz="{ixz}" iyy="{iyy}" iyz="{iyz}" izz="{izz}"/></inertial></link>'
        f'<joint name="j{k}" type="revolute"><parent link="{"base" if k == 0 else f"l{k - 1}"}"/><child link="l{k}"/>'
        f'<axis xyz="{axis}"/><limit lower="-3" upper="3" effort="10" velocity="5"/></joint>' for k in range(links))
    return f'{prolog}<robot name="{_name(rng, 4)}"><link name="base"/>{body}</robot>'


def bad_urdf(rng: random.Random) -> bytes:
    """A URDF that is not a robot: an entity, a non-finite or negative mass, an indefinite or
    triangle-breaking inertia, a zero axis, broken XML, or more joints than the service takes."""
    kind = rng.randrange(8)
    text = {0: lambda: _urdf(rng, mass="&m;", prolog='<!DOCTYPE robot [<!ENTITY m "5">]>'),
            1: lambda: _urdf(rng, mass=rng.choice(["nan", "inf", "-inf"])),
            2: lambda: _urdf(rng, mass=str(-rng.uniform(0.1, 5))),
            3: lambda: _urdf(rng, inertia="0.01 0.05 0 0.01 0 0.01"),
            4: lambda: _urdf(rng, inertia="0.01 0 0 0.01 0 0.05"),
            5: lambda: _urdf(rng, axis="0 0 0"),
            6: lambda: _urdf(rng)[: rng.randint(10, 120)],
            7: lambda: _urdf(rng, links=rng.randint(31, 60))}[kind]()
    data = _base()
    data["model"] = {"urdf_text": text}
    data["initial"], data["final"] = {"q": [0.0]}, {"q": [0.1]}
    return _dump(data)


def bad_warm_start(rng: random.Random) -> bytes:
    """A warm-start option of the wrong type or size (a well-formed one naming nothing is solved cold:
    not a bad request)."""
    key = rng.choice(["warm_start", "warm_token"])
    value = rng.choice([3.5, True, "", "x" * rng.randint(129, 300), "line\nbreak", ["a"], {"id": "a"}])
    return _dump({"problem": _base(), "request_id": _name(rng), key: value})


GENERATORS: tuple[Callable[[random.Random], bytes], ...] = (
    wrong_type, out_of_range, too_large, huge_number, unknown_key, unknown_name, wrong_length, non_finite, broken_bytes,
    not_an_object, surrogate, bad_envelope, deep, missing, sweep, bad_urdf, bad_warm_start)


def bad_requests(seed: int, count: int) -> list[tuple[str, bytes]]:
    """``count`` generated bad requests as ``(generator name, payload)``, reproducible from ``seed``;
    the generators take turns so that each kind is well represented."""
    rng = random.Random(seed)
    return [(GENERATORS[i % len(GENERATORS)].__name__, GENERATORS[i % len(GENERATORS)](rng)) for i in range(count)]
