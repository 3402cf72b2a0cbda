"""Every parameter of a scenario file and of the nodes, and the one path that checks them.

A :class:`Key` is one parameter: its type, default (``None`` = required), unit, meaning,
range and the function that says why a value is refused.  The tables below are the
README's scenario reference; :func:`validate` checks a flat mapping of values against a
table and then every cross-field rule (:data:`RULES`) whose fields the table has.  A
scenario file (:func:`formation_ros.core.scenario.parse_scenario`) and a node's declared
parameters (:mod:`formation_ros.nodes.params`) go through that same function, so
``ros2 run formation_ros simulator`` refuses what ``formation-ros simulate`` refuses.

Tables, by who reads them:

- :data:`LAW_KEYS` (the law: the paper's :data:`PAPER_KEYS` and one table per term beyond
  the paper, :data:`SPACING_KEYS`, :data:`SAFETY_KEYS`, :data:`TARGET_MOTION_KEYS`),
  :data:`RUN_KEYS` (robots, rates, duration, mode, claims): the pure core;
- :data:`SIMULATOR_KEYS`: the simulated robots (pure: the headless simulation reads them
  too);
- :data:`NODE_KEYS`, :data:`VIEW_KEYS`, :data:`SIMULATOR_NODE_KEYS`, :data:`RECORDER_KEYS`:
  settings only the ROS side reads (domain, what the agents show, start gating,
  trajectory file, the recorder).  They are still
  listed here so that a scenario file is checked whole, on a machine without ROS.

Bad input raises :class:`ScenarioError` (a ``ValueError``) whose message is one line
naming the field and the reason (DESIGN.md section 2).  No ROS import here.
"""
from __future__ import annotations

import dataclasses
import math
import re
from dataclasses import dataclass, replace
from typing import Any, Callable, Mapping

import numpy as np

from .law import LawParams, SafetyParams, SpacingParams, TargetMotion, control_point
from .names import (
    expand_topic_name, full_topic_name_problem, namespace_problem, node_name_problem, topic_name_problem,
)

__all__ = [
    "cmd_timeout_of", "ScenarioError", "Key", "MODES", "INHERIT", "REPLAY_RATE", "CLOCK_RATE", "positive_up_to",
    "ROBOT_TOPICS", "MAX_OBSTACLES",
    "PAPER_KEYS", "SPACING_KEYS", "SAFETY_KEYS", "TARGET_MOTION_KEYS", "AGENT_NODE_KEYS", "target_topics",
    "LAW_KEYS", "RUN_KEYS", "VIEW_KEYS", "SHARED_KEYS", "SIMULATOR_KEYS", "NODE_KEYS", "SIMULATOR_NODE_KEYS",
    "RECORDER_KEYS", "POSE_KEY", "AGENT_KEYS", "SIMULATOR_NODE_PARAMS", "TOPIC_KEYS", "AGENT_TOPIC_KEYS",
    "SIMULATOR_TOPIC_KEYS", "CMD_VEL_TYPES", "RELIABILITIES", "POSE_SOURCES", "QOS_TOPICS",
    "flatten", "check_value", "path_problem", "read_keys", "apply_rules", "validate", "pose_key_of", "law_params_from", "substeps_of", "positive", "nonnegative",
]

#: The relative topics each agent makes in its robot's namespace (nodes/interfaces.py;
#: test_scenario checks the two agree): a robot's name must leave each a valid ROS name.
ROBOT_TOPICS = ("odom", "cmd_vel", "pose", "trail", "target_distance", "obstacle_clearance")
#: The agent node's name, in each robot's namespace.
AGENT_NODE = "agent"
#: Obstacles a scenario may hold: every path that touches them (the law each step, the
#: views, the plot) stays fast below it.
MAX_OBSTACLES = 1000
#: Counts that must stay exact in a float (control steps, integration samples).
MAX_COUNT = 2 ** 53
#: A ROS 2 integer parameter is 64-bit.
INT64 = (-2 ** 63, 2 ** 63 - 1)
MODES = ("lockstep", "realtime")
CMD_VEL_TYPES = ("twist", "twist_stamped")
RELIABILITIES = ("auto", "reliable", "best_effort")
POSE_SOURCES = ("odom", "world_pose")
#: The topics whose QoS is a parameter (``qos.<topic>.reliability``, ``qos.<topic>.depth``).
QOS_TOPICS = ("odom", "cmd_vel", "pose", "world_pose")


def one_line(text: str) -> str:
    """``text`` with every control character (a newline in a key a file wrote, a NUL)
    written as its escape (``\\n``), so a message built from it stays one line."""
    if text.isprintable():
        return text
    return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in text)


class ScenarioError(ValueError):
    """Invalid scenario or parameter: ``str(err)`` is ``"<field>: <reason>"``, one line
    (control characters in either, e.g. from a key a file wrote, are escaped)."""

    def __init__(self, field: str, reason: str):
        self.field = one_line(str(field))
        self.reason = one_line(str(reason))
        super().__init__(f"{self.field}: {self.reason}")


class _Inherit:
    """The default of a simulator key that takes the shared section's value of the same name."""

    def __repr__(self) -> str:
        return "the law's"


#: Default of a key whose value, when the section does not set it, is the shared section's
#: (as ROS 2 gives a node the ``/**`` value unless its own section sets one).
INHERIT = _Inherit()


@dataclass(frozen=True)
class Key:
    """One parameter: its type, default (``None`` = required), unit, meaning and range;
    ``refuse(value)`` returns why a (well-typed, finite) value is refused, or ``None``."""

    kind: str  # "float", "int", "bool", "float_list", "point", "pose", "string_list", "string"
    default: Any
    refuse: Callable[[Any], str | None] | None
    unit: str
    doc: str
    range: str = ""


def positive(x):
    return None if x > 0 else "must be > 0"


def nonnegative(x):
    return None if x >= 0 else "must be >= 0"


def positive_up_to(limit: float, unit: str = "", why: str = ""):
    """A refusal: ``> 0`` and at most ``limit`` (``why`` says where the limit comes from)."""
    def refuse(x):
        return positive(x) or (None if x <= limit else f"must be at most {limit:g}{unit}: {why}")
    return refuse


#: The replay's playback speed and ``/clock`` rate (``formation-ros replay`` and its node).
REPLAY_RATE = Key("float", 1.0, positive_up_to(1000.0, "", "faster, a replay outruns its subscribers"), "",
                  "playback speed: 2.0 plays twice as fast", "> 0, <= 1000")
CLOCK_RATE = Key("float", 100.0, positive_up_to(1000.0, " Hz", "a /clock in steps of 1 ms"), "Hz",
                 "how often /clock is published", "> 0, <= 1000")


def _mode(x):
    return None if x in MODES else f"must be one of {', '.join(MODES)}"


def _one_of(choices):
    def refuse(x):
        return None if x in choices else f"must be one of {', '.join(choices)}"
    return refuse


def _domain_id(x):
    return None if x == -1 or 0 <= x <= 232 else "must be -1 or a ROS domain id from 0 to 232"


def _compression(x):
    return None if x in ("zstd", "lz4", "none") else "must be zstd, lz4 or none"


def _regex(x):
    try:
        re.compile(x)
    except re.error as err:
        return f"is not a valid regular expression ({err})"
    return None


def _nonzero(x):
    return None if x != 0 else "must be nonzero (the control point must be off the wheel axis)"


def _at_least_one(x):
    return None if x >= 1 else "must be >= 1"


#: The paper's law (eqs. 3, 12, 26, 27, 29) and the saturations.
PAPER_KEYS: dict[str, Key] = {
    "target": Key("point", None, None, "m", "target C = [x, y], centre of the circle to surround", "finite"),
    "circle_radius": Key("float", None, positive, "m", "radius l of the circle around the target", "> 0"),
    "obstacles.x": Key("float_list", [], None, "m", "x of each obstacle circle's centre O", "finite"),
    "obstacles.y": Key("float_list", [], None, "m", "y of each obstacle circle's centre O", "finite"),
    "obstacles.radius": Key("float_list", [], nonnegative, "m",
                            "radius r of each obstacle circle (inflate it by the body radius and abs(d))", ">= 0"),
    "k_a": Key("float", 1.0, positive, "1/(m^2 s)", "gain of the attractive term (eq. 12)", "> 0"),
    "k_nu": Key("float", 1.0, positive, "1/(m s)", "gain of the regulator nu (eq. 29)", "> 0"),
    "control_point_offset": Key("float", 0.1, _nonzero, "m",
                                "offset d of the control point along the robot's axis (eq. 3)", "!= 0"),
    "u_max": Key("float", 1.0, positive, "m/s", "limit on the control point speed norm(u)", "> 0"),
    "v_max": Key("float", 1.0, positive, "m/s", "limit on the linear velocity abs(v)", "> 0"),
    "w_max": Key("float", 5.0, positive, "rad/s", "limit on the angular velocity abs(w)", "> 0"),
    "distance_epsilon": Key("float", 1e-6, positive, "m",
                            "lower clamp on the obstacle distance delta (eq. 26)", "> 0"),
}

#: The ring-gap spacing term (DESIGN.md section 5).
SPACING_KEYS: dict[str, Key] = {
    "k_s": Key("float", 0.0, nonnegative, "1/s",
               "gain of the ring-gap spacing term nu += k_s (g+ - g-); 0: off", ">= 0"),
}

#: The inter-robot safety filter (DESIGN.md section 5).
SAFETY_KEYS: dict[str, Key] = {
    "safety.enabled": Key("bool", False, None, "", "the inter-robot safety filter (a control barrier function)",
                          "true or false"),
    "safety.distance": Key("float", 0.0, nonnegative, "m",
                           "safety distance D kept between control points; < 2 l sin(pi/N)", ">= 0; > 0 when enabled"),
    "safety.gamma": Key("float", 100.0, positive, "1/(m^4 s)",
                        "gain gamma of the barrier rows -2 (q_i - q_j).u <= (gamma/2) h^3", "> 0"),
    "safety.sensing_radius": Key("float", 1.0, positive, "m",
                                 "robots farther than this give the filter no row", "> safety.distance"),
    "safety.obstacles": Key("bool", False, None, "", "obstacle rows in the filter too", "true or false"),
    "safety.obstacle_margin": Key("float", 0.0, nonnegative, "m",
                                  "obstacle rows keep the control point this far beyond each obstacle circle", ">= 0"),
}

#: A scripted moving target and its feed-forward (DESIGN.md section 5).
TARGET_MOTION_KEYS: dict[str, Key] = {
    "target_motion.velocity": Key("point", [0.0, 0.0], None, "m/s",
                                  "constant target velocity: C(t) = target + velocity t", "finite, |.| < the limits"),
    "target_motion.times": Key("float_list", [], None, "s",
                               "waypoint times: C is piecewise linear from target through (x, y) reached at these "
                               "times, then stays", "increasing, > 0"),
    "target_motion.x": Key("float_list", [], None, "m", "x of each waypoint", "finite, one per time"),
    "target_motion.y": Key("float_list", [], None, "m", "y of each waypoint", "finite, one per time"),
    "target_motion.feed_forward": Key("bool", True, None, "",
                                      "add the target velocity C_dot to the command (only the feedback saturated)",
                                      "true or false"),
}

LAW_KEYS: dict[str, Key] = {**PAPER_KEYS, **SPACING_KEYS, **SAFETY_KEYS, **TARGET_MOTION_KEYS}

RUN_KEYS: dict[str, Key] = {
    "control_rate": Key("float", 50.0, positive, "Hz", "rate at which agents compute commands", "> 0"),
    "odom_timeout": Key("float", 0.5, positive, "s",
                        "an agent with no odometry for this long commands zero and waits", "> 0"),
    "max_pose_age": Key("float", 0.5, positive, "s",
                        "realtime: an agent whose latest pose is older than this (by its stamp) commands zero",
                        "> 0"),
    "delay_compensation": Key("bool", True, None, "",
                              "realtime: predict the pose forward by its age from the commands sent "
                              "(needs synchronised clocks)", "true or false"),
    "mode": Key("string", "lockstep", _mode, "",
                "lockstep: simulated time, the simulator waits for every agent each step; "
                "realtime: wall-clock timers, as on real robots", "lockstep or realtime"),
    "robots": Key("string_list", None, lambda x: None if x else "must name at least one robot", "",
                  "names of the robots (one agent and namespace each)", "unique ROS names, at least one"),
    "duration": Key("float", None, positive, "s", "length of a run", "> 0"),
    "claims.min_clearance": Key("float", 0.0, nonnegative, "m",
                                "clearance to every obstacle circle a run must keep (paper: 0.20)", ">= 0"),
    "claims.radius_tolerance": Key("float", 1e-3, positive, "m",
                                   "a robot has converged once its radius error stays below this", "> 0"),
    "claims.min_separation": Key("float", 0.0, nonnegative, "m",
                                 "every pair of control points must stay at least this far apart; 0: no claim",
                                 ">= 0"),
    "claims.spacing_tolerance": Key("float", 1.0, positive, "deg",
                                    "with k_s > 0: every final angular gap within this of 360/N", "> 0"),
}

#: ROS-only settings of the shared section.
NODE_KEYS: dict[str, Key] = {
    "domain_id": Key("int", -1, _domain_id, "", "ROS domain of `formation-ros run`; -1: ROS_DOMAIN_ID or 0",
                     "-1 or 0 to 232"),
}

def _topic_name(x):
    """A topic name as ROS takes it (``{robot}`` standing for the robot's name)."""
    problem = topic_name_problem(x.replace("{robot}", "robot"))
    return None if problem is None else f"must be a ROS topic name ({{robot}} for the robot's name): it {problem}"


def _topic_name_or_empty(x):
    return None if not x else _topic_name(x)


#: Largest QoS history depth (rclpy refuses depths past 32 bits; the middleware keeps
#: that many samples per topic).
MAX_QOS_DEPTH = 10_000


def _qos_depth(x):
    return _at_least_one(x) or (None if x <= MAX_QOS_DEPTH else f"must be at most {MAX_QOS_DEPTH}")


def _qos_keys(topic: str, what: str, depth: int = 10, why: str = "") -> dict[str, Key]:
    return {
        f"qos.{topic}.reliability": Key(
            "string", "auto", _one_of(RELIABILITIES), "",
            f"QoS reliability of {what}; auto: publishers reliable, subscriptions best effort in "
            "realtime (they match reliable and best-effort publishers alike) and reliable in lockstep",
            "auto, reliable, best_effort"),
        f"qos.{topic}.depth": Key("int", depth, _qos_depth, "",
                                  f"QoS history depth (keep last) of {what}{why}", f"1 to {MAX_QOS_DEPTH}"),
    }


#: How the nodes meet a robot driver: message types, QoS, where an agent's pose comes from.
#: ROS-only; in the shared section so that agents and simulator agree.
TOPIC_KEYS: dict[str, Key] = {
    "cmd_vel_type": Key("string", "twist", _one_of(CMD_VEL_TYPES), "",
                        "message type of cmd_vel: twist (geometry_msgs/Twist) or twist_stamped "
                        "(geometry_msgs/TwistStamped, what Jazzy's diff_drive_controller takes)",
                        "twist, twist_stamped"),
    **_qos_keys("odom", "odom (robot -> agent)"),
    **_qos_keys("cmd_vel", "cmd_vel (agent -> robot)",
                why=" on the subscribing side (the agent's own publisher keeps the last command only)"),
    **_qos_keys("pose", "the agent's pose output"),
    **_qos_keys("world_pose", "world_pose_topic (motion capture -> agent)"),
    "pose_source": Key("string", "odom", _one_of(POSE_SOURCES), "",
                       "where an agent takes its robot's pose: odom (nav_msgs/Odometry, moved into the world "
                       "frame by odom_origin) or world_pose (geometry_msgs/PoseStamped on world_pose_topic, "
                       "already in the world frame, e.g. motion capture)", "odom, world_pose"),
    "world_pose_topic": Key("string", "/vrpn_mocap/{robot}/pose", _topic_name, "",
                            "pose_source world_pose: the PoseStamped topic; {robot} is the agent's robot "
                            "(its namespace); a relative name is in that namespace", "a topic name"),
}

#: What the agents show while they run (ROS-only settings of the shared section): markers,
#: trails and distances for RViz and Foxglove, and /diagnostics.
VIEW_KEYS: dict[str, Key] = {
    "visualize": Key("bool", False, None, "",
                     "publish markers (/formation/scene, /formation/markers), each robot's trail "
                     "(/<r>/trail) and distances (/<r>/target_distance, /<r>/obstacle_clearance); "
                     "`formation-ros run` turns it on", "true or false"),
    "visualization_rate": Key("float", 5.0, positive, "Hz",
                              "rate of the markers, trails and distances, on the odometry stamps "
                              "(simulated time in lock-step)", "> 0"),
    "trail_length": Key("int", 1000, lambda x: None if x >= 2 else "must be >= 2", "",
                        "points kept in each robot's trail (the oldest go)", ">= 2 (an integer)"),
    "trail_spacing": Key("float", 0.01, nonnegative, "m",
                         "a trail point is added (at most one per visualization period) once the control point "
                         "moved this far", ">= 0"),
    "marker_scale": Key("float", 0.05, positive, "m",
                        "size of a robot's markers (control point sphere; the heading arrow is 3x)", "> 0"),
    "diagnostics": Key("bool", True, None, "",
                       "publish each agent's status on /diagnostics (diagnostic_msgs/DiagnosticArray)",
                       "true or false"),
    "diagnostics_rate": Key("float", 1.0, positive, "Hz",
                            "rate of /diagnostics, on the odometry stamps, and on wall time when "
                            "odometry stops", "> 0"),
}


#: ROS-only settings of the agents (shared section): where the other robots and a live
#: target come from.
AGENT_NODE_KEYS: dict[str, Key] = {
    "neighbour_timeout": Key("float", 1.0, positive, "s",
                             "a robot whose odometry has not arrived for this long is dropped from the neighbour "
                             "set (named), until it arrives again; lock-step: waited for at most this long per step",
                             "> 0"),
    "target_pose_topic": Key("string", "", _topic_name_or_empty, "",
                             "geometry_msgs/PoseStamped of the target, followed live (default /target/pose when "
                             "the scenario's target moves; empty: the parameter target)", "a topic name or empty"),
    "target_twist_topic": Key("string", "", _topic_name_or_empty, "",
                              "geometry_msgs/TwistStamped of the target's velocity, fed forward (default "
                              "/target/twist when the target moves; empty with a pose topic: from the poses)",
                              "a topic name or empty"),
}

#: The shared section (``/**``) of a scenario file.
SHARED_KEYS: dict[str, Key] = {**LAW_KEYS, **RUN_KEYS, **NODE_KEYS, **TOPIC_KEYS, **AGENT_NODE_KEYS,
                               **VIEW_KEYS}

POSE_KEY = Key("pose", None, None, "m, m, rad", "start pose [x, y, theta] of each robot in robots", "finite")

SIMULATOR_KEYS: dict[str, Key] = {
    "simulation_rate": Key("float", 200.0, positive, "Hz",
                           "integration rate; an integer multiple of control_rate", "> 0"),
    "cmd_timeout": Key("float", 0.0, nonnegative, "s",
                       "realtime: a robot whose last command is older than this stops; "
                       "0: five control periods", ">= 0"),
    "odom_rate": Key("float", 50.0, positive, "Hz",
                     "realtime: rate of each robot's odometry (lockstep: once per step)", "> 0"),
    "step_timeout": Key("float", 5.0, positive, "s",
                        "lockstep: wall time to wait for an agent's command before the step "
                        "proceeds with that robot stopped", "> 0"),
    "v_max": Key("float", INHERIT, positive, "m/s",
                 "the simulated robot's own limit on abs(v): a command beyond it is clamped, counted and "
                 "warned about, as a robot driver does (default: the law's v_max)", "> 0"),
    "w_max": Key("float", INHERIT, positive, "rad/s",
                 "the simulated robot's own limit on abs(w), like v_max (default: the law's w_max)", "> 0"),
    "initial_poses.<robot>": POSE_KEY,
}

#: ROS-only settings of the simulator section.
SIMULATOR_NODE_KEYS: dict[str, Key] = {
    "min_odom_subscribers": Key("int", 1, _at_least_one, "",
                            "the run starts once each robot's odom has this many subscriptions "
                            "(2 with a recorder)", ">= 1"),
    "allow_missing_agents": Key("bool", False, None, "",
                                "start after step_timeout even when some agents are not matched "
                                "(otherwise that is an error and the simulator exits)", "true or false"),
    "resume_wait": Key("float", 3.0, lambda x: nonnegative(x) or (None if x <= 60 else "must be at most 60 s"), "s",
                       "a simulator started while agents run (a restart) waits this long, once each agent's "
                       "pose is matched, for its latched last pose and starts that robot there; 0: never "
                       "(formation-ros run and the launch file start fresh agents)", ">= 0, <= 60"),
    "wait_for_recorder": Key("bool", False, None, "",
                             "hold the start until a recorder announces on /recorder/ready that it "
                             "has matched every topic", "true or false"),
    "trajectory_file": Key("string", "", None, "",
                           "if set, the simulator writes the run's times and poses there (.npz) when it ends",
                           "a writable path or empty"),
}

RECORDER_KEYS: dict[str, Key] = {
    "output": Key("string", "formation.mcap", None, "", "the MCAP file to write", "a writable path"),
    "topics": Key("string_list", [], None, "",
                  "topics to record instead of the scenario's (types from the ROS graph)", "topic names"),
    "topic_pattern": Key("string", "", _regex, "",
                         "record every topic whose name matches this regular expression", "a Python regex"),
    "scenario_file": Key("string", "", None, "",
                         "scenario file stored inside the recording (the run's own by default)", "a path"),
    "chunk_size": Key("int", 1048576, lambda x: None if x > 0 else "must be > 0", "bytes",
                      "uncompressed size at which a chunk is closed", "> 0"),
    "flush_period": Key("float", 1.0, positive, "s",
                        "the open chunk is closed and written at least this often (what a SIGKILL can lose)",
                        "> 0"),
    "compression": Key("string", "zstd", _compression, "", "chunk compression", "zstd, lz4 or none"),
    "rosout": Key("bool", False, None, "",
                  "also record /rosout (every node's log lines, kept 10 s for a late subscriber) and "
                  "/parameter_events (parameter changes once matched)", "true or false"),
}

#: What an agent node declares and may change live: the law, its own timing, the
#: odom -> world transform of its robot (one per robot, so not a scenario file key), the
#: robot list (whose poses it listens to for the spacing and safety terms; optional
#: here) and :data:`AGENT_NODE_KEYS`.
AGENT_KEYS: dict[str, Key] = {
    **LAW_KEYS,
    **{k: RUN_KEYS[k] for k in ("control_rate", "odom_timeout", "max_pose_age", "delay_compensation", "mode")},
    "odom_origin": Key("pose", [0.0, 0.0, 0.0], None, "m, m, rad",
                       "the robot's pose in the world frame where its odometry reads (0, 0, 0), i.e. its "
                       "start pose: the odom -> world transform (pose_source odom)", "finite"),
    "robots": dataclasses.replace(RUN_KEYS["robots"], default=[], refuse=None), **AGENT_NODE_KEYS,
    "world_bound": Key("float_list", [], None, "m",
                       "[xmin, xmax, ymin, ymax]: a pose outside is refused (set by the planner from the "
                       "scenario; empty: the target, the obstacles and odom_origin grown by 1e5 m)",
                       "empty, or 4 finite numbers with xmin < xmax, ymin < ymax"),
    **VIEW_KEYS,  # what it shows
}

def target_topics(values: Mapping[str, Any]) -> tuple[str, str]:
    """``(pose topic, twist topic)`` of a live target for validated values: the keys, or
    ``/target/pose`` and ``/target/twist`` when the scenario's target moves; ``("", "")``
    for a fixed target."""
    pose, twist = values.get("target_pose_topic", ""), values.get("target_twist_topic", "")
    moving = bool(values.get("target_motion.times")) or tuple(values.get("target_motion.velocity", (0.0, 0.0))) \
        != (0.0, 0.0)
    if moving and not pose:
        pose, twist = "/target/pose", twist or "/target/twist"
    return pose, twist


#: What an agent node declares read-only (its topics are made once).
AGENT_TOPIC_KEYS: dict[str, Key] = dict(TOPIC_KEYS)

#: What the simulator node declares of the topic keys: its side of odom and cmd_vel.
SIMULATOR_TOPIC_KEYS: dict[str, Key] = {
    k: v for k, v in TOPIC_KEYS.items() if k == "cmd_vel_type" or k.startswith(("qos.odom.", "qos.cmd_vel."))}

#: What the simulator node declares (besides one ``initial_poses.<robot>`` per robot): the
#: run, the simulated robots, and the obstacles with the offset d, so that it refuses a
#: robot whose control point starts inside an obstacle as a scenario file does.
SIMULATOR_NODE_PARAMS: dict[str, Key] = {
    **{k: RUN_KEYS[k] for k in ("robots", "control_rate", "duration", "mode")},
    **{k: LAW_KEYS[k] for k in ("obstacles.x", "obstacles.y", "obstacles.radius", "control_point_offset")},
    # the target's path: the simulator publishes the target when it moves
    "target": dataclasses.replace(LAW_KEYS["target"], default=[0.0, 0.0]),
    **{k: LAW_KEYS[k] for k in ("u_max", "v_max", "w_max")}, **TARGET_MOTION_KEYS,
    **{k: AGENT_NODE_KEYS[k] for k in ("target_pose_topic", "target_twist_topic")},
    **{k: v for k, v in SIMULATOR_KEYS.items() if "<" not in k},
    # a node gets the shared section's v_max/w_max unless its own section sets them
    **{k: replace(SIMULATOR_KEYS[k], default=LAW_KEYS[k].default) for k in ("v_max", "w_max")},
    **SIMULATOR_NODE_KEYS,
    **SIMULATOR_TOPIC_KEYS,
}


#: ``cmd_timeout: 0`` means this many control periods.
CMD_TIMEOUT_PERIODS = 5


def cmd_timeout_of(cmd_timeout: float, control_rate: float) -> float:
    """The command timeout in force (s): the value, or five control periods when it is 0."""
    return cmd_timeout if cmd_timeout > 0 else CMD_TIMEOUT_PERIODS / control_rate


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested maps to dotted names, as ROS 2 reads a parameters file."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def check_value(name: str, key: Key, value: Any) -> Any:
    """Type-check and range-check one value; return it in its canonical Python type."""
    kind = key.kind

    def number(x, where):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ScenarioError(where, f"must be a number (got {x!r})")
        if not isinstance(x, float):
            raise ScenarioError(
                where, f"must be written as a floating-point number, e.g. {x}.0 "
                "(ROS 2 parameters are typed)")
        if not math.isfinite(x):
            raise ScenarioError(where, f"must be finite (got {x})")
        if key.refuse is not None:
            reason = key.refuse(x)
            if reason:
                raise ScenarioError(where, f"{reason} (got {x})")
        return float(x)

    if kind == "float":
        return number(value, name)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(name, f"must be true or false (got {value!r})")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(name, f"must be an integer (got {value!r})")
        if not INT64[0] <= value <= INT64[1]:
            raise ScenarioError(name, f"must fit in a 64-bit integer, as a ROS 2 parameter (got {_short(value)})")
        reason = key.refuse(value) if key.refuse else None
        if reason:
            raise ScenarioError(name, f"{reason} (got {value})")
        return value
    if kind in ("float_list", "point", "pose"):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(name, f"must be a list of numbers (got {value!r})")
        want = {"point": 2, "pose": 3}.get(kind)
        if want is not None and len(value) != want:
            raise ScenarioError(name, f"must have {want} numbers (got {len(value)})")
        return tuple(number(x, f"{name}[{i}]") for i, x in enumerate(value))
    if kind == "string_list":
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
            raise ScenarioError(name, f"must be a list of strings (got {value!r})")
        reason = key.refuse(value) if key.refuse else None
        if reason:
            raise ScenarioError(name, reason)
        return tuple(value)
    if kind == "string":
        if not isinstance(value, str):
            raise ScenarioError(name, f"must be a string (got {value!r})")
        reason = key.refuse(value) if key.refuse else None
        if reason:
            raise ScenarioError(name, f"{reason} (got {value!r})")
        return value
    raise AssertionError(kind)  # pragma: no cover - table is static


def _short(x) -> str:
    """A number or name short enough for one line of an error."""
    text = str(x)
    return text if len(text) <= 40 else f"{text[:20]}...({len(text)} characters)"


def path_problem(path: str) -> str | None:
    """Why a file cannot be written at ``path`` (its directory is missing or not
    writable, or the path is a directory), or ``None``.  Checked by the nodes and the
    command line before a run, not by the scenario validator: a scenario read back from a
    recording made elsewhere stays valid."""
    import os

    if os.path.isdir(path):
        return f"{path} is a directory"
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent):
        return f"cannot write {path} (directory {parent} does not exist)"
    if not os.access(parent, os.W_OK | os.X_OK):
        return f"cannot write {path} (directory {parent} is not writable)"
    if os.path.exists(path) and not os.access(path, os.W_OK):
        return f"cannot write {path} (the file is not writable)"
    return None


def pose_key_of(names) -> Callable[[str], Key | None]:
    """``initial_poses.<robot>`` for the robots ``names``."""
    names = set(names or ())

    def of(name: str) -> Key | None:
        if name.startswith("initial_poses.") and name[len("initial_poses."):] in names:
            return POSE_KEY
        return None

    return of


def read_keys(values: Mapping[str, Any], keys: Mapping[str, Key], section: str = "",
              extra: Callable[[str], Key | None] = lambda k: None, required: bool = True) -> dict[str, Any]:
    """Check every value against ``keys`` (unknown names refused, named ``section.name``);
    fill defaults; a missing required key is refused when ``required``."""
    out: dict[str, Any] = {}
    for name, value in values.items():
        key = keys.get(name) or extra(name)
        if key is None:
            shown = name if name.strip() and not name.endswith(".") else repr(name)  # '' or 'obstacles.'
            raise ScenarioError(f"{section}.{shown}" if section else shown, "unknown key")
        try:
            out[name] = check_value(name, key, value)
        except ScenarioError as err:  # named as in the file: simulator.simulation_rate
            raise ScenarioError(f"{section}.{err.field}" if section else err.field, err.reason) from None
    for name, key in keys.items():
        if "<" in name or name in out or key.default is INHERIT:
            continue
        if key.default is None:
            if required:
                raise ScenarioError(f"{section}.{name}" if section else name, "is required")
            continue
        out[name] = key.default if not isinstance(key.default, list) else tuple(key.default)
    return out


# -- cross-field rules ---------------------------------------------------------------------
# Each rule names the fields it needs; validate() applies those whose fields are all there.
# ``where(name)`` is how a field is named in the error (a file prefixes its section).

def rule_obstacles(v, where) -> None:
    ox, oy, orad = v["obstacles.x"], v["obstacles.y"], v["obstacles.radius"]
    if not len(ox) == len(oy) == len(orad):
        raise ScenarioError(
            "obstacles", f"x, y and radius must have the same length (got {len(ox)}, {len(oy)}, {len(orad)})")
    if len(ox) > MAX_OBSTACLES:
        raise ScenarioError("obstacles", f"{len(ox)} obstacles is more than the {MAX_OBSTACLES} a scenario may hold")


def _obstacles(v) -> tuple[np.ndarray, np.ndarray]:
    """``(centres (m, 2), radii (m,))``."""
    centres = np.array([v["obstacles.x"], v["obstacles.y"]], dtype=float).T.reshape(-1, 2)
    return centres, np.array(v["obstacles.radius"], dtype=float)


def _first(bad: np.ndarray) -> int | None:
    """Index of the first true entry, or ``None``."""
    hits = np.flatnonzero(bad)
    return int(hits[0]) if hits.size else None


def rule_obstacle_off_target_circle(v, where) -> None:
    centres, radii = _obstacles(v)
    target, l = np.array(v["target"]), v["circle_radius"]
    gaps = np.hypot(*(centres - target).T) - radii
    j = _first(gaps <= l)
    if j is not None:
        raise ScenarioError(
            f"obstacles[{j}]",
            f"obstacle circle reaches the target circle (|O - C| - r = {gaps[j]:.6g} m <= circle_radius {l:g} m)")


def _name_problem(name: str) -> str | None:
    """Why a robot's name cannot be a ROS namespace for its agent and topics, or ``None``."""
    problem = node_name_problem(name)
    if problem:
        return problem
    problem = namespace_problem(f"/{name}")
    if problem:
        return f"its namespace /{name[:20]}... {problem}"
    for topic in ROBOT_TOPICS:
        problem = full_topic_name_problem(f"/{name}/{topic}")
        if problem:
            return f"its topic /{name[:20]}.../{topic} {problem}"
    return None


def rule_robot_names(v, where) -> None:
    """Every robot's name is one ROS name token whose namespace and topics are valid ROS
    names (rcl's rules and length limits), and no two robots share one."""
    seen: set[str] = set()
    for name in v["robots"]:
        problem = _name_problem(name)
        if problem:
            raise ScenarioError("robots", f"{_short(name)!r} is not a valid ROS name for a robot (letters, "
                                          f"digits, _; not starting with a digit): {problem}")
        if name in seen:
            raise ScenarioError("robots", f"two robots share the name {name!r}")
        seen.add(name)


def rule_robot_topics(v, where) -> None:
    """The topic keys, expanded in each robot's namespace as its agent subscribes to them
    (``{robot}`` first), are valid full ROS topic names."""
    for key in ("world_pose_topic", "target_pose_topic", "target_twist_topic"):
        if not v[key]:
            continue
        for name in v["robots"]:
            template = v[key].replace("{robot}", name) if key == "world_pose_topic" else v[key]
            try:
                full = expand_topic_name(template, AGENT_NODE, f"/{name}")
            except ValueError as err:
                raise ScenarioError(where(key), str(err)) from None
            problem = full_topic_name_problem(full)
            if problem:
                raise ScenarioError(where(key), f"for robot {_short(name)}: {_short(full)} {problem}")


def substeps_of(simulation_rate: float, control_rate: float, field: str = "simulation_rate") -> int:
    """Integration steps per control period; refused unless a whole number >= 1."""
    ratio = simulation_rate / control_rate
    if not ratio <= MAX_COUNT or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            field,
            f"must be an integer multiple of control_rate ({simulation_rate:g} / {control_rate:g} = {ratio:g})")
    return int(round(ratio))


def rule_control_steps(v, where) -> None:
    """A run has at least one control step: ``duration >= 1 / control_rate``."""
    steps = v["duration"] * v["control_rate"]
    if not steps <= MAX_COUNT:
        raise ScenarioError("duration", f"is {steps:.3g} control steps ({v['duration']:g} s at {v['control_rate']:g} "
                                        f"Hz), more than a run counts (2**53)")
    if steps < 1.0 - 1e-9:
        raise ScenarioError(
            "duration", f"must be at least one control period, 1/control_rate = {1.0 / v['control_rate']:.6g} s "
            f"(got {v['duration']:g} s: {steps:.3g} control steps)")


def rule_substeps(v, where) -> None:
    substeps_of(v["simulation_rate"], v["control_rate"], where("simulation_rate"))


def rule_samples(v, where) -> None:
    """The integration samples of a run can be counted: ``duration * simulation_rate <= 2**53``."""
    samples = v["duration"] * v["simulation_rate"]
    if not samples <= MAX_COUNT:
        raise ScenarioError("duration", f"is {samples:.3g} integration samples ({v['duration']:g} s at "
                                        f"{v['simulation_rate']:g} Hz), more than a run counts (2**53)")


def rule_odom_rate(v, where) -> None:
    if v["odom_rate"] > v["simulation_rate"]:
        raise ScenarioError(where("odom_rate"), f"must be <= simulation_rate (odometry goes out on integration "
                                                f"steps: {v['odom_rate']:g} > {v['simulation_rate']:g})")


def _start_points(v) -> np.ndarray:
    """``(n, 2)`` control points of the robots at their start poses."""
    poses = np.array([v[f"initial_poses.{r}"] for r in v["robots"]], dtype=float).reshape(-1, 3)
    return control_point(poses, v["control_point_offset"])


def _inside(q0: np.ndarray, v, margin: float = 0.0):
    """``(robot, obstacle, distance)`` of the first robot (in order) whose control point is
    within an obstacle circle grown by ``margin``, or ``None``."""
    centres, radii = _obstacles(v)
    for i, q in enumerate(q0):
        dist = np.hypot(*(q - centres).T)
        j = _first(dist <= radii + margin)
        if j is not None:
            return i, j, float(dist[j])
    return None


def rule_poses(v, where) -> None:
    names = v["robots"]
    for name in names:
        if f"initial_poses.{name}" not in v:
            raise ScenarioError(where(f"initial_poses.{name}"), "is required for every robot")
    hit = _inside(_start_points(v), v)
    if hit is not None:
        i, j, dist = hit
        raise ScenarioError(
            where(f"initial_poses.{names[i]}"),
            f"control point starts inside obstacle {j} ({dist:.6g} m from its centre, radius "
            f"{v['obstacles.radius'][j]:g} m)")


def rule_start_separation(v, where) -> None:
    """With the safety filter, robots start at least D apart (and, with obstacle rows,
    beyond each obstacle's margin): otherwise the filter is infeasible from the start."""
    if not v["safety.enabled"]:
        return
    names = v["robots"]
    if not all(f"initial_poses.{r}" in v for r in names):
        return  # rule_poses names the missing one
    q0 = _start_points(v)
    D = v["safety.distance"]
    for j in range(1, len(names)):  # the first j (in order) closer than D to an earlier robot
        dist = np.hypot(*(q0[:j] - q0[j]).T)
        i = _first(dist < D)
        if i is not None:
            raise ScenarioError(
                where(f"initial_poses.{names[j]}"),
                f"control point starts {dist[i]:.6g} m from {names[i]}'s, closer than safety.distance {D:g} m")
    if v["safety.obstacles"]:
        m = v["safety.obstacle_margin"]
        hit = _inside(q0, v, m)
        if hit is not None:
            raise ScenarioError(where(f"initial_poses.{names[hit[0]]}"),
                                f"control point starts within safety.obstacle_margin {m:g} m of obstacle {hit[1]}")


def rule_safety(v, where) -> None:
    """The filter's distance: > 0, below the sensing radius, and small enough for N robots
    to fit on the circle (``D < 2 l sin(pi/N)``); obstacle rows must leave the circle free."""
    if not v["safety.enabled"]:
        return
    D, R = v["safety.distance"], v["safety.sensing_radius"]
    if not D > 0:
        raise ScenarioError("safety.distance", f"must be > 0 when safety.enabled (got {D:g})")
    if not R > D:
        raise ScenarioError("safety.sensing_radius", f"must be > safety.distance {D:g} m (got {R:g})")
    n, l = len(v["robots"]), v["circle_radius"]
    if n >= 2:
        room = 2.0 * l * math.sin(math.pi / n)
        if D >= room:
            raise ScenarioError(
                "safety.distance",
                f"{n} robots cannot keep {D:g} m apart on the circle: needs D < 2 l sin(pi/N) = {room:.6g} m")
    if v["safety.obstacles"]:
        centres, radii = _obstacles(v)
        m = v["safety.obstacle_margin"]
        gaps = np.hypot(*(centres - np.array(v["target"])).T) - radii - m
        j = _first(gaps <= l)
        if j is not None:
            raise ScenarioError(
                "safety.obstacle_margin",
                f"obstacle {j} with the margin reaches the target circle (|O - C| - r - margin = {gaps[j]:.6g} m "
                f"<= circle_radius {l:g} m)")


def motion_of(v) -> TargetMotion:
    return TargetMotion(velocity=tuple(v["target_motion.velocity"]), times=tuple(v["target_motion.times"]),
                        points=tuple(zip(v["target_motion.x"], v["target_motion.y"])),
                        feed_forward=v["target_motion.feed_forward"])


def rule_target_motion(v, where) -> None:
    """A path is a velocity or waypoints (not both), with increasing times, and never faster
    than the robots can follow: ``|C_dot| < min(u_max, v_max, |d| w_max)``."""
    t, x, y = v["target_motion.times"], v["target_motion.x"], v["target_motion.y"]
    if not len(t) == len(x) == len(y):
        raise ScenarioError("target_motion", f"times, x and y must have the same length "
                                             f"(got {len(t)}, {len(x)}, {len(y)})")
    if t and tuple(v["target_motion.velocity"]) != (0.0, 0.0):
        raise ScenarioError("target_motion", "give a velocity or waypoints (times, x, y), not both")
    prev = 0.0
    for k, tk in enumerate(t):
        if not tk > prev:
            raise ScenarioError(f"target_motion.times[{k}]",
                                f"must be > {'0' if k == 0 else 'the time before'} (got {tk:g})")
        prev = tk
    limit = min(v["u_max"], v["v_max"], abs(v["control_point_offset"]) * v["w_max"])
    _, _, vel = motion_of(v).segments(v["target"])
    for k, (vx, vy) in enumerate(vel):
        speed = math.hypot(vx, vy)
        if speed >= limit:
            field = "target_motion.velocity" if not t else f"target_motion.times[{k}]"
            raise ScenarioError(field, f"the target moves at {speed:.6g} m/s, not below what the robots can "
                                       f"follow: min(u_max, v_max, abs(d) w_max) = {limit:.6g} m/s")


def rule_target_path_clear(v, where) -> None:
    """A moving target's circle never reaches an obstacle circle during the run (with the
    safety filter's obstacle rows: the circle inflated by their margin)."""
    motion = motion_of(v)
    if not motion.moving:
        return
    l = v["circle_radius"]
    margin = v["safety.obstacle_margin"] if v["safety.enabled"] and v["safety.obstacles"] else 0.0
    tk, pk, vk = motion.segments(v["target"])
    ends = np.append(tk[1:], max(v["duration"], tk[-1]))
    centres, radii = _obstacles(v)
    for k in range(len(tk)):  # the closest point of each segment to every obstacle centre
        span = max(0.0, min(ends[k], v["duration"]) - tk[k])
        a, ab = pk[k], span * vk[k]
        s = np.zeros(len(radii)) if not ab.any() else np.clip((centres - a) @ ab / np.dot(ab, ab), 0.0, 1.0)
        gaps = np.hypot(*(a + s[:, None] * ab - centres).T) - radii - margin
        j = _first(gaps <= l)
        if j is not None:
            what = "obstacle circle" if not margin else "obstacle circle with safety.obstacle_margin"
            raise ScenarioError(
                f"obstacles[{j}]",
                f"the moving target's circle reaches the {what} at t = "
                f"{tk[k] + s[j] * span:.3g} s (|O - C| - r{' - margin' if margin else ''} = {gaps[j]:.6g} m "
                f"<= circle_radius {l:g} m)")


def rule_world_bound(v, where) -> None:
    """An agent's ``world_bound``: empty (derived) or a box ``[xmin, xmax, ymin, ymax]``."""
    b = v["world_bound"]
    if b and not (len(b) == 4 and b[0] < b[1] and b[2] < b[3]):
        raise ScenarioError(where("world_bound"), f"must be empty or [xmin, xmax, ymin, ymax] with xmin < xmax "
                                                  f"and ymin < ymax (got {list(b)})")


def _timer_rate(name: str):
    """A rule: ``name`` (Hz) is a timer's rate, so its period must be one rclpy can make
    (1e-6 to 1e6 Hz; 5e-324 Hz has an infinite period, 1e308 Hz one of 0 ns)."""
    def rule(v, where) -> None:
        if not 1e-6 <= v[name] <= 1e6:
            raise ScenarioError(where(name), f"must be from 1e-6 to 1e6 Hz (a timer's rate; got {v[name]:g})")
    return rule


_OBSTACLES = ("obstacles.x", "obstacles.y", "obstacles.radius")
_SAFETY = tuple(SAFETY_KEYS)
_MOTION = tuple(TARGET_MOTION_KEYS)
#: ``(fields it needs, rule)``, in the order they are applied.
RULES: tuple[tuple[tuple[str, ...], Callable], ...] = (
    (_OBSTACLES, rule_obstacles),
    (_OBSTACLES + ("target", "circle_radius"), rule_obstacle_off_target_circle),
    (("robots",), rule_robot_names),
    (("robots", "world_pose_topic", "target_pose_topic", "target_twist_topic"), rule_robot_topics),
    (("duration", "control_rate"), rule_control_steps),
    (("simulation_rate", "control_rate"), rule_substeps),
    (("duration", "simulation_rate"), rule_samples),
    (("odom_rate", "simulation_rate"), rule_odom_rate),
    (("world_bound",), rule_world_bound),
    *(((k,), _timer_rate(k)) for k in ("control_rate", "diagnostics_rate", "visualization_rate")),
    # the start poses: where the simulated robots' table is (an agent knows robots, not poses)
    (_OBSTACLES + ("robots", "control_point_offset", "simulation_rate"), rule_poses),
    (_SAFETY + _OBSTACLES + ("robots", "circle_radius", "target"), rule_safety),
    (_SAFETY + _OBSTACLES + ("robots", "control_point_offset", "simulation_rate"), rule_start_separation),
    (_MOTION + ("target", "u_max", "v_max", "w_max", "control_point_offset"), rule_target_motion),
    (_MOTION + _OBSTACLES + _SAFETY + ("target", "circle_radius", "duration"), rule_target_path_clear),
)


def apply_rules(v: Mapping[str, Any], where: Callable[[str], str] = lambda name: name,
                skip: tuple = ()) -> None:
    """Every cross-field rule whose fields ``v`` has (``skip``: rules already applied)."""
    for needs, rule in RULES:
        if rule not in skip and all(k in v for k in needs):
            rule(v, where)


def validate(values: Mapping[str, Any], keys: Mapping[str, Key], where: Callable[[str], str] = lambda n: n,
             required: bool = True) -> dict[str, Any]:
    """The one path for a node's parameters: every value checked against ``keys`` (plus
    ``initial_poses.<robot>`` for the listed robots), defaults filled, then every
    cross-field rule those keys allow.  Returns the validated values."""
    v = read_keys(values, keys, extra=pose_key_of(values.get("robots")), required=required)
    apply_rules(v, where)
    return v


def law_params_from(values: Mapping[str, Any]) -> LawParams:
    """Validate the law's parameters (flat dotted names) and build :class:`LawParams`.

    Used by scenario files and by the agent node for live parameter changes, so both
    refuse the same things with the same messages.
    """
    v = validate({k: values[k] for k in LAW_KEYS if k in values}, LAW_KEYS)
    return law_from_valid(v)


def law_from_valid(v: Mapping[str, Any]) -> LawParams:
    """:class:`LawParams` from values :func:`validate` has already checked."""
    centers, radii = _obstacles(v)
    return LawParams(
        target=np.array(v["target"]), circle_radius=v["circle_radius"], obstacle_centers=centers,
        obstacle_radii=radii,
        k_a=v["k_a"], k_nu=v["k_nu"], control_point_offset=v["control_point_offset"],
        u_max=v["u_max"], v_max=v["v_max"], w_max=v["w_max"], distance_epsilon=v["distance_epsilon"],
        spacing=SpacingParams(k_s=v["k_s"]),
        safety=SafetyParams(enabled=v["safety.enabled"], distance=v["safety.distance"], gamma=v["safety.gamma"],
                            sensing_radius=v["safety.sensing_radius"], obstacles=v["safety.obstacles"],
                            obstacle_margin=v["safety.obstacle_margin"]),
        motion=motion_of(v),
    )
