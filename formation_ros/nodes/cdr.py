"""The few ROS 2 messages the control loop sends and reads, written and read straight as
CDR bytes (XCDR1, the encapsulation rmw_fastrtps and every ROS 2 rmw use): no message
object is built or converted on the loop's path.

rclpy's ``Publisher.publish`` takes the serialized bytes as well as a message
(``publish_raw``), and a subscription created with ``raw=True`` hands its callback the
bytes.  Building, converting and serialising a nav_msgs/Odometry cost ~16 us per publish
on this machine, its bytes ~2.5 us; reading its pose from the bytes ~3 us against ~50 us
for deserialising the message (README, "Benchmarks").  What rclpy decodes from every
writer's bytes is the message meant (a Twist, which has no padding, is byte for byte
rclpy's; the others differ only in their padding, which rclpy leaves uninitialised and
these write as zeros), and every reader reads rclpy's bytes as the message holds them
(test/test_cdr.py, test/test_neighbours.py).

Offsets in CDR count from the end of the 4-byte encapsulation header; a string is its
length (with the terminating NUL) as uint32, then its bytes and the NUL; doubles are
aligned to 8.  The writers write little endian (what ``serialize_message`` writes
here); the readers read either byte order.  A pose whose position is not finite, or
whose orientation is no rotation (:func:`~formation_ros.core.plausible.planar_yaw`: not
finite, or a norm more than 10 % off 1), is read as ``None``.  Pure Python (``struct``):
no ROS import.
"""
from __future__ import annotations

import math
import struct
from functools import lru_cache

from ..core.stamps import NS
from ..core.plausible import planar_yaw

__all__ = ["odometry_bytes", "pose_stamped_bytes", "twist_bytes", "twist_stamped_bytes",
           "odometry_pose_cdr", "odometry_cdr", "pose_stamped_cdr", "pose_stamped_pose_cdr",
           "twist_stamped_cdr", "twist_command_cdr"]

_LE = b"\x00\x01\x00\x00"  # encapsulation: CDR, little endian


def _align(off: int, k: int) -> int:
    return (off + k - 1) & ~(k - 1)


def _pose(x: float, y: float, qx: float, qy: float, qz: float, qw: float):
    """``(x, y, yaw)``, or ``None`` (see the module docstring)."""
    th = planar_yaw(qx, qy, qz, qw)
    return None if th is None or not (math.isfinite(x) and math.isfinite(y)) else (x, y, th)


# -- writing ------------------------------------------------------------------------------

def _cdr_string(text: str) -> bytes:
    return text.encode("utf-8") + b"\0"


def _string_fmt(n: int, off: int) -> tuple[str, int]:
    """The format of a string of ``n`` bytes (its NUL included) at ``off``: its alignment
    padding, length and bytes; and the offset after it."""
    start = _align(off, 4)
    return f"{start - off}xI{n}s", start + 4 + n


@lru_cache(maxsize=4096)  # one per frame name: a frame per robot, bounded
def _stamped(frame: str, tail: str) -> tuple[struct.Struct, bytes]:
    """Header (stamp, ``frame``), padding to 8, then ``tail``: the Struct and the frame's bytes."""
    f = _cdr_string(frame)
    s, off = _string_fmt(len(f), 8)
    return struct.Struct(f"<4siI{s}{_align(off, 8) - off}x{tail}"), f


@lru_cache(maxsize=4096)
def _odometry(frame: str, child: str) -> tuple[struct.Struct, bytes, bytes]:
    f, c = _cdr_string(frame), _cdr_string(child)
    s1, off = _string_fmt(len(f), 8)
    s2, off = _string_fmt(len(c), off)
    # pose (7 doubles), its covariance (36 zeros), twist (6), its covariance (36 zeros)
    return struct.Struct(f"<4siI{s1}{s2}{_align(off, 8) - off}x7d288x6d288x"), f, c


def pose_stamped_bytes(sec: int, nanosec: int, frame: str, x: float, y: float, qz: float, qw: float) -> bytes:
    """A geometry_msgs/PoseStamped at ``(x, y, 0)``, rotated about z by the quaternion
    ``(0, 0, qz, qw)``."""
    st, f = _stamped(frame, "7d")
    return st.pack(_LE, sec, nanosec, len(f), f, x, y, 0.0, 0.0, 0.0, qz, qw)


def odometry_bytes(sec: int, nanosec: int, frame: str, child: str, x: float, y: float, qz: float, qw: float,
                   v: float, w: float) -> bytes:
    """A nav_msgs/Odometry of a planar robot: pose ``(x, y)``, yaw quaternion ``(0, 0, qz,
    qw)``, twist ``linear.x = v``, ``angular.z = w``, covariances zero."""
    st, f, c = _odometry(frame, child)
    return st.pack(_LE, sec, nanosec, len(f), f, len(c), c, x, y, 0.0, 0.0, 0.0, qz, qw, v, 0.0, 0.0, 0.0, 0.0, w)


_TWIST = struct.Struct("<4s6d")


def twist_bytes(v: float, w: float) -> bytes:
    """A geometry_msgs/Twist with ``linear.x = v``, ``angular.z = w``."""
    return _TWIST.pack(_LE, v, 0.0, 0.0, 0.0, 0.0, w)


def twist_stamped_bytes(sec: int, nanosec: int, frame: str, v: float, w: float) -> bytes:
    """A geometry_msgs/TwistStamped with ``linear.x = v``, ``angular.z = w``."""
    st, f = _stamped(frame, "6d")
    return st.pack(_LE, sec, nanosec, len(f), f, v, 0.0, 0.0, 0.0, 0.0, w)


# -- reading ------------------------------------------------------------------------------

def _header(data: bytes) -> tuple[str, int, int]:
    """``(byte order, stamp_ns, offset after the header)`` of a stamped CDR message."""
    order = "<" if data[1] & 1 else ">"  # encapsulation 0x0001: CDR little endian
    sec, nsec, n = struct.unpack_from(order + "iII", data, 4)
    return order, sec * NS + nsec, 12 + n


def _string(data: bytes, order: str, off: int) -> tuple[str, int]:
    """A CDR string at ``off``: ``(text, offset after)``."""
    off = _align(off, 4)
    (n,) = struct.unpack_from(order + "I", data, 4 + off)
    if n > len(data):
        raise struct.error("string longer than the message")
    text = bytes(data[4 + off + 4:4 + off + 4 + max(n - 1, 0)]).decode("utf-8", "replace")
    return text, off + 4 + n


def odometry_pose_cdr(data: bytes):
    """``(stamp_ns, (x, y, theta))`` of a serialized nav_msgs/Odometry, or ``None`` for a
    pose that is not one (see the module docstring)."""
    order, stamp, off = _header(data)
    off = _align(off, 4)
    (n,) = struct.unpack_from(order + "I", data, 4 + off)  # child_frame_id
    off = _align(off + 4 + n, 8)
    x, y, _, qx, qy, qz, qw = struct.unpack_from(order + "7d", data, 4 + off)
    pose = _pose(x, y, qx, qy, qz, qw)
    return None if pose is None else (stamp, pose)


def odometry_cdr(data: bytes):
    """What an agent reads of its own serialized nav_msgs/Odometry: ``(sec, nanosec,
    frame_id, child_frame_id, (x, y, theta))``, the pose ``None`` when it is not one;
    raises ``struct.error`` on bytes too short for the message."""
    order = "<" if data[1] & 1 else ">"
    sec, nsec = struct.unpack_from(order + "iI", data, 4)
    frame, off = _string(data, order, 8)
    child, off = _string(data, order, off)
    x, y, _, qx, qy, qz, qw = struct.unpack_from(order + "7d", data, 4 + _align(off, 8))
    return sec, nsec, frame, child, _pose(x, y, qx, qy, qz, qw)


def pose_stamped_cdr(data: bytes):
    """``(stamp_ns, (x, y))`` of a serialized geometry_msgs/PoseStamped, or ``None``."""
    got = pose_stamped_pose_cdr(data)
    return None if got is None else (got[0], got[1][:2])


def pose_stamped_pose_cdr(data: bytes):
    """``(stamp_ns, (x, y, theta))`` of a serialized geometry_msgs/PoseStamped, or ``None``
    for a pose that is not one."""
    order, stamp, off = _header(data)
    x, y, _, qx, qy, qz, qw = struct.unpack_from(order + "7d", data, 4 + _align(off, 8))
    pose = _pose(x, y, qx, qy, qz, qw)
    return None if pose is None else (stamp, pose)


def twist_stamped_cdr(data: bytes):
    """``(stamp_ns, (vx, vy))`` of a serialized geometry_msgs/TwistStamped (its linear part),
    or ``None``."""
    order, stamp, off = _header(data)
    vx, vy = struct.unpack_from(order + "2d", data, 4 + _align(off, 8))
    if not (math.isfinite(vx) and math.isfinite(vy)):
        return None
    return stamp, (vx, vy)


def twist_command_cdr(data: bytes, stamped: bool):
    """``(v, w)`` (``linear.x``, ``angular.z``) of a serialized geometry_msgs/Twist or, with
    ``stamped``, TwistStamped; ``None`` when any of its six fields is not finite; raises
    ``struct.error`` on bytes too short for the message."""
    order = "<" if data[1] & 1 else ">"
    off = 0
    if stamped:
        _, off = _string(data, order, 8)
        off = _align(off, 8)
    vals = struct.unpack_from(order + "6d", data, 4 + off)
    if not all(map(math.isfinite, vals)):
        return None
    return vals[0], vals[5]
