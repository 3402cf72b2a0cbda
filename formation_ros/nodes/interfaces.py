"""What the nodes say to each other and to robot drivers: topic names, the QoS of each
role, the ``cmd_vel`` message type, and the conversions between messages and plain
numbers (poses, stamps).

The QoS of each driver topic is a parameter (``qos.<topic>.reliability``/``depth``,
:func:`topic_qos`).  ``auto``: publishers are reliable (they match reliable and
best-effort subscriptions), subscriptions are best effort in real time (they match
reliable and best-effort publishers: a robot driver publishing sensor-data QoS) and
reliable in lock-step (the package's simulator, where a lost message would cost a resend).
"""
from __future__ import annotations

import importlib
import warnings


def _import_lark_quietly() -> None:
    """rclpy loads a message's type support through rosidl_generator_py, which imports
    rosidl_parser and so lark; the lark-parser 0.12 that comes with ROS 2 from PyPI imports
    ``sre_parse`` and ``sre_constants``, deprecated since Python 3.11: four lines of
    DeprecationWarning at the start of every node.  Import lark once here with exactly
    those two warnings ignored (a ROS install's lark 1.x does not import them)."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=r"module 'sre_(parse|constants)' is deprecated",
                                category=DeprecationWarning)
        try:
            import lark  # noqa: F401
        except ImportError:
            pass


_import_lark_quietly()

from builtin_interfaces.msg import Time as TimeMsg
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from ..core.stamps import seconds_ns, split_ns, stamp_ns
from ..core.unicycle import planar_pose
from .cdr import twist_bytes, twist_stamped_bytes

__all__ = [
    "topic_qos", "cmd_vel_class", "cmd_vel_type_name", "CmdVel", "clock_ns",
    "CLOCK_QOS", "LATCHED_QOS", "MARKER_QOS", "DIAGNOSTICS_QOS", "QOS", "TARGET_QOS",
    "odom_topic", "cmd_topic", "pose_topic", "trail_topic", "target_distance_topic", "clearance_topic",
    "CLOCK_TOPIC", "PROGRESS_TOPIC", "READY_TOPIC", "SCENE_TOPIC", "MARKERS_TOPIC", "DIAGNOSTICS_TOPIC", "ROSOUT_TOPIC",
    "PARAMETER_EVENTS_TOPIC", "LATCHED_TOPICS",
    "stamp_ns", "ns_stamp", "seconds_stamp", "odom_pose", "formation_topics",
    "message_class", "view_topics", "quiet_events",
]

def topic_qos(values, topic: str, role: str) -> QoSProfile:
    """The QoS of ``topic`` (odom, cmd_vel, pose, world_pose) for a ``role`` ("pub" or
    "sub") from a node's validated values (``qos.<topic>.*`` and ``mode``).  The agent's
    ``pose`` is published transient local: a restarted simulator gets each robot's last
    pose from it (and resumes there); volatile subscribers match it as well."""
    reliability = values[f"qos.{topic}.reliability"]
    if reliability == "auto":
        reliable = role == "pub" or values.get("mode", "realtime") == "lockstep"
        reliability = "reliable" if reliable else "best_effort"
    policy = ReliabilityPolicy.RELIABLE if reliability == "reliable" else ReliabilityPolicy.BEST_EFFORT
    latched = topic == "pose" and role == "pub"
    return QoSProfile(depth=values[f"qos.{topic}.depth"], reliability=policy,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


def cmd_vel_class(kind: str):
    """The message class of ``cmd_vel`` for ``cmd_vel_type`` (twist, twist_stamped)."""
    from geometry_msgs.msg import Twist, TwistStamped

    return TwistStamped if kind == "twist_stamped" else Twist


def cmd_vel_type_name(kind: str) -> str:
    return "geometry_msgs/msg/TwistStamped" if kind == "twist_stamped" else "geometry_msgs/msg/Twist"


def clock_ns(clock) -> int:
    """``clock``'s time now (ns): ``clock.now().nanoseconds`` without building a ``Time``
    (the control loop reads it per pose and per command)."""
    with clock.handle:
        return clock.handle.get_now().nanoseconds


class CmdVel:
    """One robot's ``cmd_vel`` publisher, Twist or TwistStamped (stamped with ``clock``'s
    time and ``frame_id``: diff_drive_controller drops commands older than its timeout).
    Published as CDR bytes (:mod:`formation_ros.nodes.cdr`): no message is built."""

    def __init__(self, node, topic: str, kind: str, qos: QoSProfile, frame_id: str = "base_link"):
        self.stamped = kind == "twist_stamped"
        self.frame_id = frame_id
        self.clock = node.get_clock()
        self.pub = node.create_publisher(cmd_vel_class(kind), topic, qos)

    def publish(self, v: float, w: float) -> None:
        """Publish ``(v, w)`` (m/s, rad/s): ``linear.x`` and ``angular.z``."""
        if self.stamped:
            sec, nanosec = split_ns(clock_ns(self.clock))
            self.pub.publish(twist_stamped_bytes(sec, nanosec, self.frame_id, v, w))
        else:
            self.pub.publish(twist_bytes(v, w))


#: A live target's pose and velocity (simulator or tracker -> agents).
TARGET_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)


#: ``/clock`` of a lock-step run.
CLOCK_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Latched (reliable, transient local, depth 1): a late subscriber still gets the last one.
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
#: Reliable, keep-last 10: what ``auto`` gives every publisher (and what a probe in a test uses).
QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Markers of the robots, trails and distances (keep-last 10, reliable, volatile); the
#: static scene is latched (:data:`LATCHED_QOS`) so that a viewer started later still gets it.
MARKER_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: ``/diagnostics`` (as diagnostic_updater: reliable, volatile).
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)

CLOCK_TOPIC = "/clock"
READY_TOPIC = "/recorder/ready"
#: rosgraph_msgs/Clock: in lock-step, the latest /clock the recorder has received, so that
#: the simulator does not outrun it.
PROGRESS_TOPIC = "/recorder/progress"
#: visualization_msgs/MarkerArray, latched: target circle, obstacles, lines C-O (every agent).
SCENE_TOPIC = "/formation/scene"
#: visualization_msgs/MarkerArray: per robot (namespace = its name) control point, heading, side.
MARKERS_TOPIC = "/formation/markers"
DIAGNOSTICS_TOPIC = "/diagnostics"
ROSOUT_TOPIC = "/rosout"
PARAMETER_EVENTS_TOPIC = "/parameter_events"
#: Topics whose publishers are latched (transient local): a recorder asks the same, to get
#: what was published before it matched.
LATCHED_TOPICS = frozenset({SCENE_TOPIC, ROSOUT_TOPIC})


def odom_topic(robot: str) -> str:
    return f"/{robot}/odom"


def cmd_topic(robot: str) -> str:
    return f"/{robot}/cmd_vel"


def pose_topic(robot: str) -> str:
    return f"/{robot}/pose"


def quiet_events():
    """Event callbacks for the publishers of what is shown: none.  rclpy gives every
    publisher two default QoS-event handlers (incompatible QoS, incompatible type), each a
    waitable that a SingleThreadedExecutor visits on every spin: for the six view
    publishers of each agent that costs a lock-step run more than the views themselves.
    A subscriber asking for incompatible QoS is still warned, on its own side."""
    from rclpy.event_handler import PublisherEventCallbacks

    return PublisherEventCallbacks(use_default_callbacks=False)


def trail_topic(robot: str) -> str:
    """nav_msgs/Path: the last points of the robot's control point."""
    return f"/{robot}/trail"


def target_distance_topic(robot: str) -> str:
    """std_msgs/Float64: |q - C| (m), the paper's Fig. 5."""
    return f"/{robot}/target_distance"


def clearance_topic(robot: str) -> str:
    """std_msgs/Float64: min_j |q - O_j| - r_j (m), the paper's Fig. 4."""
    return f"/{robot}/obstacle_clearance"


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


def view_topics(robots, visualize: bool = True, diagnostics: bool = True, obstacles: bool = True) -> dict[str, str]:
    """The topics the agents publish to be looked at (see :func:`formation_topics`)."""
    out = {}
    if visualize:
        out[SCENE_TOPIC] = out[MARKERS_TOPIC] = "visualization_msgs/msg/MarkerArray"
        for r in robots:
            out[trail_topic(r)] = "nav_msgs/msg/Path"
            out[target_distance_topic(r)] = "std_msgs/msg/Float64"
            if obstacles:
                out[clearance_topic(r)] = "std_msgs/msg/Float64"
    if diagnostics:
        out[DIAGNOSTICS_TOPIC] = "diagnostic_msgs/msg/DiagnosticArray"
    return out


def formation_topics(robots, cmd_vel_type: str = "twist", visualize: bool = False, diagnostics: bool = False,
                     rosout: bool = False, obstacles: bool = True, target_pose: str = "",
                     target_twist: str = "") -> dict[str, str]:
    """The topics a formation run publishes, with their types: per robot ``cmd_vel``,
    ``odom``, ``pose``, and ``/clock``; with ``visualize`` the markers, trails and
    distances (``obstacles``: the scenario has obstacles, so clearances exist), with
    ``diagnostics`` ``/diagnostics``, with ``rosout`` ``/rosout`` and ``/parameter_events``;
    a moving target's ``target_pose`` (PoseStamped) and ``target_twist`` (TwistStamped)."""
    out = {}
    if target_pose:
        out[target_pose] = "geometry_msgs/msg/PoseStamped"
    if target_twist:
        out[target_twist] = "geometry_msgs/msg/TwistStamped"
    for r in robots:
        out[cmd_topic(r)] = cmd_vel_type_name(cmd_vel_type)
        out[odom_topic(r)] = "nav_msgs/msg/Odometry"
        out[pose_topic(r)] = "geometry_msgs/msg/PoseStamped"
    out[CLOCK_TOPIC] = "rosgraph_msgs/msg/Clock"
    out.update(view_topics(robots, visualize, diagnostics, obstacles))
    if rosout:
        out[ROSOUT_TOPIC] = "rcl_interfaces/msg/Log"
        out[PARAMETER_EVENTS_TOPIC] = "rcl_interfaces/msg/ParameterEvent"
    return out


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type`` (what rosidl_runtime_py's get_message does)."""
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)
