"""The unicycle of eq. 1, integrated exactly, and pose conversions.  numpy only, no ROS.

Poses are ``(n, 3)`` arrays ``(rx, ry, theta)`` in metres and radians.
"""
from __future__ import annotations

import math

import numpy as np

from .plausible import planar_yaw

__all__ = ["integrate_arc", "integrate_period", "wrap_angle", "yaw_to_quaternion", "quaternion_to_yaw",
           "planar_pose"]


def integrate_arc(poses: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """Advance eq. 1 by ``dt`` seconds with ``(v, w)`` (m/s, rad/s) held constant.

    Exact along the circular arc: the robot moves the chord ``2 (v/w) sin(w dt/2)``
    in the direction ``theta + w dt/2``, written with ``sinc`` so that ``w -> 0`` (a
    straight line) needs no special case.  Returns a new ``(n, 3)`` array; ``theta``
    is not wrapped (it stays continuous).
    """
    a = w * dt
    half = poses[:, 2] + 0.5 * a
    chord = v * dt * np.sinc(a / (2.0 * np.pi))  # np.sinc(x) = sin(pi x)/(pi x)
    out = np.empty_like(poses, dtype=float)
    out[:, 0] = poses[:, 0] + chord * np.cos(half)
    out[:, 1] = poses[:, 1] + chord * np.sin(half)
    out[:, 2] = poses[:, 2] + a
    return out


def integrate_period(poses: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float, k: int) -> np.ndarray:
    """The poses after ``1, 2, ..., k`` steps of ``dt`` seconds with ``(v, w)`` held: ``(k, n, 3)``.

    Each sample is the exact arc from ``poses`` (not ``k`` chained arcs), in one
    vectorised call: what the headless simulation and the simulator node both use for
    one control period, so their trajectories agree to rounding.
    """
    t = dt * np.arange(1, k + 1)[:, None]  # (k, 1)
    a = w[None, :] * t
    half = poses[None, :, 2] + 0.5 * a
    chord = v[None, :] * t * np.sinc(a / (2.0 * np.pi))
    out = np.empty((k,) + poses.shape)
    out[..., 0] = poses[None, :, 0] + chord * np.cos(half)
    out[..., 1] = poses[None, :, 1] + chord * np.sin(half)
    out[..., 2] = poses[None, :, 2] + a
    return out


def wrap_angle(theta):
    """Wrap an angle (rad) to ``[-pi, pi)``."""
    return (np.asarray(theta) + np.pi) % (2.0 * np.pi) - np.pi


def yaw_to_quaternion(theta: float) -> tuple[float, float, float, float]:
    """Planar yaw (rad) to a unit quaternion ``(x, y, z, w)`` about +z."""
    return 0.0, 0.0, math.sin(0.5 * theta), math.cos(0.5 * theta)


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, in ``(-pi, pi]``) of a quaternion ``(x, y, z, w)``; exact for rotations about z."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def planar_pose(pose) -> tuple[float, float, float] | None:
    """``(x, y, theta)`` of anything shaped like a geometry_msgs/Pose (``position.x/y``,
    ``orientation.x/y/z/w``: a ROS message or a decoded recording), or ``None`` when one
    of those fields is not finite or the orientation is no rotation
    (:func:`~formation_ros.core.plausible.planar_yaw`)."""
    p, o = pose.position, pose.orientation
    th = planar_yaw(o.x, o.y, o.z, o.w)
    if th is None or not (math.isfinite(p.x) and math.isfinite(p.y)):
        return None
    return p.x, p.y, th
