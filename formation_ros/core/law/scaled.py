"""The whole law for one agent computed in scaled form, so that it stays right for any
finite input: what :func:`~.pipeline.control` and :func:`~.pipeline.control_one` fall
back to when the plain formulas overflow.  numpy only (plain floats here).

The plain path multiplies ``e = |q - C|^2 - l^2`` by gains and distances; with a target
1e200 m away ``e`` is ``inf``, with a gain of 1e300 the product is, and a norm taken as
``sqrt(ux^2 + uy^2)`` overflows long before ``u`` does.  Here every length and gain is
carried as (sign, log magnitude) and every direction as a unit vector::

    u = e |q - C| (-k_a n + k_nu S n^perp),   n = (q - C)/|q - C|,   S = sum_j s_j / delta_j

so ``|u| = |e| |q - C| hypot(k_a, k_nu S)`` is a sum of logarithms and the direction of
``u`` is a unit vector computed from ratios that never overflow.  Both saturations then
act on logarithms (``min``), and only the final ``(v, w)``, bounded by ``v_max`` and
``w_max``, is exponentiated.  The same equations as the plain path (eqs. 3, 13, 12, 26,
29, 27, both saturations, 2), so on ordinary input the two agree to rounding (tested
to 1e-12 relative), and against exact decimal arithmetic on overflowing input.
"""
from __future__ import annotations

import math

__all__ = ["control_scaled"]

_LN4 = math.log(4.0)


def _log_norm(ax: float, ay: float) -> tuple[float, float, float, float]:
    """A vector given at a quarter of its size: ``(log |a|, |a|, ax/|a|, ay/|a|)``, with
    ``|a|`` possibly ``inf`` (beyond the float range) but its logarithm finite; ``-inf, 0``
    and ``(0, 0)`` for zero.  Never overflows to ``nan`` for finite components."""
    m = max(abs(ax), abs(ay))
    if m == 0.0:
        return -math.inf, 0.0, 0.0, 0.0
    sx, sy = ax / m, ay / m
    h = math.hypot(sx, sy)
    return math.log(m) + math.log(h) + _LN4, 4.0 * m * h, sx / h, sy / h  # 4 m h: inf past the range


def _log_abs_diff(log_a: float, a: float, b: float) -> float:
    """``log |a - b|`` for ``a >= 0`` given as its log and its float value (``inf`` when
    beyond the float range) and ``b >= 0`` finite; ``-inf`` when they are equal."""
    if math.isfinite(a):
        return math.log(abs(a - b)) if a != b else -math.inf
    log_b = math.log(b) if b > 0.0 else -math.inf
    return log_a + math.log1p(-math.exp(log_b - log_a))


def _log_sum(log_a: float, log_b: float) -> float:
    """``log(a + b)`` from ``log a`` and ``log b``."""
    hi, lo = max(log_a, log_b), min(log_a, log_b)
    return hi + math.log1p(math.exp(lo - hi))


def control_scaled(x: float, y: float, theta: float, sign, p) -> tuple[float, float]:
    """The saturated command ``(v, w)`` (m/s, rad/s) of one agent at pose
    ``(x, y, theta)``, ``sign`` its side-sign row, ``p`` the :class:`LawParams`; right for
    any finite pose and parameters.  ``(0, 0)`` on the circle (``e = 0``), at the target,
    and for a non-finite pose (no direction can be told)."""
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
        return 0.0, 0.0
    d = p.control_point_offset
    c, s = math.cos(theta), math.sin(theta)
    # the control point (eq. 3) and q - C at a quarter of their size: no overflow
    qx4, qy4 = 0.25 * x + (0.25 * d) * c, 0.25 * y + (0.25 * d) * s
    log_r, r, nx, ny = _log_norm(qx4 - 0.25 * p._target[0], qy4 - 0.25 * p._target[1])
    l = p.circle_radius
    if log_r == -math.inf or r == l:
        return 0.0, 0.0  # at the target or on the circle: u = 0
    # eq. 13: e = (|q - C| - l)(|q - C| + l), as a sign and a log magnitude
    log_l = math.log(l)
    sign_e = 1.0 if r > l else -1.0
    log_e = _log_abs_diff(log_r, r, l) + _log_sum(log_r, log_l)
    # eqs. 26, 29: S = sum_j s_j / delta_j as a sign and a log magnitude
    log_a, log_b, sign_b = math.log(p.k_a), -math.inf, 0.0
    if p._radii_list:
        log_eps = math.log(p.distance_epsilon)
        log_deltas = []
        for (ox, oy), rj in zip(p._obstacles_list, p._radii_list):
            log_ro, ro, _, _ = _log_norm(qx4 - 0.25 * ox, qy4 - 0.25 * oy)
            log_deltas.append(max(_log_abs_diff(log_ro, ro, rj), log_eps))
        lo = min(log_deltas)
        total = sum(sj * math.exp(lo - ld) for sj, ld in zip(sign, log_deltas))  # S * delta_min
        if total != 0.0:
            log_b = math.log(p.k_nu) + math.log(abs(total)) - lo
            sign_b = math.copysign(1.0, total)
    # eqs. 12, 27: u = e |q - C| h with h = -k_a n + k_nu S n^perp, scaled by its larger gain
    big = max(log_a, log_b)
    a1 = math.exp(log_a - big)
    b1 = sign_b * math.exp(log_b - big) if sign_b else 0.0
    hx, hy = -a1 * nx - b1 * ny, -a1 * ny + b1 * nx
    hn = math.hypot(hx, hy)  # in [1, sqrt 2]: n and n^perp are orthonormal
    ux, uy = sign_e * hx / hn, sign_e * hy / hn  # the direction of u
    log_u = min(log_e + log_r + big + math.log(hn), math.log(p.u_max))  # |u|, saturation 1
    # eq. 2 on the direction: v = |u| v1, w = |u| w1 / d; saturation 2 on logarithms
    v1, w1 = c * ux + s * uy, c * uy - s * ux
    log_d = math.log(abs(d))
    log_f = log_u  # log(f |u|) = min(log |u|, log v_max - log |v1|, log w_max + log |d| - log |w1|)
    if v1 != 0.0:
        log_f = min(log_f, math.log(p.v_max) - math.log(abs(v1)))
    if w1 != 0.0:
        log_f = min(log_f, math.log(p.w_max) + log_d - math.log(abs(w1)))
    v = math.copysign(math.exp(log_f + math.log(abs(v1))), v1) if v1 != 0.0 else 0.0
    w = math.copysign(math.exp(log_f + math.log(abs(w1)) - log_d), w1) * math.copysign(1.0, d) \
        if w1 != 0.0 else 0.0
    return v, w
