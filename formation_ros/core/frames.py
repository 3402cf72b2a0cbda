"""Planar frames: a robot's pose in the world from a pose in another frame (its odometry's
``odom``, which starts at (0, 0, 0) wherever the robot boots).  No ROS import.

A planar transform is a pose ``(x, y, theta)`` (m, m, rad): the pose of frame B's origin
in frame A.  :func:`compose` ``(a_from_b, pose_in_b)`` is ``pose_in_a``.
"""
from __future__ import annotations

import math

__all__ = ["IDENTITY", "compose", "inverse", "is_identity"]

IDENTITY = (0.0, 0.0, 0.0)


def is_identity(t) -> bool:
    return tuple(float(v) for v in t) == IDENTITY


def compose(a_from_b, pose_in_b) -> tuple[float, float, float]:
    """``pose_in_b`` seen from frame A, ``a_from_b`` being the pose of B's origin in A.

    The identity returns ``pose_in_b`` unchanged (bit for bit), so an agent whose
    odometry is already in the world frame computes exactly what it did without frames."""
    if is_identity(a_from_b):
        return tuple(pose_in_b)
    ox, oy, oth = a_from_b
    x, y, th = pose_in_b
    c, s = math.cos(oth), math.sin(oth)
    return ox + c * x - s * y, oy + s * x + c * y, math.atan2(math.sin(oth + th), math.cos(oth + th))


def inverse(a_from_b) -> tuple[float, float, float]:
    """``b_from_a``: the pose of A's origin in B."""
    ox, oy, oth = a_from_b
    c, s = math.cos(oth), math.sin(oth)
    return -c * ox - s * oy, s * ox - c * oy, math.atan2(math.sin(-oth), math.cos(-oth))
