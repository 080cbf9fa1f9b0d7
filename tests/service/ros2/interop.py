"""Where the independent implementations of ``make interop`` are: the Python of the ``ros2-test``
extra (rclpy and the official type-description generator, in their own venv) and the oxidros-zenoh
peer binary.  The tests run only with ``COLLOCATE_INTEROP`` set (``make test`` skips them); with
``COLLOCATE_INTEROP=require`` (``make interop``) a missing piece fails: a green interop run never
hides a missing install."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.support import REPO


def _required(what: str, path: Path) -> Path:
    mode = os.environ.get("COLLOCATE_INTEROP", "")
    if not mode:
        pytest.skip("an interop test: make interop runs it")
    if path.exists():
        return path
    message = f"{what} not found at {path}: run make interop"
    if mode == "require":
        pytest.fail(message)
    pytest.skip(message)


def ros_python() -> Path:
    """The Python that has rclpy and rosidl_generator_type_description."""
    return _required("the ros2-test venv", Path(os.environ.get("COLLOCATE_ROS2_PYTHON")
                                                or REPO / ".venv-ros2" / "bin" / "python"))


def peer_binary() -> Path:
    """The oxidros-zenoh peer (tests/service/ros2/peer)."""
    default = Path.home() / ".cache" / "collocate" / "ros2-peer" / "debug" / "collocate-ros2-peer"
    return _required("the oxidros-zenoh peer", Path(os.environ.get("COLLOCATE_ROS2_PEER") or default))
