"""Who else publishes on a robot's topics: a robot's ``cmd_vel`` has one source (its
agent, or the relay of ``run --latency/--loss``) and its ``odom`` one (the robot or the
simulator, or that relay); a second one (a forgotten teleop, a replayed bag, an attacker
flooding zeros) silently takes over the robot.  :class:`PublisherWatch` checks the ROS
graph every ``period`` seconds and names, with a warning, every topic published by more
than one node: a **foreign source**.  Shared by the agent and the simulator.

Sources are nodes (namespace and name), not endpoints: a node killed and started again
leaves its old endpoints in the graph until DDS's participant lease runs out (Fast DDS:
20 s), so for a while the topic has two publishers of the same node; that is the same
source restarted, not a foreign one.  (A second node started under the very name of the
first is therefore not told apart from a restart.)  A foreign source stays named until
the end, even after it left: it drove the robot for a while.

A count of a topic's publishers walks rmw's whole graph cache (it costs more the more
endpoints the process knows: ~170 us with 48 robots in one process), and in one process
the simulator and each agent watch the same topics; so the nodes of one context share
what they see: a look taken by one is used by the others for a period, and the
publishers' names are asked for only when a count changed.
"""
from __future__ import annotations

import time
import weakref

from rclpy.node import Node

__all__ = ["PublisherWatch", "PERIOD"]

#: Seconds between two looks at the graph.
PERIOD = 1.0

#: rmw's node name of an endpoint discovered before its node (it is named a moment later).
_UNKNOWN = "_NODE_NAME_UNKNOWN_"

#: What the nodes of a context saw, by topic: ``(monotonic time, count, publishing nodes)``.
_SEEN: "weakref.WeakKeyDictionary[object, dict[str, tuple[float, int, frozenset]]]" = weakref.WeakKeyDictionary()


class PublisherWatch:
    """Name the foreign sources on ``topics`` (resolved names): :attr:`sources` holds the
    nodes seen publishing on each topic, :attr:`foreign` the topics with more than one;
    ``warnings`` counts the warnings given (one per new source on such a topic)."""

    def __init__(self, node: Node, topics, period: float = PERIOD):
        self.node = node
        self.topics = [node.resolve_topic_name(t) for t in topics]
        self.sources: dict[str, set[str]] = {t: set() for t in self.topics}
        self.warnings = 0
        self.period = period
        self.timer = node.create_timer(period, self.check)

    def _publishers(self, topic: str) -> frozenset:
        """The nodes publishing on ``topic``: what another watch of this context saw less
        than a period ago, or a new look (so a new source is named within two periods)."""
        shared = _SEEN.setdefault(self.node.context, {})
        now = time.monotonic()
        got = shared.get(topic)
        if got is not None and now - got[0] < self.period:
            return got[2]
        count = self.node.count_publishers(topic)
        if got is not None and count == got[1]:
            return got[2]
        infos = self.node.get_publishers_info_by_topic(topic)
        names = frozenset(f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos
                          if i.node_name != _UNKNOWN)
        # an endpoint whose node is not known yet is asked about again at the next look
        shared[topic] = (now, -1 if any(i.node_name == _UNKNOWN for i in infos) else count, names)
        return names

    @property
    def foreign(self) -> list[str]:
        """``"<topic>: <node>, <node>"`` for each topic that more than one node published on."""
        return [f"{t}: {', '.join(sorted(s))}" for t, s in self.sources.items() if len(s) > 1]

    def check(self) -> None:
        for topic in self.topics:
            seen = self.sources[topic]
            new = self._publishers(topic) - seen
            if not new:
                continue
            seen |= new
            if len(seen) > 1:
                self.warnings += 1
                self.node.get_logger().warning(
                    f"{topic} is published by {len(seen)} nodes ({', '.join(sorted(seen))}): a foreign source "
                    "drives this robot; its commands or poses are not the formation's")
