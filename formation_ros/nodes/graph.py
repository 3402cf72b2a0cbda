"""Who else publishes on a robot's topics: a robot's ``cmd_vel`` has one publisher (its
agent) and its ``odom`` one (the robot or the simulator); a second one (a forgotten
teleop, a replayed bag, an attacker flooding zeros) silently takes over the robot.
:class:`PublisherWatch` checks the ROS graph every ``period`` seconds and warns, naming
the publishers, whenever a topic has more than one.  Shared by the agent and the
simulator.
"""
from __future__ import annotations

from rclpy.node import Node

__all__ = ["PublisherWatch", "PERIOD"]

#: Seconds between two looks at the graph.
PERIOD = 1.0


class PublisherWatch:
    """Warn when one of ``topics`` (resolved names) has more than one publisher; again
    each time the count grows.  ``warnings`` counts the warnings given."""

    def __init__(self, node: Node, topics, period: float = PERIOD):
        self.node = node
        self.topics = [node.resolve_topic_name(t) for t in topics]
        self.seen = {t: 1 for t in self.topics}
        self.warnings = 0
        self.timer = node.create_timer(period, self.check)

    def check(self) -> None:
        for topic in self.topics:
            count = self.node.count_publishers(topic)
            if count > self.seen[topic]:
                self.seen[topic] = count
                self.warnings += 1
                names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}"
                                for i in self.node.get_publishers_info_by_topic(topic)})
                self.node.get_logger().warning(
                    f"{topic} has {count} publishers ({', '.join(names)}): more than one source drives "
                    "this robot; its commands or poses may not be the formation's")
