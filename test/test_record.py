"""Recording, independent readers, report, replay, SIGTERM/SIGKILL of the recorder."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from helpers import poll, write_odometry_bag

from formation_ros.recording.bag import read_bag
from formation_ros.core.metrics import score_poses
from formation_ros.runner import RunOptions, run_in_process


@pytest.fixture(scope="module")
def recorded(paper, tmp_path_factory, module_domain):
    """The paper scenario in lock-step over DDS, recorded: (bag path, RunResult)."""
    bag = tmp_path_factory.mktemp("bag") / "paper.mcap"
    res = run_in_process(paper, RunOptions("lockstep", domain=module_domain, bag=str(bag)))
    return bag, res


def cli(*args, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "formation_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def test_file_is_ros2_mcap_with_schemas_qos_and_scenario(recorded, paper, paper_path):
    from mcap.reader import make_reader

    bag, res = recorded
    with open(bag, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        attachments = list(reader.iter_attachments())
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert header.profile == "ros2"
    assert summary is not None and summary.chunk_indexes, "finished, chunked, indexed"
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert all(c.compressed_size < c.uncompressed_size for c in summary.chunk_indexes)
    schemas = {s.name: s for s in summary.schemas.values()}
    assert set(schemas) >= {"nav_msgs/msg/Odometry", "geometry_msgs/msg/Twist",
                            "geometry_msgs/msg/PoseStamped", "rosgraph_msgs/msg/Clock"}
    assert all(s.encoding == "ros2msg" for s in schemas.values())
    odom_def = schemas["nav_msgs/msg/Odometry"].data.decode()
    for dep in ("std_msgs/Header", "geometry_msgs/PoseWithCovariance", "geometry_msgs/Twist",
                "builtin_interfaces/Time", "geometry_msgs/Quaternion"):  # named as the fields name them
        assert f"\n{'=' * 80}\nMSG: {dep}\n" in odom_def, dep
    assert "MSG: std_msgs/msg/" not in odom_def
    topics = {c.topic: c for c in summary.channels.values()}
    assert "/rosout" not in topics and "/parameter_events" not in topics  # only when asked (rosout: true)
    for r in paper.names:
        for t in ("cmd_vel", "odom", "pose"):
            ch = topics[f"/{r}/{t}"]
            assert ch.message_encoding == "cdr"
            qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
            assert isinstance(qos, list) and qos[0]["reliability"] == "reliable"
            latched = t == "pose"  # the agent's last pose is latched: a restarted simulator resumes there
            assert qos[0]["durability"] == ("transient_local" if latched else "volatile")
            assert set(qos[0]["deadline"]) == {"sec", "nsec"}
            assert ch.metadata["topic_type_hash"].startswith("RIHS01_") and "topic_type" not in ch.metadata
    scen = [a for a in attachments if a.name == "scenario.yaml"]
    assert len(scen) == 1 and scen[0].data.decode() == paper_path.read_text()
    assert metadata["formation_ros"]["version"] and metadata["formation_ros"]["mode"] == "lockstep"
    # nothing lost: every odometry message the simulator sent is in the file (a step resent
    # to a slow agent under load is in it twice, with the same stamp)
    counts = summary.statistics.channel_message_counts
    by_topic = {c.topic: counts[i] for i, c in summary.channels.items()}
    assert all(by_topic[f"/{r}/odom"] >= len(res.odom_times) for r in paper.names)


def test_rosbags_reads_every_message_with_the_right_values(recorded, paper):
    from rosbags.highlevel import AnyReader

    bag, res = recorded
    with AnyReader([Path(bag)]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types["/robot_0/odom"] == "nav_msgs/msg/Odometry"
        assert types["/robot_0/cmd_vel"] == "geometry_msgs/msg/Twist"
        for i, r in enumerate(paper.names):
            conns = [c for c in reader.connections if c.topic == f"/{r}/odom"]
            xs, stamps = [], []
            for conn, t, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
                assert msg.header.frame_id == "odom" and msg.child_frame_id == f"{r}/base_link"
                if stamps and stamp == stamps[-1]:  # a step resent to a slow agent: the same sample
                    assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == xs[-1]
                    continue
                xs.append((msg.pose.pose.position.x, msg.pose.pose.position.y))
                stamps.append(stamp)
            np.testing.assert_array_equal(np.array(xs), res.odom_poses[:, i, :2])
            np.testing.assert_allclose(np.array(stamps) * 1e-9, res.odom_times, atol=1e-9)
        n_cmd = sum(1 for _ in reader.messages(connections=[c for c in reader.connections
                                                              if c.topic == "/robot_3/cmd_vel"]))
        assert n_cmd >= len(res.odom_times) - 1


def test_mcap_ros2_decodes_every_message(recorded):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rclpy.serialization import deserialize_message
    from geometry_msgs.msg import Twist

    bag, _ = recorded
    ours = {}
    for m in read_bag(bag).messages:
        if m.topic == "/robot_2/cmd_vel":
            t = deserialize_message(m.data, Twist)
            ours.setdefault(m.topic, []).append((t.linear.x, t.angular.z))
    n, twists = 0, []
    with open(bag, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            n += 1
            if channel.topic == "/robot_2/cmd_vel":
                twists.append((decoded.linear.x, decoded.angular.z))
            if channel.topic == "/clock":  # lock-step: the log time is the simulated time
                assert message.log_time == decoded.clock.sec * 10**9 + decoded.clock.nanosec
            if schema.name == "nav_msgs/msg/Odometry":  # at most one step behind its /clock
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                assert stamp - 20_000_000 <= message.log_time <= stamp
            assert message.publish_time > 10**18  # the DDS source timestamp: wall time, not simulated
    assert n == len(read_bag(bag).messages) > 20000
    assert twists == ours["/robot_2/cmd_vel"]


@pytest.mark.processes
def test_report_rescores_to_the_live_numbers(recorded, paper):
    bag, res = recorded
    live = score_poses(res.odom_times, res.odom_poses, res.names, paper).to_dict()
    r = cli("report", str(bag), "--json")
    assert r.returncode == 0, r.stderr
    rec = json.loads(r.stdout)
    assert rec["lyapunov_nonincreasing"] == live["lyapunov_nonincreasing"]
    for a, b in zip(rec["robots"], live["robots"]):
        assert a["name"] == b["name"] and a["side_changes"] == b["side_changes"]
        for k in ("min_clearance", "final_radius_error", "convergence_time"):
            assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12), k
    assert {k: v["pass"] for k, v in rec["claims"].items()} == {k: v["pass"] for k, v in live["claims"].items()}
    table = cli("report", str(bag))
    assert table.returncode == 0 and table.stdout.count("PASS") == 4


@pytest.mark.processes
def test_plot_draws_the_papers_three_figures(recorded, tmp_path):
    import matplotlib.image

    bag, _ = recorded
    out = tmp_path / "run.png"
    r = cli("plot", str(bag), "-o", str(out))
    assert r.returncode == 0, r.stderr
    img = matplotlib.image.imread(out)
    assert img.shape[1] > 1000 and img.shape[1] > img.shape[0] and img.std() > 0.05


@pytest.mark.processes
def test_report_refuses_files_that_are_not_formation_runs(tmp_path):
    from formation_ros.recording.bag import BagWriter

    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    r = cli("report", str(junk))
    assert r.returncode == 2 and "not an MCAP file" in r.stderr and "Traceback" not in r.stderr
    plain = tmp_path / "plain.mcap"
    w = BagWriter(plain)
    w.add_channel("/x", "geometry_msgs/msg/Twist")
    w.close()
    r = cli("report", str(plain))
    assert r.returncode == 2 and "no scenario inside" in r.stderr and len(r.stderr.strip().splitlines()) == 1


# -- the recorder as its own process ------------------------------------------------------

def recorder_process(tmp_path, domain_id, *params):
    from formation_ros.runner import executable

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    out = tmp_path / "rec.mcap"
    cmd = [*executable("recorder"), "--ros-args", "-p", "robots:=[r0]", "-p", f"output:={out}", *params]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True), out


class Twister:
    """Publishes Twists numbered 0, 1, 2, ... on /r0/cmd_vel at about 1 kHz."""

    def __init__(self, ros_context):
        from geometry_msgs.msg import Twist
        from rclpy.node import Node
        from rclpy.qos import QoSProfile

        from formation_ros.nodes.interfaces import QOS

        self.node = Node("pub", context=ros_context)
        qos = QoSProfile(depth=1000, reliability=QOS.reliability)  # no sample replaced before it is acked
        self.pub = self.node.create_publisher(Twist, "/r0/cmd_vel", qos)
        self.msg, self.next = Twist(), 0
        deadline = time.monotonic() + 20
        while self.pub.get_subscription_count() < 1:
            assert time.monotonic() < deadline, "the recorder did not subscribe"
            time.sleep(0.02)

    def publish(self, n):
        for _ in range(n):
            self.msg.linear.x = float(self.next)
            self.pub.publish(self.msg)
            self.next += 1
            time.sleep(0.001)  # paced: never more in flight than the queues hold


def recorded_values(out):
    from geometry_msgs.msg import Twist
    from rclpy.serialization import deserialize_message

    from formation_ros.recording.bag import BagError

    try:
        return [deserialize_message(m.data, Twist).linear.x for m in read_bag(out).messages]
    except BagError:  # not created yet
        return []


def wait_until_in_file(out, value, twister=None, timeout=20.0):
    """Poll the recording on disk (read as a killed one would be) until it holds ``value``;
    with ``twister``, keep publishing meanwhile (the recorder may still be matching)."""
    deadline = time.monotonic() + timeout
    while value not in recorded_values(out):
        assert time.monotonic() < deadline, f"{value} never reached the file ({len(recorded_values(out))} there)"
        if twister is not None:
            twister.publish(20)
        else:
            time.sleep(0.05)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
@pytest.mark.processes
def test_recorder_finishes_the_file_on_signal(tmp_path, ros_context, domain_id, sig, shm_clean):
    proc, out = recorder_process(tmp_path, domain_id, "-p", "flush_period:=0.2")
    try:
        tw = Twister(ros_context)
        poll(lambda: recorded_values(out) or proc.poll() is not None, what="the recorder to write",
             between=lambda: tw.publish(20))  # the recorder is matched and writing
        assert proc.poll() is None
        first = tw.next
        for _ in range(4):  # every one of these 200 must be in the file; in bursts the queues hold
            tw.publish(50)  # (a loaded recorder may lag, and a full keep-last queue replaces samples)
            wait_until_in_file(out, float(tw.next - 1))
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
        tw.node.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    bag = read_bag(out)
    assert bag.complete
    values = recorded_values(out)
    assert values[-200:] == [float(v) for v in range(first, first + 200)]
    assert values == sorted(values) and len(set(values)) == len(values)
    assert f"recorder: wrote {len(values)} messages on 1 topics" in err


@pytest.mark.processes
def test_recorder_sigkill_keeps_every_completed_chunk(tmp_path, ros_context, domain_id, shm_clean):
    proc, out = recorder_process(tmp_path, domain_id, "-p", "flush_period:=0.2")
    try:
        tw = Twister(ros_context)
        poll(lambda: recorded_values(out), what="the recorder to write", between=lambda: tw.publish(20))
        tw.publish(300)
        last = float(tw.next - 1)
        # a chunk is completed and written at least every flush_period
        wait_until_in_file(out, last)
        before = recorded_values(out)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
        tw.node.destroy_node()
    finally:
        if proc.poll() is None:
            proc.kill()
    bag = read_bag(out)
    assert not bag.complete  # no summary, no footer
    assert recorded_values(out) == before and before[-1] == last and len(before) > 300
    fixed = tmp_path / "fixed.mcap"
    r = cli("recover", str(out), "-o", str(fixed))
    assert r.returncode == 0 and "ended early" in r.stderr, r.stderr
    assert read_bag(fixed).complete
    from rosbags.highlevel import AnyReader

    with AnyReader([fixed]) as reader:
        xs = [reader.deserialize(raw, c.msgtype).linear.x for c, _, raw in reader.messages()]
    assert xs == before


# -- replay ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def realtime_bag(tmp_path_factory, module_domain):
    from helpers import realtime_scenario

    bag = tmp_path_factory.mktemp("rt") / "rt.mcap"
    run_in_process(realtime_scenario(duration=2.0), RunOptions(domain=module_domain, bag=str(bag)))
    return bag


def test_replay_faster_than_recorded_queues_the_same_span_of_the_bag(recorded, ros_context):
    """At rate 25 a keep-last publisher holds 25 times the offered depth (the queue spans
    as much of the bag as at rate 1); at rate 1 and below, the offered depth."""
    import yaml
    from rclpy.node import Node

    from formation_ros.nodes.replay import Replayer

    bag = read_bag(recorded[0])
    offered = yaml.safe_load(bag.qos["/robot_0/odom"])[0]["depth"]
    node = Node("replay_depth", context=ros_context)
    try:
        for rate, depth in ((0.5, max(10, offered)), (1.0, max(10, offered)), (25.0, 25 * max(10, offered))):
            r = Replayer(node, bag, rate=rate, topics=["/robot_0/odom"])
            assert r.publishers["/robot_0/odom"].qos_profile.depth == depth, rate
    finally:
        node.destroy_node()


@pytest.mark.parametrize("rate,tolerance", [(1.0, 0.1), (10.0, 0.1)])
@pytest.mark.realtime
def test_replay_republishes_in_order_with_the_recorded_timing(realtime_bag, ros_context, rate, tolerance):
    """Every message of the chosen topics arrives, in order, byte for byte; each arrives
    within ``tolerance`` s of its recorded time offset / rate, 95 % within 20 ms, half
    within 5 ms (offsets against the stream's median delivery latency: a constant latency
    is not a timing error, and one message's latency must not shift all the others)."""
    from geometry_msgs.msg import Twist
    from nav_msgs.msg import Odometry
    from rclpy.node import Node

    from formation_ros.nodes.process import make_executor
    from formation_ros.nodes.replay import Replayer

    topics = ["/a/odom", "/a/cmd_vel"]
    bag = read_bag(realtime_bag)
    expected = [m for m in bag.messages if m.topic in topics]
    assert len(expected) > 100
    sink = Node("sink", context=ros_context)
    got = []
    for topic, cls in (("/a/odom", Odometry), ("/a/cmd_vel", Twist)):
        sink.create_subscription(cls, topic, lambda data, topic=topic: got.append((topic, data, time.monotonic())),
                                 10, raw=True)
    src = Node("replay", context=ros_context)
    replayer = Replayer(src, bag, rate=rate, topics=topics)
    ex = make_executor("events", ros_context)
    ex.add_node(sink)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.01)

    spinner = threading.Thread(target=spin)
    spinner.start()
    try:
        assert replayer.wait_for_subscribers(10.0, ros_context.ok)
        deadline = time.monotonic() + 10
        while not all(p.get_subscription_count() for p in replayer.publishers.values()) or \
                not sink.count_publishers("/a/odom"):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert replayer.play(ros_context.ok)
        deadline = time.monotonic() + 10
        while len(got) < len(expected) and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        spinner.join(5)
        sink.destroy_node()
        src.destroy_node()
    assert len(got) == len(expected)
    for topic in topics:
        assert [d for t, d, _ in got if t == topic] == [m.data for m in expected if m.topic == topic]
    # timing of each topic's stream against the recorded one
    for topic in topics:
        rx = np.array([t for tp, _, t in got if tp == topic])
        log = np.array([m.log_time for m in expected if m.topic == topic]) * 1e-9
        lag = (rx - rx[0]) - (log - log[0]) / rate
        err = np.abs(lag - np.median(lag))
        assert np.max(err) < tolerance, (topic, np.max(err))
        assert np.percentile(err, 95) < 0.02, (topic, np.percentile(err, 95))
        assert np.median(err) < 0.005, (topic, np.median(err))


@pytest.mark.processes
def test_processes_run_with_bag_then_report_gives_the_same_json(paper_path, tmp_path, domain_id, shm_clean):
    bag = tmp_path / "p.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    live = cli("run", str(paper_path), "--processes", "--bag", str(bag), "--json", "-q", env=env)
    assert live.returncode == 0, live.stderr
    assert "recorder: wrote" in live.stderr
    rec = cli("report", str(bag), "--json")
    # exit 3 names what the recording lacks (e.g. odometry the recorder did not get)
    assert rec.returncode == 0, (rec.stderr, json.loads(rec.stdout)["recording"]["degraded"] if rec.stdout else "")
    # `run` shows the run: the agent processes publish their markers, the recorder has them
    contents = read_bag(bag)
    assert {"/formation/scene", "/formation/markers", "/robot_4/trail", "/diagnostics"} <= set(contents.channels)
    assert sum(1 for m in contents.messages if m.topic == "/formation/markers") >= 6 * 120  # 126 each at 5 Hz
    a, b = json.loads(live.stdout), json.loads(rec.stdout)
    for x, y in zip(a["robots"], b["robots"]):
        for k in ("min_clearance", "final_radius_error", "convergence_time"):
            assert x[k] == pytest.approx(y[k], rel=1e-9, abs=1e-12), k
    assert a["lyapunov_nonincreasing"] == b["lyapunov_nonincreasing"] is True


@pytest.mark.processes
def test_a_lockstep_recorder_that_falls_behind_loses_nothing(paper_path, tmp_path, ros, domain_id, shm_clean):
    """run --processes --bag in lock-step, the recorder process stopped (SIGSTOP) for 1.5 s
    at 2 s of simulated time: the simulator waits for its /recorder/progress instead of
    running on (the publishers' keep-last queues would drop what the recorder has not
    taken: 1.5 s is hundreds of lock-step steps), so /clock stands still within a few
    steps while it is stopped, and the bag holds every odometry message and command of
    every robot and reports clean."""
    from helpers import process_with, spin_for, wait_for
    from rosgraph_msgs.msg import Clock

    from formation_ros.nodes.interfaces import CLOCK_QOS

    clocks = []
    ros.probe().create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec + m.clock.nanosec * 1e-9),
                                    CLOCK_QOS)
    bag = tmp_path / "slow.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([sys.executable, "-m", "formation_ros.cli", "run", str(paper_path), "--processes",
                             "--mode", "lockstep", "--bag", str(bag), "--json", "-q"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pid = poll(lambda: process_with(proc.pid, "recorder"), timeout=60, what="the recorder process")
        wait_for(ros.executor, lambda: clocks and clocks[-1] >= 2.0, timeout=120, what="2 s of simulated time")
        os.kill(pid, signal.SIGSTOP)
        spin_for(ros.executor, 0.3)  # what was on its way arrives
        held_at = clocks[-1]
        spin_for(ros.executor, 1.5)  # the stall under test
        held_until = clocks[-1]
        os.kill(pid, signal.SIGCONT)
        out, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert held_at < 24.0 and held_until - held_at <= 0.1, (held_at, held_until)  # 50 steps/s: at most 5
    assert "lack messages" not in err
    counts = {}
    for m in read_bag(bag).messages:
        if m.topic.endswith("/odom") or m.topic.endswith("/cmd_vel"):
            counts[m.topic] = counts.get(m.topic, 0) + 1
    steps = 25 * 50
    assert all(counts[f"/robot_{i}/odom"] >= steps + 1 for i in range(6)), counts
    assert all(counts[f"/robot_{i}/cmd_vel"] >= steps for i in range(6)), counts
    rec = cli("report", str(bag), "--json")
    assert rec.returncode == 0, json.loads(rec.stdout)["recording"]["degraded"] if rec.stdout else rec.stderr


@pytest.mark.parametrize("command", ["formation-ros replay", "ros2 run formation_ros replay"])
@pytest.mark.processes
@pytest.mark.realtime
def test_replay_commands_with_topic_filter_and_clock(realtime_bag, ros_context, domain_id, command):
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from formation_ros.nodes.process import make_executor

    n_odom = sum(1 for m in read_bag(realtime_bag).messages if m.topic == "/b/odom")
    sink = Node("sink", context=ros_context)
    odoms, clocks = [], []
    sink.create_subscription(Odometry, "/b/odom", lambda m: odoms.append(m.header.stamp.sec), 10)
    sink.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec), 10)
    sink.create_subscription(Odometry, "/a/odom", lambda m: odoms.append("wrong topic"), 10)
    ex = make_executor("events", ros_context)
    ex.add_node(sink)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    if command == "formation-ros replay":
        cmd = [sys.executable, "-m", "formation_ros.cli", "replay", str(realtime_bag),
               "--topics", "/b/odom", "--rate", "4", "--clock", "--wait", "10", "-q"]
    else:  # the executable `ros2 run` starts, with its parameters
        from formation_ros.runner import executable

        cmd = [*executable("replay"), "--ros-args", "-p", f"bag:={realtime_bag}",
               "-p", "topics:=[/b/odom]", "-p", "rate:=4.0", "-p", "clock:=true", "-p", "wait:=10.0"]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None or len(odoms) < n_odom:
            assert time.monotonic() < deadline, (len(odoms), n_odom)
            ex.spin_once(timeout_sec=0.02)
        _, err = proc.communicate(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
        sink.destroy_node()
    assert proc.returncode == 0, err
    assert f"replay: published {n_odom} messages" in err
    assert len(odoms) == n_odom and "wrong topic" not in odoms
    assert len(clocks) > 10 and clocks == sorted(clocks)


@pytest.mark.processes
def test_report_reads_an_unfinished_file_and_says_so(recorded, tmp_path):
    bag, _ = recorded
    data = bag.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])  # as if the recorder died there
    r = cli("report", str(cut), "--json")
    assert r.returncode == 3, r.stderr  # a part of the planned run: degraded, and said so
    out = json.loads(r.stdout)
    assert len(out["robots"]) == 6
    end = out["recording"]["covers"][1]
    assert end < 25.0 and not out["claims"]["convergence"]["pass"] and "cut" in out["claims"]["convergence"]
    table = cli("report", str(cut))
    assert "file not finished" in table.stdout and f"covers 0.00 to {end:.2f} s of the planned 25 s" in table.stdout
    full = json.loads(cli("report", str(bag), "--json").stdout)
    # fewer samples: the run is cut short, so it may not have converged yet
    assert out["robots"][0]["min_clearance"] >= full["robots"][0]["min_clearance"] - 1e-12


@pytest.mark.processes
def test_unwritable_outputs_are_one_line_errors(recorded, tmp_path):
    bag, _ = recorded
    for args in (("plot", str(bag), "-o", "/nonexistent_dir/x.png"),
                 ("recover", str(bag), "-o", "/nonexistent_dir/x.mcap")):
        r = cli(*args)
        assert r.returncode == 2, r.stderr
        assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert "/nonexistent_dir/x" in r.stderr


@pytest.mark.realtime
def test_replay_of_a_lockstep_bag_follows_simulated_time(recorded, ros_context):
    """A lock-step recording's time line is its /clock: played at rate 25, the 25 s of
    simulated time take 1 s, each odometry arrives at its stamp / 25, and the /clock the
    replay publishes (``clock``) is the bag's simulated time, 0 to 25 s."""
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock

    from formation_ros.nodes.interfaces import CLOCK_QOS
    from formation_ros.nodes.process import make_executor
    from formation_ros.nodes.replay import Replayer

    bag = read_bag(recorded[0])
    sink = Node("sink", context=ros_context)
    got, clocks = [], []
    sink.create_subscription(Odometry, "/robot_0/odom",
                             lambda m: got.append((m.header.stamp.sec * 10**9 + m.header.stamp.nanosec,
                                                   time.monotonic())), 100)
    sink.create_subscription(Clock, "/clock", lambda m: clocks.append(m.clock.sec * 10**9 + m.clock.nanosec),
                             CLOCK_QOS)
    src = Node("replay", context=ros_context)
    replayer = Replayer(src, bag, rate=25.0, topics=["/robot_0/odom"], clock=True, clock_rate=50.0)
    assert replayer.duration == pytest.approx(25.0, abs=0.021)  # simulated seconds, not wall
    ex = make_executor("events", ros_context)
    ex.add_node(sink)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.01) for _ in iter(stop.is_set, True)])
    spinner.start()
    try:
        assert replayer.wait_for_subscribers(10.0, ros_context.ok)
        deadline = time.monotonic() + 10
        while not sink.count_publishers("/robot_0/odom") or not sink.count_publishers("/clock"):
            assert time.monotonic() < deadline
            time.sleep(0.01)
        t0 = time.monotonic()
        assert replayer.play(ros_context.ok)
        wall = time.monotonic() - t0
        deadline = time.monotonic() + 10
        while len(got) < 1251 and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        stop.set()
        spinner.join(5)
        sink.destroy_node()
        src.destroy_node()
    # 25 s of simulated time at rate 25 (the wall receive times would have been 1-2 s in all)
    assert len(got) == 1251 and 0.95 < wall < 2.5, wall
    stamps = np.array([s for s, _ in got]) * 1e-9
    rx = np.array([t for _, t in got])
    err = np.abs((rx - rx[0]) - (stamps - stamps[0]) / 25.0)
    assert np.median(err) < 0.01 and np.percentile(err, 95) < 0.08 and np.max(err) < 0.3, \
        (np.median(err), np.max(err))
    assert clocks and clocks == sorted(clocks)
    assert 0 <= clocks[0] <= 10**9 and clocks[-1] == pytest.approx(25e9, abs=2e7)  # the bag's 0..25 s


@pytest.mark.processes
def test_run_no_visualize_records_no_markers(paper_path, tmp_path, domain_id):
    bag = tmp_path / "plain.mcap"
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    r = cli("run", str(paper_path), "--duration", "2", "--no-visualize", "--bag", str(bag), "-q", env=env)
    assert r.returncode == 0, r.stderr
    channels = set(read_bag(bag).channels)
    assert "/diagnostics" in channels and "/robot_0/odom" in channels  # diagnostics stay (default on)
    assert not channels & {"/formation/scene", "/formation/markers", "/robot_0/trail", "/robot_0/target_distance"}


# -- recordings scored honestly: refused samples, a cut end, a restarted simulator -----------

@pytest.fixture(scope="module")
def headless(paper):
    """The paper scenario headless, at the odometry instants: (stamps ns, poses), and its scores."""
    from formation_ros.core.simulation import simulate

    tr = simulate(paper)
    k = paper.substeps
    stamps = np.round(tr.times[::k] * 1e9).astype(np.int64)
    return stamps, tr.poses[::k], score_poses(tr.times[::k], tr.poses[::k], tr.names, paper)


def report_of(bag):
    from formation_ros.cli import main

    import contextlib
    import io

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["report", str(bag), "-q"])
    table = out.getvalue()
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        assert main(["report", str(bag), "--json", "-q"]) == code
    return code, table, json.loads(out.getvalue()), err.getvalue()


def test_a_clean_bag_reports_the_headless_scores_and_covers_the_whole_run(paper, headless, tmp_path):
    stamps, poses, live = headless
    code, table, rec, err = report_of(write_odometry_bag(tmp_path / "clean.mcap", paper, stamps, poses))
    assert code == 0 and err == ""
    assert "covers 0.00 to 25.00 s of the planned 25 s" in table.splitlines()[0] and "DEGRADED" not in table
    assert rec["recording"]["refused"] == {} and rec["recording"]["degraded"] == []
    assert {k: c["pass"] for k, c in rec["claims"].items()} == {k: c["pass"] for k, c in live.claims.items()}
    for a, b in zip(rec["robots"], live.to_dict()["robots"]):
        assert a["min_clearance"] == pytest.approx(b["min_clearance"], abs=1e-12)
        assert a["convergence_time"] == b["convergence_time"]


def test_nan_odometry_is_named_per_robot_and_no_claim_passes_over_it(paper, headless, tmp_path):
    """The issue's bag: NaN odometry from 0.22 s on.  Before, it was scored as a clean 0.20 s
    run, every claim PASS and the dropped samples unmentioned."""
    stamps, poses, _ = headless
    bad = poses.copy()
    bad[11:, 1] = np.nan  # robot_1 from t = 0.22 s
    bad[40:, 4, 0] = np.nan  # robot_4 from t = 0.80 s
    code, table, rec, err = report_of(write_odometry_bag(tmp_path / "nan.mcap", paper, stamps, bad))
    assert code == 3
    head = table.splitlines()[0]
    assert "robot_1: 1240 non-finite (from t = 0.22 s)" in head and "robot_4: 1211 non-finite (from t = 0.80 s)" in head
    assert "covers 0.00 to 0.20 s of the planned 25 s" in head
    assert rec["recording"]["refused"] == {"robot_1": {"nonfinite": 1240}, "robot_4": {"nonfinite": 1211}}
    assert rec["recording"]["first_refused"] == {"robot_1": pytest.approx(0.22), "robot_4": pytest.approx(0.80)}
    assert rec["claims"] and not any(c["pass"] for c in rec["claims"].values())
    assert all(c["unseen"] == ["robot_1", "robot_4"] for c in rec["claims"].values())
    assert "PASS" not in table and "not every sample was seen: robot_1: 1240 non-finite" in table


def test_implausible_odometry_is_refused_by_the_agents_rules(paper, headless, tmp_path):
    """A second publisher on /robot_2/odom (its own stamps, poses far away) and poses beyond
    the world bound: refused, counted, named; the rest is scored."""
    stamps, poses, _ = headless
    bad = poses.copy()
    bad[600, 3, :2] = 1e300  # outside the world bound
    foreign = [("/robot_2/odom", int(ns) + 5_000_000, (2.0, 2.0, 0.0)) for ns in stamps[::5]]
    code, table, rec, _ = report_of(write_odometry_bag(tmp_path / "two.mcap", paper, stamps, bad, extra=foreign))
    assert code == 3
    assert rec["recording"]["refused"] == {"robot_2": {"jump": 251}, "robot_3": {"bound": 1}}
    assert "robot_3: 1 outside the world bound (from t = 12.00 s)" in table.splitlines()[0]
    assert not any(c["pass"] for c in rec["claims"].values())
    assert rec["robots"][3]["final_radius_error"] < 1e-3  # the plausible samples are scored


def test_a_cut_recording_says_what_it_covers_and_the_end_claims_fail(paper, headless, tmp_path):
    stamps, poses, live = headless
    bag = write_odometry_bag(tmp_path / "full.mcap", paper, stamps, poses, chunk_size=20_000)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bag.read_bytes()[: int(bag.stat().st_size * 0.5)])
    code, table, rec, _ = report_of(cut)
    assert code == 3
    end = rec["recording"]["covers"][1]
    assert 5.0 < end < 20.0 and f"covers 0.00 to {end:.2f} s of the planned 25 s" in table
    assert "file not finished" in table
    for name in ("convergence",):
        assert not rec["claims"][name]["pass"]
        assert rec["claims"][name]["cut"] == f"the samples scored end at {end:.2f} s of the planned 25 s"
    # the claims over every instant are judged on the part recorded, as the headless run's are
    for name in ("obstacle_clearance", "lyapunov", "side_of_line"):
        assert rec["claims"][name]["pass"] == live.claims[name]["pass"] is True
    fixed = tmp_path / "fixed.mcap"
    from formation_ros.recording.bag import recover

    recover(cut, fixed)
    code2, table2, rec2, _ = report_of(fixed)
    assert code2 == 3 and rec2["recording"]["covers"] == rec["recording"]["covers"] and "not finished" not in table2


def test_a_restarted_simulator_is_named_as_a_discontinuity(paper, headless, tmp_path):
    """Real-time stamps: 12 s of the run, no odometry for 3 s, then the run again from the
    start poses (a simulator restarted from scratch)."""
    stamps, poses, live = headless
    base = 1_700_000_000 * 10**9
    first = stamps[:601]  # 0 to 12 s
    again = stamps + first[-1] + 3 * 10**9
    bag = write_odometry_bag(tmp_path / "restart.mcap", paper, np.r_[first, again] + base,
                             np.r_[poses[:601], poses], mode="realtime")
    code, table, rec, _ = report_of(bag)
    assert code == 3
    (line,) = rec["recording"]["discontinuities"]
    assert line == ("no odometry from 12.00 to 15.00 s, then robot_0, robot_1 and 4 other robots back at "
                    "their start poses (the simulator restarted?)")
    assert "DEGRADED: discontinuity: no odometry from 12.00 to 15.00 s" in table.splitlines()[0]
    assert rec["recording"]["refused"] == {}
    # judged within each piece: Theorem 1 holds in both, as in the headless run, and is said so
    assert rec["claims"]["lyapunov"]["pass"] is True and "within each of the 2 continuous parts" in table
    assert rec["claims"]["side_of_line"]["pass"] is True
    assert rec["claims"]["convergence"]["pass"] is True  # the second run's end is in the file
    for a, b in zip(rec["robots"], live.to_dict()["robots"]):
        assert a["min_clearance"] == pytest.approx(b["min_clearance"], abs=1e-12)


def test_out_of_order_conflicting_and_missing_samples_are_refused_and_named(paper, headless, tmp_path):
    stamps, poses, _ = headless
    extra = [("/robot_0/odom", int(stamps[100]), tuple(poses[100, 0] + [0.01, 0.0, 0.0])),  # a second pose at a stamp
             ("/robot_5/odom", int(stamps[3]), tuple(poses[3, 5]))]  # the same stamp, the same pose: resent
    code, table, rec, _ = report_of(write_odometry_bag(tmp_path / "odd.mcap", paper, stamps, poses, extra=extra))
    assert code == 3 and rec["recording"]["refused"] == {"robot_0": {"conflict": 1}}
    late = [("/robot_1/odom", int(stamps[5]) + 1_000_000, tuple(poses[5, 1]))]  # arrives after the last one
    code, table, rec, _ = report_of(write_odometry_bag(tmp_path / "late.mcap", paper, stamps, poses, extra=late,
                                                       extra_last=True))
    assert rec["recording"]["refused"] == {"robot_1": {"late": 1}}
    assert "robot_1: 1 stamped before its previous one (from t = 0.10 s)" in table
    keep = np.ones(len(stamps), dtype=bool)
    keep[200] = False
    holes = write_odometry_bag(tmp_path / "holes.mcap", paper, stamps[keep], poses[keep],
                               extra=[(f"/robot_{i}/odom", int(stamps[200]), tuple(poses[200, i])) for i in (0, 1, 2)])
    code, table, rec, _ = report_of(holes)
    assert code == 3 and rec["recording"]["refused"] == {f"robot_{i}": {"absent": 1} for i in (3, 4, 5)}
    assert "robot_3: 1 missing (no odometry at an instant the others have) (from t = 4.00 s)" in table
    assert not any(c["pass"] for c in rec["claims"].values())


def test_a_damaged_scenario_is_found_and_recover_says_what_it_was_made_from(paper, headless, tmp_path):
    from formation_ros.recording.bag import recover

    stamps, poses, _ = headless
    bag = write_odometry_bag(tmp_path / "ok.mcap", paper, stamps, poses)
    data = bytearray(bag.read_bytes())
    i = data.index(b"circle_radius: 0.1") + len("circle_radius: 0.")
    data[i] = ord("2")  # the claims would now be judged on l = 0.2 m
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data))
    code, table, rec, _ = report_of(bad)
    assert code == 3 and "DEGRADED: file damaged: the data section's CRC does not match" in table.splitlines()[0]
    fixed = tmp_path / "fixed.mcap"
    recover(bad, fixed)
    code, table, rec, _ = report_of(fixed)
    assert code == 3 and "recovered from a damaged file: the data section's CRC does not match" in table
