"""The decentralised law of El Kamel, Beji and Abichou (SyRoCo 2009), in numpy.

Every function is vectorised over ``n`` agents: poses are ``(n, 3)`` arrays of
``(rx, ry, theta)`` (metres, metres, radians), planar points and velocities are
``(n, 2)`` arrays (metres, metres per second).  Obstacles come as a list: their
centres are an ``(m, 2)`` array and their radii an ``(m,)`` array (metres); the
paper's case is ``m = 1``.  No ROS import here (DESIGN.md section 4).

The law, exactly as fixed in DESIGN.md section 1::

    q   = (rx + d cos(theta), ry + d sin(theta))            (eq. 3)
    e   = |q - C|^2 - l^2
    u_a = -k_a e (q - C)                                      (eq. 12)
    delta_j = max(| |q - O_j| - r_j |, eps)                   (eq. 26)
    nu  = k_nu e sum_j s_j / delta_j                          (eq. 29)
    u   = u_a + nu (q - C)^perp,  (a, b)^perp = (-b, a)       (eq. 27)
    v   = cos(theta) ux + sin(theta) uy                       (eq. 2)
    w   = (-sin(theta) ux + cos(theta) uy) / d

With several obstacles the regulator sums one paper term per obstacle; for one
obstacle it is the paper's eq. 29.  The tangential term never changes ``|q - C|``,
so Theorem 1 holds for any number of obstacles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = [
    "LawParams",
    "control_point",
    "unicycle_mapping",
    "radius_error",
    "attractive_term",
    "obstacle_distance",
    "side_sign",
    "paper_side_sign",
    "regulator",
    "perp",
    "command",
    "saturate_planar",
    "saturate_unicycle",
    "control",
    "control_one",
]


@dataclass(frozen=True)
class LawParams:
    """Everything an agent needs to compute its command (no other agent's data).

    Units: metres, seconds, radians.  ``obstacle_centers`` is ``(m, 2)``,
    ``obstacle_radii`` is ``(m,)``.  Validation lives in :mod:`formation_ros.scenario`.
    """

    target: np.ndarray
    circle_radius: float
    obstacle_centers: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    obstacle_radii: np.ndarray = field(default_factory=lambda: np.zeros(0))
    k_a: float = 1.0
    k_nu: float = 1.0
    control_point_offset: float = 0.1
    u_max: float = np.inf
    v_max: float = np.inf
    w_max: float = np.inf
    distance_epsilon: float = 1e-6

    def __post_init__(self) -> None:
        object.__setattr__(self, "target", np.asarray(self.target, dtype=float).reshape(2))
        object.__setattr__(
            self, "obstacle_centers", np.asarray(self.obstacle_centers, dtype=float).reshape(-1, 2)
        )
        object.__setattr__(
            self, "obstacle_radii", np.asarray(self.obstacle_radii, dtype=float).reshape(-1)
        )
        # plain-float copies for control_one
        object.__setattr__(self, "_obstacles_list", [tuple(o) for o in self.obstacle_centers.tolist()])
        object.__setattr__(self, "_radii_list", self.obstacle_radii.tolist())


def control_point(poses: np.ndarray, d: float) -> np.ndarray:
    """Eq. 3: the off-axis control point ``q = r + d (cos theta, sin theta)`` (m).

    ``poses (..., 3)`` -> ``(..., 2)``: one robot set ``(n, 3)`` or a whole run ``(T, n, 3)``."""
    poses = np.asarray(poses, dtype=float)
    theta = poses[..., 2]
    return np.stack((poses[..., 0] + d * np.cos(theta), poses[..., 1] + d * np.sin(theta)), axis=-1)


def unicycle_mapping(theta: np.ndarray, u: np.ndarray, d: float) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 2: map a control-point velocity ``u`` (m/s) to ``(v, w)`` (m/s, rad/s).

    ``v = cos(theta) ux + sin(theta) uy``, ``w = (-sin(theta) ux + cos(theta) uy) / d``,
    so that the control point moves with exactly ``q_dot = u`` (eq. 4).
    """
    c, s = np.cos(theta), np.sin(theta)
    return c * u[:, 0] + s * u[:, 1], (c * u[:, 1] - s * u[:, 0]) / d


def radius_error(q: np.ndarray, target: np.ndarray, l: float) -> np.ndarray:
    """Eq. 13: ``e = |q - C|^2 - l^2`` (m^2), ``(n,)``."""
    dq = q - target
    return np.einsum("ij,ij->i", dq, dq) - l * l


def attractive_term(dq: np.ndarray, e: np.ndarray, k_a: float) -> np.ndarray:
    """Eq. 12 with a gain: ``u_a = -k_a e (q - C)`` (m/s), ``(n, 2)``.

    ``dq = q - C`` (m) and ``e`` is :func:`radius_error` (m^2).
    """
    return (-k_a * e)[:, None] * dq


def obstacle_distance(
    q: np.ndarray, centers: np.ndarray, radii: np.ndarray, eps: float
) -> np.ndarray:
    """Eq. 26: ``delta = max(| |q - O| - r |, eps)``, distance from q to each obstacle circle (m).

    Returns ``(n, m)``: one column per obstacle.
    """
    diff = q[:, None, :] - centers[None, :, :]
    return np.maximum(np.abs(np.sqrt(np.einsum("ijk,ijk->ij", diff, diff)) - radii[None, :]), eps)


def side_sign(q0: np.ndarray, target: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Side sign of eq. 29, fixed once per agent from its first control point ``q0``.

    ``s = +1`` where ``(Ox - Cx)(q0y - Cy) - (Oy - Cy)(q0x - Cx) > 0``, else ``-1``:
    the paper's ``-sign([y0 - L(x0)][Cx - Ox])`` as a cross product, also right when the
    line from C to O is vertical.  Returns ``(n, m)``, one column per obstacle.
    """
    to_o = centers - target  # (m, 2)
    to_q = q0 - target  # (n, 2)
    cross = to_o[None, :, 0] * to_q[:, None, 1] - to_o[None, :, 1] * to_q[:, None, 0]
    return np.where(cross > 0.0, 1.0, -1.0)


def paper_side_sign(q0: np.ndarray, target: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """The paper's literal sign ``-sign([y0 - L(x0)][Cx - Ox])`` with ``sign(0) = 1`` (eq. 29).

    ``L`` is the line through C and O; undefined (taken as the paper's formula gives,
    ``-sign(0) = -1`` for every agent) when the line is vertical.  Kept for comparison only.
    """
    ox, oy = centers[None, :, 0], centers[None, :, 1]
    cx, cy = target
    x0, y0 = q0[:, None, 0], q0[:, None, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        slope = (oy - cy) / (ox - cx)
        above = np.where(ox != cx, y0 - (cy + slope * (x0 - cx)), 0.0)
    prod = above * (cx - ox)
    return -np.where(prod >= 0.0, 1.0, -1.0)


def regulator(e: np.ndarray, delta: np.ndarray, sign: np.ndarray, k_nu: float) -> np.ndarray:
    """Eq. 29 with a gain: ``nu = k_nu e sum_j s_j / delta_j`` (1/s), ``(n,)``."""
    return k_nu * e * np.sum(sign / delta, axis=1)


def perp(a: np.ndarray) -> np.ndarray:
    """``(a, b)^perp = (-b, a)``: rotation by +90 degrees, ``(n, 2)``."""
    return np.stack((-a[:, 1], a[:, 0]), axis=1)


def command(q: np.ndarray, sign: np.ndarray, p: LawParams) -> np.ndarray:
    """Eq. 27: ``u = u_a + nu (q - C)^perp`` (m/s), before saturation, ``(n, 2)``."""
    dq = q - p.target
    e = radius_error(q, p.target, p.circle_radius)
    u = attractive_term(dq, e, p.k_a)
    if p.obstacle_radii.size:
        delta = obstacle_distance(q, p.obstacle_centers, p.obstacle_radii, p.distance_epsilon)
        nu = regulator(e, delta, sign, p.k_nu)
        u = u + nu[:, None] * perp(dq)
    return u


def saturate_planar(u: np.ndarray, u_max: float) -> np.ndarray:
    """Saturation 1: where ``|u| > u_max``, scale ``u`` to ``u_max`` keeping its direction."""
    norm = np.sqrt(np.einsum("ij,ij->i", u, u))
    with np.errstate(divide="ignore", invalid="ignore"):
        f = np.where(norm > u_max, u_max / norm, 1.0)
    return u * f[:, None]


def saturate_unicycle(
    v: np.ndarray, w: np.ndarray, v_max: float, w_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Saturation 2: ``f = min(1, v_max/|v|, w_max/|w|)``, ``(v, w) <- f (v, w)``."""
    with np.errstate(divide="ignore"):
        f = np.minimum(1.0, np.minimum(v_max / np.abs(v), w_max / np.abs(w)))
    return f * v, f * w


def control(poses: np.ndarray, sign: np.ndarray, p: LawParams) -> tuple[np.ndarray, np.ndarray]:
    """The whole law for ``n`` agents: poses ``(n, 3)`` -> ``(v, w)`` (m/s, rad/s), saturated.

    ``sign`` is :func:`side_sign` of the agents' first control points, ``(n, m)``.
    """
    d = p.control_point_offset
    q = control_point(poses, d)
    u = saturate_planar(command(q, sign, p), p.u_max)
    v, w = unicycle_mapping(poses[:, 2], u, d)
    return saturate_unicycle(v, w, p.v_max, p.w_max)


def control_one(x: float, y: float, theta: float, sign, p: LawParams) -> tuple[float, float, float, float]:
    """:func:`control` for a single agent in plain floats: the agent node's hot path.

    Returns ``(v, w, qx, qy)``: the saturated command (m/s, rad/s) and the control point (m).

    The same equations, step by step (eqs. 3, 13, 12, 26, 29, 27, both saturations, 2),
    about eight times faster than numpy on one agent; the tests hold it equal to
    :func:`control` to 1e-12 over random states.  ``sign`` is the agent's ``(m,)`` row of
    :func:`side_sign`.
    """
    d = p.control_point_offset
    c, s = math.cos(theta), math.sin(theta)
    qx, qy = x + d * c, y + d * s  # eq. 3
    dx, dy = qx - p.target[0], qy - p.target[1]
    e = dx * dx + dy * dy - p.circle_radius * p.circle_radius  # eq. 13
    ux, uy = -p.k_a * e * dx, -p.k_a * e * dy  # eq. 12
    if len(p.obstacle_radii):
        acc = 0.0
        for (ox, oy), r, sj in zip(p._obstacles_list, p._radii_list, sign):
            delta = max(abs(math.sqrt((qx - ox) ** 2 + (qy - oy) ** 2) - r), p.distance_epsilon)  # eq. 26
            acc += sj / delta
        nu = p.k_nu * e * acc  # eq. 29
        ux, uy = ux - nu * dy, uy + nu * dx  # eq. 27
    norm = math.sqrt(ux * ux + uy * uy)
    if norm > p.u_max:  # saturation 1
        ux, uy = ux * (p.u_max / norm), uy * (p.u_max / norm)
    v, w = c * ux + s * uy, (c * uy - s * ux) / d  # eq. 2
    f = 1.0  # saturation 2
    if abs(v) > 0.0:
        f = min(f, p.v_max / abs(v))
    if abs(w) > 0.0:
        f = min(f, p.w_max / abs(w))
    return f * v, f * w, qx, qy
