"""Kinematic unicycle simulator: hosts any number of robots over the topics a real driver uses.

Per robot ``<r>``: subscribes ``/<r>/cmd_vel`` (geometry_msgs/Twist, or TwistStamped with
``cmd_vel_type: twist_stamped``), publishes
``/<r>/odom`` (nav_msgs/Odometry, frame ``odom``, child ``<r>/base_link``, pose and the
held twist).  The robots are a :class:`~formation_ros.core.fleet.Fleet` (exact arcs);
this node is the plumbing around it, with one driver per mode:

- ``realtime`` (:class:`RealtimeDriver`): a wall-clock timer at ``simulation_rate``
  integrates the latest commands; a command older than ``cmd_timeout`` stops its robot
  (like turtlesim); odometry goes out at ``odom_rate`` (on the integration tick at or
  after each multiple of the odometry period, so the average rate is ``odom_rate``).
- ``lockstep`` (:class:`LockstepDriver`): simulated time.  Each step publishes ``/clock``
  and every robot's odometry, waits for one command from every agent, then advances one
  control period.  The trajectory is then the same on any machine at any load.  Who
  answered and who is absent is the pure :class:`~formation_ros.core.lockstep.StepBook`:
  an agent late by ``step_timeout`` is waited for while alive (its ``cmd_vel`` publisher
  on the graph), named every ``step_timeout``, at most ``ALIVE_WAIT`` times as long;
  a step taken without a robot's command is counted (``missed_steps``: the run is then
  not lock-step).  Real time counts the stops by ``cmd_timeout`` (``timeouts``) and the
  moments every driven robot is stopped at once (``stalls``).

A moving target (the scenario's ``target_motion``) is part of the simulated world: the
node publishes its pose (geometry_msgs/PoseStamped) and velocity
(geometry_msgs/TwistStamped) on ``/target/pose`` and ``/target/twist`` (or the
``target_*_topic`` parameters), in lock-step once per step before the odometry (stamped
like it, at ``C(k / control_rate)``), in real time with each odometry.

Both start once every agent is matched (:class:`~formation_ros.core.lockstep.StartGate`),
from the robots' last poses when the agents have them within ``resume_wait`` (their
latched ``pose``: a restarted simulator resumes where the robots are, said in one line;
``formation-ros run`` sets 0, its agents start with it), else from ``initial_poses``.
In lock-step with a recorder (``wait_for_recorder``) a step is published only once the
recorder's ``/recorder/progress`` is within a few steps of it, so that a slow recorder
loses nothing.
A command with a NaN or infinite field is dropped and counted (a warning once per robot,
the counts at shutdown); a finite command beyond the robot's own limits (``v_max``,
``w_max`` of its section, by default the law's) is clamped to them and counted, as a
robot driver does.  Another node publishing on a robot's ``cmd_vel`` or ``odom`` is a
foreign source, warned about (:class:`~formation_ros.nodes.graph.PublisherWatch`) and
listed in ``trajectory_file`` (``foreign``).  The run ends after ``duration``: the node sets ``done``, writes
``trajectory_file`` if one is set, and its ``main`` exits.

``ros2 run formation_ros simulator --ros-args --params-file config/paper.yaml``
"""
from __future__ import annotations

import math
import struct
import time

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ..core.fleet import Fleet, log_bytes
from ..core.lockstep import StallWatch, StartGate, StepBook, describe_missed, missed_rows
from ..core.memory import check_fits
from ..core.plausible import world_bound
from ..core.schema import (
    SIMULATOR_NODE_PARAMS, ScenarioError, cmd_timeout_of, motion_of, path_problem, substeps_of, target_topics,
)
from ..core.simulation import step_time
from ..core.unicycle import planar_pose, yaw_to_quaternion
from .cdr import odometry_bytes, twist_command_cdr
from .graph import PublisherWatch
from .interfaces import (
    CLOCK_QOS, CLOCK_TOPIC, LATCHED_QOS, PROGRESS_TOPIC, READY_TOPIC, TARGET_QOS, cmd_topic, cmd_vel_class, odom_topic,
    pose_topic, seconds_stamp, stamp_ns, topic_qos,
)
from .params import load_parameters
from .process import quiet_at_shutdown

__all__ = ["SimulatorNode", "LockstepDriver", "RealtimeDriver", "main", "SIM_KEYS"]

SIM_KEYS = SIMULATOR_NODE_PARAMS
#: Real time: odometry periods a late timer may make up for, one message per tick.
CATCH_UP = 5

class SimulatorNode(Node):
    """The simulator.  Usual :class:`rclpy.node.Node` keywords (``context``,
    ``parameter_overrides``, ...); its parameters are read once, at construction."""

    def __init__(self, node_name: str = "simulator", **kwargs):
        super().__init__(node_name, **kwargs)
        v = load_parameters(self, SIM_KEYS, read_only=True, per_robot_poses=True)
        self.names = list(v["robots"])
        self.n = len(self.names)
        self.mode = v["mode"]
        self.duration = v["duration"]
        self.cmd_timeout = cmd_timeout_of(v["cmd_timeout"], v["control_rate"])
        self.trajectory_file = v["trajectory_file"]
        if self.trajectory_file:
            problem = path_problem(self.trajectory_file)
            if problem:
                raise ScenarioError("trajectory_file", problem)
        self.trajectory_error = ""  # why the trajectory file could not be written, at the end
        self.min_odom_subscribers = v["min_odom_subscribers"]
        self.recorder_expected = v["wait_for_recorder"] or v["min_odom_subscribers"] > 1
        self.hold = v["wait_for_recorder"]  # until /recorder/ready arrives
        substeps = substeps_of(v["simulation_rate"], v["control_rate"])
        steps = int(round(v["duration"] * v["control_rate"]))
        check_fits(log_bytes(self.n, steps * substeps + 1, steps + 1), "duration",
                   f"the simulator's logs of {self.n} robots for {self.duration:g} s at {v['simulation_rate']:g} Hz")
        self.fleet = Fleet([v[f"initial_poses.{r}"] for r in self.names], 1.0 / v["simulation_rate"], substeps,
                           v["v_max"], v["w_max"])
        self.dropped = np.zeros(self.n, dtype=int)
        self.odom_sent = [0] * self.n  # odometry messages published per robot
        self.done = False
        self.failed = ""  # why the run could not start (then done is set too)
        self.allow_missing_agents = v["allow_missing_agents"]
        self.wall_finished = None  # monotonic time of the end
        self.cpu_started = self.cpu_finished = None  # CPU time of the spinning thread (benchmarks)
        self.gate = StartGate(time.monotonic(), v["step_timeout"])
        self._robot_log = [self.get_logger().get_child(r) for r in self.names]
        # a restarted simulator resumes where the robots are: each agent's latched last pose
        self.resumed: list[str] = []  # robots started from it, not from initial_poses
        self._last_poses: dict[int, tuple[float, float, float]] = {}
        self._pose_matched_at: list[float | None] = [None] * self.n
        self._offset = v["control_point_offset"]
        self._bound = world_bound([*(v[f"initial_poses.{r}"] for r in self.names), v["target"],
                                   *zip(v["obstacles.x"], v["obstacles.y"], v["obstacles.radius"])],
                                  v["v_max"] * v["duration"])
        self.resume_wait = v["resume_wait"]
        self._pose_subs = [self.create_subscription(PoseStamped, pose_topic(r),
                                                    lambda m, i=i: self._on_last_pose(i, m), LATCHED_QOS)
                           for i, r in enumerate(self.names)] if self.resume_wait > 0 else []
        if self.hold:
            from std_msgs.msg import String

            self.create_subscription(String, READY_TOPIC, self._on_recorder_ready, LATCHED_QOS)

        odom_qos, cmd_qos = topic_qos(v, "odom", "pub"), topic_qos(v, "cmd_vel", "sub")
        self.odom_pubs = [self.create_publisher(Odometry, odom_topic(r), odom_qos) for r in self.names]
        self._children = [f"{r}/base_link" for r in self.names]  # odometry's child_frame_id
        # commands read from their CDR bytes (raw): no message is built per command
        self._stamped = v["cmd_vel_type"] == "twist_stamped"
        self.cmd_subs = [
            self.create_subscription(cmd_vel_class(v["cmd_vel_type"]), cmd_topic(r),
                                     lambda m, i=i: self._on_cmd(i, m), cmd_qos, raw=True)
            for i, r in enumerate(self.names)]
        self.publisher_watch = PublisherWatch(self, [t for r in self.names for t in (cmd_topic(r), odom_topic(r))])
        self.motion = motion_of(v)
        self.target0 = v["target"]
        self.target_pubs = []
        if self.motion.moving:
            target_pose, twist_topic = target_topics(v)
            self._target_msgs = (PoseStamped(), TwistStamped())
            for m in self._target_msgs:
                m.header.frame_id = "odom"
            self.target_pubs = [self.create_publisher(PoseStamped, target_pose, TARGET_QOS)]
            if twist_topic:
                self.target_pubs.append(self.create_publisher(TwistStamped, twist_topic, TARGET_QOS))
        if self.mode == "lockstep":
            self.driver = LockstepDriver(self, v)
        else:
            self.driver = RealtimeDriver(self, v)
        self.get_logger().info(
            f"{self.n} robots, {self.mode}, {self.duration:g} s, "
            f"{v['simulation_rate']:g} Hz integration, {v['control_rate']:g} Hz control")

    # -- what the drivers and the callers read ---------------------------------------
    @property
    def poses(self) -> np.ndarray:
        return self.fleet.poses

    @property
    def cmd(self) -> np.ndarray:
        return self.fleet.cmd

    @property
    def t(self) -> float:
        return self.fleet.t

    @property
    def started(self) -> bool:
        return self.gate.started

    @property
    def wall_started(self) -> float | None:
        return self.gate.started_at

    # -- commands ----------------------------------------------------------------------
    @quiet_at_shutdown
    def _on_cmd(self, i: int, data: bytes) -> None:
        """A command for robot ``i``: a serialized geometry_msgs/Twist, or TwistStamped."""
        try:
            cmd = twist_command_cdr(data, self._stamped)
            why = "a non-finite field"
        except (struct.error, IndexError):  # bytes no typed publisher writes: dropped like a bad field
            cmd, why = None, "bytes too short for its type"
        if cmd is None:
            self.dropped[i] += 1
            self._robot_log[i].warning(f"dropped a cmd_vel with {why} (counting further drops)", once=True)
            return
        if self.done:
            return
        v, w = cmd
        if self.fleet.command(i, v, w):
            self._robot_log[i].warning(
                f"cmd_vel beyond the robot's limits (v = {v:.3g} m/s, w = {w:.3g} rad/s; limits "
                f"{self.fleet.v_max:g} m/s, {self.fleet.w_max:g} rad/s): clamped (counting further clamps)",
                once=True)
        self.driver.on_command(i)

    # -- a restart ---------------------------------------------------------------------
    def _on_last_pose(self, i: int, msg: PoseStamped) -> None:
        """Before the start: robot ``i``'s agent's last pose (its control point and
        heading, in this simulator's ``odom`` frame), kept when it is finite, in that frame
        and inside the world bound of the scenario."""
        got = planar_pose(msg.pose)
        if self.gate.started or got is None or msg.header.frame_id != "odom":
            return
        qx, qy, th = got
        x, y = qx - self._offset * math.cos(th), qy - self._offset * math.sin(th)
        if self._bound.contains(x, y):
            self._last_poses[i] = (x, y, th)

    def _poses_pending(self, now: float) -> bool:
        """Whether a robot's latched last pose may still come: its agent's ``pose`` is not
        matched yet, or was matched less than ``resume_wait`` s ago without a sample."""
        pending = False
        for i, sub in enumerate(self._pose_subs):
            if i in self._last_poses:
                continue
            if sub.get_publisher_count() < 1:
                pending = True
            elif self._pose_matched_at[i] is None:
                self._pose_matched_at[i] = now
                pending = True
            elif now - self._pose_matched_at[i] < self.resume_wait:
                pending = True
        return pending

    def _resume(self) -> None:
        """At the start: robots whose agent has a last pose start there (the agents ran on
        while a simulator was restarted: a real robot does not teleport), said in one line."""
        for sub in self._pose_subs:
            self.destroy_subscription(sub)
        self._pose_subs = []
        for i, pose in sorted(self._last_poses.items()):
            self.fleet.place(i, pose)
            self.resumed.append(self.names[i])
        if self.resumed:
            fresh = [r for r in self.names if r not in self.resumed]
            self.get_logger().warning(
                f"resumed {', '.join(self.resumed)} from their agents' last poses (a restarted simulator)"
                + (f"; {', '.join(fresh)} at initial_poses (no last pose)" if fresh else ""))
        elif self.resume_wait > 0:
            self.get_logger().info(f"no agent had a last pose within resume_wait {self.resume_wait:g} s: "
                                   "every robot starts at initial_poses")

    # -- start gating ------------------------------------------------------------------
    def _on_recorder_ready(self, msg) -> None:
        if self.hold:
            self.hold = False
            self.get_logger().info(f"recorder ready: {msg.data}")

    def unmatched_robots(self) -> list[str]:
        """Robots whose agent (and recorder, see ``min_odom_subscribers``) is not yet matched
        on odom and cmd_vel, and the moving target's topics while nobody listens to them."""
        out = [r for r, pub, sub in zip(self.names, self.odom_pubs, self.cmd_subs)
               if pub.get_subscription_count() < self.min_odom_subscribers or sub.get_publisher_count() < 1]
        if any(p.get_subscription_count() < 1 for p in self.target_pubs):
            out.append("the target's topics")
        return out

    def try_start(self, now: float) -> bool:
        """Whether the run has started (starting it now if the gate opens)."""
        if self.gate.started:
            return True
        missing = self.unmatched_robots()
        if not missing and self._poses_pending(now) and now - self.gate.created < self.gate.timeout:
            return False  # an agent's latched last pose may still come (within step_timeout)
        ok, warnings = self.gate.check(now, missing, self.hold)
        if ok and missing and not self.allow_missing_agents:
            self.failed = (f"agents for {', '.join(missing)} not matched within step_timeout "
                           f"{self.gate.timeout:g} s (is their discovery range or ROS_DOMAIN_ID the "
                           f"simulator's? allow_missing_agents:=true starts without them)")
            self.get_logger().error(self.failed)
            self.done = True
            return False
        for w in warnings:
            self.get_logger().warning(w)
        if ok:
            self._resume()
            self.hold = False
            self.publisher_watch.check()  # who else is there at the start (and each second on)
            self.cpu_started = time.thread_time()
        return ok

    # -- output ------------------------------------------------------------------------
    def publish_target(self, t: float, stamp) -> None:
        """The moving target's pose and velocity at time ``t`` (s), stamped ``stamp``."""
        if not self.target_pubs:
            return
        (cx, cy), (vx, vy) = self.motion.state(self.target0, t)
        pose, twist = self._target_msgs
        pose.header.stamp = twist.header.stamp = stamp
        pose.pose.position.x, pose.pose.position.y = float(cx), float(cy)
        pose.pose.orientation.w = 1.0
        twist.twist.linear.x, twist.twist.linear.y = float(vx), float(vy)
        self.target_pubs[0].publish(pose)
        if len(self.target_pubs) > 1:
            self.target_pubs[1].publish(twist)

    def publish_odom(self, which, stamp) -> None:
        """Odometry of robots ``which`` with ``stamp``; the full set is logged as the
        odometry stream every subscriber sees (resends to some robots are not)."""
        if len(which) == self.n:
            self.fleet.log_odometry(stamp_ns(stamp))
        poses, cmds = self.fleet.poses.tolist(), self.fleet.cmd.tolist()
        sec, nanosec = stamp.sec, stamp.nanosec
        for i in which:
            self.odom_sent[i] += 1
            x, y, th = poses[i]
            _, _, qz, qw = yaw_to_quaternion(th)
            self.odom_pubs[i].publish(odometry_bytes(sec, nanosec, "odom", self._children[i], x, y, qz, qw,
                                                     *cmds[i]))

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """``times (T,)`` s and ``poses (T, n, 3)`` so far (lock-step times are ``k dt``)."""
        return self.fleet.trajectory()

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """The published odometry stream: ``times (K,)`` s from the first stamp, ``poses (K, n, 3)``.

        This is what a recording of the run holds, so it is what runs are scored on."""
        return self.fleet.odometry()

    def finish(self) -> None:
        """The run is over: robots stopped, ``done`` set, the trajectory file written."""
        self.fleet.stop()
        self.done = True
        self.wall_finished = time.monotonic()
        self.publisher_watch.check()  # a run shorter than the watch's period is looked at too
        self.cpu_finished = time.thread_time()
        times, poses = self.trajectory()
        self.get_logger().info(f"run finished: {self.t:.3f} s simulated, {len(times)} samples")
        missed = describe_missed(self.names, self.missed_steps)
        if missed:
            self.get_logger().error(f"not lock-step: steps taken without an agent's command: {missed}")
        if self.trajectory_file:
            odom_times, odom_poses = self.odometry()
            try:
                np.savez(self.trajectory_file, times=times, poses=poses, names=np.array(self.names),
                         dropped=self.dropped, clamped=self.fleet.clamped, odom_times=odom_times,
                         odom_poses=odom_poses, foreign=np.array(self.publisher_watch.foreign, dtype=str),
                         timeouts=self.timeouts, stalls=np.array(self.stalls, dtype=float),
                         missed=np.array(missed_rows(self.missed_steps), dtype=int).reshape(-1, 3))
            except OSError as err:
                self.trajectory_error = f"trajectory_file: cannot write {self.trajectory_file} ({err.strerror or err})"
                self.get_logger().error(self.trajectory_error)

    @property
    def missed_steps(self) -> list:
        """Lock-step: per robot, the ``[first, last]`` ranges of steps taken without its
        command (any makes the run not lock-step); real time: none."""
        return self.driver.book.missed if self.mode == "lockstep" else [[] for _ in self.names]

    @property
    def timeouts(self) -> np.ndarray:
        """Real time: per robot, how often ``cmd_timeout`` stopped it (lock-step: zeros)."""
        return self.driver.timeouts if self.mode == "realtime" else np.zeros(self.n, dtype=int)

    @property
    def stalls(self) -> list[float]:
        """Real time: the simulated times (s) every driven robot was stopped by
        ``cmd_timeout`` at once (lock-step: none)."""
        return self.driver.stall.stalls if self.mode == "realtime" else []

    @property
    def clamped(self) -> np.ndarray:
        """Commands beyond the robots' limits, clamped, per robot."""
        return self.fleet.clamped

    def drop_summary(self) -> str:
        return ", ".join(f"{r}: {c}" for r, c in zip(self.names, self.dropped) if c)

    def clamp_summary(self) -> str:
        return ", ".join(f"{r}: {c}" for r, c in zip(self.names, self.fleet.clamped) if c)

    def outgoing(self) -> list:
        """The publishers whose last messages a recorder must still get at the end."""
        return list(self.odom_pubs) + list(self.target_pubs) + \
            ([self.driver.clock_pub] if self.mode == "lockstep" else [])

    def destroy_node(self):
        if self.dropped.any():
            self.get_logger().warning(f"dropped cmd_vel with non-finite fields: {self.drop_summary()}")
        if self.fleet.clamped.any():
            self.get_logger().warning(f"clamped cmd_vel beyond the robots' limits: {self.clamp_summary()}")
        return super().destroy_node()


class LockstepDriver:
    """Simulated time: publish step k (``/clock`` + odometry stamped ``k / control_rate``),
    wait for one command per awaited agent, advance one control period."""

    def __init__(self, node: SimulatorNode, v: dict):
        self.node = node
        self.control_period = 1.0 / v["control_rate"]
        self.control_rate = v["control_rate"]
        self.total_steps = int(round(v["duration"] * v["control_rate"]))
        self.step = 0
        self.book = StepBook(node.n, v["step_timeout"])
        self.clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        # with a recorder, a step is published only once the recorder has reached the step
        # `window` before it (its /recorder/progress): the publishers' queues (keep-last
        # qos.<topic>.depth) then hold every message it has not yet taken, so the recording
        # loses none however slow the recorder's process is; given up, and said, when the
        # recorder is gone or silent as long as an agent is waited for
        self.recorder_window = max(0, min(v["qos.odom.depth"], v["qos.cmd_vel.depth"]) // 2 - 1)
        self.recorder_step = -1  # the latest step whose /clock the recorder has received
        self._held = None  # monotonic time since the next step waits for the recorder
        self.progress_sub = (node.create_subscription(Clock, PROGRESS_TOPIC, self._on_progress, CLOCK_QOS)
                             if node.recorder_expected else None)
        self.timer = node.create_timer(0.02, self._watchdog)

    def _stamp(self):
        return seconds_stamp(self.node.fleet.t)

    def on_command(self, i: int) -> None:
        if not self.node.started:
            return
        first, returned = self.book.answer(i)
        if returned:
            self.node.get_logger().info(f"{self.node.names[i]}: its agent answers again")
        if first and self.book.complete:
            self._advance()

    @quiet_at_shutdown
    def _watchdog(self) -> None:
        node = self.node
        if node.done:
            return
        now = time.monotonic()
        if not node.started:
            if node.try_start(now):
                self._publish_step()
            return
        if self._held is not None:
            self._wait_for_recorder(now)
            return
        late = self.book.overdue(now, self.alive)
        if late:
            node.get_logger().error(
                f"step {self.step}: no command from {', '.join(node.names[j] for j in late)} within "
                f"{now - self.book.opened_at:.1f} s: stopped for this step, not waited for until it answers "
                "(the run is not lock-step from here)")
        if self.book.complete:  # every awaited agent answered or was given up on; or all absent:
            self._advance()  # nobody's answer will advance the step (each new step's odometry
            return  # still goes to all, so they can return)
        still = self.book.to_report(now)
        if still:
            node.get_logger().warning(
                f"step {self.step}: waiting {now - self.book.opened_at:.0f} s for the command of "
                f"{', '.join(node.names[j] for j in still)} (agent alive: its cmd_vel publisher is on the graph; "
                f"at most {self.book.alive_wait * self.book.step_timeout:g} s)")
        resend = self.book.to_resend(now)
        if resend:  # the whole step again: a late agent may wait for another robot's pose too
            stamp = self._stamp()
            node.publish_target(step_time(self.step, self.control_rate), stamp)
            node.publish_odom(range(node.n), stamp)

    def _publish_step(self) -> None:
        stamp = self._stamp()
        self.clock_pub.publish(Clock(clock=stamp))
        self.book.begin(time.monotonic())
        self.node.publish_target(step_time(self.step, self.control_rate), stamp)
        self.node.publish_odom(range(self.node.n), stamp)

    def alive(self) -> set[int]:
        """The robots whose agent is alive: their ``cmd_vel`` has a publisher on the ROS graph
        (a killed process's stays there until its DDS participant's lease ends)."""
        return {j for j, sub in enumerate(self.node.cmd_subs) if sub.get_publisher_count() > 0}

    def _advance(self) -> None:
        fleet = self.node.fleet
        for j, answered in enumerate(self.book.answered):
            if not answered:
                fleet.stop(j)
        self.book.close(self.step)
        fleet.advance_period()
        self.step += 1
        fleet.t = self.step * self.control_period
        if self.step >= self.total_steps:
            fleet.stop()
            self._publish_step()
            self.node.finish()
        elif self.progress_sub is not None and self.recorder_step < self.step - 1 - self.recorder_window:
            self._held = time.monotonic()  # published by _on_progress (or _wait_for_recorder)
        else:
            self._publish_step()

    # -- a recorder that keeps step ----------------------------------------------------
    def _on_progress(self, msg) -> None:
        self.recorder_step = max(self.recorder_step, round(stamp_ns(msg.clock) * self.control_rate / 1e9))
        if self._held is not None and self.recorder_step >= self.step - 1 - self.recorder_window:
            self._held = None
            self._publish_step()

    def _wait_for_recorder(self, now: float) -> None:
        """The next step waits for the recorder: go on without it once it has no
        /recorder/progress publisher (it died, or never had one: another recorder), or
        after as long as an alive agent is waited for; said in one line, and not waited
        for again."""
        gone = self.progress_sub.get_publisher_count() == 0
        if not gone and now - self._held < self.book.alive_wait * self.book.step_timeout:
            return
        if gone and self.recorder_step < 0:  # a recorder that does not say its progress (ros2 bag)
            self.node.get_logger().info("the recorder does not publish /recorder/progress: not waited for")
        else:
            self.node.get_logger().warning(
                f"step {self.step}: the recorder {'is gone' if gone else f'is {now - self._held:.0f} s behind'}: "
                "the run goes on without waiting for it (its recording may lack messages from here)")
        self.node.destroy_subscription(self.progress_sub)
        self.progress_sub = self._held = None
        self._publish_step()


class RealtimeDriver:
    """Wall-clock time: integrate at ``simulation_rate`` over the measured elapsed time,
    stop robots whose command is older than ``cmd_timeout``, odometry at ``odom_rate``."""

    def __init__(self, node: SimulatorNode, v: dict):
        self.node = node
        self.cmd_timeout = node.cmd_timeout
        self.odom_period = 1.0 / v["odom_rate"]
        self.cmd_rx = np.full(node.n, -math.inf)  # monotonic time of each robot's last command
        self.timed_out = np.zeros(node.n, dtype=bool)  # stopped by cmd_timeout since its last command
        self.timeouts = np.zeros(node.n, dtype=int)  # how often each robot was stopped so
        self.stall = StallWatch()  # when every driven robot was stopped so at once
        self._last_tick = None
        self._next_odom_t = None  # simulated time (s) at or after which the next odometry goes out
        self.timer = node.create_timer(node.fleet.dt, self._tick)

    def on_command(self, i: int) -> None:
        self.cmd_rx[i] = time.monotonic()

    def _log_timeouts(self, stale, changed, now: float) -> None:
        """Say when a robot is stopped for want of commands, and when it drives again."""
        for i in np.nonzero(changed)[0]:
            name = self.node.names[i]
            if stale[i] and math.isfinite(self.cmd_rx[i]):
                self.timeouts[i] += 1
                self.node.get_logger().warning(
                    f"{name}: no command for {now - self.cmd_rx[i]:.2f} s (> cmd_timeout "
                    f"{self.cmd_timeout:g} s): stopped")
            elif not stale[i]:
                self.node.get_logger().info(f"{name}: commands again: driving")
        self.timed_out = stale.copy()

    @quiet_at_shutdown
    def _tick(self) -> None:
        node, fleet = self.node, self.node.fleet
        if node.done:
            return
        now = time.monotonic()
        if not node.try_start(now):
            return
        dt = fleet.dt if self._last_tick is None else min(now - self._last_tick, self.cmd_timeout)
        self._last_tick = now
        stale = now - self.cmd_rx > self.cmd_timeout
        fleet.stop(stale)
        changed = stale != self.timed_out
        if changed.any():
            self._log_timeouts(stale, changed, now)
            if self.stall.update(fleet.t, stale, np.isfinite(self.cmd_rx)):
                node.get_logger().error(f"t = {fleet.t:.2f} s: every robot stopped by cmd_timeout at once "
                                        "(a stall: no agent is in control; the machine is overloaded?)")
        fleet.advance(dt)
        if self._next_odom_t is None or fleet.t >= self._next_odom_t - 1e-9:
            # the next one is due one period after this one was due, not after this tick (which
            # may be late): the average rate is odom_rate.  A late timer catches up (one per
            # tick) on at most CATCH_UP periods; after a longer stall it starts again from now.
            due = fleet.t if self._next_odom_t is None else self._next_odom_t
            self._next_odom_t = max(due + self.odom_period, fleet.t - CATCH_UP * self.odom_period)
            stamp = node.get_clock().now().to_msg()
            node.publish_target(fleet.t, stamp)
            node.publish_odom(range(node.n), stamp)
        if fleet.t >= node.duration:
            node.finish()


def _wait_delivered(node: SimulatorNode) -> int:
    """After the run: wait until every subscriber acknowledged the last messages (a
    recorder must get them; agents need nothing more), at most 2 s (0.2 s without a
    recorder), so the process may exit without losing them.  Exit code 1 when the
    trajectory file could not be written or the run could not start (agents missing)."""
    from .process import wait_delivered

    wait_delivered(node.outgoing(), 2.0 if node.recorder_expected else 0.2)
    return 1 if node.trajectory_error or node.failed else 0


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros simulator``; exits when the run ends."""
    from .process import run_node

    return run_node(SimulatorNode, args, until=lambda node: node.done, on_exit=_wait_delivered)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
