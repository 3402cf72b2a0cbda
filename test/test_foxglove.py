"""A recording read the way ROS users' tools read it: Foxglove's own parsers run by node
(every channel parses, every message decodes), rosbag2's schema text, its ``rosbag2``
metadata record and type hashes, its stamps (log = receive time on the recorder's clock,
publish = DDS source time), and the Foxglove layout shipped in config/."""
import json
import shutil
import subprocess
from pathlib import Path

import pytest
import yaml

from formation_ros.recording.bag import SEPARATOR, _msg_file, message_definition, read_bag, type_hash

JS = Path(__file__).resolve().parent / "js"
ROBOTS = [f"robot_{i}" for i in range(6)]


def foxglove_decode(bag, *topics) -> dict:
    """Run test/js/decode.js (Foxglove's @mcap/core, @foxglove/rosmsg,
    @foxglove/rosmsg2-serialization) on ``bag``."""
    node = shutil.which("node")
    assert node, "node is needed (Foxglove's parsers run on it); see scripts/setup"
    assert (JS / "node_modules" / "@foxglove" / "rosmsg2-serialization").is_dir(), \
        "Foxglove's parsers are not installed: run scripts/setup (npm ci in test/js)"
    r = subprocess.run([node, str(JS / "decode.js"), str(bag), *topics], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def decoded(paper_view_bag):
    bag, _ = paper_view_bag
    return foxglove_decode(bag, "/robot_0/odom", "/robot_3/pose", "/formation/scene", "/formation/markers",
                           "/robot_1/trail", "/robot_2/target_distance", "/diagnostics", "/rosout", "/clock")


def test_foxglove_parses_every_channel_and_decodes_every_message(decoded, paper_view_bag, capsys):
    bag, res = paper_view_bag
    contents = read_bag(bag)
    assert decoded["profile"] == "ros2"
    assert decoded["total"] == len(contents.messages) == int(decoded["statistics_messages"]) > 25000
    bad = {t: c["error"] or c["errors"] for t, c in decoded["channels"].items()
           if not c["parsed"] or c["decoded"] != c["messages"]}
    assert not bad, bad
    assert decoded["decoded"] == decoded["total"]
    expected = {f"/{r}/{t}" for r in ROBOTS for t in ("odom", "pose", "cmd_vel", "trail", "target_distance",
                                                      "obstacle_clearance")}
    expected |= {"/clock", "/formation/scene", "/formation/markers", "/diagnostics", "/rosout"}
    assert expected <= set(decoded["channels"])
    assert all(decoded["channels"][f"/{r}/odom"]["messages"] == len(res.odom_times) for r in ROBOTS)
    with capsys.disabled():
        print(f"\nFoxglove's parser decoded {decoded['decoded']} of {decoded['total']} messages "
              f"on {len(decoded['channels'])} channels")


def test_foxglove_reads_the_right_values(decoded, paper_view_bag, paper):
    _, res = paper_view_bag
    s = decoded["samples"]
    first, last = s["/robot_0/odom"]["first"]["message"], s["/robot_0/odom"]["last"]["message"]
    assert first["header"]["frame_id"] == "odom" and first["child_frame_id"] == "robot_0/base_link"
    assert (first["pose"]["pose"]["position"]["x"], first["pose"]["pose"]["position"]["y"]) == \
        pytest.approx(tuple(res.odom_poses[0, 0, :2]), abs=1e-12)
    assert (last["pose"]["pose"]["position"]["x"], last["pose"]["pose"]["position"]["y"]) == \
        pytest.approx(tuple(res.odom_poses[-1, 0, :2]), abs=1e-12)
    assert last["header"]["stamp"] == {"sec": 25, "nanosec": 0}
    scene = s["/formation/scene"]["first"]["message"]["markers"]
    ring = next(m for m in scene if m["ns"] == "target_circle")
    assert max(abs((p["x"] ** 2 + p["y"] ** 2) ** 0.5 - 0.1) for p in ring["points"]) < 1e-9
    markers = s["/formation/markers"]["last"]["message"]["markers"]
    assert {m["ns"] for m in markers} <= set(ROBOTS) and markers[2]["text"].startswith(markers[2]["ns"])
    trail = s["/robot_1/trail"]["last"]["message"]
    assert trail["header"]["frame_id"] == "odom" and len(trail["poses"]) > 20
    end = trail["poses"][-1]["pose"]["position"]
    assert (end["x"] ** 2 + end["y"] ** 2) ** 0.5 == pytest.approx(0.1, abs=0.01)  # on the circle, to trail_spacing
    assert s["/robot_2/target_distance"]["last"]["message"]["data"] == pytest.approx(0.1, abs=1e-3)
    status = s["/diagnostics"]["last"]["message"]["status"][0]
    assert status["level"] == 0 and status["name"].endswith(": formation agent")
    assert {kv["key"] for kv in status["values"]} >= {"e [m^2]", "delta 0 [m]", "nu [1/s]", "|u| [m/s]",
                                                     "saturation", "odometry age [s]", "ignored pose messages"}


def test_schemas_are_rosbag2s_text(paper_view_bag):
    """The schema text is what rosbag2's LocalMessageDefinitionSource writes: the .msg file,
    then each dependency depth first, sorted, once, after "\\n" + 80 "=" + "\\nMSG: pkg/Type\\n"."""
    def text(t):
        return _msg_file(t).read_text()

    want = text("geometry_msgs/msg/PoseStamped")
    for dep in ("geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion", "std_msgs/Header",
                "builtin_interfaces/Time"):
        want += f"\n{SEPARATOR}\nMSG: {dep}\n" + text(dep)
    assert message_definition("geometry_msgs/msg/PoseStamped") == want
    bag, _ = paper_view_bag
    schemas = read_bag(bag).schemas
    assert schemas["geometry_msgs/msg/PoseStamped"].decode() == want
    for name, data in schemas.items():
        assert "MSG: " not in data.decode() or "/msg/" not in "".join(
            line for line in data.decode().splitlines() if line.startswith("MSG: ")), name


def test_rosbag2_metadata_record_and_type_hashes(paper_view_bag):
    from mcap.reader import make_reader

    bag, _ = paper_view_bag
    with open(bag, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        records = [m for m in reader.iter_metadata() if m.name == "rosbag2"]
        log_times = [m.log_time for _, _, m in reader.iter_messages()]
    assert len(records) == 2  # at the start, and complete at the end (rosbag2 reads the last)
    meta = yaml.safe_load(records[-1].metadata["serialized_metadata"])
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap" and meta["ros_distro"] == "jazzy"
    assert meta["relative_file_paths"] == [bag.name] and meta["files"][0]["path"] == bag.name
    channels = {c.topic: c for c in summary.channels.values()}
    counts = {summary.channels[i].topic: n for i, n in summary.statistics.channel_message_counts.items()}
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert set(topics) == set(channels)
    for name, t in topics.items():
        tm = t["topic_metadata"]
        assert t["message_count"] == counts[name], name
        assert tm["type"] == summary.schemas[channels[name].schema_id].name and tm["serialization_format"] == "cdr"
        assert tm["type_description_hash"] == channels[name].metadata["topic_type_hash"] == type_hash(tm["type"])
        assert tm["type_description_hash"].startswith("RIHS01_")
        assert tm["offered_qos_profiles"] == yaml.safe_load(channels[name].metadata["offered_qos_profiles"])
    assert meta["message_count"] == sum(counts.values()) == meta["files"][0]["message_count"]
    assert meta["starting_time"]["nanoseconds_since_epoch"] == min(log_times)
    assert meta["duration"]["nanoseconds"] == max(log_times) - min(log_times) == 25 * 10**9  # simulated
    scene_qos = yaml.safe_load(channels["/formation/scene"].metadata["offered_qos_profiles"])
    assert {q["durability"] for q in scene_qos} == {"transient_local"} and len(scene_qos) == 6


def test_stamps_mean_what_rosbag2s_mean(paper_view_bag):
    """Lock-step: log time = the recorder's simulated clock (the latest /clock), publish time
    = the DDS source timestamp (wall time, in publishing order on each channel)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, _ = paper_view_bag
    per_channel = {}
    with open(bag, "rb") as f:
        for schema, channel, message, decoded in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=["/clock", "/robot_0/odom", "/robot_0/cmd_vel"]):
            per_channel.setdefault(channel.topic, []).append(message)
            if channel.topic == "/clock":
                assert message.log_time == decoded.clock.sec * 10**9 + decoded.clock.nanosec
    for topic, msgs in per_channel.items():
        pub = [m.publish_time for m in msgs]
        assert all(p > 10**18 for p in pub) and pub == sorted(pub), topic
        log = [m.log_time for m in msgs]
        assert log == sorted(log) and 0 <= log[0] and log[-1] <= 25 * 10**9, topic


def test_rosout_and_parameter_events_are_recorded_when_asked(paper_view_bag):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    bag, _ = paper_view_bag
    logs = []
    with open(bag, "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]) \
                .iter_decoded_messages(topics=["/rosout"]):
            logs.append((msg.name, msg.msg))
    # the simulator's first line comes from its start, before the recorder had matched it:
    # /rosout is latched (transient local), so it is in the file all the same
    assert any(name == "simulator" and "6 robots, lockstep" in text for name, text in logs), logs[:5]
    assert any(name == "simulator" and text.startswith("run finished") for name, text in logs)
    assert any(name == "recorder" and text.startswith("ready: recording") for name, text in logs)


def test_recorder_records_parameter_changes_with_rosout(ros, tmp_path):
    """/parameter_events with the recorder's ``rosout``: a live parameter change of another
    node, once matched, is in the file, as is a log line sent before the recorder started."""
    from rcl_interfaces.msg import Log, ParameterEvent
    from rclpy.parameter import Parameter
    from rclpy.serialization import deserialize_message

    from formation_ros.nodes.recorder import RecorderNode

    from helpers import params, wait_for

    probe = ros.probe("probe")
    probe.get_logger().info("said before the recorder existed")
    out = tmp_path / "r.mcap"
    rec = ros.add(RecorderNode(context=ros.context, parameter_overrides=params(
        robots=["r0"], output=str(out), rosout=True)))
    ex = ros.executor
    sub = rec.subscriptions_by_topic["/parameter_events"]
    wait_for(ex, lambda: sub.get_publisher_count() >= 2, what="the probe's /parameter_events matched")
    probe.declare_parameter("speed", 1.0)
    probe.set_parameters([Parameter("speed", value=2.5)])
    counts = rec.writer.counts
    wait_for(ex, lambda: counts.get("/parameter_events", 0) >= 2 and counts.get("/rosout", 0) >= 1,
             what="the events and the log line in the recorder")
    rec.close()
    msgs = read_bag(out).messages
    events = [deserialize_message(m.data, ParameterEvent) for m in msgs if m.topic == "/parameter_events"]
    changed = [(e.node, p.name, p.value.double_value) for e in events for p in e.changed_parameters]
    assert ("/probe", "speed", 2.5) in changed
    logs = [deserialize_message(m.data, Log) for m in msgs if m.topic == "/rosout"]
    assert any(lg.name == "probe" and lg.msg == "said before the recorder existed" for lg in logs)


# -- the Foxglove layout ---------------------------------------------------------------------

def test_the_shipped_layout_is_the_papers_and_uses_topics_of_a_recording(root, paper, decoded):
    from formation_ros.layout import foxglove_layout, layout_topics

    shipped = json.loads((root / "config" / "foxglove_layout.json").read_text())
    assert shipped == foxglove_layout(paper), "regenerate: formation-ros layout config/paper.yaml -o " \
                                              "config/foxglove_layout.json"
    kinds = {k.split("!")[0] for k in shipped["configById"]}
    assert {"3D", "Plot", "DiagnosticSummary"} <= kinds
    used = layout_topics(shipped)
    assert {"/formation/scene", "/formation/markers", "/diagnostics", "/robot_0/trail",
            "/robot_0/target_distance", "/robot_5/obstacle_clearance"} <= set(used)
    channels = decoded["channels"]
    missing = sorted(set(used) - set(channels))
    assert not missing, f"the layout uses topics that are not in a recording: {missing}"
    for topic, fields in used.items():
        assert channels[topic]["messages"] > 0, topic
        for field in fields:  # a plot's message path: a numeric field of the decoded message
            sample = decoded["samples"].get(topic) or None
            if sample is not None:
                assert isinstance(sample["first"]["message"][field], (int, float)), (topic, field)
            else:
                assert field == "data" and channels[topic]["schema"] == "std_msgs/msg/Float64", topic
    three_d = next(v for k, v in shipped["configById"].items() if k.startswith("3D"))
    assert three_d["followTf"] == "odom"


@pytest.mark.processes
def test_layout_command_writes_a_layout_for_other_robots(root, tmp_path):
    import sys

    out = tmp_path / "tb3.json"
    r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "layout", str(root / "config" / "turtlebot3.yaml"),
                        "-o", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    used = json.loads(out.read_text())
    from formation_ros.layout import layout_topics

    assert "/tb3_2/target_distance" in layout_topics(used) and "/robot_0/trail" not in layout_topics(used)
