"""Whether a robot's pose can be real: inside the world the scenario spans, and reached
from the robot's last pose within its limits.

A pose that is finite can still be impossible: odometry 1e300 m away, or a robot 3 m
from where it was 20 ms ago.  Such a pose is refused before anything uses it (the law,
the views, the scores).  Two rules, both from the scenario:

- **the world bound** (:func:`world_bound`): the box around everything the scenario
  places (the robots' starts, the target and its path, the obstacles), grown by how far
  a robot can drive in the run (``v_max x duration``, at most :data:`MAX_REACH`) plus
  :data:`WORLD_MARGIN`;
- **the jump** (:meth:`PoseGate.check`): from the last accepted pose, a new one ``dt``
  seconds later may have moved at most ``JUMP_FACTOR x v_max x dt + JUMP_SLACK`` metres
  and turned at most ``JUMP_FACTOR x w_max x dt + TURN_SLACK`` radians.

A refused pose never becomes the reference the next ones are judged by, so one bad
message cannot blind a robot.  A robot that really moved (a simulator that reset its
robots, a localisation that re-converged) is taken up again once its new poses have
agreed with each other, with no accepted pose in between, for :data:`SETTLE` seconds:
the verdict is then ``"rebased"``, which callers report.

An orientation is a quaternion: :func:`planar_yaw` takes its yaw scale-free (the
quaternion normalised) when its norm is within :data:`QUATERNION_TOLERANCE` of 1, and
refuses it otherwise (all zeros, subnormal or tiny, 1e300: no rotation a sender meant).

numpy only, no ROS.  Metres, radians, seconds.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["WorldBound", "world_bound", "PoseGate", "plausible_samples", "planar_yaw",
           "QUATERNION_TOLERANCE", "WORLD_MARGIN", "MAX_REACH", "JUMP_FACTOR", "JUMP_SLACK", "TURN_SLACK", "SETTLE"]

#: Metres added around the scenario's extent and the robots' reach.
WORLD_MARGIN = 10.0
#: The most a robot's reach adds to the world bound (m): a 1e6 s run does not make the
#: bound so wide that 1e300 m odometry passes.
MAX_REACH = 1.0e5
#: How much faster than its limits a robot may seem to move between two poses (timing
#: jitter of stamps, odometry noise).
JUMP_FACTOR = 1.5
#: Metres and radians any step may add (noise at a standstill, equal stamps).
JUMP_SLACK = 0.05
TURN_SLACK = 0.2
#: How far from 1 a quaternion's norm may be for its yaw to be used (tf2 refuses beyond
#: 1 % of its squared norm; a sender's float32 rounding or a small tilt stays well inside).
QUATERNION_TOLERANCE = 0.1
#: Seconds a new, self-consistent track must last, with no accepted pose in between,
#: before it replaces the reference.
SETTLE = 1.0


@dataclass(frozen=True)
class WorldBound:
    """An axis-aligned box, metres.  NaN is never inside."""

    xmin: float
    xmax: float
    ymin: float
    ymax: float

    def contains(self, x: float, y: float) -> bool:
        return self.xmin <= x <= self.xmax and self.ymin <= y <= self.ymax

    def inside(self, xy: np.ndarray) -> np.ndarray:
        """``(...)`` bool for points ``(..., 2)``."""
        x, y = xy[..., 0], xy[..., 1]
        with np.errstate(invalid="ignore"):
            return (x >= self.xmin) & (x <= self.xmax) & (y >= self.ymin) & (y <= self.ymax)

    def as_list(self) -> list[float]:
        return [self.xmin, self.xmax, self.ymin, self.ymax]

    def describe(self) -> str:
        return (f"x in [{self.xmin:.6g}, {self.xmax:.6g}] m, y in [{self.ymin:.6g}, {self.ymax:.6g}] m")


def world_bound(points, reach: float, margin: float = WORLD_MARGIN) -> WorldBound:
    """The box around ``points`` (each ``(x, y)``, or a circle ``(x, y, radius)``: the
    starts, the target's path, the obstacles), grown by ``min(reach, MAX_REACH) +
    margin`` metres.  ``reach``: how far a robot can drive in the run, ``v_max x
    duration`` (infinite or NaN counts as :data:`MAX_REACH`)."""
    rows = [(float(q[0]), float(q[1]), float(q[2]) if len(q) > 2 else 0.0) for q in points]
    p = np.array(rows, dtype=float).reshape(-1, 3) if rows else np.zeros((1, 3))
    r = p[:, 2]
    r = np.where(np.isfinite(r), np.abs(r), 0.0)
    ok = np.isfinite(p[:, 0]) & np.isfinite(p[:, 1])
    p, r = (p[ok], r[ok]) if ok.any() else (np.zeros((1, 2)), np.zeros(1))
    grow = (min(reach, MAX_REACH) if math.isfinite(reach) and reach >= 0 else MAX_REACH) + margin
    return WorldBound(float(np.min(p[:, 0] - r)) - grow, float(np.max(p[:, 0] + r)) + grow,
                      float(np.min(p[:, 1] - r)) - grow, float(np.max(p[:, 1] + r)) + grow)


def planar_yaw(x: float, y: float, z: float, w: float) -> float | None:
    """The yaw (rad, in ``(-pi, pi]``) of the quaternion ``(x, y, z, w)`` normalised, or
    ``None`` when a component is not finite or its norm is not within
    :data:`QUATERNION_TOLERANCE` of 1.  Exact for rotations about z of any accepted norm."""
    n2 = x * x + y * y + z * z + w * w  # inf on overflow, 0 on underflow: both refused
    lo, hi = (1.0 - QUATERNION_TOLERANCE) ** 2, (1.0 + QUATERNION_TOLERANCE) ** 2
    if not lo <= n2 <= hi:  # NaN too
        return None
    # w^2 + x^2 - y^2 - z^2, written n2 - 2 (y^2 + z^2): a unit quaternion (to rounding)
    # gets the usual 1 - 2 (y^2 + z^2), bit for bit
    n2 = 1.0 if abs(n2 - 1.0) < 1e-12 else n2
    return math.atan2(2.0 * (w * z + x * y), n2 - 2.0 * (y * y + z * z))


def _turn(a: float, b: float) -> float:
    """|b - a| wrapped to [0, pi]."""
    d = (b - a) % (2.0 * math.pi)
    return min(d, 2.0 * math.pi - d)


class PoseGate:
    """The plausibility of one robot's successive poses.  :meth:`check` gives a verdict
    per pose: ``"ok"`` (accepted, the new reference), ``"rebased"`` (accepted after a
    settled jump), ``"nonfinite"``, ``"bound"`` (outside ``bound``) or ``"jump"``
    (beyond the limits from the reference); only accepted poses become the reference."""

    __slots__ = ("bound", "v_max", "w_max", "ref", "_track")

    def __init__(self, bound: WorldBound | None, v_max: float, w_max: float):
        self.bound, self.v_max, self.w_max = bound, float(v_max), float(w_max)
        self.ref = None  # (t, x, y, theta) of the last accepted pose
        self._track = None  # (t_first, t, x, y, theta): refused poses that agree with each other

    def reachable(self, frm, t: float, x: float, y: float, th: float) -> bool:
        """Whether ``(x, y, th)`` at ``t`` is within the limits from ``frm = (t0, x0, y0, th0)``."""
        t0, x0, y0, th0 = frm
        dt = abs(t - t0)
        if not math.isfinite(dt):
            return False
        return (math.hypot(x - x0, y - y0) <= JUMP_FACTOR * self.v_max * dt + JUMP_SLACK
                and _turn(th0, th) <= JUMP_FACTOR * self.w_max * dt + TURN_SLACK)

    def check(self, t: float, x: float, y: float, th: float) -> str:
        """The verdict on the pose ``(x, y, th)`` stamped ``t`` seconds (see the class)."""
        if not (math.isfinite(t) and math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
            return "nonfinite"
        if self.bound is not None and not self.bound.contains(x, y):
            return "bound"
        if self.ref is None or self.reachable(self.ref, t, x, y, th):
            self.ref, self._track = (t, x, y, th), None
            return "ok"
        track = self._track
        if track is not None and self.reachable(track[1:], t, x, y, th):
            if t - track[0] >= SETTLE:
                self.ref, self._track = (t, x, y, th), None
                return "rebased"
            self._track = (track[0], t, x, y, th)
        else:
            self._track = (t, t, x, y, th)
        return "jump"

    def reset(self) -> None:
        """Forget the reference (a new run: simulated time went back)."""
        self.ref = self._track = None


def plausible_samples(times, poses, bound: WorldBound | None, v_max: float, w_max: float) -> np.ndarray:
    """``(T, n)`` verdicts (strings, as :meth:`PoseGate.check`) for ``poses (T, n, 3)`` at
    ``times (T,)`` s, each robot through its own gate: what a recorded run's scoring
    refuses, by the same rules as a live agent."""
    t = np.asarray(times, dtype=float)
    p = np.asarray(poses, dtype=float)
    out = np.empty(p.shape[:2], dtype=object)
    for j in range(p.shape[1]):
        gate = PoseGate(bound, v_max, w_max)
        col = p[:, j, :].tolist()
        for k, (x, y, th) in enumerate(col):
            out[k, j] = gate.check(float(t[k]), x, y, th)
    return out
