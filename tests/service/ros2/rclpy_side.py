"""The official side of test_official.py, run by the Python of the ``ros2-test`` extra (rclpy, the
type-description generator), never by the suite's own: it imports nothing of collocate.

``python rclpy_side.py hashes PACKAGE_DIR``: the official generator's hashes of the package's
service types and the shipped type descriptions' hashes of the messages, as JSON.
``python rclpy_side.py decode TYPE`` (CDR on stdin): rclpy's ``deserialize_message``, as JSON.
``python rclpy_side.py encode TYPE`` (JSON on stdin): rclpy's ``serialize_message``, as hex.
"""

import contextlib
import importlib
import json
import sys
import tempfile
from pathlib import Path

MESSAGES = ("trajectory_msgs/msg/JointTrajectory", "trajectory_msgs/msg/JointTrajectoryPoint",
            "sensor_msgs/msg/JointState", "std_msgs/msg/Header", "builtin_interfaces/msg/Time",
            "builtin_interfaces/msg/Duration", "service_msgs/msg/ServiceEventInfo")
INCLUDES = ("sensor_msgs", "trajectory_msgs", "std_msgs", "builtin_interfaces", "service_msgs")


def hashes(package: Path) -> dict:
    from rosidl_adapter.srv import convert_srv_to_idl
    from rosidl_generator_type_description import generate_type_hash

    share = Path(sys.prefix) / "share"
    out = {}
    for name in MESSAGES:
        pkg, _, typ = name.split("/")
        shipped = json.loads((share / pkg / "msg" / f"{typ}.json").read_text())
        out[name] = shipped["type_hashes"][0]["hash_string"]
    work = Path(tempfile.mkdtemp())
    for srv in sorted((package / "srv").glob("*.srv")):
        convert_srv_to_idl(package, package.name, srv.relative_to(package), work / "idl" / "srv")
    args = {"package_name": package.name, "output_dir": str(work / "json"),
            "idl_tuples": [f"{work / 'idl'}:srv/{p.name}" for p in sorted((work / "idl" / "srv").glob("*.idl"))],
            "include_paths": [f"{p}:{share / p}" for p in INCLUDES]}
    (work / "args.json").write_text(json.dumps(args))
    for path in generate_type_hash(str(work / "args.json")):
        for entry in json.loads(Path(path).read_text())["type_hashes"]:
            if entry["type_name"].startswith(package.name + "/"):
                out[entry["type_name"]] = entry["hash_string"]
    return out


def message_class(name: str):
    pkg, kind, typ = name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), typ)


def to_data(msg):
    if hasattr(msg, "get_fields_and_field_types"):
        return {f: to_data(getattr(msg, f)) for f in msg.get_fields_and_field_types()}
    if isinstance(msg, (list, tuple)) or type(msg).__name__ in ("array", "ndarray"):
        return [to_data(x) for x in msg]
    return msg


def from_data(cls, data: dict):
    msg = cls()
    for field, ftype in msg.get_fields_and_field_types().items():
        value = data[field]
        base = ftype.split("<")[-1].rstrip(">") if ftype.startswith("sequence<") else ftype
        if "/" in base:  # a nested message, or a sequence of them
            sub = message_class(base.replace("/", "/msg/", 1))
            value = [from_data(sub, v) for v in value] if ftype.startswith("sequence<") else from_data(sub, value)
        setattr(msg, field, value)
    return msg


def main(argv: list[str]) -> int:
    if argv[0] == "hashes":
        with contextlib.redirect_stdout(sys.stderr):  # the adapter reports the files it writes
            out = hashes(Path(argv[1]))
        print(json.dumps(out))
        return 0
    from rclpy.serialization import deserialize_message, serialize_message

    cls = message_class(argv[1])
    if argv[0] == "decode":
        print(json.dumps(to_data(deserialize_message(sys.stdin.buffer.read(), cls))))
    elif argv[0] == "encode":
        print(serialize_message(from_data(cls, json.loads(sys.stdin.read()))).hex())
    else:
        raise SystemExit(f"unknown command {argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
