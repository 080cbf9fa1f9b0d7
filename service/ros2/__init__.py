"""ROS 2 on rmw_zenoh: the planning service as a ROS 2 node, with no ROS 2 installed (docs/ros2.md).

Modules: :mod:`service.ros2.wire` (rmw_zenoh's keys, liveliness tokens, QoS text and attachment),
:mod:`service.ros2.typesupport` (the ROS 2 types, their RIHS01 hashes and CDR, through rosbags),
:mod:`service.ros2.adapter` (the node: a ``JointTrajectory`` publisher and the
``collocate_interfaces/srv/PlanJointTrajectory`` service, handing requests to the service's
scheduler), :mod:`service.ros2.cli` (``collocate serve --ros2``).  Importing this package imports
nothing else.
"""

__all__ = ["wire", "typesupport", "adapter", "cli"]
