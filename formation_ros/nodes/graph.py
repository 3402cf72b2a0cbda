"""Who else publishes on a robot's topics: a robot's ``cmd_vel`` has one publisher (its
agent) and its ``odom`` one (the robot or the simulator); a second one (a forgotten
teleop, a replayed bag, an attacker flooding zeros) silently takes over the robot.
:class:`PublisherWatch` checks the ROS graph every ``period`` seconds and warns, naming
the publishers, whenever a topic has more than one.  Shared by the agent and the
simulator.

A count of a topic's publishers walks rmw's whole graph cache (it costs more the more
endpoints the process knows: ~170 us with 48 robots in one process), and in one process
the simulator and each agent watch the same topics; so the nodes of one context share
their counts: a count taken by one is used by the others for a period.
"""
from __future__ import annotations

import time
import weakref

from rclpy.node import Node

__all__ = ["PublisherWatch", "PERIOD"]

#: Seconds between two looks at the graph.
PERIOD = 1.0

#: Publisher counts by context and topic: ``(monotonic time, count)``.
_COUNTS: "weakref.WeakKeyDictionary[object, dict[str, tuple[float, int]]]" = weakref.WeakKeyDictionary()


class PublisherWatch:
    """Warn when one of ``topics`` (resolved names) has more than one publisher; again
    each time the count grows.  ``warnings`` counts the warnings given."""

    def __init__(self, node: Node, topics, period: float = PERIOD):
        self.node = node
        self.topics = [node.resolve_topic_name(t) for t in topics]
        self.seen = {t: 1 for t in self.topics}
        self.warnings = 0
        self.period = period
        self.timer = node.create_timer(period, self.check)

    def _count(self, topic: str) -> int:
        """Publishers on ``topic``: a count another watch of this context took less than a
        period ago, or a new one (so a second publisher is named within two periods)."""
        shared = _COUNTS.setdefault(self.node.context, {})
        now = time.monotonic()
        got = shared.get(topic)
        if got is not None and now - got[0] < self.period:
            return got[1]
        count = self.node.count_publishers(topic)
        shared[topic] = (now, count)
        return count

    def check(self) -> None:
        for topic in self.topics:
            count = self._count(topic)
            if count > self.seen[topic]:
                self.seen[topic] = count
                self.warnings += 1
                names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                                for i in self.node.get_publishers_info_by_topic(topic)})
                self.node.get_logger().warning(
                    f"{topic} has {count} publishers ({', '.join(names)}): more than one source drives "
                    "this robot; its commands or poses may not be the formation's")
