"""Shared helpers of the ROS 2 tests: a loopback Zenoh router, a ROS 2 caller and listener written
from rmw_zenoh's design document (the independent peers are in test_oxidros.py and test_official.py),
and a ``collocate serve --ros2`` subprocess."""

from __future__ import annotations

import json
import queue

import zenoh

from service.config import pick_free_port
from service.ros2 import wire
from service.ros2.typesupport import RESPONSE_TYPE, SERVICE_TYPE, TRAJECTORY_TYPE, TypeSupport
from tests.service.instances import ServiceProcess

TYPES = TypeSupport("jazzy")


def router() -> tuple[zenoh.Session, str]:
    """A Zenoh router on a free loopback port: ``(session, endpoint)``; close the session when done."""
    endpoint = f"tcp/127.0.0.1:{pick_free_port()}"
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("router"))
    conf.insert_json5("listen/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf), endpoint


def client_session(endpoint: str) -> zenoh.Session:
    """A client session of the router at ``endpoint``."""
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps("client"))
    conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    return zenoh.open(conf)


def service_key(name: str = "/collocate/plan", domain: int = 0) -> str:
    return wire.data_key(domain, name, SERVICE_TYPE, TYPES.type_hash(SERVICE_TYPE))


def topic_key(name: str = "/collocate/trajectory", domain: int = 0) -> str:
    return wire.data_key(domain, name, TRAJECTORY_TYPE, TYPES.type_hash(TRAJECTORY_TYPE))


GID = bytes(range(16))


def call(session: zenoh.Session, payload: bytes, *, key: str | None = None, sequence: int = 7,
         attachment: bytes | None = None, timeout: float = 60.0) -> list:
    """One service call as rmw_zenoh's client makes it (target ALL_COMPLETE, the 33-byte attachment):
    every reply, as ``("ok", response, Attachment)`` or ``("err", text, None)``."""
    att = attachment if attachment is not None else wire.Attachment(sequence, wire.now_ns(), GID).pack()
    out = []
    for reply in session.get(key or service_key(), payload=payload, attachment=att,
                             target=zenoh.QueryTarget.ALL_COMPLETE, timeout=timeout):
        if reply.ok is not None:
            meta = wire.unpack_attachment(reply.ok.attachment.to_bytes() if reply.ok.attachment else None)
            out.append(("ok", TYPES.decode(reply.ok.payload.to_bytes(), RESPONSE_TYPE), meta))
        else:
            out.append(("err", reply.err.payload.to_bytes().decode(), None))
    return out


class Listener:
    """A subscription to the trajectory topic: every sample's ``(JointTrajectory, Attachment)``."""

    def __init__(self, session: zenoh.Session, key: str | None = None) -> None:
        self.samples: queue.Queue = queue.Queue()
        self._sub = session.declare_subscriber(key or topic_key(), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        self.samples.put((sample.payload.to_bytes(), att))

    def drain(self) -> None:
        """Forget what was heard so far."""
        while not self.samples.empty():
            self.samples.get_nowait()

    def next(self, timeout: float = 60.0):
        payload, att = self.samples.get(timeout=timeout)
        return TYPES.decode(payload, TRAJECTORY_TYPE), wire.unpack_attachment(att)

    def close(self) -> None:
        self._sub.undeclare()


def ros2_service(endpoint: str, instance: str = "ros2", *extra: str, workers: int = 1) -> ServiceProcess:
    """``collocate serve --ros2`` (as ``python -m service serve``) on a free port, a client of the router."""
    return ServiceProcess(instance, workers=workers, extra=("--ros2", "--ros2-connect", endpoint, *extra),
                          env={"ROS_DOMAIN_ID": "", "ZENOH_SESSION_CONFIG_URI": "", "ROS_DISTRO": ""})
