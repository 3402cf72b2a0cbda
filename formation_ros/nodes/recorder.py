"""Recorder: the formation's topics, as they arrive (serialized, raw), into one MCAP file.

By default it records, for every robot of the scenario (``robots``), ``/<r>/cmd_vel``,
``/<r>/odom`` and ``/<r>/pose``, plus ``/clock``; with ``visualize`` the markers, trails
and distances, with ``diagnostics`` ``/diagnostics``, with ``rosout`` ``/rosout`` and
``/parameter_events``.  ``topics`` (a list) or ``topic_pattern`` (a regular expression)
replace that with topics discovered from the ROS graph, whatever their type.

Subscriptions are raw (``raw=True``): the CDR bytes are written as received, never
decoded and re-encoded.  Their QoS adapts to the publishers (reliable when all offer
reliable, transient local when all offer it; the latched scene and ``/rosout``: transient
local), depth 100.  Each channel carries the publishers' ``offered_qos_profiles`` and
``topic_type_hash``.  Times, as rosbag2 stamps them: publish time = the DDS source
timestamp (when the publisher sent it); log time = when it was received, on the
recorder's clock: the DDS reception time in real time, the simulated time (the latest
``/clock``, as ``ros2 bag record --use-sim-time``) in lock-step, so a lock-step recording
plays back at the simulated pace.  The scenario file travels inside (attachment
``scenario.yaml``) with the package version (metadata ``formation_ros``) and rosbag2's
own ``rosbag2`` metadata record.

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
from rosgraph_msgs.msg import Clock

from .. import __version__
from ..core.schema import LAW_KEYS, RECORDER_KEYS, RUN_KEYS, TOPIC_KEYS, VIEW_KEYS, ScenarioError
from ..recording.bag import (
    METADATA_NAME, SCENARIO_ATTACHMENT, BagError, BagWriter, leading_stamp, qos_yaml, type_hash,
)
from .interfaces import (
    CLOCK_QOS, CLOCK_TOPIC, LATCHED_QOS, LATCHED_TOPICS, PARAMETER_EVENTS_TOPIC, PROGRESS_TOPIC, READY_TOPIC, ROSOUT_TOPIC,
    formation_topics, message_class,
)
from .params import load_parameters
from .process import quiet_at_shutdown, with_message_info

__all__ = ["RecorderNode", "main", "REC_KEYS"]

REC_KEYS = {**{k: RUN_KEYS[k] for k in ("robots", "mode")}, "cmd_vel_type": TOPIC_KEYS["cmd_vel_type"],
            **{k: VIEW_KEYS[k] for k in ("visualize", "diagnostics")},
            "obstacles.radius": LAW_KEYS["obstacles.radius"], **RECORDER_KEYS}
REC_KEYS["robots"] = dataclasses.replace(RUN_KEYS["robots"], default=[], refuse=None)  # optional here
QOS_DEPTH = 100
#: Not waited for before a run starts (nor ``/clock`` in real time, where nobody publishes it).
OPTIONAL_TOPICS = (ROSOUT_TOPIC, PARAMETER_EVENTS_TOPIC)


def _type_hash(publishers) -> str:
    """The publishers' common type hash (``RIHS01_...``, rosbag2's
    ``type_description_hash_for_topic``); "" when none reports one (the recorder then takes
    the installed type description's), ``None`` when they differ (unknown)."""
    hashes = {str(h) for h in (getattr(p, "topic_type_hash", None) for p in publishers)
              if h is not None and getattr(h, "version", 0) > 0}
    return hashes.pop() if len(hashes) == 1 else (None if hashes else "")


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
        self.sim_ns = 0  # lock-step: the latest /clock (ns), the time line of the recording
        # lock-step: each new /clock is sent back on /recorder/progress, so the simulator
        # never runs further ahead of the recorder than its publishers' queues hold
        self._progress_pub = self.create_publisher(Clock, PROGRESS_TOPIC, CLOCK_QOS) if self.lockstep else None
        self._progress = Clock()
        if not (self.pattern or self.explicit):
            topics = formation_topics(v["robots"], v["cmd_vel_type"], visualize=v["visualize"],
                                      diagnostics=v["diagnostics"], rosout=v["rosout"],
                                      obstacles=bool(v["obstacles.radius"]))
            for topic, type_name in topics.items():
                self._subscribe(topic, type_name, None)
        else:
            if v["rosout"]:
                self.explicit += [t for t in (ROSOUT_TOPIC, PARAMETER_EVENTS_TOPIC) if t not in self.explicit]
            self._discover()
            self.create_timer(0.25, self._discover)
        if self.lockstep and CLOCK_TOPIC not in self.subscriptions_by_topic and not (
                self.pattern and self.pattern.search(CLOCK_TOPIC)) and CLOCK_TOPIC not in self.explicit:
            # the time line even when /clock itself is not recorded
            self.create_subscription(Clock, CLOCK_TOPIC, self._on_clock_bytes, CLOCK_QOS, raw=True)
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
        elif topic in LATCHED_TOPICS:  # its publishers are latched: get what they sent before
            qos.durability = DurabilityPolicy.TRANSIENT_LOCAL
        is_clock = topic == CLOCK_TOPIC

        def on_message(data, info, topic=topic, type_name=type_name, is_clock=is_clock):
            if is_clock:
                self._on_clock_bytes(data)
            self._on_message(topic, type_name, data, info)

        self.subscriptions_by_topic[topic] = self.create_subscription(
            cls, topic, with_message_info(on_message), qos, raw=True)

    def ready(self) -> bool:
        """Every topic it records (but /rosout, /parameter_events, and /clock in real
        time), and every topic of ``topics``, has a matched publisher: in a formation run,
        every agent and the simulator are there.  In lock-step the simulator's /clock is
        awaited too, so that a short run loses none of its steps."""
        if self.explicit and not all(t in self.subscriptions_by_topic for t in self.explicit):
            return False  # a listed topic has not appeared on the graph yet
        optional = OPTIONAL_TOPICS + (() if self.lockstep else (CLOCK_TOPIC,))
        subs = [s for t, s in self.subscriptions_by_topic.items() if s is not None and t not in optional]
        return bool(subs) and all(s.get_publisher_count() >= 1 for s in subs)

    # -- messages -----------------------------------------------------------------------
    def _on_clock_bytes(self, data: bytes) -> None:
        """A /clock message (raw): the recorder's simulated time moves on (never back), and
        says so on /recorder/progress (a Clock made anew: the bytes that came may be anything)."""
        ns = leading_stamp(data, self.sim_ns)
        if ns > self.sim_ns:
            self.sim_ns = ns
            if self._progress_pub is not None and ns < 2 ** 31 * 10 ** 9:  # a stamp Time holds
                self._progress.clock.sec, self._progress.clock.nanosec = divmod(ns, 10 ** 9)
                self._progress_pub.publish(self._progress)

    def _on_message(self, topic: str, type_name: str, data: bytes, info: dict) -> None:
        """One raw message and its MessageInfo (``source_timestamp``, ``received_timestamp``)."""
        w = self.writer
        if w.closed:
            return
        received = info.get("received_timestamp") or time.time_ns()
        log_time = self.sim_ns if self.lockstep else received
        publish_time = info.get("source_timestamp") or received
        if topic not in w.channels:  # first message: the publishers' offers are known now
            pubs = self.get_publishers_info_by_topic(topic)
            known = _type_hash(pubs)
            w.add_channel(topic, type_name, qos_yaml([_profile_dict(p.qos_profile) for p in pubs]),
                          type_hash(type_name) if known == "" else (known or ""))
        w.write(topic, data, log_time, publish_time)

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
