"""Replay a recording onto DDS with its original timing.

The serialized messages are published as they were recorded (raw bytes, no decode),
spaced by their recorded receive times divided by ``rate``, on publishers of the
recorded types with the QoS their publishers offered.  Options: ``rate``, ``loop``, a
topic filter, and ``/clock`` published from the bag's time (``clock``, at
``clock_rate`` Hz of wall time; the recorded ``/clock`` is then left out).

``formation-ros replay BAG [--rate R] [--loop] [--topics T ...] [--clock]`` or
``ros2 run formation_ros replay --ros-args -p bag:=run.mcap -p rate:=2.0``
"""
from __future__ import annotations

import math
import sys
import time
from typing import Callable

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..core.scenario import yaml_load
from ..core.schema import CLOCK_RATE, MAX_QOS_DEPTH, REPLAY_RATE, Key, ScenarioError, check_value
from ..recording.bag import BagContents, BagError, read_bag
from .interfaces import CLOCK_QOS, CLOCK_TOPIC, message_class, ns_stamp
from .params import load_parameters

__all__ = ["Replayer", "ReplayNode", "offered_qos", "main"]

REPLAY_KEYS = {
    "bag": Key("string", "", None, "", "the MCAP file to replay", "a file written by the recorder"),
    "rate": REPLAY_RATE,
    "loop": Key("bool", False, None, "", "start again at the end", "true or false"),
    "topics": Key("string_list", [], None, "", "only these topics (default: all)", "topic names"),
    "clock": Key("bool", False, None, "", "publish /clock from the bag's time", "true or false"),
    "clock_rate": CLOCK_RATE,
    "wait": Key("float", 2.0, lambda x: None if x >= 0 else "must be >= 0", "s",
                "wait up to this long for a subscriber on every topic before playing", ">= 0"),
}


#: Largest history depth a replayed topic is given (a bag's offered depth is its writer's word).
MAX_DEPTH = MAX_QOS_DEPTH


def offered_qos(yaml_text: str) -> QoSProfile:
    """The QoS to publish a recorded topic with, from its ``offered_qos_profiles``: the
    first profile's reliability, durability and depth (from 10 to :data:`MAX_DEPTH`);
    reliable, volatile, depth 10 when the channel has none or it is not plain YAML."""
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    try:
        profiles = yaml_load(yaml_text) if yaml_text else None
    except ScenarioError:
        profiles = None
    if isinstance(profiles, list) and profiles and isinstance(profiles[0], dict):
        p = profiles[0]
        if p.get("reliability") == "best_effort":
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        if p.get("durability") == "transient_local":
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        if p.get("history") == "keep_all":
            qos.history = HistoryPolicy.KEEP_ALL
        depth = p.get("depth")
        if isinstance(depth, int) and not isinstance(depth, bool):
            qos.depth = min(max(10, depth), MAX_DEPTH)
    return qos


class Replayer:
    """Publishes a bag's messages from ``node``; :meth:`play` does one pass.  Above rate 1
    a keep-last publisher's depth is the offered one times ``rate`` (the same span of the
    bag in the queue)."""

    def __init__(self, node: Node, bag: BagContents, rate: float = 1.0, topics=None,
                 clock: bool = False, clock_rate: float = 100.0):
        for name, key, value in (("rate", REPLAY_RATE, rate), ("clock_rate", CLOCK_RATE, clock_rate)):
            check_value(name, key, float(value))
        self.node, self.rate, self.clock, self.clock_period = node, rate, clock, 1.0 / clock_rate
        wanted = set(topics) if topics else None
        if wanted:
            unknown = sorted(wanted - set(bag.channels))
            if unknown:
                raise ScenarioError("topics", f"not in the bag: {', '.join(unknown)}")
        self.messages = [m for m in bag.messages
                         if (wanted is None or m.topic in wanted) and not (clock and m.topic == "/clock")]
        self.messages.sort(key=lambda m: m.log_time)
        self.publishers = {}
        for topic in sorted({m.topic for m in self.messages}):
            try:
                cls = message_class(bag.channels[topic])
            except (ValueError, ImportError, AttributeError):
                raise BagError(f"{topic}: {bag.channels[topic]!r} is not a ROS message type name installed here "
                               "(expected pkg/msg/Type)") from None
            qos = offered_qos(bag.qos.get(topic, ""))
            if rate > 1.0 and qos.history != HistoryPolicy.KEEP_ALL:
                # faster than recorded: a queue holding as many seconds of the bag as the recorded
                # one did (keep-last replaces samples a subscriber has not taken yet)
                qos.depth = math.ceil(qos.depth * rate)
            self.publishers[topic] = node.create_publisher(cls, topic, qos)
        self.clock_pub = None
        if clock:
            from rosgraph_msgs.msg import Clock

            self.clock_pub = node.create_publisher(Clock, CLOCK_TOPIC, CLOCK_QOS)
        self.published = 0

    @property
    def duration(self) -> float:
        """Recorded span (s) of the selected messages."""
        if not self.messages:
            return 0.0
        return (self.messages[-1].log_time - self.messages[0].log_time) * 1e-9

    def wait_for_subscribers(self, timeout: float, ok: Callable[[], bool], settle: float = 0.1) -> bool:
        """Wait until every publisher has matched a subscriber, or ``timeout`` s; then
        ``settle`` s more, for the subscribers' side of the match (a message published
        before a volatile subscriber has matched the publisher is not delivered)."""
        deadline = time.monotonic() + timeout
        while ok() and time.monotonic() < deadline:
            if all(p.get_subscription_count() > 0 for p in self.publishers.values()):
                time.sleep(settle)
                return True
            time.sleep(0.02)
        return False

    def _publish_clock(self, bag_ns: int) -> None:
        from rosgraph_msgs.msg import Clock

        self.clock_pub.publish(Clock(clock=ns_stamp(bag_ns)))

    def play(self, ok: Callable[[], bool] = lambda: True, progress: Callable | None = None) -> bool:
        """One pass with the recorded timing; returns False when ``ok()`` turned false."""
        if not self.messages:
            return True
        t0 = self.messages[0].log_time
        start = time.monotonic()
        next_clock = start
        total = len(self.messages)
        for i, m in enumerate(self.messages):
            due = start + (m.log_time - t0) * 1e-9 / self.rate
            while True:
                if not ok():
                    return False
                now = time.monotonic()
                if self.clock_pub is not None and next_clock <= min(now, due):
                    self._publish_clock(t0 + round((next_clock - start) * self.rate * 1e9))
                    # the next tick one period on, never in the past: a late tick is not made up
                    next_clock = max(next_clock + self.clock_period, now)
                    continue
                if now >= due:
                    break
                wake = due if self.clock_pub is None else min(due, next_clock)
                time.sleep(min(0.05, max(0.0, wake - now)))
            self.publishers[m.topic].publish(m.data)
            self.published += 1
            if progress is not None and (i % 200 == 0 or i == total - 1):
                progress(i + 1, total, f"{(m.log_time - t0) * 1e-9:7.2f} s of {self.duration:.2f} s")
        if self.clock_pub is not None:
            self._publish_clock(self.messages[-1].log_time)
        return True

    def delivered(self, timeout: float = 3.0) -> bool:
        """Wait until every subscriber acknowledged every message (see
        :func:`~formation_ros.nodes.process.wait_delivered`)."""
        from .process import wait_delivered

        return wait_delivered(list(self.publishers.values()) + ([self.clock_pub] if self.clock_pub else []),
                              timeout)


class ReplayNode(Node):
    """``ros2 run formation_ros replay``: parameters ``bag``, ``rate``, ``loop``,
    ``topics``, ``clock``, ``clock_rate``, ``wait``."""

    def __init__(self, node_name: str = "replay", **kwargs):
        super().__init__(node_name, **kwargs)
        v = load_parameters(self, REPLAY_KEYS, read_only=True)
        if not v["bag"]:
            raise ScenarioError("bag", "is required (the MCAP file to replay)")
        try:
            bag = read_bag(v["bag"])
        except BagError as err:
            raise ScenarioError("bag", str(err)) from None
        self.loop, self.wait = v["loop"], v["wait"]
        try:
            self.replayer = Replayer(self, bag, v["rate"], v["topics"], v["clock"], v["clock_rate"])
        except BagError as err:
            raise ScenarioError("bag", f"{v['bag']}: {err}") from None


def _play(node: ReplayNode) -> None:
    import rclpy

    r = node.replayer
    if node.wait > 0:
        r.wait_for_subscribers(node.wait, rclpy.ok)
    while r.play(rclpy.ok) and node.loop and rclpy.ok():
        pass
    r.delivered()
    print(f"replay: published {r.published} messages", file=sys.stderr)


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros replay``: plays the bag (looping if asked),
    then exits; Ctrl-C/SIGTERM stop it cleanly."""
    from .process import run_node

    return run_node(ReplayNode, args, body=_play)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
