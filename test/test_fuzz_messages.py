"""Every message type into every callback (issue 17), fuzzed with Hypothesis: CDR-valid
field values (+-1e308, NaN, inf, subnormals, stamps far in the future and the past, odd
frame ids), serialised by rclpy, and bytes truncated or with a bit flipped, handed
straight to the nodes' callbacks in this process (no DDS: fast, every example counts).

The properties: no exception escapes; the pose an agent acts on, its trail and every
sample of its feed are finite and inside its world bound; every command published is
finite and within the limits; every pose message is either used or counted by reason;
the recorder writes every message it gets, and the file reads back."""
from __future__ import annotations

import math
import time

import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from helpers import AGENT_PARAMS, params
from hypothesis import given, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock

from formation_ros.core.stamps import NS, split_ns

#: Field values: the usual and the hostile.
VALUES = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from([0.0, -0.0, 1e308, -1e308, 1.7976931348623157e308, math.nan, math.inf, -math.inf,
                     5e-324, -5e-324, 2.2250738585072014e-308, 1e-300, 1e300, 1e154, 1e-154]),
    st.floats(allow_nan=True, allow_infinity=True),
)
#: A stamp, relative to now (s) or absolute in the whole int32/uint32 range.
OFFSETS = st.one_of(st.floats(-0.05, 0.05), st.sampled_from([1e6, -1e6, 0.4, -0.4, 2.0, 1e9]))
FRAMES = st.one_of(st.sampled_from(["odom", "", "map", "r/base_link"]), st.text(max_size=40))


@st.composite
def stamps(draw):
    """``(sec, nanosec)``: near this process's clock, near simulated time 0 (the lock-step
    agent), or anywhere CDR allows."""
    where = draw(st.sampled_from(["now", "sim", "any"]))
    if where == "now":
        return split_ns(time.time_ns() + int(draw(OFFSETS) * NS))
    if where == "sim":
        return split_ns(max(0, int(draw(st.floats(0.0, 4.0)) * NS)))
    return draw(st.integers(-2**31, 2**31 - 1)), draw(st.integers(0, 2**32 - 1))


def fill_pose(draw, p) -> None:
    """A geometry_msgs/Pose: a position near the start, a jump away, far (finite) or any
    values; a unit quaternion (maybe scaled, maybe not a rotation) or any values."""
    where = draw(st.sampled_from(["near", "near", "jump", "far", "any"]))
    if where == "any":
        p.position.x, p.position.y = draw(VALUES), draw(VALUES)
    else:
        r = {"near": 0.02, "jump": 5.0, "far": 1e300}[where]
        p.position.x, p.position.y = 2.0 + draw(st.floats(-r, r)), 0.5 + draw(st.floats(-r, r))
    if draw(st.integers(0, 3)):
        th, k = draw(st.floats(-math.pi, math.pi)), draw(st.sampled_from([1.0, 1.0, 1.0, 0.95, 1.05, 0.5, 1e-3, 0.0]))
        p.orientation.z, p.orientation.w = k * math.sin(th / 2), k * math.cos(th / 2)
    else:
        p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (draw(VALUES) for _ in range(4))


@st.composite
def odometry(draw):
    m = Odometry()
    m.header.stamp = Time(sec=(s := draw(stamps()))[0], nanosec=s[1])
    m.header.frame_id = draw(st.sampled_from(["odom"] * 6) | FRAMES)
    m.child_frame_id = draw(st.sampled_from([""] * 6) | FRAMES)
    fill_pose(draw, m.pose.pose)
    m.twist.twist.linear.x, m.twist.twist.angular.z = draw(VALUES), draw(VALUES)
    return m


@st.composite
def pose_stamped(draw):
    m = PoseStamped()
    m.header.stamp = Time(sec=(s := draw(stamps()))[0], nanosec=s[1])
    m.header.frame_id = draw(st.sampled_from(["world"] * 6) | FRAMES)
    fill_pose(draw, m.pose)
    return m


@st.composite
def twist_stamped(draw):
    m = TwistStamped()
    m.header.stamp = Time(sec=(s := draw(stamps()))[0], nanosec=s[1])
    m.header.frame_id = draw(FRAMES)
    m.twist.linear.x, m.twist.linear.y, m.twist.angular.z = draw(VALUES), draw(VALUES), draw(VALUES)
    return m


@st.composite
def twist(draw):
    m = Twist()
    m.linear.x, m.linear.y, m.linear.z = draw(VALUES), draw(VALUES), draw(VALUES)
    m.angular.x, m.angular.y, m.angular.z = draw(VALUES), draw(VALUES), draw(VALUES)
    return m


@st.composite
def damaged(draw, data: bytes) -> bytes:
    """``data`` as sent, truncated, or with one bit flipped."""
    how = draw(st.sampled_from(["whole", "whole", "cut", "flip"]))
    if how == "cut":
        return data[:draw(st.integers(0, len(data)))]
    if how == "flip":
        k = draw(st.integers(0, 8 * len(data) - 1))
        out = bytearray(data)
        out[k // 8] ^= 1 << (k % 8)
        return bytes(out)
    return data


def wire(messages):
    """A list of serialised ``messages``, each maybe damaged."""
    return messages.map(serialize_message).flatmap(damaged)


class Nodes:
    """The nodes whose callbacks are fuzzed, made once on a private context: a real-time
    agent ``r`` with the spacing term (robot ``b``) and a live target, a lock-step agent
    ``s`` (sim time), an agent ``w`` on a world_pose topic, a simulator, a recorder."""

    def __init__(self, ctx, folder):
        from formation_ros.nodes.agent import AgentNode
        from formation_ros.nodes.recorder import RecorderNode
        from formation_ros.nodes.relay import RelayNode
        from formation_ros.nodes.simulator import SimulatorNode

        common = dict(AGENT_PARAMS, diagnostics=True, visualize=True, trail_length=20, trail_spacing=0.0)
        self.rt = AgentNode(context=ctx, namespace="/r", parameter_overrides=params(
            **common, mode="realtime", robots=["r", "b"], k_s=1.0, target_pose_topic="/target/pose",
            target_twist_topic="/target/twist", odom_origin=[0.0, 0.0, 0.0]))
        self.ls = AgentNode(context=ctx, namespace="/s", parameter_overrides=params(
            **common, mode="lockstep", use_sim_time=True))
        self.wp = AgentNode(context=ctx, namespace="/w", parameter_overrides=params(
            **common, mode="realtime", pose_source="world_pose", world_pose_topic="/mocap/{robot}/pose"))
        self.sim = SimulatorNode(context=ctx, parameter_overrides=params(
            robots=["r"], **{"initial_poses.r": [2.0, 0.5, 0.0]}, mode="realtime", duration=60.0,
            v_max=1.0, w_max=20.0))
        self.bag = folder / "fuzz.mcap"
        self.rec = RecorderNode(context=ctx, parameter_overrides=params(robots=["r"], output=str(self.bag)))
        self.relay = RelayNode(context=ctx, parameter_overrides=params(robots=["r"]))
        self.recorded = 0
        self.commands: list[tuple[float, float, float, float]] = []  # (v, w, and the limits then)
        self.accepted = {}
        for agent in (self.rt, self.ls, self.wp):
            self._spy(agent)

    def _spy(self, agent):
        """Collect every command ``agent`` publishes and count the poses it uses."""
        publish, show = agent.cmd.publish, agent._show
        self.accepted[agent] = 0

        def on_command(v, w):
            self.commands.append((v, w, agent.law.v_max, agent.law.w_max))
            publish(v, w)

        def on_pose(header, stamp):
            self.accepted[agent] += 1
            show(header, stamp)

        agent.cmd.publish, agent._show = on_command, on_pose

    def agents(self):
        return (self.rt, self.ls, self.wp)

    def fresh(self):
        """Each example from a fresh start: no newest stamp, frame or reference pose yet."""
        for agent in self.agents():
            agent._newest = agent._frames = None
            agent.gate.reset()
            agent.feed._gates.clear()
            agent.feed.latest.update(dict.fromkeys(agent.feed.latest))
        self.ls._time_source._clock_sub.callback(Clock(clock=Time(sec=1)))  # simulated time 1 s

    def close(self):
        for n in (self.rt, self.ls, self.wp, self.sim, self.rec, self.relay):
            n.destroy_node()


@pytest.fixture(scope="module")
def nodes(module_domain, tmp_path_factory):
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx, domain_id=module_domain, args=[])
    made = Nodes(ctx, tmp_path_factory.mktemp("fuzz"))
    yield made
    made.close()
    rclpy.try_shutdown(context=ctx)


def ignored(agent) -> int:
    return agent.dropped + agent.out_of_order + agent.stale + sum(agent.refused.values())


def check_agents(nodes):
    """Nothing implausible reached the law or the views; every command within the limits."""
    for agent in nodes.agents():
        b = agent.gate.bound
        if agent.pose is not None:
            assert all(math.isfinite(v) for v in agent.pose) and b.contains(*agent.pose[:2])
        for x, y in agent.visual.trail.points:
            assert math.isfinite(x) and math.isfinite(y) and b.contains(x, y)
        for source, last in agent.feed.latest.items():
            if last is not None:
                assert all(math.isfinite(v) for v in last[1])
                if len(last[1]) == 3 or source == "@target":
                    assert b.contains(*last[1][:2])
        assert agent.health_state().dropped >= 0  # the diagnostics' figures build
    for v, w, v_max, w_max in nodes.commands:
        assert math.isfinite(v) and math.isfinite(w) and abs(v) <= v_max and abs(w) <= w_max


@given(st.lists(st.tuples(st.sampled_from(["/r/odom", "/b/odom", "/s/odom"]), wire(odometry())), max_size=12))
def test_odometry_of_any_field_values_or_bytes_into_the_agents(nodes, batch):
    nodes.fresh()
    before = {a: (nodes.accepted[a], ignored(a)) for a in nodes.agents()}
    mine = {"/r/odom": nodes.rt, "/s/odom": nodes.ls}
    for topic, data in batch:
        (nodes.rt.feed if topic != "/s/odom" else nodes.ls.feed)._dispatch(topic, data)
        nodes.rt._on_timer()
        check_agents(nodes)
    for topic, agent in mine.items():
        sent = sum(1 for t, _ in batch if t == topic)
        used, refused = nodes.accepted[agent] - before[agent][0], ignored(agent) - before[agent][1]
        assert used + refused == sent  # every message used or counted


@given(st.lists(st.one_of(st.tuples(st.just("/target/pose"), wire(pose_stamped())),
                          st.tuples(st.just("/target/twist"), wire(twist_stamped()))), max_size=12),
       st.lists(pose_stamped(), max_size=6))
def test_target_and_world_poses_of_any_values_into_the_agents(nodes, batch, world):
    nodes.fresh()
    for topic, data in batch:
        nodes.rt.feed._dispatch(topic, data)
        nodes.rt._on_timer()
    before = (nodes.accepted[nodes.wp], ignored(nodes.wp))
    for msg in world:
        nodes.wp._on_world_pose(msg)
        nodes.wp._on_timer()
    check_agents(nodes)
    assert nodes.accepted[nodes.wp] - before[0] + ignored(nodes.wp) - before[1] == len(world)
    vel = nodes.rt.feed.latest.get("@target_velocity")
    if vel is not None:
        assert math.hypot(*vel[1]) <= 1.5 * nodes.rt.law.v_max + 0.05


@given(st.lists(st.tuples(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1)), max_size=8))
def test_clock_of_any_time_into_a_lockstep_agent(nodes, clocks):
    """A negative /clock made rclpy's time source raise (ValueError): ignored, counted."""
    sub = nodes.ls._time_source._clock_sub
    refused = nodes.ls.clock_refused
    for sec, nsec in clocks:
        sub.callback(Clock(clock=Time(sec=sec, nanosec=nsec)))
    assert nodes.ls.clock_refused - refused == sum(1 for s, _ in clocks if s < 0)
    sub.callback(Clock(clock=Time(sec=0, nanosec=0)))  # back to the start for the other tests


@given(st.lists(wire(twist()), max_size=12), st.booleans())
def test_commands_of_any_values_or_bytes_into_the_simulator(nodes, batch, stamped):
    sim = nodes.sim
    sim._stamped = stamped  # the same bytes read as the other type: the reader must not care
    for data in batch:
        sim._on_cmd(0, data)
        v, w = sim.fleet.cmd[0]
        assert math.isfinite(v) and math.isfinite(w) and abs(v) <= 1.0 and abs(w) <= 20.0
    sim._stamped = False


@settings(max_examples=40)
@given(st.lists(st.tuples(st.sampled_from(["/r/odom", "/r/cmd_vel", "/clock"]), st.binary(max_size=300)),
                max_size=10))
def test_any_bytes_into_the_recorder_and_the_relay(nodes, batch):
    types = {"/r/odom": "nav_msgs/msg/Odometry", "/r/cmd_vel": "geometry_msgs/msg/Twist",
             "/clock": "rosgraph_msgs/msg/Clock"}
    for topic, data in batch:
        if topic == "/clock":
            nodes.rec._on_clock_bytes(data)
        nodes.rec._on_message(topic, types[topic], data, {})
        nodes.recorded += 1
        nodes.relay._hold(nodes.relay._pubs[0], data)
    assert nodes.rec.writer.message_count == nodes.recorded


@settings(max_examples=40)
@given(st.sampled_from(["k_a", "circle_radius", "v_max", "odom_timeout", "control_rate", "world_bound",
                        "odom_origin", "target"]),
       st.one_of(VALUES, st.lists(VALUES, max_size=5), st.text(max_size=5), st.integers(), st.booleans()))
def test_parameter_changes_of_any_value(nodes, name, value):
    """A live change is taken or refused with a reason; nothing raises, the agent still
    computes bounded commands."""
    try:
        result = nodes.rt.set_parameters([Parameter(name, value=value)])[0]
    except (TypeError, ValueError, AttributeError) as err:  # rclpy refuses the Parameter itself
        assert "type" in str(err).lower() or "value" in str(err).lower()
        return
    assert result.successful or result.reason
    nodes.rt._on_timer()
    check_agents(nodes)


def test_the_recording_reads_back(nodes):
    """Whatever bytes it was handed, the recorder's file is an MCAP file that reads back."""
    from formation_ros.recording.bag import read_bag

    nodes.rec._on_message("/r/odom", "nav_msgs/msg/Odometry", b"\x00\x01\x00\x00", {})
    nodes.recorded += 1
    nodes.rec.close()
    got = read_bag(nodes.bag)
    assert got.complete and len(got.messages) == nodes.recorded
