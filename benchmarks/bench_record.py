#!/usr/bin/env python3
"""The recorder against a bare ``mcap`` writer, and under a 10 000 messages/s load.

1. Write path: the recorder's message handler (what its raw subscriptions call with the
   message's MessageInfo: times taken from it, channel registered on first use, chunked
   zstd write) fed the
   same serialized Odometry/Twist bytes as a bare ``mcap.writer.Writer`` doing nothing
   else, same chunk size and compression, in the same run, alternated, best of 3.
   Ratio recorder / bare (goal >= 0.8).
2. Load: a publisher process sends 100 topics x 100 Hz = 10 000 Twist messages per
   second for 10 s to the ``recorder`` executable (its own process, ``topics`` = the
   100 names); published counts (by the publisher) against messages in the file (read
   back), per topic; file size per message.  Goal: no message lost.

Run on demand::

    .venv/bin/python benchmarks/bench_record.py [--seconds 10] [--topics 100] [--rate 100]
"""
from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_ros_log_"))


def sample_messages(n: int):
    """``n`` serialized (topic, type, bytes): Odometry and Twist, alternating over 12 topics."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.serialization import serialize_message

    out = []
    for i in range(n):
        r = f"/robot_{i % 6}"
        if i % 2:
            m = Odometry()
            m.header.stamp.sec, m.header.stamp.nanosec = i // 50, (i % 50) * 20_000_000
            m.header.frame_id = "odom"
            m.pose.pose.position.x = 0.001 * i
            m.pose.pose.orientation.w = 1.0
            out.append((f"{r}/odom", "nav_msgs/msg/Odometry", serialize_message(m)))
        else:
            t = Twist()
            t.linear.x, t.angular.z = 0.001 * i, -0.002 * i
            out.append((f"{r}/cmd_vel", "geometry_msgs/msg/Twist", serialize_message(t)))
    return out


def bare_writer(msgs, path: Path) -> float:
    from mcap.writer import CompressionType, Writer

    from formation_ros.recording.bag import message_definition

    t0 = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1024 * 1024, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="bare")
        schemas, channels = {}, {}
        for topic, type_name, data in msgs:
            cid = channels.get(topic)
            if cid is None:
                if type_name not in schemas:
                    schemas[type_name] = w.register_schema(type_name, "ros2msg", message_definition(type_name).encode())
                cid = channels[topic] = w.register_channel(topic, "cdr", schemas[type_name])
            now = time.time_ns()
            w.add_message(channel_id=cid, log_time=now, data=data, publish_time=now)
        w.finish()
    return len(msgs) / (time.perf_counter() - t0)


def recorder_path(msgs, path: Path, domain: int) -> float:
    import rclpy
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from formation_ros.nodes.recorder import RecorderNode

    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    try:
        node = RecorderNode(context=ctx, parameter_overrides=[
            Parameter("robots", value=[f"robot_{i}" for i in range(6)]), Parameter("output", value=str(path)),
            Parameter("mode", value="realtime")])
        handler = node._on_message
        t0 = time.perf_counter()
        for topic, type_name, data in msgs:
            now = time.time_ns()  # what rclpy hands the callback beside the bytes
            handler(topic, type_name, data, {"source_timestamp": now, "received_timestamp": now})
        node.close()
        rate = len(msgs) / (time.perf_counter() - t0)
        node.destroy_node()
        return rate
    finally:
        rclpy.try_shutdown(context=ctx)


def publisher_main(args) -> None:
    """The load: ``--topics`` Twist topics at ``--rate`` Hz each for ``--seconds``."""
    import rclpy
    from geometry_msgs.msg import Twist
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    rclpy.init(args=[])
    node = Node("load")
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(Twist, f"/load/t{i:03d}", qos) for i in range(args.topics)]
    ready = []
    node.create_subscription(String, "/recorder/ready", lambda m: ready.append(m.data),
                             QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    deadline = time.monotonic() + 60
    while not ready or not all(p.get_subscription_count() for p in pubs):
        rclpy.spin_once(node, timeout_sec=0.05)
        if time.monotonic() > deadline:
            print("publisher: the recorder never got ready", file=sys.stderr)
            sys.exit(1)
    msg = Twist()
    counts = [0] * args.topics
    period = 1.0 / args.rate
    t0 = time.monotonic()
    k = 0
    while time.monotonic() - t0 < args.seconds:
        due = t0 + k * period
        now = time.monotonic()
        if due > now:
            time.sleep(due - now)
        for i, p in enumerate(pubs):
            msg.linear.x = float(k)
            p.publish(msg)
            counts[i] += 1
        k += 1
    elapsed = time.monotonic() - t0
    for p in pubs:
        p.wait_for_all_acked()
    print(f"{sum(counts)} {elapsed:.3f}", flush=True)
    node.destroy_node()
    rclpy.shutdown()


def load_test(args, tmp: Path) -> None:
    from formation_ros.recording.bag import read_bag

    domain = 60 + os.getpid() % 60
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    out = tmp / "load.mcap"
    topics = "[" + ",".join(f"/load/t{i:03d}" for i in range(args.topics)) + "]"
    from formation_ros.runner import executable

    rec = subprocess.Popen([*executable("recorder"), "--ros-args",
                            "-p", f"output:={out}", "-p", f"topics:={topics}"],
                           env=env, stderr=subprocess.PIPE, text=True)
    pub = subprocess.run([sys.executable, __file__, "--publisher", "--topics", str(args.topics),
                          "--rate", str(args.rate), "--seconds", str(args.seconds)],
                         env=env, capture_output=True, text=True, timeout=args.seconds + 120)
    if pub.returncode != 0:
        rec.kill()
        raise SystemExit(f"publisher failed: {pub.stderr[-2000:]}")
    published, elapsed = pub.stdout.split()
    published, elapsed = int(published), float(elapsed)
    # the recorder holds what it received once it has written it: wait for the file
    # to contain that many, then stop it (SIGTERM finishes the file)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:
        time.sleep(0.5)
        try:
            if len(read_bag(out).messages) >= published:
                break
        except Exception:
            pass
    rec.send_signal(signal.SIGTERM)
    _, err = rec.communicate(timeout=30)
    bag = read_bag(out)
    received = len(bag.messages)
    per_topic = {}
    for m in bag.messages:
        per_topic[m.topic] = per_topic.get(m.topic, 0) + 1
    size = out.stat().st_size
    print(f"load: {published} published in {elapsed:.2f} s ({published / elapsed:.0f} msgs/s over "
          f"{args.topics} topics), {received} in the file, lost {published - received} "
          f"(goal 0); per topic min/max {min(per_topic.values())}/{max(per_topic.values())}; "
          f"file {size / 1e6:.2f} MB = {size / max(received, 1):.1f} bytes per message (zstd)")
    print("  " + err.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--publisher", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--topics", type=int, default=100)
    ap.add_argument("--rate", type=float, default=100.0, help="Hz per topic")
    ap.add_argument("--messages", type=int, default=100_000, help="messages in the write-path test")
    args = ap.parse_args()
    if args.publisher:
        publisher_main(args)
        return
    tmp = Path(tempfile.mkdtemp(prefix="bench_record_"))
    msgs = sample_messages(args.messages)
    bare, ours = [], []
    for k in range(3):
        bare.append(bare_writer(msgs, tmp / f"bare{k}.mcap"))
        ours.append(recorder_path(msgs, tmp / f"rec{k}.mcap", 30 + os.getpid() % 30))
    print(f"write path: recorder {max(ours):9.0f} msgs/s, bare mcap writer {max(bare):9.0f} msgs/s "
          f"(best of 3, {args.messages} messages), ratio {max(ours) / max(bare):.2f} (goal >= 0.8)")
    load_test(args, tmp)


if __name__ == "__main__":
    main()
