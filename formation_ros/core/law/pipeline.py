"""The law chained: eq. 27 then both saturations and eq. 2, for n agents (:func:`control`)
and for one agent in plain floats (:func:`control_one`, the agent node's hot path).
"""
from __future__ import annotations

import math

import numpy as np

from .attractive import attractive_term
from .geometry import control_point, perp, radius_error, unicycle_mapping
from .params import LawParams
from .regulator import obstacle_distance, regulator
from .saturation import saturate_planar, saturate_unicycle

__all__ = ['command', 'control', 'control_one']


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
