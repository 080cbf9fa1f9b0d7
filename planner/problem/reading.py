"""Problems in: reading TOML files, JSON text and mappings into a validated :class:`Problem`.

``Problem`` (:mod:`planner.problem.schema`) checks types and ranges on its own; every error becomes
one :class:`~planner.errors.ProblemError` whose ``field`` is a dotted path such as
``limits.tau_max`` and whose text says why.  Checking a problem against its model is
:mod:`planner.problem.binding`.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any, Mapping

from pydantic import ValidationError

from planner.dynamics.urdf import read_urdf_file
from planner.errors import ProblemError
from planner.problem.methods import method_names
from planner.problem.schema import JSON_SCHEMA_DIALECT, SCHEMA_VERSION, Problem


_TYPE_TAGS = {"float", "int", "str", "bool", "none", "dict", "list"}


def _is_type_tag(part) -> bool:
    """pydantic inserts union-member names (``float``, ``list[float]``...) into error locations."""
    return isinstance(part, str) and (part in _TYPE_TAGS or ("[" in part and part.endswith("]"))
                                      or part.startswith("constrained-"))


def _loc(loc: tuple) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif not _is_type_tag(part):
            out += ("." if out else "") + str(part)
    return out


_STRICT_TYPES = {"int_type", "float_type", "bool_type", "string_type", "list_type", "dict_type", "model_type"}
_JSON_TYPES = {"str": "a string", "bool": "a boolean", "int": "an integer", "float": "a number", "list": "an array",
               "dict": "an object", "NoneType": "null"}


def _from_validation(err: ValidationError) -> ProblemError:
    """The most informative pydantic error as one ProblemError naming its field."""
    errors = err.errors(include_url=False)
    # union members produce one error each; prefer the one that is not a type mismatch
    best = errors[0]
    for e in errors:
        if e["type"] not in ("float_type", "literal_error", "none_required", "int_type", "list_type", "float_parsing"):
            best = e
            break
    field = _loc(best["loc"]) or None
    msg = best["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, "):]
        if ":" in msg and msg.split(":")[0].replace("_", "").isalnum() and msg.split(":")[0] in Problem.model_fields:
            field, msg = msg.split(":", 1)[0], msg.split(":", 1)[1].strip()
    if msg.startswith("[") and "]: " in msg and field is not None:  # a list validator names the entry
        index, msg = msg.split(": ", 1)
        field += index
    if best["type"] == "extra_forbidden":
        msg = "unknown field"
    if best["type"] == "missing":
        msg = "required field is missing"
    if "input" in best and best["type"] in _STRICT_TYPES:  # strict mode: say what came instead
        got = best["input"]
        if best["type"] == "float_type" and type(got) is int:
            msg = "too large a number"  # an integer beyond the float range
        else:
            msg = f"{msg}, got {_JSON_TYPES.get(type(got).__name__, type(got).__name__)}"
    if "input" in best and best["type"] in ("finite_number",):
        msg = f"must be finite, got {best['input']}"
        if field and field.startswith(("initial.", "final.")):
            msg += "; an entry left free is written \"free\" (or null in JSON)"
    return ProblemError(field, msg)


def parse_problem(data: Mapping | str | bytes | Problem, *, strict: bool = False) -> Problem:
    """Validate a problem given as a mapping, a JSON text or a :class:`Problem`.

    Args:
        data: the problem.
        strict: no type coercion (pydantic strict mode): ``"20"`` is not an integer and ``true``
            is not a number (what the service asks of remote requests).

    Raises:
        ProblemError: naming the first offending field.
    """
    if isinstance(data, Problem):
        return data
    if isinstance(data, (str, bytes, bytearray)):
        try:
            data = json.loads(data)
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ProblemError(None, f"malformed JSON: {exc}") from None
    if not isinstance(data, Mapping):
        raise ProblemError(None, f"a problem is a JSON object / TOML table, got {type(data).__name__}")
    try:
        return Problem.model_validate(dict(data), strict=strict)
    except ValidationError as exc:
        raise _from_validation(exc) from None


def load_problem(path: str | Path) -> Problem:
    """Read a problem file (``.toml`` or ``.json``).

    A file is read as strictly as a service request (``parse_problem(..., strict=True)``): TOML and
    JSON have numbers, booleans and strings of their own, so ``N = "100"`` is refused as it is over
    the wire.  Only Python callers (:func:`parse_problem` of a mapping) get pydantic's coercion,
    for NumPy scalars and the like.

    Raises:
        ProblemError: unreadable file, bad syntax (field ``None``, reason with the line), or an
            invalid field.
    """
    path = Path(path)
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise ProblemError(None, f"cannot read {path}: {exc.strerror or exc}") from None
    if path.suffix.lower() == ".json":
        return _resolve_files(parse_problem(text, strict=True), path.parent)
    try:
        data = tomllib.loads(text.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ProblemError(None, f"{path.name}: invalid TOML: {exc}") from None
    return _resolve_files(parse_problem(data, strict=True), path.parent)


def _resolve_files(problem: Problem, folder: Path) -> Problem:
    """A relative ``model.urdf`` is relative to the problem file's folder."""
    urdf = problem.model.urdf
    if urdf is None or Path(urdf).is_absolute():
        return problem
    model = problem.model.model_copy(update={"urdf": str((folder / urdf).resolve())})
    return problem.model_copy(update={"model": model})


def inline_files(problem: Problem) -> Problem:
    """The problem with its ``model.urdf`` file read into ``model.urdf_text`` (its label kept), so
    that it can travel: what a client sends a service, which reads no files.

    Raises:
        ModelError: (field ``model.urdf``) the file is unreadable, too large or not UTF-8.
    """
    if problem.model.urdf is None:
        return problem
    model = problem.model.model_copy(update={"urdf": None, "urdf_text": read_urdf_file(problem.model.urdf)})
    return problem.model_copy(update={"model": model})


def shipped_problems_dir() -> Path:
    """The shipped problem files (``problems/*.toml``): package data of :mod:`planner.problem`
    (``shipped`` links to the checkout's ``problems/``; a wheel holds the files themselves)."""
    return (Path(__file__).parent / "shipped").resolve()


def problem_json_schema() -> dict:
    """JSON Schema of a problem (the request schema of the service)."""
    schema = Problem.model_json_schema()
    schema["properties"]["method"]["enum"] = list(method_names())
    return {"$schema": JSON_SCHEMA_DIALECT, "$id": f"urn:collocate:problem:v{SCHEMA_VERSION}", **schema}


def with_overrides(problem: Problem, overrides: Mapping[str, Any]) -> Problem:
    """A copy of ``problem`` with dotted fields replaced, e.g. ``{"limits.tau_max": [4.0]}``.

    Raises:
        ProblemError: the path does not exist or the new value is invalid.
    """
    data = problem.to_data()
    data.pop("sweep", None)
    for path, value in overrides.items():
        parts = path.split(".")
        node = data
        for part in parts[:-1]:
            if not isinstance(node, dict):
                raise ProblemError(f"sweep.{path}", "not a field of the problem")
            if node.get(part) is None:  # an optional section left out
                node[part] = {}
            node = node[part]
        if not isinstance(node, dict):
            raise ProblemError(f"sweep.{path}", "not a field of the problem")
        node[parts[-1]] = value
    try:
        return Problem.model_validate(data)
    except ValidationError as exc:
        inner = _from_validation(exc)
        raise ProblemError(f"sweep.{path}" if inner.field is None else inner.field, inner.reason) from None


__all__ = ["parse_problem", "load_problem", "inline_files", "problem_json_schema", "with_overrides",
           "shipped_problems_dir"]
