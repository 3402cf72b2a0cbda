"""Simulated unicycles: poses, held commands, exact integration and the logs of a run.
What the simulator node wraps (in both modes) and what its trajectory file holds.
No ROS import.
"""
from __future__ import annotations

import math

import numpy as np

from .unicycle import integrate_arc, integrate_period

__all__ = ["Fleet", "clamp_to_limits", "CLAMP_TOLERANCE", "log_bytes"]

#: A command within this relative margin of a limit is clamped but not counted: rounding
#: of a law that saturates at exactly the same limit, not a command beyond it.
CLAMP_TOLERANCE = 1e-9


def clamp_to_limits(v, w, v_max: float, w_max: float):
    """A robot driver's hardware limits: ``(v, w)`` clamped to ``|v| <= v_max``,
    ``|w| <= w_max`` (m/s, rad/s), each on its own, and whether each was beyond its limit
    (by more than :data:`CLAMP_TOLERANCE`).  Scalars or arrays."""
    beyond = (np.abs(v) > v_max * (1.0 + CLAMP_TOLERANCE)) | (np.abs(w) > w_max * (1.0 + CLAMP_TOLERANCE))
    return np.clip(v, -v_max, v_max), np.clip(w, -w_max, w_max), beyond


def log_bytes(n: int, samples: int, odometry_samples: int) -> int:
    """Memory (bytes) the logs of a :class:`Fleet` of ``n`` robots take after ``samples``
    integration samples and ``odometry_samples`` published odometry sets: one ``(n, 3)``
    array (about 112 bytes of header plus ``24 n``) and a time per sample, then the
    stacked copy :meth:`Fleet.trajectory` makes at the end."""
    per = 112 + 24 * n + 32
    return samples * (per + 24 * n) + odometry_samples * (per + 24 * n)


class Fleet:
    """``n`` robots with poses ``(n, 3)`` (m, m, rad) and held commands ``(n, 2)`` (v, w).

    Two logs: every integration sample (``times``/``poses`` of :meth:`trajectory`), and
    the odometry stream as any subscriber sees it (:meth:`log_odometry`,
    :meth:`odometry`), on which runs are scored.
    """

    def __init__(self, poses0, dt: float, substeps: int, v_max: float = np.inf, w_max: float = np.inf):
        self.poses = np.array(poses0, dtype=float).reshape(-1, 3)
        self.n = self.poses.shape[0]
        self.cmd = np.zeros((self.n, 2))
        self.v_max, self.w_max = v_max, w_max  # the robots' own limits (m/s, rad/s)
        self.clamped = np.zeros(self.n, dtype=int)  # commands beyond those limits, per robot
        self.dt = dt
        self.substeps = substeps
        self.t = 0.0
        self._times = [0.0]
        self._hist = [self.poses.copy()]
        self._odom_stamps: list[int] = []
        self._odom_poses: list[np.ndarray] = []

    def place(self, i: int, pose) -> None:
        """Put robot ``i`` at ``pose`` ``(x, y, theta)`` before the run moves anything (the
        first logged sample moves with it)."""
        self.poses[i] = pose
        self._hist[0] = self.poses.copy()

    def command(self, i: int, v: float, w: float) -> bool:
        """Hold ``(v, w)`` for robot ``i``, clamped to the robots' limits; True (and
        counted) when it was beyond them."""
        v, w = float(v), float(w)
        vm, wm = self.v_max, self.w_max
        if math.isfinite(v) and math.isfinite(w):  # plain floats: numpy's clip costs 10x on scalars
            beyond = abs(v) > vm * (1.0 + CLAMP_TOLERANCE) or abs(w) > wm * (1.0 + CLAMP_TOLERANCE)
            cv, cw = min(max(v, -vm), vm), min(max(w, -wm), wm)
        else:
            cv, cw, beyond = clamp_to_limits(v, w, vm, wm)
        self.cmd[i] = (cv, cw)
        if beyond:
            self.clamped[i] += 1
        return bool(beyond)

    def advance_period(self) -> None:
        """One control period (``substeps`` exact arcs from the held commands), lock-step:
        the samples' times are ``k dt``."""
        period = integrate_period(self.poses, self.cmd[:, 0].copy(), self.cmd[:, 1].copy(),
                                  self.dt, self.substeps)
        self.poses = period[-1]
        self._hist.extend(period)
        self._times.extend(self.dt * np.arange(len(self._times), len(self._times) + self.substeps))

    def advance(self, dt: float) -> None:
        """``dt`` seconds along the arcs of the held commands (real time)."""
        self.poses = integrate_arc(self.poses, self.cmd[:, 0], self.cmd[:, 1], dt)
        self.t += dt
        self._times.append(self.t)
        self._hist.append(self.poses)

    def stop(self, which=slice(None)) -> None:
        """Zero the held command of ``which`` robots (all by default)."""
        self.cmd[which] = 0.0

    def log_odometry(self, stamp_ns: int) -> None:
        """Record the poses published with stamp ``stamp_ns`` (a repeated stamp is the same sample)."""
        if not self._odom_stamps or stamp_ns != self._odom_stamps[-1]:
            self._odom_stamps.append(stamp_ns)
            self._odom_poses.append(self.poses.copy())

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """``times (T,)`` s and ``poses (T, n, 3)`` at every integration sample so far."""
        return np.array(self._times, dtype=float), np.stack(self._hist)

    def odometry(self) -> tuple[np.ndarray, np.ndarray]:
        """The published odometry stream: ``times (K,)`` s from the first stamp, ``poses (K, n, 3)``."""
        stamps = np.array(self._odom_stamps, dtype=np.int64)
        times = (stamps - stamps[0]) * 1e-9 if len(stamps) else np.zeros(0)
        return times, np.array(self._odom_poses).reshape(-1, self.n, 3)
