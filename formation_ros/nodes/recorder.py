"""Recorder: the formation's topics, as they arrive (serialized, raw), into one MCAP file.

By default it records, for every robot of the scenario (``robots``), ``/<r>/cmd_vel``,
``/<r>/odom`` and ``/<r>/pose``, plus ``/clock``, ``/rosout`` and ``/parameter_events``
(what the nodes publish).  ``topics`` (a list) or ``topic_pattern`` (a regular
expression) replace that with topics discovered from the ROS graph, whatever their type.

Subscriptions are raw (``raw=True``): the CDR bytes are written as received, never
decoded and re-encoded.  Their QoS adapts to the publishers (reliable when all offer
reliable, transient local when all offer it), depth 100.  Each channel carries the
publishers' ``offered_qos_profiles``.  The scenario file travels inside (attachment
``scenario.yaml``) with the package version (metadata ``formation_ros``).

The open chunk is closed and written every ``flush_period`` seconds, so a SIGKILL loses
at most that much; SIGINT/SIGTERM finish the file (summary, indexes) and print one line
saying what was written.

``ros2 run formation_ros recorder --ros-args --params-file config/paper.yaml -p output:=run.mcap``
"""
from __future__ import annotations

import dataclasses
import re
import sys
import time
from pathlib import Path

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from .. import __version__
from ..core.schema import RECORDER_KEYS, RUN_KEYS, TOPIC_KEYS, ScenarioError
from ..recording.bag import (
    METADATA_NAME, SCENARIO_ATTACHMENT, BagError, BagWriter, publish_time_of, qos_yaml, stamp_field_first,
)
from .interfaces import LATCHED_QOS, READY_TOPIC, formation_topics, message_class
from .params import load_parameters
from .process import quiet_at_shutdown

__all__ = ["RecorderNode", "main", "REC_KEYS"]

REC_KEYS = {**{k: RUN_KEYS[k] for k in ("robots", "mode")}, "cmd_vel_type": TOPIC_KEYS["cmd_vel_type"],
            **RECORDER_KEYS}
REC_KEYS["robots"] = dataclasses.replace(RUN_KEYS["robots"], default=[], refuse=None)  # optional here
QOS_DEPTH = 100


def _profile_dict(qos) -> dict:
    def ns(d):
        return getattr(d, "nanoseconds", 0)

    return {
        "history": qos.history.short_key, "depth": qos.depth,
        "reliability": qos.reliability.short_key, "durability": qos.durability.short_key,
        "deadline": ns(qos.deadline), "lifespan": ns(qos.lifespan),
        "liveliness": qos.liveliness.short_key,
        "liveliness_lease_duration": ns(qos.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": qos.avoid_ros_namespace_conventions,
    }


class RecorderNode(Node):
    """The recorder.  ``scenario_text`` (the run's scenario file) overrides the
    ``scenario_file`` parameter; usual :class:`rclpy.node.Node` keywords."""

    def __init__(self, node_name: str = "recorder", scenario_text: str | None = None,
                 scenario_path: str = "", **kwargs):
        super().__init__(node_name, **kwargs)
        v = load_parameters(self, REC_KEYS, read_only=True)
        self.lockstep = v["mode"] == "lockstep"
        self.pattern = re.compile(v["topic_pattern"]) if v["topic_pattern"] else None
        self.explicit = list(v["topics"])
        if not (self.pattern or self.explicit or v["robots"]):
            raise ScenarioError("topics", "nothing to record: give robots (a scenario), topics or topic_pattern")
        if scenario_text is None and v["scenario_file"]:
            try:
                scenario_text = Path(v["scenario_file"]).read_text()
                scenario_path = v["scenario_file"]
            except OSError as err:
                raise ScenarioError("scenario_file", f"cannot read {v['scenario_file']} ({err.strerror})") from None
        try:
            self.writer = BagWriter(v["output"], chunk_size=v["chunk_size"], compression=v["compression"])
        except BagError as err:
            raise ScenarioError("output", str(err)) from None
        now = time.time_ns()
        if scenario_text is not None:
            self.writer.attach(SCENARIO_ATTACHMENT, scenario_text.encode(), "application/yaml", now)
        self.writer.metadata(METADATA_NAME, {
            "package": "formation_ros", "version": __version__, "scenario_path": scenario_path,
            "mode": v["mode"], "robots": ",".join(v["robots"]), "started_ns": str(now)})
        self.writer.flush()  # the header, scenario and metadata are on disk from the start
        self.subscriptions_by_topic: dict[str, object] = {}
        self._stamped: dict[str, bool] = {}
        if not (self.pattern or self.explicit):
            for topic, type_name in formation_topics(v["robots"], v["cmd_vel_type"]).items():
                self._subscribe(topic, type_name, None)
        else:
            self._discover()
            self.create_timer(0.25, self._discover)
        self.create_timer(v["flush_period"], self.writer.flush)
        from std_msgs.msg import String

        self._ready_pub = self.create_publisher(String, READY_TOPIC, LATCHED_QOS)
        self.announced = False
        self._ready_timer = self.create_timer(0.05, self._announce)

    @quiet_at_shutdown
    def _announce(self) -> None:
        """Once every formation topic has a matched publisher, say so on /recorder/ready
        (latched): a simulator with ``wait_for_recorder`` starts then, and loses nothing."""
        if self.announced or not self.ready():
            return
        from std_msgs.msg import String

        self.announced = True
        self._ready_pub.publish(String(data=str(self.writer.path)))
        self.destroy_timer(self._ready_timer)
        self.get_logger().info(f"ready: recording {len(self.subscriptions_by_topic)} topics")

    # -- topics -----------------------------------------------------------------------
    def _wanted(self, topic: str) -> bool:
        return topic in self.explicit or bool(self.pattern and self.pattern.search(topic))

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or not self._wanted(topic) or not types:
                continue
            self._subscribe(topic, types[0], self.get_publishers_info_by_topic(topic))

    def _subscribe(self, topic: str, type_name: str, publishers) -> None:
        try:
            cls = message_class(type_name)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warning(f"{topic}: type {type_name} is not installed here; not recorded")
            self.subscriptions_by_topic[topic] = None
            return
        qos = QoSProfile(depth=QOS_DEPTH, reliability=ReliabilityPolicy.RELIABLE)
        if publishers:
            if not all(p.qos_profile.reliability == ReliabilityPolicy.RELIABLE for p in publishers):
                qos.reliability = ReliabilityPolicy.BEST_EFFORT
            if all(p.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publishers):
                qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        self._stamped[topic] = stamp_field_first(type_name)
        self.subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, lambda data, topic=topic, t=type_name: self._on_message(topic, t, data), qos, raw=True)

    def ready(self) -> bool:
        """Every topic it records (but /rosout, /parameter_events, and /clock in real
        time), and every topic of ``topics``, has a matched publisher: in a formation run,
        every agent and the simulator are there.  In lock-step the simulator's /clock is
        awaited too, so that a short run loses none of its steps."""
        if self.explicit and not all(t in self.subscriptions_by_topic for t in self.explicit):
            return False  # a listed topic has not appeared on the graph yet
        optional = ("/rosout", "/parameter_events") + (() if self.lockstep else ("/clock",))
        subs = [s for t, s in self.subscriptions_by_topic.items() if s is not None and t not in optional]
        return bool(subs) and all(s.get_publisher_count() >= 1 for s in subs)

    # -- messages -----------------------------------------------------------------------
    def _on_message(self, topic: str, type_name: str, data: bytes) -> None:
        log_time = time.time_ns()
        w = self.writer
        if w.closed:
            return
        if topic not in w.channels:  # first message: the publishers' offers are known now
            offers = [_profile_dict(p.qos_profile) for p in self.get_publishers_info_by_topic(topic)]
            w.add_channel(topic, type_name, qos_yaml(offers))
        w.write(topic, data, log_time, publish_time_of(data, log_time) if self._stamped[topic] else log_time)

    def close(self) -> str:
        """Finish the file; returns the line saying what was written."""
        if self.writer.closed:
            return ""
        self.writer.close()
        size = self.writer.path.stat().st_size
        return (f"recorder: wrote {self.writer.message_count} messages on {len(self.writer.channels)} topics "
                f"({size / 1e6:.2f} MB) to {self.writer.path}")

    def destroy_node(self):
        line = self.close()
        if line:
            print(line, file=sys.stderr, flush=True)
        return super().destroy_node()


def main(args=None) -> int:
    """Entry point of ``ros2 run formation_ros recorder``: records until SIGINT/SIGTERM."""
    from .process import run_node

    return run_node(RecorderNode, args)


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
