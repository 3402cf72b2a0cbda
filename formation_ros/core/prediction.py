"""Delay compensation: an agent predicts its robot's pose forward from the commands it sent.

A pose measured at ``t0`` reaches the agent ``age`` seconds later; the command computed
now reaches the robot ``delay`` seconds later (assumed equal to ``age``: symmetric
links, synchronised clocks).  Meanwhile the robot drives on the commands already sent,
each acting from ``sent + delay`` on.  The unicycle is known exactly, so the agent
integrates those commands along their arcs from ``t0`` to ``now + delay`` and computes the
law on that predicted pose: the relative timing the law sees is then the paper's
(no delay), whatever the delay, as long as commands arrive.  Plain floats (the agent's
hot path), no ROS.
"""
from __future__ import annotations

import math
from collections import deque

__all__ = ["CommandLog", "predict", "arc"]


def arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float, float]:
    """The unicycle (eq. 1) after ``dt`` s of ``(v, w)``, exactly along the arc."""
    a = w * dt
    half = th + 0.5 * a
    h = 0.5 * a
    chord = v * dt * (math.sin(h) / h if abs(h) > 1e-12 else 1.0 - h * h / 6.0)
    return x + chord * math.cos(half), y + chord * math.sin(half), th + a


class CommandLog:
    """The commands an agent sent, ``(t, v, w)`` oldest first (s, m/s, rad/s), keeping
    ``horizon`` seconds."""

    def __init__(self, horizon: float = 2.0):
        self.horizon = horizon
        self.entries: deque[tuple[float, float, float]] = deque()

    def add(self, t: float, v: float, w: float) -> None:
        self.entries.append((t, v, w))
        while self.entries and self.entries[0][0] < t - self.horizon:
            self.entries.popleft()

    def clear(self) -> None:
        self.entries.clear()


def predict(pose: tuple[float, float, float], t0: float, t1: float, log: CommandLog,
            delay: float) -> tuple[float, float, float]:
    """The pose at ``t1`` from the pose at ``t0`` (s), the robot driving command ``j`` of
    ``log`` from ``t_j + delay`` until the next one takes over (none before the first:
    standing still).  ``t1 <= t0`` returns ``pose`` unchanged."""
    x, y, th = pose
    if t1 <= t0:
        return pose
    v = w = 0.0
    t = t0
    for sent, cv, cw in log.entries:
        start = sent + delay
        if start <= t0:
            v, w = cv, cw  # the command the robot was driving at t0
            continue
        if start >= t1:
            break
        x, y, th = arc(x, y, th, v, w, start - t)
        t, v, w = start, cv, cw
    return arc(x, y, th, v, w, t1 - t)
