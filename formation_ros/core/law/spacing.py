"""Even spacing on the circle: the ring-gap term added to nu (DESIGN.md section 5).

``sigma_i = atan2(q_iy - Cy, q_ix - Cx)``; ``g_i+`` is the angle from robot i
counter-clockwise to the next robot, ``g_i-`` clockwise to the previous one (both in
``(0, 2 pi]``); the term is ``k_s (g_i+ - g_i-)`` (1/s), added to nu.  With one robot
there is no term.  Robots at the same angle are ordered by their index, in both forms.
Tangential: it moves robots along ``(q - C)^perp`` only, so Theorem 1 still holds.
numpy only.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ['ring_gaps', 'spacing_term', 'spacing_term_one']

TWO_PI = 2.0 * math.pi


def ring_gaps(sigma: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(g+, g-)`` (rad, ``(n,)``) of robots at angles ``sigma (n,)`` around C.

    Sorted by angle (ties by index); ``g+ = sigma_next - sigma_i``, plus 2 pi across the
    cut, ``g- = sigma_i - sigma_prev`` likewise.  One robot: both 2 pi."""
    n = sigma.shape[0]
    order = np.lexsort((np.arange(n), sigma))
    s = sigma[order]
    ahead = np.empty(n)
    ahead[:-1] = s[1:] - s[:-1]
    ahead[-1] = (s[0] - s[-1]) + TWO_PI
    gp = np.empty(n)
    gm = np.empty(n)
    gp[order] = ahead
    gm[order] = np.roll(ahead, 1)
    return gp, gm


def spacing_term(dq: np.ndarray, k_s: float) -> np.ndarray:
    """``k_s (g+ - g-)`` (1/s) for robots at ``dq = q - C (n, 2)``; zeros for one robot."""
    n = dq.shape[0]
    if n < 2:
        return np.zeros(n)
    gp, gm = ring_gaps(np.arctan2(dq[:, 1], dq[:, 0]))
    return k_s * (gp - gm)


def spacing_term_one(i: int, dx: float, dy: float, others, cx: float, cy: float, k_s: float) -> float:
    """:func:`spacing_term` for robot ``i`` alone (plain floats): ``(dx, dy) = q_i - C``,
    ``others`` = ``(j, qx_j, qy_j)`` of the robots it knows (any order)."""
    if not others:
        return 0.0
    atan2, two_pi = math.atan2, TWO_PI
    si = atan2(dy, dx)
    gp = gm = math.inf
    for j, qx, qy in others:
        sj = atan2(qy - cy, qx - cx)
        fwd = sj - si  # j ahead of i (counter-clockwise)
        back = si - sj  # j behind i
        if fwd < 0.0 or (fwd == 0.0 and j < i):
            fwd += two_pi
        if back < 0.0 or (back == 0.0 and j > i):
            back += two_pi
        if fwd < gp:
            gp = fwd
        if back < gm:
            gm = back
    return k_s * (gp - gm)
