"""``collocate serve --ros2``: the options of the ROS 2 node (:mod:`service.ros2.adapter`).

Importing this module imports neither Zenoh's ROS side nor rosbags: ``collocate serve`` without
``--ros2`` pays nothing for it.
"""

from __future__ import annotations

import argparse
import os

from service.config import ConfigError

_DEFAULT_ROUTER = "tcp/localhost:7447"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``--ros2*`` options to the ``serve`` parser."""
    g = parser.add_argument_group("ROS 2 (rmw_zenoh; docs/ros2.md)")
    g.add_argument("--ros2", action="store_true",
                   help="also be a ROS 2 node on an rmw_zenoh router: the service collocate_interfaces/srv/"
                        "PlanJointTrajectory and every answer as trajectory_msgs/msg/JointTrajectory")
    g.add_argument("--ros2-connect", action="append", metavar="ENDPOINT", default=None,
                   help=f"the router's endpoint, repeatable (default: {_DEFAULT_ROUTER}, rmw_zenohd's)")
    g.add_argument("--ros2-config", metavar="FILE.json5", default=None,
                   help="Zenoh session configuration of the node (default: $ZENOH_SESSION_CONFIG_URI, else a "
                        "client of --ros2-connect)")
    g.add_argument("--ros2-domain", type=int, default=None, metavar="ID",
                   help="ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else 0)")
    g.add_argument("--ros2-namespace", default="/", metavar="NS", help="the node's namespace (default: /)")
    g.add_argument("--ros2-node", default="collocate", metavar="NAME", help="the node's name (default: collocate)")
    g.add_argument("--ros2-service", default="~/plan", metavar="NAME",
                   help="the service's name (default: ~/plan, i.e. /collocate/plan)")
    g.add_argument("--ros2-topic", default="~/trajectory", metavar="NAME",
                   help="the topic every answer is published on (default: ~/trajectory)")
    g.add_argument("--ros2-publish", choices=("ok", "all", "none"), default="ok",
                   help="which answers are published: ok = converged solves (default), all = every answer with a "
                        "trajectory, none")
    g.add_argument("--ros2-distro", default=None, metavar="DISTRO",
                   help="jazzy or kilted (default: $ROS_DISTRO, else jazzy); humble is refused")


def options_from_args(args: argparse.Namespace):
    """The :class:`~service.ros2.adapter.Ros2Options` of ``--ros2``, or ``None`` without it.

    Raises:
        ConfigError: an invalid option, naming it.
    """
    if not getattr(args, "ros2", False):
        return None
    try:
        from service.ros2.adapter import Ros2Options
    except ImportError as exc:
        raise ConfigError(f"--ros2 needs the ros2 extra (pip install 'collocate[ros2]'): {exc}") from None

    domain = args.ros2_domain
    if domain is None:
        text = os.environ.get("ROS_DOMAIN_ID", "").strip()
        try:
            domain = int(text) if text else 0
        except ValueError:
            raise ConfigError(f"ROS_DOMAIN_ID: expected an integer, got {text!r}") from None
    config_file = args.ros2_config or os.environ.get("ZENOH_SESSION_CONFIG_URI") or None
    distro = args.ros2_distro or os.environ.get("ROS_DISTRO") or "jazzy"
    return Ros2Options(connect=tuple(args.ros2_connect) if args.ros2_connect else None, config_file=config_file,
                       domain=domain, namespace=args.ros2_namespace, node=args.ros2_node, service=args.ros2_service,
                       topic=args.ros2_topic, publish=args.ros2_publish, distro=distro).validate()


def make_adapter(options, limits):
    """The :class:`~service.ros2.adapter.Ros2Adapter` of ``options`` (``None`` gives ``None``).

    Raises:
        ConfigError: rosbags is missing (the ``ros2`` extra) or an option is invalid.
    """
    if options is None:
        return None
    try:
        from service.ros2.adapter import Ros2Adapter
        return Ros2Adapter(options, limits)
    except ImportError as exc:
        raise ConfigError(f"--ros2 needs the ros2 extra (pip install 'collocate[ros2]'): {exc}") from None


__all__ = ["add_arguments", "options_from_args", "make_adapter"]
