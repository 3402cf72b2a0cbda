"""What reaches an agent from the other robots and from a live target, over DDS: their
poses from the same source the agent uses for itself (``pose_source``: their odometry,
``/<r>/odom``, nav_msgs/Odometry, taken as their pose in the world frame, as the
simulator publishes it; or their ``world_pose_topic``, geometry_msgs/PoseStamped, e.g.
motion capture), the target's pose (geometry_msgs/PoseStamped) and velocity
(geometry_msgs/TwistStamped).

A :class:`PoseFeed` holds the subscriptions on one node and keeps the latest sample of
each source (``latest``: name -> ``(stamp_ns, value, arrived_at)``, monotonic seconds).
An agent alone in its process has its own feed; agents sharing a process may share one
(``formation-ros run`` does): one subscription per topic per process instead of one per
agent, the same messages, each agent still keeping its own neighbour set and timeouts
(:class:`~formation_ros.core.lockstep.NeighbourBook` over the shared ``latest``).
Messages with a non-finite field (or an orientation that is no rotation) are dropped
and counted (``dropped``).  With the rules of the agents (:meth:`PoseFeed.guard`) a
sample is also refused and counted by reason (``refused``), before anything uses it:
stamped beyond the node's clock plus the tolerance (``future``: it never becomes the
newest stamp of its source), a robot's or the target's position outside the world bound
(``bound``), a robot's pose farther from its last one than the limits allow (``jump``,
:class:`~formation_ros.core.plausible.PoseGate`), a target velocity beyond
``JUMP_FACTOR x v_max`` (``speed``: the scenario refuses a target faster than the
robots).  The feed reads only what the law needs (stamp, position, heading or velocity)
straight from the CDR bytes (:mod:`formation_ros.nodes.cdr`, tested against rclpy's
serialisation): no message object is built for the other robots' odometry, and their
frame ids are not read (the poses are taken in the world frame, see above; the bound and
the jump rule still hold).
"""
from __future__ import annotations

import math
import struct
import time
from typing import Callable

from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Odometry

from ..core.plausible import JUMP_FACTOR, JUMP_SLACK, PoseGate
from .cdr import odometry_pose_cdr, pose_stamped_cdr, pose_stamped_pose_cdr, twist_stamped_cdr
from .interfaces import TARGET_QOS, clock_ns, odom_topic

__all__ = ["PoseFeed", "TARGET", "TARGET_VELOCITY", "robot_pose_topic"]


def robot_pose_topic(pose_source: str, template: str, robot: str) -> str:
    """The topic of ``robot``'s pose for an agent whose own comes from ``pose_source``:
    ``/<robot>/odom``, or ``world_pose_topic`` with ``{robot}`` replaced (a relative name
    is in the robot's namespace)."""
    if pose_source == "odom":
        return odom_topic(robot)
    name = template.replace("{robot}", robot)
    return name if name.startswith("/") else f"/{robot}/{name.lstrip('~/')}"


#: Source names of a live target's pose and velocity in :attr:`PoseFeed.latest`.
TARGET = "@target"
TARGET_VELOCITY = "@target_velocity"


class PoseFeed:
    """Subscriptions (on ``node``) to robots' odometry and a target's topics, wanted by
    the agents that use this feed (:meth:`want`); every new sample is stored in
    :attr:`latest` and handed to each listener ``(source, stamp_ns)`` of
    :attr:`listeners` (``key -> callable``: an agent listens only while a lock-step step
    waits)."""

    def __init__(self, node, qos=None, pose_source: str = "odom", world_pose_topic: str = ""):
        self.node = node
        self.qos = qos if qos is not None else TARGET_QOS  # of the robots' pose subscriptions
        self.pose_source, self.world_pose_topic = pose_source, world_pose_topic
        self.offset = None  # the control-point offset d of the agents that use it (m)
        self.points: dict[str, tuple[float, float, int]] = {}  # each robot's latest control point (m) and stamp
        self.latest: dict[str, tuple | None] = {}
        self.subscriptions: dict[str, object] = {}  # topic -> subscription, the sources wanted
        self.listeners: dict[object, Callable[[str, int], None]] = {}
        self.dropped = 0  # messages with a non-finite field
        self.refused = dict.fromkeys(("future", "bound", "jump", "speed"), 0)  # implausible samples
        self._rules = None  # (bound, v_max, w_max, future_ns) of guard()
        self._gates: dict[str, PoseGate] = {}  # per robot or target source
        self._warned: set[str] = set()
        self._subs: dict[str, object] = {}  # topic -> subscription, every one this feed made
        self._sources: dict[str, Callable[[bytes], None]] = {}  # topic -> its handler as a wanted source
        self._owners: dict[str, Callable[[bytes], None]] = {}  # topic -> an agent's own odometry callback

    def _subscription(self, kind, topic: str, qos):
        """The one subscription of ``topic`` (made on first use): each message goes to the
        agent whose own odometry it is, then to the feed's sources."""
        sub = self._subs.get(topic)
        if sub is None:
            sub = self._subs[topic] = self.node.create_subscription(
                kind, topic, lambda m, t=topic: self._dispatch(t, m), qos, raw=True)
        return sub

    def _dispatch(self, topic: str, data: bytes) -> None:
        owner = self._owners.get(topic)
        if owner is not None:
            owner(data)
        source = self._sources.get(topic)
        if source is not None:
            source(data)

    def own(self, topic: str, callback: Callable[[bytes], None], qos):
        """An agent's own odometry (nav_msgs/Odometry on the resolved ``topic``) through this
        feed: ``callback(bytes)`` for each message, from the same subscription as the other
        agents of the process use for that robot (one delivery, not two).  Returns it."""
        self._owners[topic] = callback
        return self._subscription(Odometry, topic, qos)

    def want(self, robots=(), target_pose: str = "", target_twist: str = "", offset: float | None = None) -> None:
        """Subscribe to the poses of ``robots`` and to the target's topics (empty: none),
        unless this feed already does.  ``offset``: the control-point offset d with which
        :attr:`points` is kept (the first agent's; one that differs computes its own)."""
        if offset is not None and self.offset is None:
            self.offset = offset
        odom = self.pose_source == "odom"
        kind, decode = (Odometry, odometry_pose_cdr) if odom else (PoseStamped, pose_stamped_pose_cdr)
        for r in robots:
            topic = robot_pose_topic(self.pose_source, self.world_pose_topic, r)
            if topic not in self.subscriptions:
                self.latest.setdefault(r, None)
                self._sources[topic] = lambda m, r=r: self._on(r, decode, m)
                self.subscriptions[topic] = self._subscription(kind, topic, self.qos)
        if target_pose and target_pose not in self.subscriptions:
            self.latest.setdefault(TARGET, None)
            self._sources[target_pose] = lambda m: self._on(TARGET, pose_stamped_cdr, m)
            self.subscriptions[target_pose] = self._subscription(PoseStamped, target_pose, TARGET_QOS)
        if target_twist and target_twist not in self.subscriptions:
            self.latest.setdefault(TARGET_VELOCITY, None)
            self._sources[target_twist] = lambda m: self._on(TARGET_VELOCITY, twist_stamped_cdr, m)
            self.subscriptions[target_twist] = self._subscription(TwistStamped, target_twist, TARGET_QOS)

    def guard(self, bound, v_max: float, w_max: float, future_ns: int) -> None:
        """The rules samples are refused by (see the module docstring), from the agents
        that use this feed (the same in a run; after a live change, the changed agent's,
        and the jump rule starts afresh)."""
        rules = (bound, v_max, w_max, future_ns)
        if self._rules != rules:
            self._rules, self._gates = rules, {}

    def _refuse(self, source: str, reason: str) -> None:
        self.refused[reason] += 1
        if reason not in self._warned:
            self._warned.add(reason)
            self.node.get_logger().warning(f"refused a sample of {source.lstrip('@')}: {reason} (counting further "
                                           "ones, of every source)")

    def _verdict(self, source: str, stamp: int, value) -> str:
        """``""`` when the sample may be used, else the reason it is refused."""
        bound, v_max, w_max, future_ns = self._rules
        if stamp > clock_ns(self.node.get_clock()) + future_ns:
            return "future"
        if source == TARGET_VELOCITY:
            return "speed" if math.hypot(*value) > JUMP_FACTOR * v_max + JUMP_SLACK else ""
        gate = self._gates.get(source)
        if gate is None:  # the target: the bound only; a robot: the bound and its limits
            gate = self._gates[source] = PoseGate(bound, math.inf, math.inf) if source == TARGET else \
                PoseGate(bound, v_max, w_max)
        verdict = gate.check(stamp * 1e-9, value[0], value[1], value[2] if len(value) == 3 else 0.0)
        return "" if verdict in ("ok", "rebased") else verdict

    def _on(self, source: str, decode, data: bytes) -> None:
        try:
            got = decode(data)
        except (struct.error, IndexError):
            got = None
        if got is None:
            self.dropped += 1
            self.node.get_logger().warning(
                f"dropped a message of {source.lstrip('@')} with a non-finite field (counting further drops)",
                once=True)
            return
        stamp, value = got
        last = self.latest.get(source)
        if last is not None and stamp < last[0]:
            return  # older than what we have: a late resend
        reason = self._verdict(source, stamp, value) if self._rules is not None else ""
        if reason:
            self._refuse(source, reason)
            return
        self.latest[source] = (stamp, value, time.monotonic())
        d = self.offset
        if d is not None and len(value) == 3:  # a robot's pose: its control point once, for every agent
            self.points[source] = (value[0] + d * math.cos(value[2]), value[1] + d * math.sin(value[2]), stamp)
        if self.listeners:
            for listener in list(self.listeners.values()):
                listener(source, stamp)
