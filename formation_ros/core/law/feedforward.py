"""A moving target: feed-forward of its velocity ``C_dot`` with only the feedback saturated
(DESIGN.md section 5)::

    u = C_dot + f u_fb,   f in (0, 1] the largest with |u| <= u_max, |v| <= v_max, |w| <= w_max

where ``u_fb = u_a + nu (q - C)^perp`` (after the safety filter) and ``(v, w)`` is eq. 2
of ``u``.  The relative motion of ``q - C`` is then the paper's times ``f``, so Theorem 1
holds exactly.  Needs ``|C_dot| < u_max``, ``< v_max`` and ``< |d| w_max`` (the scenario
refuses a path faster than that; a live target that is faster is slowed to fit, see
:func:`fit_feed_forward`).  numpy only.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['saturate_feed_forward', 'saturate_feed_forward_one', 'fit_feed_forward', 'FF_FRACTION']

#: A live target velocity is scaled to at most this fraction of the robots' limits.
FF_FRACTION = 0.95


def fit_feed_forward(fx: float, fy: float, u_max: float, v_max: float, w_max: float, d: float):
    """``(fx, fy, scaled)``: the target velocity, scaled down to ``FF_FRACTION`` of the
    tightest limit when it is not below it (a robot is never commanded beyond its limits)."""
    limit = min(u_max, v_max, abs(d) * w_max)
    speed = math.sqrt(fx * fx + fy * fy)
    if speed < limit:
        return fx, fy, False
    k = FF_FRACTION * limit / speed
    return fx * k, fy * k, True


def _linear_limit(base, slope, f, limit):
    """Largest ``g <= f`` with ``|base + g slope| <= limit`` (``|base| < limit``)."""
    over = np.abs(base + f * slope) > limit
    with np.errstate(divide="ignore", invalid="ignore"):
        g = (np.copysign(limit, slope) - base) / slope
    return np.where(over, g, f)


def saturate_feed_forward(theta: np.ndarray, u: np.ndarray, ff: np.ndarray, d: float, u_max: float,
                          v_max: float, w_max: float) -> tuple[np.ndarray, np.ndarray]:
    """``(v, w)`` of ``u = ff + f u`` for ``n`` agents (``u (n, 2)`` the feedback part, ``ff (2,)``)."""
    c, s = np.cos(theta), np.sin(theta)
    fx, fy = ff[0], ff[1]
    ux, uy = u[:, 0], u[:, 1]
    tx, ty = fx + ux, fy + uy
    over = tx * tx + ty * ty > u_max * u_max
    aa = ux * ux + uy * uy
    bq = fx * ux + fy * uy
    cc = fx * fx + fy * fy - u_max * u_max
    with np.errstate(divide="ignore", invalid="ignore"):
        root = (-bq + np.sqrt(bq * bq - aa * cc)) / aa
    f = np.where(over, np.minimum(root, 1.0), 1.0)
    vc, wc = c * fx + s * fy, (c * fy - s * fx) / d
    vf, wf = c * ux + s * uy, (c * uy - s * ux) / d
    f = _linear_limit(vc, vf, f, v_max)
    f = _linear_limit(wc, wf, f, w_max)
    v = np.clip(vc + f * vf, -v_max, v_max)
    w = np.clip(wc + f * wf, -w_max, w_max)
    return v, w


def saturate_feed_forward_one(c: float, s: float, ux: float, uy: float, fx: float, fy: float, d: float,
                              u_max: float, v_max: float, w_max: float) -> tuple[float, float]:
    """:func:`saturate_feed_forward` for one agent in plain floats (``c, s`` = cos, sin of theta)."""
    tx, ty = fx + ux, fy + uy
    f = 1.0
    if tx * tx + ty * ty > u_max * u_max:
        aa = ux * ux + uy * uy
        bq = fx * ux + fy * uy
        cc = fx * fx + fy * fy - u_max * u_max
        f = min((-bq + math.sqrt(bq * bq - aa * cc)) / aa, 1.0)
    vc, wc = c * fx + s * fy, (c * fy - s * fx) / d
    vf, wf = c * ux + s * uy, (c * uy - s * ux) / d
    if abs(vc + f * vf) > v_max:
        f = (math.copysign(v_max, vf) - vc) / vf
    if abs(wc + f * wf) > w_max:
        f = (math.copysign(w_max, wf) - wc) / wf
    v = min(max(vc + f * vf, -v_max), v_max)
    w = min(max(wc + f * wf, -w_max), w_max)
    return v, w
