"""What an agent shows while it runs, for RViz and Foxglove, all in its odometry frame
(``odom``, the world): the messages are built here, the geometry is
:mod:`formation_ros.core.visual`.

- ``/formation/scene`` (visualization_msgs/MarkerArray, latched: reliable, transient
  local, depth 1, so a viewer started later still gets it): the target (a sphere), the
  circle of radius l around it (a line strip), each obstacle as a cylinder of its radius
  r (the inflated radius the law avoids) with a label, and the paper's line L through C
  and each obstacle centre (a robot keeps the side of it where it started).  Every agent
  publishes the same markers (same namespaces and ids): any one of them is enough.
- ``/formation/markers`` (MarkerArray, namespace = the robot's name): the control point
  q (sphere), the robot's position and heading (arrow), and a label with its name and
  side sign ``s=+1`` / ``s=-1`` per obstacle.
- ``/<r>/trail`` (nav_msgs/Path): the last ``trail_length`` control points, one per
  period once the control point moved ``trail_spacing`` metres.
- ``/<r>/target_distance`` and ``/<r>/obstacle_clearance`` (std_msgs/Float64):
  ``|q - C|`` and ``min_j |q - O_j| - r_j`` (m), the paper's Figs. 5 and 4, for plots.

Published at ``visualization_rate`` Hz of the odometry stamps (simulated time in
lock-step), from the odometry callback, after the command; the trail when it grew.  The
robot markers and the trail are kept serialized and patched (:class:`_Template`,
:class:`_PathBytes`), so that showing a run costs the control loop little (measured by
``benchmarks/bench_dds.py``).
"""
from __future__ import annotations

import math
from collections import deque

from geometry_msgs.msg import Point, PoseStamped
from nav_msgs.msg import Path
from std_msgs.msg import ColorRGBA, Float64
from visualization_msgs.msg import Marker, MarkerArray

from ..core.law import LawParams
from ..core.stamps import StampGrid, seconds_ns
from ..core.visual import (
    Trail, circle_points, robot_colour, side_label, side_line,
)
from .interfaces import (
    LATCHED_QOS, MARKER_QOS, MARKERS_TOPIC, SCENE_TOPIC, clearance_topic, ns_stamp, quiet_events,
    target_distance_topic, trail_topic,
)

__all__ = ["scene_markers", "robot_markers", "Visualizer"]

TARGET_COLOUR = (0.10, 0.55, 0.10)
OBSTACLE_COLOUR = (0.35, 0.35, 0.35)


def _colour(rgb, a: float = 1.0) -> ColorRGBA:
    return ColorRGBA(r=float(rgb[0]), g=float(rgb[1]), b=float(rgb[2]), a=float(a))


def _marker(frame: str, stamp, ns: str, mid: int, kind: int, rgb, alpha: float = 1.0) -> Marker:
    m = Marker()
    m.header.frame_id = frame
    m.header.stamp.sec, m.header.stamp.nanosec = stamp.sec, stamp.nanosec  # its own copy
    m.ns, m.id, m.type, m.action = ns, mid, kind, Marker.ADD
    m.pose.orientation.w = 1.0
    m.color = _colour(rgb, alpha)
    return m


def _points(xy, z: float = 0.0) -> list[Point]:
    return [Point(x=float(x), y=float(y), z=z) for x, y in xy]


def scene_markers(law: LawParams, frame: str = "odom", stamp=None, scale: float = 0.05) -> MarkerArray:
    """The static part: target, target circle, obstacles (cylinders of radius r, labels)
    and the line through C and each obstacle centre."""
    stamp = stamp if stamp is not None else ns_stamp(0)
    out = MarkerArray()
    t = _marker(frame, stamp, "target", 0, Marker.SPHERE, TARGET_COLOUR)
    t.pose.position.x, t.pose.position.y = float(law.target[0]), float(law.target[1])
    t.scale.x = t.scale.y = t.scale.z = scale
    out.markers.append(t)
    ring = _marker(frame, stamp, "target_circle", 0, Marker.LINE_STRIP, TARGET_COLOUR)
    ring.scale.x = 0.2 * scale  # line width
    ring.points = _points(circle_points(law.target, law.circle_radius))
    out.markers.append(ring)
    extent = 2.0 * max([law.circle_radius, *law.obstacle_radii.tolist()])
    for j, ((ox, oy), r) in enumerate(zip(law.obstacle_centers.tolist(), law.obstacle_radii.tolist())):
        height = max(scale, 0.5 * r)
        c = _marker(frame, stamp, "obstacles", j, Marker.CYLINDER, OBSTACLE_COLOUR, 0.6)
        c.pose.position.x, c.pose.position.y, c.pose.position.z = ox, oy, 0.5 * height
        c.scale.x = c.scale.y = max(2.0 * r, 1e-3)
        c.scale.z = height
        out.markers.append(c)
        label = _marker(frame, stamp, "obstacle_labels", j, Marker.TEXT_VIEW_FACING, OBSTACLE_COLOUR)
        label.pose.position.x, label.pose.position.y, label.pose.position.z = ox, oy + r + 2 * scale, height
        label.scale.z = 1.5 * scale
        label.text = f"obstacle {j} (r = {r:g} m)"
        out.markers.append(label)
        line = _marker(frame, stamp, "side_lines", j, Marker.LINE_STRIP, OBSTACLE_COLOUR, 0.5)
        line.scale.x = 0.1 * scale
        line.points = _points(side_line(law, j, extent))
        out.markers.append(line)
    return out


def robot_markers(name: str, pose, q, sign, frame: str = "odom", stamp=None, scale: float = 0.05,
                  into: MarkerArray | None = None) -> MarkerArray:
    """One robot's markers (namespace ``name``): id 0 its control point ``q``, id 1 an arrow
    from its position along its heading, id 2 a label ``name s=+1``.  ``into``: a
    MarkerArray made by an earlier call, updated in place (cheaper)."""
    stamp = stamp if stamp is not None else ns_stamp(0)
    x, y, th = (float(v) for v in pose)
    if into is None:
        rgb = robot_colour(name)
        into = MarkerArray()
        s = _marker(frame, stamp, name, 0, Marker.SPHERE, rgb)
        s.scale.x = s.scale.y = s.scale.z = scale
        a = _marker(frame, stamp, name, 1, Marker.ARROW, rgb)
        a.scale.x, a.scale.y, a.scale.z = 0.3 * scale, 0.6 * scale, 0.9 * scale  # shaft, head, head length
        a.points = [Point(), Point()]
        txt = _marker(frame, stamp, name, 2, Marker.TEXT_VIEW_FACING, rgb)
        txt.scale.z = 1.2 * scale
        into.markers = [s, a, txt]
    s, a, txt = into.markers
    for m in (s, a, txt):
        m.header.frame_id = frame
        m.header.stamp.sec, m.header.stamp.nanosec = stamp.sec, stamp.nanosec
    s.pose.position.x, s.pose.position.y = float(q[0]), float(q[1])
    a.points[0].x, a.points[0].y = x, y
    a.points[1].x, a.points[1].y = x + 3.0 * scale * math.cos(th), y + 3.0 * scale * math.sin(th)
    txt.pose.position.x, txt.pose.position.y, txt.pose.position.z = float(q[0]), float(q[1]) + 2.0 * scale, scale
    txt.text = f"{name} {side_label(sign)}".strip()
    return into


class _Template:
    """A message serialized once; later only some numbers change, so they are packed into
    a copy of those bytes at their offsets (found by serialising sentinel values) instead
    of serialising the whole message again (a MarkerArray takes ~60 us to serialise, a
    patch ~5 us).  ``doubles``: setters of float64 fields; ``stamps``: setters of
    ``builtin_interfaces/Time`` fields (all given the same stamp)."""

    def __init__(self, msg, doubles, stamps):
        import struct

        from rclpy.serialization import serialize_message

        sentinels = [712345.25 + 1.5 * i for i in range(len(doubles))]
        for set_, v in zip(doubles, sentinels):
            set_(v)
        stamp_sentinels = [(0x7A7A0000 + i, 0x3B3B0000 + i) for i in range(len(stamps))]
        for set_, v in zip(stamps, stamp_sentinels):
            set_(*v)
        data = serialize_message(msg)
        self.order = "<" if data[1] & 1 else ">"  # CDR encapsulation: little or big endian

        def where(packed: bytes) -> int:
            i = data.find(packed)
            if i < 0 or data.find(packed, i + 1) >= 0:
                raise RuntimeError("serialized template: a sentinel is missing or repeated")  # pragma: no cover
            return i

        self.double_at = [where(struct.pack(self.order + "d", v)) for v in sentinels]
        self.stamp_at = [where(struct.pack(self.order + "iI", *v)) for v in stamp_sentinels]
        self.buf = bytearray(data)
        self._pack = struct.pack_into

    def render(self, values, sec: int, nanosec: int) -> bytes:
        buf, pack, d, st = self.buf, self._pack, self.order + "d", self.order + "iI"
        for off, v in zip(self.double_at, values):
            pack(d, buf, off, v)
        for off in self.stamp_at:
            pack(st, buf, off, sec, nanosec)
        return bytes(buf)


class _PathBytes:
    """A nav_msgs/Path that grows by one pose at a time, kept serialized: each pose is
    encoded once and the message is their concatenation behind the header.  That holds
    when every pose starts 8-byte aligned (the frame name decides it: ``odom`` does);
    otherwise (``fallback``) the Path message is serialised whole by rclpy."""

    def __init__(self, frame: str, length: int):
        import struct

        self.frame, self.length = frame, length
        self.poses: deque[bytes] = deque(maxlen=length)
        name = frame.encode() + b"\0"
        self._struct = struct
        # payload offsets: header = stamp (8) + frame string (4 + len); count aligned to 4
        count_at = (8 + 4 + len(name) + 3) // 4 * 4
        pose_frame = (8 + 4 + len(name) + 7) // 8 * 8  # a pose's frame string, padded to 8
        self.fallback = (count_at + 4) % 8 != 0  # where the first pose starts
        self._name = name
        self._head_pad = b"\0" * (count_at - 12 - len(name))
        self._pose_pad = b"\0" * (pose_frame - 12 - len(name))
        self.msg = Path() if self.fallback else None
        if self.msg is not None:
            self.msg.header.frame_id = frame

    def add(self, sec: int, nanosec: int, x: float, y: float) -> None:
        if self.fallback:
            p = PoseStamped()
            p.header.frame_id = self.frame
            p.header.stamp.sec, p.header.stamp.nanosec = sec, nanosec
            p.pose.position.x, p.pose.position.y = x, y
            p.pose.orientation.w = 1.0
            self.msg.poses.append(p)
            if len(self.msg.poses) > self.length:
                del self.msg.poses[0]
            return
        pk = self._struct.pack
        self.poses.append(pk("<iII", sec, nanosec, len(self._name)) + self._name + self._pose_pad
                          + pk("<7d", x, y, 0.0, 0.0, 0.0, 0.0, 1.0))

    def serialized(self, sec: int, nanosec: int):
        """The Path stamped ``(sec, nanosec)``: CDR bytes (or the message, ``fallback``)."""
        if self.fallback:
            self.msg.header.stamp.sec, self.msg.header.stamp.nanosec = sec, nanosec
            return self.msg
        pk = self._struct.pack
        return (b"\x00\x01\x00\x00" + pk("<iII", sec, nanosec, len(self._name)) + self._name + self._head_pad
                + pk("<I", len(self.poses)) + b"".join(self.poses))


class Visualizer:
    """The visualisation publishers of one agent (robot ``name``) on ``node``.

    :meth:`configure` with the agent's validated values (and again after a live change);
    :meth:`on_odometry` from the odometry callback: every ``1 / visualization_rate`` s of
    odometry stamps it adds a trail point (when the control point moved ``trail_spacing``)
    and publishes the robot's markers, its trail (when it grew) and its distances."""

    def __init__(self, node, name: str):
        self.node, self.name = node, name
        self.enabled = False
        self._pubs = None
        self._template = None
        self._template_sign = None
        self._grid = StampGrid()
        self.published = 0  # marker arrays sent (tests, benchmarks)

    def configure(self, values: dict, law: LawParams, frame: str = "odom") -> None:
        """(Re)apply ``visualize``, ``visualization_rate``, ``trail_length``,
        ``trail_spacing``, ``marker_scale`` and the law (the scene is sent again)."""
        self.enabled = bool(values["visualize"])
        self.law = law
        self._obstacles = [(float(o[0]), float(o[1]), float(r))
                           for o, r in zip(law.obstacle_centers, law.obstacle_radii)]
        self._target = (float(law.target[0]), float(law.target[1]))
        self._grid.period_ns = seconds_ns(1.0 / values["visualization_rate"])
        self.scale = values["marker_scale"]
        shape = (values["trail_length"], values["trail_spacing"], frame)
        if getattr(self, "_trail_shape", None) != shape:  # a gain change keeps the trail
            self._trail_shape = shape
            self.trail = Trail(values["trail_length"], values["trail_spacing"])
            self._path = _PathBytes(frame, values["trail_length"])
            self._path_changed = False
        self.frame = frame
        self._template = None  # the scale or the frame may have changed
        if not self.enabled:
            return
        node = self.node
        if self._pubs is None:
            def pub(cls, topic, qos):
                return node.create_publisher(cls, topic, qos, event_callbacks=quiet_events())

            self._pubs = {
                "scene": pub(MarkerArray, SCENE_TOPIC, LATCHED_QOS),
                "markers": pub(MarkerArray, MARKERS_TOPIC, MARKER_QOS),
                "trail": pub(Path, trail_topic(self.name), MARKER_QOS),
                "target": pub(Float64, target_distance_topic(self.name), MARKER_QOS),
                "clearance": pub(Float64, clearance_topic(self.name), MARKER_QOS),
            }
            self._target_msg, self._clearance_msg = Float64(), Float64()
        self._grid.restart()
        self._pubs["scene"].publish(scene_markers(law, frame, node.get_clock().now().to_msg(), self.scale))

    def restart(self) -> None:
        """Time went back (a new run, a replay): report at the next odometry."""
        self._grid.restart()

    def due_ns(self) -> float:
        """The odometry stamp (ns) from which the next call may publish: the caller may skip
        the calls before it (``inf`` when off)."""
        return self._grid.due_ns() if self.enabled else math.inf

    def publishers(self) -> list:
        return list(self._pubs.values()) if self._pubs else []

    def _markers_template(self, sign) -> _Template:
        msg = robot_markers(self.name, (0.0, 0.0, 0.0), (0.0, 0.0), sign, self.frame, None, self.scale)
        s, a, t = msg.markers
        p0, p1 = a.points

        def setter(obj, field):
            return lambda v: setattr(obj, field, v)

        def stamp_setter(m):
            def set_(sec, nsec):
                m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
            return set_

        doubles = [setter(s.pose.position, "x"), setter(s.pose.position, "y"), setter(p0, "x"), setter(p0, "y"),
                   setter(p1, "x"), setter(p1, "y"), setter(t.pose.position, "x"), setter(t.pose.position, "y")]
        return _Template(msg, doubles, [stamp_setter(m) for m in (s, a, t)])

    def on_odometry(self, stamp, stamp_ns: int, pose, sign) -> None:
        """A new odometry ``pose`` (x, y, theta) stamped ``stamp`` (``stamp_ns`` ns)."""
        if not self.enabled or not self._grid.take(stamp_ns):
            return
        law, pubs, scale = self.law, self._pubs, self.scale
        x, y, th = pose
        c, s = math.cos(th), math.sin(th)
        d = law.control_point_offset
        qx, qy = x + d * c, y + d * s
        sec, nanosec = stamp.sec, stamp.nanosec
        if self.trail.add(qx, qy):
            self._path.add(sec, nanosec, qx, qy)
            self._path_changed = True
        key = tuple(sign)
        if self._template is None or self._template_sign != key:
            self._template, self._template_sign = self._markers_template(sign), key
        pubs["markers"].publish(self._template.render(
            (qx, qy, x, y, x + 3.0 * scale * c, y + 3.0 * scale * s, qx, qy + 2.0 * scale), sec, nanosec))
        self.published += 1
        if self._path_changed:
            self._path_changed = False
            pubs["trail"].publish(self._path.serialized(sec, nanosec))
        # target_distance and obstacle_clearance of core.visual, in plain floats
        self._target_msg.data = math.hypot(qx - self._target[0], qy - self._target[1])
        pubs["target"].publish(self._target_msg)
        if self._obstacles:
            self._clearance_msg.data = min(math.hypot(qx - ox, qy - oy) - r for ox, oy, r in self._obstacles)
            pubs["clearance"].publish(self._clearance_msg)
