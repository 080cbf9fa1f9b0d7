"""The rmw_zenoh wire format, as rmw_zenoh's ``docs/design.md`` states it (Jazzy >= 0.2.4 and Kilted).

Pure functions and small values, no Zenoh session, so the adapter and the tests share them:

* names: ROS 2 topic and service names resolved to fully qualified names, and the mangling of
  ``/`` to ``%`` in liveliness keys;
* data keys ``<domain_id>/<fully qualified name without its leading />/<DDS type name>/<type hash>``,
  e.g. ``0/chatter/std_msgs::msg::dds_::String_/RIHS01_df66...``;
* liveliness tokens ``@ros2_lv/<domain_id>/<session id>/<node id>/<entity id>/<NN|MP|MS|SS|SC>/<enclave>/
  <namespace>/<node name>[/<name>/<type>/<hash>/<qos>]``, with the compact QoS text in which a policy
  equal to rmw_zenoh's default is left empty;
* the 33-byte attachment of every publication, request and reply: sequence number (int64 LE),
  source timestamp (ns since the UNIX epoch, int64 LE), a length byte 16 and a 16-byte GID.

Humble's rmw_zenoh is not spoken: it puts ``TypeHashNotSupported`` where the hash goes and an
attachment of another form (:data:`HUMBLE_HASH`, :func:`unpack_attachment`).
"""

from __future__ import annotations

import re
import struct
import time
from dataclasses import dataclass

import xxhash

ADMIN_SPACE = "@ros2_lv"
HUMBLE_HASH = "TypeHashNotSupported"
GID_SIZE = 16
ATTACHMENT_SIZE = 33
_ATTACHMENT = struct.Struct("<qqB16s")

NODE, PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT = "NN", "MP", "MS", "SS", "SC"
_TOKEN = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")

# rmw's QoS policy values (rmw/types.h) and rmw_zenoh's defaults (its qos.cpp): a policy equal to
# the default is written as nothing in a liveliness token.
RELIABLE, BEST_EFFORT = 1, 2
TRANSIENT_LOCAL, VOLATILE = 1, 2
KEEP_LAST, KEEP_ALL = 1, 2
AUTOMATIC = 1
INFINITE = (9223372036, 854775807)  # RMW_DURATION_INFINITE as (s, ns)


class WireError(ValueError):
    """A name, key, token or attachment that is not of the rmw_zenoh form (the message says why)."""


# --- names ---------------------------------------------------------------------------------------

def _check_tokens(text: str, what: str) -> None:
    for token in text.split("/"):
        if not _TOKEN.match(token):
            raise WireError(f"{what}: {token!r} is not a ROS name token (a letter or '_', then letters, "
                            "digits or '_')")


def validate_namespace(namespace: str) -> str:
    """A node namespace: ``/`` or ``/a/b`` (a leading ``/`` is added when missing).

    Raises:
        WireError: naming the namespace.
    """
    if not isinstance(namespace, str):
        raise WireError(f"namespace: expected text, got {type(namespace).__name__}")
    ns = namespace if namespace.startswith("/") else "/" + namespace
    if ns != "/":
        if ns.endswith("/"):
            raise WireError(f"namespace {namespace!r}: must not end with '/'")
        _check_tokens(ns[1:], f"namespace {namespace!r}")
    return ns


def validate_node_name(name: str) -> str:
    """A node name: one ROS name token.

    Raises:
        WireError: naming the node name.
    """
    if not isinstance(name, str) or not _TOKEN.match(name):
        raise WireError(f"node name {name!r}: expected one token (a letter or '_', then letters, digits or '_')")
    return name


def resolve_name(name: str, namespace: str, node: str) -> str:
    """The fully qualified name of a topic or service name, by ROS 2's rules.

    ``/a/b`` is absolute; ``a/b`` is relative to the namespace; ``~/a`` (or ``~``) is private, relative
    to the node's own fully qualified name.

    Args:
        name: the name as given.
        namespace: the node's namespace (``/`` or ``/x``).
        node: the node's name.

    Returns:
        The fully qualified name, e.g. ``/collocate/plan``.

    Raises:
        WireError: a name that is not of the ROS 2 form.
    """
    ns = validate_namespace(namespace)
    validate_node_name(node)
    if not isinstance(name, str) or not name:
        raise WireError(f"name {name!r}: expected a ROS name such as /collocate/plan or ~/plan")
    base = ns.rstrip("/")
    if name == "~" or name.startswith("~/"):
        full = f"{base}/{node}" + name[1:]
    elif name.startswith("/"):
        full = name
    else:
        full = f"{base}/{name}"
    if full.endswith("/") or "//" in full:
        raise WireError(f"name {name!r}: empty token")
    _check_tokens(full[1:], f"name {name!r}")
    return full


def mangle(name: str) -> str:
    """``/`` -> ``%`` (an empty name is ``%``), as in liveliness tokens."""
    return name.replace("/", "%") if name else "%"


def dds_type_name(type_name: str) -> str:
    """``pkg/msg/Name`` -> ``pkg::msg::dds_::Name_`` (the CDR type name rmw_zenoh puts in keys).

    Raises:
        WireError: not ``pkg/msg|srv/Name``.
    """
    parts = type_name.split("/") if isinstance(type_name, str) else []
    if len(parts) != 3 or parts[1] not in ("msg", "srv") or not all(parts):
        raise WireError(f"type {type_name!r}: expected pkg/msg/Name or pkg/srv/Name")
    return f"{parts[0]}::{parts[1]}::dds_::{parts[2]}_"


def data_key(domain: int, fq_name: str, type_name: str, type_hash: str) -> str:
    """The key of a topic's samples or a service's queries."""
    return f"{domain}/{fq_name.strip('/')}/{dds_type_name(type_name)}/{type_hash}"


# --- QoS -------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class QoS:
    """The QoS of an entity as a liveliness token carries it (rmw's values; durations as (s, ns))."""

    reliability: int = RELIABLE
    durability: int = VOLATILE
    history: int = KEEP_LAST
    depth: int = 42
    deadline: tuple[int, int] = INFINITE
    lifespan: tuple[int, int] = INFINITE
    liveliness: int = AUTOMATIC
    lease: tuple[int, int] = INFINITE

    def text(self) -> str:
        """The compact form: ``R:D:H,depth:dl_s,dl_ns:ls_s,ls_ns:L,lease_s,lease_ns``, each value left
        empty when it equals rmw_zenoh's default (:data:`DEFAULT_QOS`)."""
        d = DEFAULT_QOS

        def v(value, default) -> str:
            return "" if value == default else str(value)

        return ":".join([
            v(self.reliability, d.reliability),
            v(self.durability, d.durability),
            f"{v(self.history, d.history)},{v(self.depth, d.depth)}",
            f"{v(self.deadline[0], d.deadline[0])},{v(self.deadline[1], d.deadline[1])}",
            f"{v(self.lifespan[0], d.lifespan[0])},{v(self.lifespan[1], d.lifespan[1])}",
            f"{v(self.liveliness, d.liveliness)},{v(self.lease[0], d.lease[0])},{v(self.lease[1], d.lease[1])}",
        ])


DEFAULT_QOS = QoS()  # rmw_zenoh's own default profile
TOPIC_QOS = QoS(depth=10)    # rclcpp's default for a publisher: reliable, volatile, keep last 10
SERVICE_QOS = QoS(depth=10)  # rmw_qos_profile_services_default


# --- liveliness tokens -----------------------------------------------------------------------------

def node_token(domain: int, zid: str, node_id: int, namespace: str, node: str, enclave: str = "") -> str:
    """The liveliness token of a node (``NN``)."""
    return "/".join([ADMIN_SPACE, str(domain), zid, str(node_id), str(node_id), NODE, mangle(enclave),
                     mangle(validate_namespace(namespace)), validate_node_name(node)])


def entity_token(domain: int, zid: str, node_id: int, entity_id: int, kind: str, namespace: str, node: str,
                 fq_name: str, type_name: str, type_hash: str, qos: QoS, enclave: str = "") -> str:
    """The liveliness token of a publisher, subscription, service server or client.

    Raises:
        WireError: an unknown kind, or a malformed name or type.
    """
    if kind not in (PUBLISHER, SUBSCRIPTION, SERVICE, CLIENT):
        raise WireError(f"entity kind {kind!r}: expected one of MP, MS, SS, SC")
    head = node_token(domain, zid, node_id, namespace, node, enclave).split("/")
    head[4], head[5] = str(entity_id), kind
    return "/".join(head + [mangle(fq_name), dds_type_name(type_name), type_hash, qos.text()])


def gid_of(token: str) -> bytes:
    """The 16-byte GID of an entity: XXH3-128 of its liveliness token, low 64 bits first, each
    little-endian (how rmw_zenoh derives the GIDs its graph reports)."""
    value = xxhash.xxh3_128_intdigest(token.encode())
    return (value & (2 ** 64 - 1)).to_bytes(8, "little") + (value >> 64).to_bytes(8, "little")


# --- the attachment --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Attachment:
    """What travels beside every sample, request and reply.

    Attributes:
        sequence: the publisher's or the client's sequence number.
        timestamp_ns: source time, ns since the UNIX epoch.
        gid: the publisher's or the client's 16-byte GID.
    """

    sequence: int
    timestamp_ns: int
    gid: bytes

    def pack(self) -> bytes:
        """The 33 bytes."""
        if len(self.gid) != GID_SIZE:
            raise WireError(f"gid: expected {GID_SIZE} bytes, got {len(self.gid)}")
        return _ATTACHMENT.pack(self.sequence, self.timestamp_ns, GID_SIZE, bytes(self.gid))


def now_ns() -> int:
    """The wall clock in ns since the UNIX epoch (the attachments' source timestamp)."""
    return time.time_ns()


def unpack_attachment(data: bytes | None) -> Attachment:
    """Read a 33-byte attachment.

    Raises:
        WireError: missing, or not of the form of rmw_zenoh_cpp >= 0.2.4 (Jazzy) and Kilted.
    """
    form = "the 33-byte attachment of rmw_zenoh_cpp >= 0.2.4 (Jazzy) or Kilted"
    if not data:
        raise WireError(f"no attachment: expected {form} (sequence number, timestamp, GID)")
    if len(data) != ATTACHMENT_SIZE:
        raise WireError(f"attachment of {len(data)} bytes: expected {form}; an older rmw_zenoh "
                        "(Humble, Jazzy before 0.2.4) is not supported")
    sequence, stamp, size, gid = _ATTACHMENT.unpack(bytes(data))
    if size != GID_SIZE:
        raise WireError(f"attachment: GID length byte {size}, expected {GID_SIZE} ({form})")
    return Attachment(sequence, stamp, gid)


def split_data_key(key: str) -> tuple[str, str, str, str] | None:
    """``(domain, name without leading /, DDS type, hash)`` of a data key, or ``None`` when it has fewer
    than four chunks."""
    parts = key.split("/")
    if len(parts) < 4:
        return None
    return parts[0], "/".join(parts[1:-2]), parts[-2], parts[-1]


__all__ = ["ADMIN_SPACE", "HUMBLE_HASH", "GID_SIZE", "ATTACHMENT_SIZE", "NODE", "PUBLISHER", "SUBSCRIPTION",
           "SERVICE", "CLIENT", "WireError", "QoS", "DEFAULT_QOS", "TOPIC_QOS", "SERVICE_QOS", "validate_namespace",
           "validate_node_name", "resolve_name", "mangle", "dds_type_name", "data_key", "node_token", "entity_token",
           "gid_of", "Attachment", "now_ns", "unpack_attachment", "split_data_key"]
