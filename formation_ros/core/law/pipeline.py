"""The law chained: eq. 27 then both saturations and eq. 2, for n agents (:func:`control`)
and for one agent in plain floats (:func:`control_one`, the agent node's hot path).

Both compute the plain formulas first; where those overflow (a non-finite command, or a
nonzero ``u`` that came out as ``(0, 0)``) they fall back to
:func:`~.scaled.control_scaled`, the same law in scaled form, right for any finite input.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .attractive import attractive_term
from .geometry import control_point, perp, radius_error, unicycle_mapping
from .params import LawParams
from .regulator import obstacle_distance, regulator
from .saturation import saturate_planar, saturate_unicycle
from .scaled import control_scaled

__all__ = ['command', 'control', 'control_one', 'LawTerms', 'terms_one']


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
    with np.errstate(over="ignore", invalid="ignore", under="ignore"):
        u0 = command(q, sign, p)
        u = saturate_planar(u0, p.u_max)
        v, w = unicycle_mapping(poses[:, 2], u, d)
        v, w = saturate_unicycle(v, w, p.v_max, p.w_max)
        overflowed = ~(np.isfinite(v) & np.isfinite(w)) | ((v == 0.0) & (w == 0.0) & (u0 != 0.0).any(axis=1))
    if overflowed.any():
        for i in np.flatnonzero(overflowed):
            v[i], w[i] = control_scaled(*poses[i].tolist(), sign[i].tolist(), p)
    return v, w


def control_one(x: float, y: float, theta: float, sign, p: LawParams,
                terms: dict | None = None) -> tuple[float, float, float, float]:
    """:func:`control` for a single agent in plain floats: the agent node's hot path.

    Returns ``(v, w, qx, qy)``: the saturated command (m/s, rad/s) and the control point (m).

    The same equations, step by step (eqs. 3, 13, 12, 26, 29, 27, both saturations, 2),
    about eight times faster than numpy on one agent; the tests hold it equal to
    :func:`control` to 1e-12 over random states.  ``sign`` is the agent's ``(m,)`` row of
    :func:`side_sign`.  ``terms``, when given, receives the intermediate terms (``e``,
    ``delta``, ``nu``, ``u_norm``, ``f``: see :class:`LawTerms`).
    """
    d = p.control_point_offset
    c, s = math.cos(theta), math.sin(theta)
    qx, qy = x + d * c, y + d * s  # eq. 3
    dx, dy = qx - p._target[0], qy - p._target[1]
    e = dx * dx + dy * dy - p.circle_radius * p.circle_radius  # eq. 13
    ux, uy = -p.k_a * e * dx, -p.k_a * e * dy  # eq. 12
    nu = 0.0
    if len(p.obstacle_radii):
        acc = 0.0
        deltas = [] if terms is not None else None
        for (ox, oy), r, sj in zip(p._obstacles_list, p._radii_list, sign):
            delta = max(abs(math.hypot(qx - ox, qy - oy) - r), p.distance_epsilon)  # eq. 26
            acc += sj / delta
            if deltas is not None:
                deltas.append(delta)
        nu = p.k_nu * e * acc  # eq. 29
        ux, uy = ux - nu * dy, uy + nu * dx  # eq. 27
        if terms is not None:
            terms["delta"] = tuple(deltas)
    norm = math.hypot(ux, uy)
    u0 = ux != 0.0 or uy != 0.0
    if norm > p.u_max:  # saturation 1
        ux, uy = ux * (p.u_max / norm), uy * (p.u_max / norm)
    v, w = c * ux + s * uy, (c * uy - s * ux) / d  # eq. 2
    f = 1.0  # saturation 2
    if abs(v) > 0.0:
        f = min(f, p.v_max / abs(v))
    if abs(w) > 0.0:
        f = min(f, p.w_max / abs(w))
    v, w = f * v, f * w
    if not (math.isfinite(v) and math.isfinite(w)) or (u0 and v == 0.0 and w == 0.0):
        v, w = control_scaled(x, y, theta, sign, p)  # the plain formulas overflowed
    if terms is not None:
        terms.update(e=e, nu=nu, u_norm=norm, f=f)
    return v, w, qx, qy


@dataclass(frozen=True)
class LawTerms:
    """Every term of the law for one agent at one pose (what its diagnostics show).

    ``q`` control point (m), ``e`` radius error (m^2), ``delta`` distance to each obstacle
    circle (m, eq. 26), ``nu`` regulator (1/s, eq. 29), ``u_norm`` = norm(u) before the
    saturations (m/s), ``planar_saturated``: norm(u) > u_max scaled u down,
    ``unicycle_factor``: the factor f <= 1 of saturation 2 (1 = it did not act), ``v``,
    ``w``: the command sent (m/s, rad/s)."""

    q: tuple[float, float]
    e: float
    delta: tuple[float, ...]
    nu: float
    u_norm: float
    planar_saturated: bool
    unicycle_factor: float
    v: float
    w: float

    @property
    def saturation(self) -> str:
        """Which saturation acted: ``none``, ``u_max``, ``v_max/w_max`` or both."""
        acted = (["u_max"] if self.planar_saturated else []) + (["v_max/w_max"] if self.unicycle_factor < 1.0 else [])
        return ", ".join(acted) or "none"


def terms_one(x: float, y: float, theta: float, sign, p: LawParams) -> LawTerms:
    """:class:`LawTerms` of one agent: :func:`control_one` with its intermediate terms
    (tested against the vectorised functions)."""
    t: dict = {"delta": ()}
    v, w, qx, qy = control_one(x, y, theta, sign, p, t)
    return LawTerms(q=(float(qx), float(qy)), e=float(t["e"]), delta=tuple(float(d) for d in t["delta"]),
                    nu=float(t["nu"]), u_norm=float(t["u_norm"]), planar_saturated=bool(t["u_norm"] > p.u_max),
                    unicycle_factor=float(t["f"]), v=float(v), w=float(w))
