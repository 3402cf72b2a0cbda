"""A network in a node: each robot's odometry and commands forwarded between the robot's
topics and the agent's, every message held ``delay`` seconds and lost with probability
``loss`` (seeded).  What a slow or lossy link does to a real formation, on one machine:
the kernel here has no netem.

Per robot ``<r>``: ``/<r>/odom`` -> ``<prefix>/<r>/odom`` (robot -> agent) and
``<prefix>/<r>/cmd_vel`` -> ``/<r>/cmd_vel`` (agent -> robot); the agents are remapped
onto the ``<prefix>`` topics (``formation-ros run --latency S --loss P`` does that).
Messages are forwarded as the serialized bytes they arrived as, in order; commands keep
the latest only (depth 1).

``ros2 run formation_ros relay --ros-args -p robots:=[robot_0] -p delay:=0.05 -p loss:=0.1``
"""
from __future__ import annotations

import heapq
import itertools
import time

import numpy as np
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry
from rclpy.node import Node

from ..core.schema import RUN_KEYS, Key, nonnegative
from rclpy.qos import QoSProfile, ReliabilityPolicy

from .interfaces import cmd_topic, odom_topic
from .params import load_parameters

__all__ = ["RelayNode", "RELAY_KEYS", "main"]

RELAY_KEYS = {
    "robots": RUN_KEYS["robots"],
    "delay": Key("float", 0.0, nonnegative, "s", "one-way delay of every forwarded message", ">= 0"),
    "loss": Key("float", 0.0, lambda x: None if 0.0 <= x < 1.0 else "must be from 0 to below 1", "",
                "probability that a message is lost", "0 <= loss < 1"),
    "seed": Key("int", 0, None, "", "seed of the losses", "an integer"),
    "prefix": Key("string", "/net", lambda x: None if x.startswith("/") and len(x) > 1 else
                  "must be an absolute namespace such as /net", "", "namespace of the agents' side", "/name"),
}


class RelayNode(Node):
    """The relay; parameters read once (read-only)."""

    def __init__(self, node_name: str = "relay", **kwargs):
        super().__init__(node_name, **kwargs)
        v = load_parameters(self, RELAY_KEYS, read_only=True)
        self.delay, self.loss = v["delay"], v["loss"]
        self.rng = np.random.default_rng(v["seed"])
        self.prefix = v["prefix"]
        self.forwarded = self.dropped = 0
        self._queue: list = []  # (due monotonic s, sequence, publisher, bytes)
        self._seq = itertools.count()
        self._pubs = []
        for r in v["robots"]:
            self._link(Odometry, odom_topic(r), f"{self.prefix}{odom_topic(r)}", 10)
            self._link(Twist, f"{self.prefix}{cmd_topic(r)}", cmd_topic(r), 1)  # commands: latest value
        self.create_timer(0.001, self._release)

    def agent_remaps(self, robot: str) -> dict[str, str]:
        """How an agent of ``robot`` is remapped onto this relay."""
        return {"odom": f"{self.prefix}{odom_topic(robot)}", "cmd_vel": f"{self.prefix}{cmd_topic(robot)}"}

    def _link(self, cls, src: str, dst: str, depth: int) -> None:
        """Subscribed best effort (matches either kind of publisher: the link's own losses
        are the relay's), published reliable (matches either kind of subscription)."""
        pub = self.create_publisher(cls, dst, QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE))
        self._pubs.append(pub)
        self.create_subscription(cls, src, lambda data, pub=pub: self._hold(pub, data),
                                 QoSProfile(depth=depth, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)

    def _hold(self, pub, data: bytes) -> None:
        if self.loss and self.rng.random() < self.loss:
            self.dropped += 1
            return
        heapq.heappush(self._queue, (time.monotonic() + self.delay, next(self._seq), pub, data))
        if self.delay == 0.0:
            self._release()

    def _release(self) -> None:
        now = time.monotonic()
        q = self._queue
        while q and q[0][0] <= now:
            _, _, pub, data = heapq.heappop(q)
            pub.publish(data)
            self.forwarded += 1


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros relay``: forwards until SIGINT/SIGTERM."""
    from .process import run_node

    return run_node(RelayNode, args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
