"""The control loop's messages written and read as CDR bytes (formation_ros.nodes.cdr)
against rclpy's own serialisation: what rclpy decodes from our bytes is the message we
meant, and what we read from rclpy's bytes is what the message holds."""
import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message

from formation_ros.nodes import cdr


def _frames(rng, k):
    """Frame names of every length mod 8 (each pads differently), some not ASCII."""
    return ("f" * int(rng.integers(0, 17)) + ("é" if k % 5 == 0 else ""),
            "c/" * int(rng.integers(0, 9)) + ("ü" if k % 7 == 0 else ""))


def _stamp(rng):
    return int(rng.integers(-2**31, 2**31)), int(rng.integers(0, 10**9))


def test_written_messages_decode_in_rclpy_to_the_message_meant():
    rng = np.random.default_rng(5)
    for k in range(400):
        frame, child = _frames(rng, k)
        sec, nsec = _stamp(rng)
        x, y, v, w = rng.uniform(-1e4, 1e4, 4)
        th = rng.uniform(-math.pi, math.pi)
        qz, qw = math.sin(th / 2), math.cos(th / 2)

        m = Odometry()
        m.header.stamp.sec, m.header.stamp.nanosec, m.header.frame_id, m.child_frame_id = sec, nsec, frame, child
        p = m.pose.pose
        p.position.x, p.position.y, p.orientation.z, p.orientation.w = x, y, qz, qw
        m.twist.twist.linear.x, m.twist.twist.angular.z = v, w
        ours = cdr.odometry_bytes(sec, nsec, frame, child, x, y, qz, qw, v, w)
        assert deserialize_message(ours, Odometry) == m
        assert len(ours) == len(serialize_message(m))

        ps = PoseStamped()
        ps.header.stamp.sec, ps.header.stamp.nanosec, ps.header.frame_id = sec, nsec, frame
        ps.pose.position.x, ps.pose.position.y, ps.pose.orientation.z, ps.pose.orientation.w = x, y, qz, qw
        ours = cdr.pose_stamped_bytes(sec, nsec, frame, x, y, qz, qw)
        assert deserialize_message(ours, PoseStamped) == ps
        assert len(ours) == len(serialize_message(ps))

        ts = TwistStamped()
        ts.header.stamp.sec, ts.header.stamp.nanosec, ts.header.frame_id = sec, nsec, frame
        ts.twist.linear.x, ts.twist.angular.z = v, w
        ours = cdr.twist_stamped_bytes(sec, nsec, frame, v, w)
        assert deserialize_message(ours, TwistStamped) == ts
        assert len(ours) == len(serialize_message(ts))

        t = Twist()
        t.linear.x, t.angular.z = v, w
        assert cdr.twist_bytes(v, w) == serialize_message(t)  # no padding in a Twist: byte for byte


def test_written_padding_is_zero():
    """rclpy leaves its alignment padding uninitialised; ours is zeros (a file of the same
    run is the same bytes)."""
    a = cdr.pose_stamped_bytes(1, 2, "ab", 1.0, 2.0, 0.0, 1.0)
    assert a[4 + 12 + 3:4 + 16] == b"\0"  # after "ab\0", up to the 8-aligned pose
    assert a == cdr.pose_stamped_bytes(1, 2, "ab", 1.0, 2.0, 0.0, 1.0)


def test_commands_read_from_rclpys_bytes():
    rng = np.random.default_rng(6)
    for k in range(200):
        v, w, other = rng.uniform(-10, 10, 3)
        t = Twist()
        t.linear.x, t.angular.z, t.linear.y = v, w, other
        assert cdr.twist_command_cdr(serialize_message(t), False) == (v, w)
        ts = TwistStamped()
        ts.header.frame_id = _frames(rng, k)[0]
        ts.header.stamp.sec, ts.header.stamp.nanosec = _stamp(rng)
        ts.twist.linear.x, ts.twist.angular.z = v, w
        assert cdr.twist_command_cdr(serialize_message(ts), True) == (v, w)
    for part, field in [(p, f) for p in ("linear", "angular") for f in "xyz"]:
        for bad in (math.nan, math.inf, -math.inf):
            t = Twist()
            setattr(getattr(t, part), field, bad)
            assert cdr.twist_command_cdr(serialize_message(t), False) is None, (part, field, bad)
            ts = TwistStamped()
            ts.header.frame_id = "base_link"
            setattr(getattr(ts.twist, part), field, bad)
            assert cdr.twist_command_cdr(serialize_message(ts), True) is None, (part, field, bad)
    data = serialize_message(TwistStamped())
    for cut in (0, 3, 10, 20, 40):
        with pytest.raises((struct.error, IndexError)):
            cdr.twist_command_cdr(data[:cut], True)
