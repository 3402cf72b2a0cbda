"""What a run shows while it happens: the pure geometry and health (core/visual, core/health,
terms_one), the messages built from them, and an agent publishing markers, trails,
distances and diagnostics, checked by a subscriber."""
import math

import numpy as np
import pytest
from helpers import AGENT_PARAMS, odom_msg, params, wait_for

from formation_ros.core.health import ERROR, OK, WARN, AgentState, assess
from formation_ros.core.law import LawParams, side_sign, terms_one
from formation_ros.core.visual import (
    PALETTE, Trail, circle_points, obstacle_clearance, robot_colour, side_label, side_line, target_distance,
)

LAW = LawParams(target=[0.0, 0.0], circle_radius=0.1, obstacle_centers=[[1.2, 0.0]], obstacle_radii=[0.2],
                k_a=20.0, k_nu=5.0, control_point_offset=0.05, u_max=1.0, v_max=1.0, w_max=20.0)


# -- pure ------------------------------------------------------------------------------------

def test_stamp_grid_keeps_the_rate_on_jittery_stamps_and_restarts_after_a_gap():
    from formation_ros.core.stamps import StampGrid

    g = StampGrid(100)
    taken = [t for t in (0, 40, 99, 103, 150, 198, 205, 299, 301, 1000, 1050, 1100) if g.take(t)]
    assert taken == [0, 103, 205, 301, 1000, 1100]  # the grid 0, 100, 200, 300; a gap starts it again
    assert g.due_ns() == 1200
    g.restart()
    assert g.due_ns() == -math.inf and g.take(5) and g.due_ns() == 105


def test_circle_points_are_closed_and_on_the_circle():
    pts = circle_points((1.0, -2.0), 0.3, 64)
    assert pts.shape == (65, 2) and np.array_equal(pts[0], pts[-1])
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 1.0, pts[:, 1] + 2.0), 0.3, atol=1e-12)


def test_side_line_goes_through_the_target_and_the_obstacle():
    law = LawParams(target=[1.0, 1.0], circle_radius=0.1, obstacle_centers=[[1.0, 3.0]], obstacle_radii=[0.2])
    a, b = side_line(law, 0, 0.5)
    np.testing.assert_allclose(a, [1.0, 0.5])  # 0.5 m before C, along C -> O (a vertical line)
    np.testing.assert_allclose(b, [1.0, 3.5])


def test_robot_colours_are_stable_and_follow_the_index():
    assert robot_colour("robot_3") == PALETTE[3] == robot_colour("anything", 3) == robot_colour("r13")
    assert robot_colour("alpha") == robot_colour("alpha") and robot_colour("alpha") in PALETTE


def test_trail_keeps_spacing_and_length():
    t = Trail(length=4, spacing=0.1)
    assert t.add(0.0, 0.0) and not t.add(0.05, 0.0) and t.add(0.15, 0.0)
    for k in range(2, 10):
        assert t.add(0.15 * k, 0.0)
    assert len(t) == 4
    np.testing.assert_allclose(t.array()[:, 0], [0.9, 1.05, 1.2, 1.35])
    with pytest.raises(ValueError, match="trail_length"):
        Trail(1, 0.1)


def test_distances_are_the_papers_figures():
    q = np.array([[0.0, 0.5], [1.2, 0.5]])
    np.testing.assert_allclose(target_distance(q, LAW), [0.5, 1.3])
    np.testing.assert_allclose(obstacle_clearance(q, LAW), [math.hypot(1.2, 0.5) - 0.2, 0.3])
    assert side_label([1.0, -1.0]) == "s=+1,-1"


def test_terms_one_are_the_vectorised_laws_terms():
    """terms_one (control_one's intermediate values) against the numpy functions, one per equation."""
    from formation_ros.core.law import (
        command, control, control_point, obstacle_distance, radius_error, regulator, saturate_planar,
        unicycle_mapping,
    )

    rng = np.random.default_rng(3)
    for _ in range(200):
        x, y, th = rng.uniform(-3, 3), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi)
        poses = np.array([[x, y, th]])
        q = control_point(poses, 0.05)
        sign = side_sign(q, LAW.target, LAW.obstacle_centers)
        t = terms_one(x, y, th, sign[0].tolist(), LAW)
        e = radius_error(q, LAW.target, 0.1)
        delta = obstacle_distance(q, LAW.obstacle_centers, LAW.obstacle_radii, LAW.distance_epsilon)
        u = command(q, sign, LAW)
        v0, w0 = unicycle_mapping(poses[:, 2], saturate_planar(u, 1.0), 0.05)
        v, w = control(poses, sign, LAW)
        assert t.q == pytest.approx(tuple(q[0]), abs=1e-12)
        assert t.e == pytest.approx(e[0], rel=1e-12, abs=1e-12)
        assert t.delta == pytest.approx(tuple(delta[0]), abs=1e-12)
        assert t.nu == pytest.approx(regulator(e, delta, sign, 5.0)[0], rel=1e-12, abs=1e-12)
        assert t.u_norm == pytest.approx(float(np.hypot(*u[0])), rel=1e-12)
        assert t.planar_saturated == (float(np.hypot(*u[0])) > 1.0)
        assert (t.v, t.w) == pytest.approx((v[0], w[0]), abs=1e-12)
        assert t.unicycle_factor == pytest.approx(min(1.0, 1.0 / abs(v0[0]), 20.0 / abs(w0[0])), rel=1e-12)
        assert abs(t.v) <= 1.0 + 1e-12 and abs(t.w) <= 20.0 + 1e-12
    far = terms_one(3.0, 0.2, math.pi, [1.0], LAW)  # 3 m away: u is cubic in the distance
    assert far.planar_saturated and far.saturation.startswith("u_max")
    near = terms_one(0.0, 0.1 - 0.05, math.pi / 2, [1.0], LAW)  # control point on the circle
    assert near.saturation == "none" and abs(near.e) < 1e-12
    alone = terms_one(1.0, 1.0, 0.0, [], LawParams(target=[0.0, 0.0], circle_radius=0.5))
    assert alone.delta == () and alone.nu == 0.0


def test_terms_one_with_every_term_is_control_ones_command():
    """With spacing, the safety filter and a live target, terms_one's command is
    control_one's, the target is the one given, and the filter's status is reported."""
    import dataclasses

    from formation_ros.core.law import ACTIVE, INACTIVE, SafetyParams, SpacingParams, control_one_status

    law = dataclasses.replace(LAW, spacing=SpacingParams(k_s=1.0),
                              safety=SafetyParams(enabled=True, distance=0.05, gamma=1e4, sensing_radius=0.3))
    rng = np.random.default_rng(5)
    statuses = set()
    for _ in range(200):
        x, y, th = rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3), rng.uniform(-math.pi, math.pi)
        others = [(1, x + rng.uniform(-0.1, 0.1), y + rng.uniform(-0.1, 0.1)), (2, rng.uniform(-1, 1), 0.5)]
        target, vel = (rng.uniform(-0.1, 0.1), 0.0), (0.05, 0.0)
        v, w, qx, qy, status = control_one_status(x, y, th, [1.0], law, 0, others, target, vel)
        t = terms_one(x, y, th, [1.0], law, 0, others, target, vel)
        assert (t.v, t.w, t.q, t.safety) == (v, w, (qx, qy), status)
        assert t.target == target
        statuses.add(status)
    assert {INACTIVE, ACTIVE} <= statuses  # both seen: the status is not a constant


def test_health_of_every_term_and_a_silent_neighbour():
    import dataclasses

    from formation_ros.core.law import SafetyParams

    law = dataclasses.replace(LAW, safety=SafetyParams(enabled=True, distance=0.05, gamma=1e4))
    t = terms_one(1.0, 0.5, math.pi, [1.0], law, 0, [(1, 0.93, 0.5)], (0.5, 0.0))
    h = assess(AgentState(robot="r", mode="realtime", odom_timeout=0.5, odom_age=0.01, stopped=False,
                          dropped=0, new_drops=0, commands_sent=3, terms=t, sign=(1.0,), neighbours=1), law)
    values = dict(h.values)
    assert h.level == OK and values["neighbours"] == "1" and values["safety filter"] == "acted"
    # the distance to the target is to the target the law used (a live one), not the parameter
    assert float(values["distance to target [m]"]) == pytest.approx(math.hypot(0.95 - 0.5, 0.5), rel=1e-5)
    silent = assess(AgentState(robot="r", mode="realtime", odom_timeout=0.5, odom_age=0.01, stopped=False,
                               dropped=0, new_drops=0, commands_sent=3, terms=t, sign=(1.0,), neighbours=0,
                               silent=("pose of robot_2",)), law)
    assert silent.level == WARN and "robot_2" in silent.message
    assert dict(silent.values)["dropped for silence"] == "pose of robot_2"


def health(**kw):
    base = dict(robot="r", mode="realtime", odom_timeout=0.5, odom_age=0.01, stopped=False, dropped=0, new_drops=0,
                commands_sent=3, terms=terms_one(1.0, 0.5, math.pi, [1.0], LAW), sign=(1.0,))
    base.update(kw)
    return assess(AgentState(**base), LAW)


def test_health_levels_mean_what_they_say():
    ok = health()
    assert ok.level == OK and ok.message.startswith("commanding")
    values = dict(ok.values)
    for key in ("e [m^2]", "delta 0 [m]", "side 0", "nu [1/s]", "|u| [m/s]", "saturation", "odometry age [s]",
                "ignored pose messages", "radius error [m]", "distance to target [m]"):
        assert key in values, key
    assert float(values["distance to target [m]"]) == pytest.approx(math.hypot(0.95, 0.5), rel=1e-5)
    assert values["side 0"] == "+1"
    assert health(odom_age=None, terms=None).level == WARN
    stale = health(odom_age=0.3)
    assert stale.level == WARN and "stale" in stale.message
    stopped = health(odom_age=0.8, stopped=True)
    assert stopped.level == ERROR and "stopped" in stopped.message and "0.80 s" in stopped.message
    drops = health(new_drops=2, dropped=5)
    assert drops.level == WARN and "ignored 2" in drops.message and dict(drops.values)["ignored pose messages"] == "5"


# -- messages --------------------------------------------------------------------------------

def test_scene_markers_draw_the_circle_obstacles_and_lines():
    from visualization_msgs.msg import Marker

    from formation_ros.nodes.visualization import scene_markers

    arr = scene_markers(LAW, "odom", scale=0.05)
    by = {(m.ns, m.id): m for m in arr.markers}
    assert all(m.header.frame_id == "odom" and m.action == Marker.ADD for m in arr.markers)
    ring = by[("target_circle", 0)]
    assert ring.type == Marker.LINE_STRIP
    r = [math.hypot(p.x, p.y) for p in ring.points]
    assert len(r) > 60 and max(abs(x - 0.1) for x in r) < 1e-12
    cyl = by[("obstacles", 0)]
    assert cyl.type == Marker.CYLINDER and cyl.scale.x == cyl.scale.y == pytest.approx(0.4)
    assert (cyl.pose.position.x, cyl.pose.position.y) == (1.2, 0.0)
    assert "0.2 m" in by[("obstacle_labels", 0)].text
    line = by[("side_lines", 0)]
    assert all(abs(p.y) < 1e-12 for p in line.points)  # the x axis: through C and O


def test_patched_robot_markers_equal_freshly_built_ones():
    """The serialized template the agent publishes decodes to the markers robot_markers builds."""
    from builtin_interfaces.msg import Time
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from formation_ros.nodes.visualization import Visualizer, robot_markers

    class FakeNode:
        pass

    vis = Visualizer(FakeNode(), "robot_2")
    vis.frame, vis.scale = "odom", 0.05
    tmpl = vis._markers_template([-1.0])
    for pose in ((1.0, 2.0, 0.3), (-0.5, 0.25, -2.0)):
        x, y, th = pose
        q = (x + 0.05 * math.cos(th), y + 0.05 * math.sin(th))
        data = tmpl.render((q[0], q[1], x, y, x + 3.0 * 0.05 * math.cos(th), y + 3.0 * 0.05 * math.sin(th), q[0], q[1] + 2.0 * 0.05),
                           7, 250)
        got = deserialize_message(data, MarkerArray)
        want = robot_markers("robot_2", pose, q, [-1.0], "odom", Time(sec=7, nanosec=250), 0.05)
        assert got == deserialize_message(serialize_message(want), MarkerArray)  # (colours are float32)
        assert got.markers[2].text == "robot_2 s=-1" and got.markers[0].ns == "robot_2"


@pytest.mark.parametrize("frame", ["odom", "map", "world", "a_longer_frame_name"])
def test_trail_bytes_decode_to_the_path(frame):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path
    from rclpy.serialization import deserialize_message

    from formation_ros.nodes.visualization import _PathBytes

    pb = _PathBytes(frame, 3)
    for k in range(5):
        pb.add(k, 10 * k, 0.5 * k, -0.25 * k)
    out = pb.serialized(9, 11)
    got = deserialize_message(out, Path) if isinstance(out, bytes) else out
    want = Path()
    want.header.frame_id, want.header.stamp.sec, want.header.stamp.nanosec = frame, 9, 11
    for k in range(2, 5):
        p = PoseStamped()
        p.header.frame_id, p.header.stamp.sec, p.header.stamp.nanosec = frame, k, 10 * k
        p.pose.position.x, p.pose.position.y, p.pose.orientation.w = 0.5 * k, -0.25 * k, 1.0
        want.poses.append(p)
    assert got == want
    assert pb.fallback == (frame not in ("odom", "world"))  # the fast path where poses stay 8-aligned


# -- an agent, checked by a subscriber ---------------------------------------------------------

def view_agent(ros, **extra):
    from formation_ros.nodes.agent import AgentNode

    values = dict(AGENT_PARAMS, mode="lockstep", visualize=True, visualization_rate=50.0, trail_length=5,
                  trail_spacing=0.01, diagnostics_rate=50.0)
    values.update(extra)
    return ros.add(AgentNode(context=ros.context, namespace="/robot_1", parameter_overrides=params(**values)))


def test_agent_publishes_scene_markers_trail_and_distances(ros):
    from nav_msgs.msg import Odometry, Path
    from std_msgs.msg import Float64
    from visualization_msgs.msg import MarkerArray

    from formation_ros.nodes.interfaces import LATCHED_QOS, MARKER_QOS, QOS

    agent = view_agent(ros, v_max=10.0)  # the robot below drives at 5 m/s: within its limits
    probe = ros.probe()
    odom = probe.create_publisher(Odometry, "/robot_1/odom", QOS)
    got = {"markers": [], "trail": [], "target": [], "clearance": []}
    probe.create_subscription(MarkerArray, "/formation/markers", got["markers"].append, MARKER_QOS)
    probe.create_subscription(Path, "/robot_1/trail", got["trail"].append, MARKER_QOS)
    probe.create_subscription(Float64, "/robot_1/target_distance", lambda m: got["target"].append(m.data), MARKER_QOS)
    probe.create_subscription(Float64, "/robot_1/obstacle_clearance", lambda m: got["clearance"].append(m.data),
                              MARKER_QOS)
    ex = ros.executor
    wait_for(ex, lambda: odom.get_subscription_count() and all(
        probe.count_publishers(t) for t in ("/formation/markers", "/robot_1/trail", "/robot_1/target_distance")),
        what="the agent's publishers")
    # a robot driving along y = 0.5 towards the target, one step of 20 ms (50 Hz) each
    poses = [(2.0 - 0.1 * k, 0.5, math.pi) for k in range(8)]
    for k, pose in enumerate(poses):
        odom.publish(odom_msg(*pose, stamp_ns=k * 20_000_000))
        wait_for(ex, lambda k=k: len(got["markers"]) > k and len(got["target"]) > k, what=f"markers of step {k}")
    # the scene, asked for after it was sent: latched
    scene = []
    late = ros.probe("late")
    late.create_subscription(MarkerArray, "/formation/scene", scene.append, LATCHED_QOS)
    wait_for(ex, lambda: scene, what="the latched scene for a late subscriber")
    ns = {(m.ns, m.id) for m in scene[0].markers}
    assert {("target", 0), ("target_circle", 0), ("obstacles", 0), ("side_lines", 0)} <= ns
    # the robot's markers, in the odometry frame, at the last pose
    last = got["markers"][-1].markers
    x, y, th = poses[-1]
    q = (x + 0.05 * math.cos(th), y + 0.05 * math.sin(th))
    assert [m.ns for m in last] == ["robot_1"] * 3 and all(m.header.frame_id == "odom" for m in last)
    assert (last[0].pose.position.x, last[0].pose.position.y) == pytest.approx(q)
    assert (last[1].points[0].x, last[1].points[0].y) == pytest.approx((x, y))
    assert last[1].points[1].x < x  # heading pi: the arrow points to -x
    sign = side_sign(np.array([[2.0 - 0.05, 0.5]]), LAW.target, LAW.obstacle_centers)[0]
    assert last[2].text == f"robot_1 {side_label(sign)}" == "robot_1 s=+1"
    assert last[0].header.stamp.nanosec == 7 * 20_000_000
    # the trail: bounded to trail_length, oldest dropped, control points
    wait_for(ex, lambda: got["trail"] and len(got["trail"][-1].poses) == 5, what="a full trail")
    xs = [p.pose.position.x for p in got["trail"][-1].poses]
    assert xs == pytest.approx([px - 0.05 for px, _, _ in poses[-5:]])
    assert got["target"][-1] == pytest.approx(math.hypot(*q))
    assert got["clearance"][-1] == pytest.approx(math.hypot(q[0] - 1.2, q[1]) - 0.2)
    assert agent.visual.published == len(got["markers"])


def test_visualization_is_off_by_default_and_follows_the_rate(ros):
    from formation_ros.nodes.agent import AgentNode
    from nav_msgs.msg import Odometry
    from visualization_msgs.msg import MarkerArray

    from formation_ros.nodes.interfaces import MARKER_QOS, QOS

    off = ros.add(AgentNode(context=ros.context, namespace="/robot_2", parameter_overrides=params(**AGENT_PARAMS)))
    assert not off.visual.enabled and off.visual.publishers() == []
    assert not ros.probe("g").get_publishers_info_by_topic("/formation/markers")
    agent = view_agent(ros, visualization_rate=10.0)  # every 5th step at 50 Hz
    probe = ros.probe()
    odom = probe.create_publisher(Odometry, "/robot_1/odom", QOS)
    markers = []
    probe.create_subscription(MarkerArray, "/formation/markers", markers.append, MARKER_QOS)
    ex = ros.executor
    wait_for(ex, lambda: odom.get_subscription_count() and probe.count_publishers("/formation/markers"),
             what="matching")
    wait_for(ex, lambda: agent.get_publishers_info_by_topic("/robot_1/odom") and
             agent.visual._pubs["markers"].get_subscription_count(), what="both sides matched")
    for k in range(11):
        odom.publish(odom_msg(2.0 - 0.02 * k, 0.5, math.pi, stamp_ns=k * 20_000_000))
        wait_for(ex, lambda k=k: agent.commands_sent == k + 1, what=f"the command of step {k}")
    wait_for(ex, lambda: len(markers) == 3, what="steps 0, 5 and 10 shown")
    assert [m.markers[0].header.stamp.nanosec for m in markers] == [0, 100_000_000, 200_000_000]


def test_diagnostics_report_ok_stale_and_stopped(ros):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
    from nav_msgs.msg import Odometry

    from formation_ros.nodes.interfaces import DIAGNOSTICS_QOS, QOS

    view_agent(ros, mode="realtime", visualize=False, diagnostics_rate=10.0, odom_timeout=0.4, control_rate=20.0)
    probe = ros.probe()
    odom = probe.create_publisher(Odometry, "/robot_1/odom", QOS)
    reports = []
    probe.create_subscription(DiagnosticArray, "/diagnostics", lambda m: reports.extend(m.status), DIAGNOSTICS_QOS)
    ex = ros.executor
    wait_for(ex, lambda: any(s.message == "waiting for odometry" for s in reports),
             what="a report before any odometry")
    first = next(s for s in reports if s.message == "waiting for odometry")
    assert first.level == DiagnosticStatus.WARN and first.name == "robot_1: formation agent"
    assert first.hardware_id == "robot_1"
    feeding = {"on": True}
    # stamped now: a real-time agent ignores poses older than odom_timeout
    probe.create_timer(0.05, lambda: feeding["on"] and odom.publish(
        odom_msg(2.0, 0.5, math.pi, stamp_ns=probe.get_clock().now().nanoseconds)))
    wait_for(ex, lambda: reports[-1].level == DiagnosticStatus.OK, what="OK once odometry flows")
    values = {kv.key: kv.value for kv in reports[-1].values}
    assert float(values["odometry age [s]"]) < 0.2 and values["side 0"] == "+1"
    assert float(values["|u| [m/s]"]) > 1.0 and values["saturation"].startswith("u_max")
    assert float(values["e [m^2]"]) == pytest.approx((2.0 - 0.05) ** 2 + 0.25 - 0.01, rel=1e-5)
    feeding["on"] = False
    n = len(reports)
    wait_for(ex, lambda: any("stale" in s.message and s.level == DiagnosticStatus.WARN for s in reports[n:]),
             what="WARN: stale odometry")
    wait_for(ex, lambda: reports[-1].level == DiagnosticStatus.ERROR and "stopped" in reports[-1].message,
             what="ERROR: stopped")


def test_views_start_again_when_time_goes_back(ros):
    """A second run (stamps from 0 again) is shown from its first step, not 25 s later."""
    from nav_msgs.msg import Odometry
    from visualization_msgs.msg import MarkerArray

    from formation_ros.nodes.interfaces import MARKER_QOS, QOS

    from rosgraph_msgs.msg import Clock

    from formation_ros.nodes.interfaces import CLOCK_QOS, ns_stamp

    agent = view_agent(ros, visualization_rate=10.0, use_sim_time=True)
    probe = ros.probe()
    odom = probe.create_publisher(Odometry, "/robot_1/odom", QOS)
    clock = probe.create_publisher(Clock, "/clock", CLOCK_QOS)
    markers = []
    probe.create_subscription(MarkerArray, "/formation/markers", markers.append, MARKER_QOS)
    ex = ros.executor
    wait_for(ex, lambda: agent.get_publishers_info_by_topic("/robot_1/odom") and clock.get_subscription_count()
             and agent.visual._pubs["markers"].get_subscription_count(), what="both sides matched")
    for k, stamp in enumerate([0, 20_000_000, 25_000_000_000, 0, 20_000_000]):
        # simulated time goes back with the stamps (a new lock-step run): the agent takes them
        wait_for(ex, lambda stamp=stamp: (clock.publish(Clock(clock=ns_stamp(stamp))) or True)
                 and agent.get_clock().now().nanoseconds == stamp, what=f"the clock at {stamp} ns")
        odom.publish(odom_msg(2.0 - 0.01 * k, 0.5, math.pi, stamp_ns=stamp))
        wait_for(ex, lambda k=k: agent.commands_sent == k + 1, what=f"command {k}")
    wait_for(ex, lambda: len(markers) == 3, what="markers at 0 s, 25 s, and 0 s again")
    assert [m.markers[0].header.stamp.sec for m in markers] == [0, 25, 0]
