"""What the nodes say to each other: topic names, the QoS of each role, and the
conversions between messages and plain numbers (poses, stamps).

Every formation topic is reliable; commands keep the last one only, the others the last
10; each role has its own profile so that one can change without touching the others.
"""
from __future__ import annotations

import importlib

from builtin_interfaces.msg import Time as TimeMsg
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..core.stamps import seconds_ns, split_ns, stamp_ns
from ..core.unicycle import planar_pose, yaw_to_quaternion

__all__ = [
    "ODOM_QOS", "CMD_QOS", "POSE_QOS", "CLOCK_QOS", "LATCHED_QOS", "QOS",
    "odom_topic", "cmd_topic", "pose_topic", "CLOCK_TOPIC", "READY_TOPIC",
    "stamp_ns", "ns_stamp", "seconds_stamp", "odom_pose", "set_planar_pose", "formation_topics",
    "message_class",
]

#: Odometry (robot -> agent), commands (agent -> robot), the agent's control-point pose.
ODOM_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Commands are latest-value: keep last 1, so a link that loses or stalls never replays a
#: backlog of old commands (a stale command is worse than none); reliable, to match the
#: reliable subscriptions of robot drivers, and in lock-step there is one command per step.
CMD_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
POSE_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: ``/clock`` of a lock-step run.
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Latched (reliable, transient local, depth 1): a late subscriber still gets the last one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: The profile of the formation's topics (what a probe in a test uses).
QOS = ODOM_QOS

CLOCK_TOPIC = "/clock"
READY_TOPIC = "/recorder/ready"


def odom_topic(robot: str) -> str:
    return f"/{robot}/odom"


def cmd_topic(robot: str) -> str:
    return f"/{robot}/cmd_vel"


def pose_topic(robot: str) -> str:
    return f"/{robot}/pose"


def ns_stamp(ns: int) -> TimeMsg:
    """Integer nanoseconds as a ``builtin_interfaces/Time``."""
    sec, nanosec = split_ns(ns)
    return TimeMsg(sec=sec, nanosec=nanosec)


def seconds_stamp(t: float) -> TimeMsg:
    """Seconds (a simulated time) as a ``builtin_interfaces/Time``, rounded to the nanosecond."""
    return ns_stamp(seconds_ns(t))


def odom_pose(msg) -> tuple[float, float, float] | None:
    """``(x, y, theta)`` of a nav_msgs/Odometry, or ``None`` when a field is not finite."""
    return planar_pose(msg.pose.pose)


def set_planar_pose(pose, x: float, y: float, theta: float) -> None:
    """Write a planar pose into a geometry_msgs/Pose (a rotation about z)."""
    pose.position.x, pose.position.y = x, y
    o = pose.orientation
    _, _, o.z, o.w = yaw_to_quaternion(theta)


def formation_topics(robots) -> dict[str, str]:
    """The topics a formation run publishes, with their types."""
    out = {}
    for r in robots:
        out[cmd_topic(r)] = "geometry_msgs/msg/Twist"
        out[odom_topic(r)] = "nav_msgs/msg/Odometry"
        out[pose_topic(r)] = "geometry_msgs/msg/PoseStamped"
    out[CLOCK_TOPIC] = "rosgraph_msgs/msg/Clock"
    out["/rosout"] = "rcl_interfaces/msg/Log"
    out["/parameter_events"] = "rcl_interfaces/msg/ParameterEvent"
    return out


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (what rosidl_runtime_py's get_message does)."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)
