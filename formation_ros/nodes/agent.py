"""One agent per robot: its pose in, the paper's law, ``cmd_vel`` and the control point's pose out.

In the robot's namespace (e.g. ``/robot_0``):

- the pose comes from ``odom`` (nav_msgs/Odometry, ``pose_source: odom``), moved into the
  world frame by ``odom_origin`` (the robot's start pose: a real robot's odometry starts
  at (0, 0, 0) wherever it boots), or from a geometry_msgs/PoseStamped topic already in
  the world frame (``pose_source: world_pose``, ``world_pose_topic``, e.g. motion capture
  ``/vrpn_mocap/{robot}/pose``);
- it publishes ``cmd_vel`` (geometry_msgs/Twist, or TwistStamped with ``cmd_vel_type:
  twist_stamped``: ``linear.x`` = v [m/s], ``angular.z`` = w [rad/s]) and ``pose``
  (geometry_msgs/PoseStamped of the control point q, heading theta, in the world frame).

The paper's law needs nothing but its own pose and the target/obstacle parameters.  With
the spacing term or the safety filter on, it also listens to the other robots' poses
from the same source as its own (their ``odom``, or their ``world_pose_topic``), for
every robot of ``robots``, and with a live target to its pose and velocity topics
(:mod:`.neighbours`); a source silent for ``neighbour_timeout`` is dropped from the
neighbour set, named in a warning, until it comes back.  The QoS of each topic is a
parameter (``qos.<topic>.*``, see :func:`~formation_ros.nodes.interfaces.topic_qos`).

A pose message is ignored and counted, by reason (:data:`~formation_ros.core.health.IGNORED`),
before anything uses it (the law, the markers, the trail, the distances, the diagnostics'
figures, the pose it publishes):

- ``non-finite`` (``dropped``): a field is not finite, or the orientation is no rotation
  (a quaternion whose norm is more than 10 % off 1, :func:`~formation_ros.core.plausible.planar_yaw`);
- ``future``: stamped more than ``odom_timeout`` plus two control periods after this
  node's clock (real time: the system clock, so clocks must be synchronised to that;
  lock-step: ``/clock``, which may lag the odometry, so 1 s more).  Such a stamp never
  becomes the newest one, so it cannot make the real poses after it out of order;
- ``out-of-order`` (``out_of_order``): stamped before the newest pose accepted;
- ``stale`` (real time): stamped more than ``odom_timeout`` ago by this node's clock (a
  replayed recording, or clocks that are not synchronised);
- ``frame``: its frame ids (``header.frame_id``, and an odometry's ``child_frame_id``)
  are not those of the first pose accepted (another robot's, or another source's);
- ``bound``: outside ``world_bound`` (``[xmin, xmax, ymin, ymax]`` m, in the world frame:
  what ``formation-ros run`` and the launch file derive from the scenario's starts, target
  path and obstacles grown by ``v_max x duration`` and 10 m,
  :func:`~formation_ros.core.plausible.world_bound`; empty, for an agent started alone
  on a real robot: the target, the obstacles and ``odom_origin`` grown by 1e5 m);
- ``jump``: farther from the last accepted pose than the robot's limits (``v_max``,
  ``w_max``) allow, with a margin (:class:`~formation_ros.core.plausible.PoseGate`); a
  robot that really was moved (a restarted simulator) is taken up again after 1 s of
  poses that agree with each other, with a warning.

Each reason is warned about once, and counted in the diagnostics (WARN, by reason).  The
other robots' and the target's poses get the same rules in the feed (:mod:`.neighbours`).
A ``/clock`` with a negative time, which rclpy's time source would raise on, is ignored
and counted (``clock_refused``).  Another node publishing on the robot's ``cmd_vel`` or
its pose topic is a foreign source (:class:`~formation_ros.nodes.graph.PublisherWatch`):
the diagnostics go ERROR.  A command the law gives is published within ``v_max`` and
``w_max`` (a non-finite one, which the law never gives for accepted poses, as zero).

What it shows (shared modules): with ``visualize``, markers, its trail and its distances
(:mod:`~formation_ros.nodes.visualization`); with ``diagnostics`` (default), its status on
``/diagnostics`` (:mod:`~formation_ros.nodes.diagnostics`).

Modes (parameter ``mode``):

- ``realtime``: a timer at ``control_rate`` turns the latest pose into a command.
  With no accepted pose for ``odom_timeout`` seconds it publishes one zero command and
  waits; it resumes when poses come back.  The pose it acts on is ``age`` old (its stamp
  against this node's clock) and came over a link of latency ``L`` (its stamp against
  its arrival): with ``delay_compensation`` it is predicted forward to ``now + L``, when
  the command will act (the way back taken as long as the way here), from the commands
  sent (:mod:`formation_ros.core.prediction`); a pose older than ``max_pose_age`` gives a
  zero command and a warning instead.
- ``lockstep``: it answers each new pose message (by stamp) with one command, as soon
  as it holds that step's pose of every robot it uses (and the target's); time is the
  simulator's ``/clock`` (``use_sim_time``).  It waits at most ``neighbour_timeout``
  (wall time) for the others, then computes without the missing ones and names them.

When it stops (Ctrl-C, SIGTERM, an error after start) it publishes a zero command first
(:meth:`AgentNode.stop_robot`), so a real robot does not keep driving on the last one.

``ros2 run formation_ros agent --ros-args --params-file config/paper.yaml -r __ns:=/robot_0``
"""
from __future__ import annotations

import math
import struct
import time

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ..core.frames import compose, is_identity
from ..core.health import IGNORED, AgentState
from ..core.law import INFEASIBLE, control_one_status, control_point, side_sign, terms_one
from ..core.lockstep import NeighbourBook
from ..core.plausible import MAX_REACH, PoseGate, WorldBound, world_bound
from ..core.prediction import CommandLog, predict
from ..core.schema import AGENT_KEYS, AGENT_TOPIC_KEYS, ScenarioError, law_from_valid, target_topics
from ..core.unicycle import planar_pose, yaw_to_quaternion
from .diagnostics import AgentDiagnostics
from .graph import PublisherWatch
from .interfaces import CmdVel, clock_ns, stamp_ns, topic_qos
from .cdr import odometry_cdr, pose_stamped_bytes
from .neighbours import TARGET, TARGET_VELOCITY, PoseFeed
from .params import LiveParameters, load_parameters
from .process import quiet_at_shutdown
from .visualization import Visualizer

__all__ = ["AgentNode", "main", "AGENT_KEYS", "AGENT_TOPIC_KEYS", "world_pose_topic"]


class _Header:
    """The two fields of a std_msgs/Header the agent uses, for a pose read from CDR bytes."""

    __slots__ = ("stamp", "frame_id")

    def __init__(self, stamp, frame_id: str):
        self.stamp, self.frame_id = stamp, frame_id


def world_pose_topic(template: str, robot: str) -> str:
    """``world_pose_topic`` with ``{robot}`` replaced by the agent's robot name."""
    if "{robot}" in template and not robot:
        raise ScenarioError("world_pose_topic", f"{template!r} names {{robot}}, but the agent is not in a "
                                                "robot's namespace (-r __ns:=/<robot>)")
    return template.replace("{robot}", robot)


def _ns(seconds: float) -> int:
    """A span of seconds as integer nanoseconds, at most 1e9 s (31 years: longer is forever
    for a stamp, and 1e308 s would not be an integer)."""
    return int(min(seconds, 1e9) * 1e9)


def agent_bound(values: dict) -> WorldBound:
    """The world bound of an agent's validated ``values``: ``world_bound``, or when empty
    the box around the target, the obstacles and ``odom_origin`` grown by
    :data:`~formation_ros.core.plausible.MAX_REACH`."""
    b = values["world_bound"]
    if b:
        return WorldBound(*b)
    obstacles = zip(values["obstacles.x"], values["obstacles.y"], values["obstacles.radius"])
    return world_bound([values["target"], values["odom_origin"][:2], *obstacles], MAX_REACH)


class AgentNode(Node):
    """The agent of one robot.  Construct with the usual :class:`rclpy.node.Node` keywords
    (``context``, ``namespace``, ``cli_args``, ``parameter_overrides``); ``feed``, a
    :class:`~formation_ros.nodes.neighbours.PoseFeed` shared with the other agents of
    the process (default: its own, on this node)."""

    def __init__(self, node_name: str = "agent", feed: PoseFeed | None = None, **kwargs):
        super().__init__(node_name, **kwargs)
        values = load_parameters(self, AGENT_KEYS)  # raises ScenarioError with the field
        topics = load_parameters(self, AGENT_TOPIC_KEYS, read_only=True)  # topics are made once
        self.law = law_from_valid(values)
        self.mode = values["mode"]
        self.odom_timeout = values["odom_timeout"]
        self.max_pose_age = values["max_pose_age"]
        self.delay_compensation = values["delay_compensation"]
        self.log = CommandLog()  # realtime: the commands sent, for delay compensation
        self.pose_age = 0.0  # realtime: age (s) of the pose the last command was computed on
        self.link_latency = 0.0  # realtime: stamp-to-arrival time (s) of the latest odometry
        self.stale_steps = 0  # realtime: control periods with a pose older than max_pose_age
        self.odom_origin = values["odom_origin"]
        self.robot = self.get_namespace().strip("/").split("/")[-1]
        self.pose_source = topics["pose_source"]
        self.filter_acted = self.filter_infeasible = 0  # safety filter: steps it changed the command / braked
        self.neighbour_events: list[tuple[str, str]] = []  # ("dropped" | "back", source), in order
        self._pending = None  # lockstep: stamp (ns) of the step waiting for the others
        self._last_inputs = ((), None, None)  # (others, target, target velocity) of the last command
        self._now_ns = 0  # realtime: this node's clock (ns) at the control tick being computed
        self._rx_ns = 0  # realtime: this node's clock (ns) when the pose being taken arrived
        self._stamp_ns = 0  # stamp (ns) of the latest accepted pose
        self._need: set[str] = set()  # lockstep: the sources that step still waits for
        self._wait_since = 0.0
        self._overdue_since = None  # lockstep: when the wait was first seen overdue
        self._target_hist: list = []  # the last two (stamp_ns, (x, y)): velocity without a twist topic
        self.neighbour_stale = 0  # realtime: other robots' poses not used, stamped more than odom_timeout ago
        self._next_stale_check = 0.0  # realtime: monotonic time of the next neighbour staleness check
        if feed is None:  # the others' poses from the same source as its own, with the same QoS
            source = topics["pose_source"]
            qos = topic_qos({**topics, "mode": self.mode}, "odom" if source == "odom" else "world_pose", "sub")
            feed = PoseFeed(self, qos, source, topics["world_pose_topic"])
        self.feed = feed
        self.book = NeighbourBook([], values["neighbour_timeout"], self.feed.latest)
        self._configure_sources(values)

        self.pose = None  # latest (x, y, theta) in the world frame (m, m, rad)
        self.sign = None  # side sign per obstacle, fixed from the first control point
        self.last_odom_rx = None  # this node's clock (ns) at the latest accepted pose
        self.stopped = False  # realtime: a zero command was sent for a missing pose
        self.dropped = 0  # pose messages with a non-finite field (or no rotation)
        self.out_of_order = 0  # pose messages stamped before the newest one seen
        self.stale = 0  # realtime: pose messages stamped more than odom_timeout ago
        self.refused = dict.fromkeys(("future", "frame", "bound", "jump"), 0)  # implausible pose messages
        self.rebased = 0  # times a moved robot's poses were taken up again (PoseGate "rebased")
        self.clock_refused = 0  # /clock messages with a negative time
        self.bad_commands = 0  # commands the law gave that were not finite: zero sent instead
        self._warned: set[str] = set()  # the reasons already warned about
        self._reported: dict[str, int] = {}  # per reason, the count the last diagnostics report told
        self._frames = None  # (frame_id, child_frame_id) of the first accepted pose
        self._drops_reported = 0  # of the pose messages ignored, how many a diagnostics report told
        self.odom_rx_monotonic = None  # wall time of the latest accepted pose (diagnostics)
        self.commands_sent = 0
        self.zero_on_stop = 0  # zero commands published by stop_robot
        self.first_command_at = self.last_command_at = None  # monotonic s, for rate measurements
        self._frame = "odom"
        self._stamp = None
        self._newest = None  # stamp (ns) of the newest accepted pose message
        self._guard(values)
        self._guard_clock()
        self._answered = None  # lockstep: stamp (ns) of the last pose answered
        self._stopped_on_exit = False

        qos = {**topics, "mode": self.mode}  # auto QoS follows the mode the agent starts in
        # real time: commands are latest-value: the publisher keeps the last one only, so a
        # link that loses or stalls never has a backlog of old commands resent (a stale
        # command is worse than none); the subscriber's depth is qos.cmd_vel.depth.  In
        # lock-step every command is one step's answer, sent once: the publisher keeps
        # qos.cmd_vel.depth of them, so a recorder a few steps behind still gets each one
        cmd_qos = topic_qos(qos, "cmd_vel", "pub")
        if self.mode != "lockstep":
            cmd_qos.depth = 1
        self.cmd = CmdVel(self, "cmd_vel", topics["cmd_vel_type"], cmd_qos)
        self.cmd_pub = self.cmd.pub
        self.pose_pub = self.create_publisher(PoseStamped, "pose", topic_qos(qos, "pose", "pub"))
        if self.pose_source == "odom":
            # through the feed: one subscription per topic in the process (the other agents'
            # view of this robot and this agent's own), raw: the few fields used are read
            # from the CDR bytes (odometry_cdr), 15x cheaper than building the message
            self.pose_sub = self.feed.own(self.resolve_topic_name("odom"), self._on_odom,
                                          topic_qos(qos, "odom", "sub"))
        else:
            topic = world_pose_topic(topics["world_pose_topic"], self.robot)
            self.pose_sub = self.create_subscription(PoseStamped, topic, self._on_world_pose,
                                                     topic_qos(qos, "world_pose", "sub"))
            if self.pose_sub.topic_name == self.pose_pub.topic_name:
                raise ScenarioError("world_pose_topic", f"{topic!r} is the agent's own pose output")
        # warns of a second source on the robot's pose and command topics
        self.publisher_watch = PublisherWatch(self, [self.pose_sub.topic_name, self.cmd_pub.topic_name])
        self._view_due = -math.inf  # pose stamp (ns) of the next marker or diagnostics report
        self._last_stamp = -math.inf
        self.visual = Visualizer(self, self.robot)
        self.visual.configure(values, self.law, self._frame)
        self.diagnostics = AgentDiagnostics(self, self.robot, self.health_state, lambda: self.law)
        self.diagnostics.configure(values)
        self.timer = None
        self._start_timer(values["control_rate"])
        # lock-step: wall-clock checks while a step waits for the others (made at the first wait)
        self._watchdog_timer = None
        self.parameters = LiveParameters(self, AGENT_KEYS, values, self._apply_parameters)

    # -- the other sources: robots and a live target ------------------------------------
    def _configure_sources(self, values: dict) -> None:
        """Which robots and target topics this agent listens to, from validated values."""
        robots = list(values["robots"])
        self.index = robots.index(self.robot) if self.robot in robots else len(robots)
        needs_others = self.law.spacing.active or self.law.safety.active
        self.others = [r for r in robots if r != self.robot] if needs_others else []
        self.robot_index = {r: i for i, r in enumerate(robots)}
        self._other_index = [(r, self.robot_index[r]) for r in self.others]
        self.target_pose_topic, self.target_twist_topic = target_topics(values)
        sources = list(self.others)
        if self.target_pose_topic:
            sources.append(TARGET)
        if self.target_twist_topic:
            sources.append(TARGET_VELOCITY)
        self.feed.want(self.others, self.target_pose_topic, self.target_twist_topic, self.law.control_point_offset)
        if set(sources) != set(self.book.names):
            dropped = self.book.dropped
            self.book = NeighbourBook(sources, values["neighbour_timeout"], self.feed.latest)
            self.book.dropped = {k: v for k, v in dropped.items() if k in sources}
        self.book.timeout = values["neighbour_timeout"]
        if needs_others and not self.others:
            self.get_logger().warning("spacing or safety filter on, but robots lists no other robot: "
                                      "they see no neighbour")
        if needs_others and self.feed.pose_source == "odom" and not is_identity(values["odom_origin"]):
            self.get_logger().warning(
                "the other robots' odometry is taken as their pose in the world frame, but this robot's starts at "
                "odom_origin: give every robot a world-frame pose source (pose_source: world_pose) for the spacing "
                "and safety terms", once=True)

    def _on_source(self, source: str, stamp: int) -> None:
        """A new sample from the feed: in lock-step, it may complete the awaited step."""
        if self._pending is not None and stamp == self._pending and source in self._need:
            self._need.discard(source)
            if not self._need:
                self._step()

    def _watchdog(self) -> None:
        """Lock-step: stop waiting for silent sources after neighbour_timeout (wall time).

        Overdue twice in a row, 20 ms apart: a process that was not scheduled for a while
        handles its queued messages before the next check, so a stall is not a silence."""
        if self._pending is None:
            self._watchdog_timer.cancel()
            self.feed.listeners.pop(self, None)
            return
        now = time.monotonic()
        if now - self._wait_since <= self.book.timeout:
            self._overdue_since = None
            return
        if self._overdue_since is None:
            self._overdue_since = now
            return
        late = self.book.overdue(self._pending, self._wait_since, now)
        self._overdue_since = None
        if late:
            self.neighbour_events.extend(("dropped", n) for n in late)
            self.get_logger().warning(
                f"no {', '.join(self._source_name(s) for s in late)} for the step at t = {self._pending * 1e-9:.3f} s "
                f"within neighbour_timeout "
                f"{self.book.timeout:g} s: dropped from the neighbour set until it arrives again")
        self._need.clear()
        self._step()

    def _rejoined(self) -> None:
        for name in self.book.rejoined():
            self.neighbour_events.append(("back", name))
            self.get_logger().info(f"{self._source_name(name)} is back in the neighbour set")

    @staticmethod
    def _source_name(source: str) -> str:
        return {TARGET: "target pose", TARGET_VELOCITY: "target velocity"}.get(source, f"pose of {source}")

    def _step(self) -> None:
        """Lock-step: compute and publish the awaited step."""
        self._answered, self._pending = self._pending, None
        self.feed.listeners.pop(self, None)
        if self._watchdog_timer is not None and not self._watchdog_timer.is_canceled():
            self._watchdog_timer.cancel()
        self.publish_command()

    # -- parameters --------------------------------------------------------------
    def _start_timer(self, rate: float) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        if self.mode == "realtime":
            self.timer = self.create_timer(1.0 / rate, self._on_timer)

    def _apply_parameters(self, new: dict, changed: list[str]) -> None:
        """A validated live change (see :class:`LiveParameters`): applied at once."""
        law = law_from_valid(new)
        geometry_changed = not law.same_geometry(self.law) or tuple(new["odom_origin"]) != tuple(self.odom_origin)
        rate_changed = "control_rate" in changed or new["mode"] != self.mode
        self.law = law
        self.mode, self.odom_timeout = new["mode"], new["odom_timeout"]
        self.max_pose_age, self.delay_compensation = new["max_pose_age"], new["delay_compensation"]
        if tuple(new["odom_origin"]) != tuple(self.odom_origin) and self.pose is not None and self._raw is not None:
            self.pose = compose(new["odom_origin"], self._raw)
        self.odom_origin = new["odom_origin"]
        self._guard(new)
        self._configure_sources(new)
        if geometry_changed and self.pose is not None:
            self.sign = self._side_sign(self.pose)  # new problem: sides from where the robot is now
        if rate_changed:
            self._start_timer(new["control_rate"])
        shown = {"visualize", "visualization_rate", "trail_length", "trail_spacing", "marker_scale",
                 "target", "circle_radius", "obstacles.x", "obstacles.y", "obstacles.radius", "control_point_offset"}
        if shown & set(changed):  # the scene is sent again
            self.visual.configure(new, law, self._frame)
        if {"diagnostics", "diagnostics_rate"} & set(changed):
            self.diagnostics.configure(new)
        self._view_due = -math.inf
        self.get_logger().info("parameters updated: " + ", ".join(changed))

    # -- poses in ------------------------------------------------------------------
    def _guard(self, values: dict) -> None:
        """The plausibility rules from validated ``values``: the world bound, the robot's
        limits, the future tolerance; for this agent's pose and (the first agent of a
        process) the feed's.  A new bound or new limits start the jump rule afresh."""
        bound = agent_bound(values)
        lag = 1.0 if values["mode"] == "lockstep" else 0.0  # /clock is best effort in rclpy: it may lag
        self.future_ns = _ns(values["odom_timeout"] + 2.0 / values["control_rate"] + lag)
        gate = getattr(self, "gate", None)
        if gate is None or (gate.bound, gate.v_max, gate.w_max) != (bound, values["v_max"], values["w_max"]):
            self.gate = PoseGate(bound, values["v_max"], values["w_max"])
        self.feed.guard(bound, values["v_max"], values["w_max"], self.future_ns)

    def _guard_clock(self) -> None:
        """rclpy's time source raises (``ValueError``) on a /clock with a negative time,
        which would end the process: such a message is ignored and counted instead.  (Its
        subscription exists when ``use_sim_time`` is set at start, as the planner does.)"""
        sub = getattr(self._time_source, "_clock_sub", None)
        if sub is None:
            return
        take = sub.callback

        def guarded(msg, take=take):
            if msg.clock.sec < 0:
                self.clock_refused += 1
                self.get_logger().warning(f"ignored a /clock at a negative time ({msg.clock.sec} s; counting "
                                          "further ones)", once=True)
                return
            take(msg)

        sub.callback = guarded

    def _ignore(self, reason: str, detail: str = "") -> None:
        """Count a pose message ignored for ``reason`` (:data:`IGNORED`); warn once per reason."""
        self.refused[reason] += 1
        if reason not in self._warned:
            self._warned.add(reason)
            self.get_logger().warning(f"ignored a pose message {IGNORED[reason]}{detail} (counting further ones)")

    def _side_sign(self, pose) -> list[float]:
        """The side sign row (one entry per obstacle) from the control point at ``pose``."""
        q = control_point(np.array([pose]), self.law.control_point_offset)
        return side_sign(q, self.law.target, self.law.obstacle_centers)[0].tolist()

    _raw = None  # latest pose as received (odom frame), before odom_origin

    @quiet_at_shutdown
    def _on_odom(self, data: bytes) -> None:
        try:
            sec, nsec, frame, child, pose = odometry_cdr(data)
        except (struct.error, IndexError):  # bytes no typed publisher writes: dropped like a bad field
            pose = None
        if pose is None:
            self._drop()
            return
        if self._take(pose, _Header(Time(sec=sec, nanosec=nsec), frame), self.odom_origin, child) and child:
            self.cmd.frame_id = child

    @quiet_at_shutdown
    def _on_world_pose(self, msg: PoseStamped) -> None:
        pose = planar_pose(msg.pose)
        if pose is None:
            self._drop()
            return
        self._take(pose, msg.header, None)

    def _drop(self) -> None:
        self.dropped += 1
        self.get_logger().warning("dropped a pose message with a non-finite field or an orientation that is no "
                                  "rotation (counting further drops)", once=True)

    def _accept(self, stamp: int) -> bool:
        """Whether a pose stamped ``stamp`` (ns) may be used by its stamp: not beyond this
        node's clock plus the tolerance, not before the newest one accepted, and (real time)
        not older than ``odom_timeout``; counted when not."""
        now = clock_ns(self.get_clock())
        if stamp > now + self.future_ns:
            self._ignore("future", f" ({(stamp - now) * 1e-9:.6g} s ahead; tolerance {self.future_ns * 1e-9:g} s)")
            return False
        newest = self._newest
        if newest is not None and stamp < newest:
            if self.mode == "lockstep" and now < newest:
                self._newest = None  # simulated time went back: a new run started, start afresh
                self.gate.reset()
            else:
                self.out_of_order += 1
                self.get_logger().warning(
                    f"ignored a pose stamped {(newest - stamp) * 1e-9:.3f} s before the newest one "
                    "(out of order; counting further ones)", once=True)
                return False
        if self.mode == "realtime":
            self._rx_ns = rx = now
            age = (rx - stamp) * 1e-9
            if age > self.odom_timeout:
                self.stale += 1
                self.get_logger().warning(
                    f"ignored a pose stamped {age:.2f} s ago (older than odom_timeout {self.odom_timeout:g} s): "
                    "a replayed recording, or this computer's clock and the robot's differ (synchronise "
                    "them); counting further ones", once=True)
                return False
        return True

    def _plausible(self, stamp: int, pose, frames) -> bool:
        """Whether the world-frame ``pose`` stamped ``stamp`` (ns) with ``frames`` (frame id,
        child frame id) can be the robot's: its frames, the world bound, the jump rule."""
        if self._frames is not None and frames != self._frames:
            self._ignore("frame", f" ({frames[0]!r}, {frames[1]!r}, not {self._frames[0]!r}, {self._frames[1]!r})")
            return False
        verdict = self.gate.check(stamp * 1e-9, *pose)
        if verdict == "rebased":
            self.rebased += 1
            self.get_logger().warning(f"the robot's poses jumped to ({pose[0]:.3f} m, {pose[1]:.3f} m) and agreed "
                                      "with each other since: taken up again from there")
        elif verdict != "ok":
            self._ignore(verdict, f" ({self.gate.bound.describe()})" if verdict == "bound" else "")
            return False
        self._frames = frames
        return True

    def _take(self, pose, header, origin, child: str = "") -> bool:
        """Use a pose (odom frame with ``origin``, else world) if it passes every rule;
        returns whether it did."""
        stamp = stamp_ns(header.stamp)
        if not self._accept(stamp):
            return False
        raw = pose
        if origin is not None:
            pose = compose(origin, pose)
        if not self._plausible(stamp, pose, (header.frame_id, child)):
            return False
        self._newest = stamp
        if origin is not None:
            self._raw = raw
            self._frame = (header.frame_id or "odom") if is_identity(origin) else "world"
        else:
            self._frame = header.frame_id or "world"
        self.pose = pose
        self._stamp = header.stamp
        self._stamp_ns = stamp
        self.odom_rx_monotonic = time.monotonic()
        if self.sign is None:
            self.sign = self._side_sign(pose)
            self.get_logger().info(
                f"first pose from {self.pose_sub.topic_name}: ({pose[0]:.3f} m, {pose[1]:.3f} m, "
                f"{pose[2]:.3f} rad) in the world frame")
        if self.mode == "lockstep":
            if stamp != self._answered and stamp != self._pending:
                self._rejoined()
                self._need = set(self.book.missing(stamp))
                self._pending = stamp
                self._wait_since = time.monotonic()
                self._overdue_since = None
                if not self._need:
                    self._step()
                else:  # wait: listen to the feed, watch the clock
                    self.feed.listeners[self] = self._on_source
                    if self._watchdog_timer is None:
                        self._watchdog_timer = self.create_timer(
                            0.02, self._watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
                    else:
                        self._watchdog_timer.reset()
            self._show(header, stamp)
            return True
        self.last_odom_rx = self._rx_ns  # read by _accept for this message
        # the link's latency, measured on this message: its stamp against its arrival
        self.link_latency = max(0.0, (self.last_odom_rx - stamp) * 1e-9)
        if self.stopped:
            self.stopped = False
            self.get_logger().info("poses are back: resuming")
        self._show(header, stamp)
        return True

    def _show(self, header, stamp: int) -> None:
        """After the command (what is shown never delays it): markers, trail, distances and
        diagnostics when due, one comparison between reports."""
        if self._frame != self.visual.frame:  # the markers and trail follow the pose's frame
            self.visual.configure(self.parameters.values, self.law, self._frame)
            self._view_due = -math.inf
        if stamp < self._last_stamp:  # time went back (a new run): the views start again
            self.visual.restart()
            self.diagnostics.restart()
            self._view_due = -math.inf
        self._last_stamp = stamp
        if stamp >= self._view_due:
            self.visual.on_odometry(header.stamp, stamp, self.pose, self.sign)
            self.diagnostics.on_odometry(stamp)
            self._view_due = min(self.visual.due_ns(), self.diagnostics.due_ns())

    # -- commands out --------------------------------------------------------------
    @quiet_at_shutdown
    def _on_timer(self) -> None:
        if self.pose is None:
            return
        mono = time.monotonic()
        if self.book.names and mono >= self._next_stale_check:  # at most 10 times a second
            self._next_stale_check = mono + 0.1
            self.book.start_clock(mono)
            self._rejoined()
            late = self.book.stale(mono)
            if late:
                self.neighbour_events.extend(("dropped", n) for n in late)
                self.get_logger().warning(
                    f"no {', '.join(self._source_name(s) for s in late)} for more than neighbour_timeout "
                    f"{self.book.timeout:g} s: dropped from the neighbour set until it arrives again")
        now_ns = clock_ns(self.get_clock())
        silent = (now_ns - self.last_odom_rx) * 1e-9
        if silent > self.odom_timeout:
            if not self.stopped:
                self.stopped = True
                self.cmd.publish(0.0, 0.0)
                self.get_logger().warning(
                    f"no pose for {silent:.2f} s (> odom_timeout {self.odom_timeout:g} s): stopped, waiting")
            return
        now_s = now_ns * 1e-9
        stamp_s = self._stamp_ns * 1e-9
        age = max(0.0, now_s - stamp_s)  # a stamp from the future (clock skew): taken as fresh
        self.pose_age = age
        if age > self.max_pose_age:
            self.stale_steps += 1
            self.cmd.publish(0.0, 0.0)
            self.log.add(now_s, 0.0, 0.0)
            self.get_logger().warning(
                f"the pose is {age:.3f} s old (> max_pose_age {self.max_pose_age:g} s): commanding zero",
                throttle_duration_sec=1.0)
            return
        pose = self.pose
        self._now_ns = now_ns  # the others' poses are judged on the same instant
        delay = min(self.link_latency, age)  # the way back is taken to be as long as the way here
        if self.delay_compensation and age > 0.0:
            pose = predict(pose, stamp_s, now_s + delay, self.log, delay)
        v, w = self.publish_command(pose)
        self.log.add(now_s, v, w)

    def _inputs(self):
        """``(others, target, target_velocity)`` for the law from the sources in use: the
        others' control points ``(index, qx, qy)`` sorted by index, and a live target's
        position and velocity (``None``: the parameter ``target``, no feed-forward)."""
        dropped = self.book.dropped
        d = self.law.control_point_offset
        pairs = self._other_index if not dropped else [(r, j) for r, j in self._other_index if r not in dropped]
        if self.feed.offset == d:  # the control points, computed once per pose for every agent of the process
            pts = self.feed.points
        else:  # another offset than the feed's: this agent's own
            pts = {}
            for r, _ in pairs:
                last = self.feed.latest.get(r)
                if last is not None:
                    x, y, th = last[1]
                    pts[r] = (x + d * math.cos(th), y + d * math.sin(th), last[0])
        if self.mode == "lockstep":
            others = [(j, p[0], p[1]) for r, j in pairs if (p := pts.get(r)) is not None]
        else:  # real time: like its own, a pose stamped more than odom_timeout ago is not used
            if not self._now_ns:
                self._now_ns = clock_ns(self.get_clock())
            oldest = self._now_ns - _ns(self.odom_timeout)
            others = [(j, p[0], p[1]) for r, j in pairs if (p := pts.get(r)) is not None and p[2] >= oldest]
            if len(others) < len(pairs):  # some missing or stale: count the stale ones
                self.neighbour_stale += sum(1 for r, _ in pairs if (p := pts.get(r)) is not None and p[2] < oldest)
        target = target_velocity = None
        if self.target_pose_topic:
            last = self.feed.latest.get(TARGET)
            if last is not None:
                target = last[1]
                if self.target_twist_topic:
                    vel = self.book.value(TARGET_VELOCITY)
                    if vel is not None and TARGET_VELOCITY not in dropped:
                        target_velocity = vel
                else:  # no velocity topic: from the last two poses
                    hist = self._target_hist
                    if not hist or hist[-1][0] != last[0]:
                        hist.append((last[0], target))
                        del hist[:-2]
                    if len(hist) == 2:
                        (t0, p0), (t1, p1) = hist
                        target_velocity = ((p1[0] - p0[0]) / ((t1 - t0) * 1e-9), (p1[1] - p0[1]) / ((t1 - t0) * 1e-9))
                if TARGET in dropped:  # silent: hold the last position, stop feeding forward
                    target_velocity = None
        return others, target, target_velocity

    def publish_command(self, pose=None) -> tuple[float, float]:
        """Compute the law on ``pose`` (default: the latest measured one) and the others'
        latest poses, and publish ``cmd_vel`` and ``pose`` (the measured control point);
        returns ``(v, w)``."""
        x, y, th = self.pose if pose is None else pose
        others, target, target_velocity = self._last_inputs = self._inputs()
        v, w, qx, qy, status = control_one_status(x, y, th, self.sign, self.law, self.index, others, target,
                                                  target_velocity)
        if not (math.isfinite(v) and math.isfinite(w)):
            self.bad_commands += 1
            self.get_logger().error("the law gave a non-finite command: zero sent instead", once=True)
            v = w = 0.0
        v_max, w_max = self.law.v_max, self.law.w_max
        v, w = min(max(v, -v_max), v_max), min(max(w, -w_max), w_max)
        if status:
            self.filter_acted += 1
            if status == INFEASIBLE:
                self.filter_infeasible += 1
        if pose is not None:
            x, y, th = self.pose
            d = self.law.control_point_offset
            qx, qy = x + d * math.cos(th), y + d * math.sin(th)
        self.cmd.publish(v, w)
        self.commands_sent += 1
        self.last_command_at = time.monotonic()
        if self.first_command_at is None:
            self.first_command_at = self.last_command_at
        stamp = self._stamp
        _, _, qz, qw = yaw_to_quaternion(th)
        self.pose_pub.publish(pose_stamped_bytes(stamp.sec, stamp.nanosec, self._frame, qx, qy, qz, qw))
        return v, w

    def stop_robot(self, repeat: int = 3, wait: float = 0.5) -> bool:
        """Stop the robot before this agent goes: no more commands from the timer, then a
        zero command ``repeat`` times (10 ms apart, for best-effort subscribers), then wait
        up to ``wait`` s for reliable subscribers to acknowledge it.  Returns whether it
        was published (the context must still be valid)."""
        if self.timer is not None:
            self.destroy_timer(self.timer)
            self.timer = None
        self._stopped_on_exit = True
        if not self.context.ok():
            return False
        from rclpy.duration import Duration

        for i in range(repeat):
            if i:
                time.sleep(0.01)
            self.cmd.publish(0.0, 0.0)
            self.zero_on_stop += 1
        if wait > 0:
            self.cmd_pub.wait_for_all_acked(Duration(seconds=wait))
        return True

    def counters(self) -> dict:
        """What a run's summary adds up: pose messages dropped (non-finite), ignored (out of
        order, stale) and refused as implausible (by reason), commands sent."""
        return {"dropped": self.dropped, "ignored": self.out_of_order + self.stale,
                "refused": dict(self.refused), "commands_sent": self.commands_sent}

    def ignored_counts(self) -> dict[str, int]:
        """Pose messages ignored so far, by reason of :data:`IGNORED` (``others ...``: the
        other robots' and the target's, in this agent's feed)."""
        own = {"non-finite": self.dropped, "out-of-order": self.out_of_order, "stale": self.stale, **self.refused}
        return {**own, **{f"others {k}": n for k, n in self.feed.refused.items()},
                "others non-finite": self.feed.dropped}

    def health_state(self) -> AgentState:
        """What the diagnostics report: see :class:`~formation_ros.core.health.AgentState`."""
        terms = None
        if self.pose is not None:
            terms = terms_one(*self.pose, self.sign, self.law, self.index, *self._last_inputs)
        age = None if self.odom_rx_monotonic is None else time.monotonic() - self.odom_rx_monotonic
        counts = self.ignored_counts()
        since = tuple((k, n - self._reported.get(k, 0)) for k, n in counts.items() if n > self._reported.get(k, 0))
        self._reported = counts
        ignored = sum(counts.values())
        new = ignored - self._drops_reported
        self._drops_reported = ignored
        return AgentState(robot=self.robot, mode=self.mode, odom_timeout=self.odom_timeout, odom_age=age,
                          stopped=self.stopped, dropped=ignored, new_drops=new,
                          commands_sent=self.commands_sent, terms=terms, sign=tuple(self.sign or ()),
                          neighbours=len(self._last_inputs[0]) if self.others else None,
                          silent=tuple(sorted(self._source_name(n) for n in self.book.dropped)),
                          ignored=since, foreign=tuple(self.publisher_watch.foreign))

    def outgoing(self) -> list:
        """Publishers whose last messages a recorder must still get at the end."""
        return [self.cmd_pub, self.pose_pub] + self.visual.publishers() + self.diagnostics.publishers()

    def destroy_node(self):
        if not self._stopped_on_exit:
            try:
                self.stop_robot(repeat=1, wait=0.0)
            except Exception:  # noqa: BLE001 - a context going away while we stop: nothing left to tell
                pass
        counts = self.ignored_counts()
        if any(counts.values()):
            self.get_logger().warning("ignored pose messages: " + ", ".join(
                f"{n} {what}" for what, n in counts.items() if n))
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros agent``: runs until Ctrl-C/SIGTERM, then
    publishes a zero command and exits."""
    from .process import run_node

    return run_node(AgentNode, args, on_stop=lambda node: node.stop_robot())


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
