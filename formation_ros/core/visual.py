"""What a picture of a run is made of, as plain numbers: the target circle, the obstacles,
the line through C and each obstacle, a robot's colour, its heading arrow, a bounded trail
of its control point, and the two distances the paper plots (Figs. 4 and 5).

Shared by the live markers (:mod:`formation_ros.nodes.visualization`), the animation
(:mod:`formation_ros.animate`) and the plot.  numpy only, no ROS.  Metres and radians.
"""
from __future__ import annotations

import math
import re
import zlib
from collections import deque

import numpy as np

from .law import LawParams

__all__ = ["PALETTE", "robot_colour", "circle_points", "heading_segment", "side_line", "Trail",
           "target_distance", "obstacle_clearance", "side_label"]

#: matplotlib's tab10, as RGB in [0, 1]: robot ``k`` (``robot_k``) gets ``PALETTE[k % 10]``.
PALETTE = (
    (0.122, 0.467, 0.706), (1.000, 0.498, 0.055), (0.173, 0.627, 0.173), (0.839, 0.153, 0.157),
    (0.580, 0.404, 0.741), (0.549, 0.337, 0.294), (0.890, 0.467, 0.761), (0.498, 0.498, 0.498),
    (0.737, 0.741, 0.133), (0.090, 0.745, 0.812),
)


def robot_colour(name: str, index: int | None = None) -> tuple[float, float, float]:
    """The colour of a robot, the same in every picture: ``PALETTE[index % 10]`` when its
    index in the scenario is known, else from the number its name ends with (``robot_3``
    -> 3), else from a checksum of the name.  An agent knows only its own name, so names
    ending in their index (the shipped scenarios) give the live markers the animation's
    colours."""
    if index is None:
        m = re.search(r"(\d+)$", name)
        index = int(m.group(1)) if m else zlib.crc32(name.encode())
    return PALETTE[index % len(PALETTE)]


def circle_points(center, radius: float, n: int = 96) -> np.ndarray:
    """``(n + 1, 2)`` points of a closed polyline around the circle (first point repeated)."""
    a = np.linspace(0.0, 2.0 * math.pi, n + 1)
    c = np.asarray(center, dtype=float).reshape(2)
    pts = np.stack((c[0] + radius * np.cos(a), c[1] + radius * np.sin(a)), axis=1)
    pts[-1] = pts[0]
    return pts


def heading_segment(pose, length: float) -> np.ndarray:
    """``(2, 2)``: from the robot's position along its heading, ``length`` long."""
    x, y, th = (float(v) for v in pose)
    return np.array([[x, y], [x + length * math.cos(th), y + length * math.sin(th)]])


def side_line(law: LawParams, j: int, extent: float) -> np.ndarray:
    """``(2, 2)``: the paper's line L through the target C and obstacle ``j``'s centre,
    reaching ``extent`` metres beyond each of them.  A robot keeps the side of it where it
    started (side sign ``s_j``)."""
    c, o = law.target, law.obstacle_centers[j]
    d = o - c
    n = float(np.hypot(*d))
    u = d / n if n > 0 else np.array([1.0, 0.0])
    return np.array([c - extent * u, o + extent * u])


def side_label(sign) -> str:
    """``s=+1`` (or ``s=+1,-1`` with several obstacles): the side sign of each obstacle."""
    return "s=" + ",".join(f"{int(round(s)):+d}" for s in sign) if len(sign) else ""


def target_distance(control_points: np.ndarray, law: LawParams, targets=None) -> np.ndarray:
    """``|q - C|`` (m) for control points ``(..., 2)``: shape ``(...)`` (paper Fig. 5);
    with ``targets (T, 2)`` (a moving target's C at each sample) control points ``(T, n, 2)``."""
    q = np.asarray(control_points, dtype=float)
    C = law.target if targets is None else np.asarray(targets, dtype=float)[:, None, :]
    return np.linalg.norm(q - C, axis=-1)


def obstacle_clearance(control_points: np.ndarray, law: LawParams) -> np.ndarray:
    """``min_j (|q - O_j| - r_j)`` (m) for control points ``(..., 2)``: shape ``(...)``
    (paper Fig. 4).  Negative inside an obstacle circle; ``+inf`` without obstacles."""
    q = np.asarray(control_points, dtype=float)
    if law.obstacle_radii.size == 0:
        return np.full(q.shape[:-1], np.inf)
    diff = q[..., None, :] - law.obstacle_centers  # (..., m, 2)
    return np.min(np.linalg.norm(diff, axis=-1) - law.obstacle_radii, axis=-1)


class Trail:
    """The last ``length`` points of a control point's path, a new point once it moved
    ``spacing`` metres from the previous one (so a robot at rest adds nothing)."""

    def __init__(self, length: int, spacing: float):
        if length < 2:
            raise ValueError(f"trail_length: must be >= 2 (got {length})")
        if not spacing >= 0:
            raise ValueError(f"trail_spacing: must be >= 0 (got {spacing})")
        self.points: deque[tuple[float, float]] = deque(maxlen=int(length))
        self.spacing2 = float(spacing) ** 2

    def add(self, x: float, y: float) -> bool:
        """Add ``(x, y)`` if it is far enough from the last point; returns whether it was.
        Any finite point is taken (a distance beyond the float range is ``inf``, never an
        ``OverflowError``); a non-finite one is not."""
        if not (math.isfinite(x) and math.isfinite(y)):
            return False
        if self.points:
            lx, ly = self.points[-1]
            dx, dy = x - lx, y - ly
            if dx * dx + dy * dy < self.spacing2 or (x == lx and y == ly):
                return False
        self.points.append((x, y))
        return True

    def __len__(self) -> int:
        return len(self.points)

    def array(self) -> np.ndarray:
        """``(k, 2)`` the points, oldest first."""
        return np.array(self.points, dtype=float).reshape(-1, 2)
