"""The paper's obstacle regulator nu (eqs. 26, 29): distance to each obstacle circle, the
side sign fixed from the first control point, nu itself.  numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = ['obstacle_distance', 'side_sign', 'paper_side_sign', 'regulator']


def obstacle_distance(
    q: np.ndarray, centers: np.ndarray, radii: np.ndarray, eps: float
) -> np.ndarray:
    """Eq. 26: ``delta = max(| |q - O| - r |, eps)``, distance from q to each obstacle circle (m).

    Returns ``(n, m)``: one column per obstacle.
    """
    diff = q[:, None, :] - centers[None, :, :]
    return np.maximum(np.abs(np.hypot(diff[..., 0], diff[..., 1]) - radii[None, :]), eps)


def side_sign(q0: np.ndarray, target: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Side sign of eq. 29, fixed once per agent from its first control point ``q0``.

    ``s = +1`` where ``(Ox - Cx)(q0y - Cy) - (Oy - Cy)(q0x - Cx) > 0``, else ``-1``:
    the paper's ``-sign([y0 - L(x0)][Cx - Ox])`` as a cross product, also right when the
    line from C to O is vertical.  Returns ``(n, m)``, one column per obstacle.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        cross = _cross(centers - target, q0 - target)
        if not np.isfinite(cross).all():  # overflow: the same signs from vectors scaled down
            to_o, to_q = _unit_scale(0.25 * centers - 0.25 * target), _unit_scale(0.25 * q0 - 0.25 * target)
            cross = np.where(np.isfinite(cross), cross, _cross(to_o, to_q))
    return np.where(cross > 0.0, 1.0, -1.0)


def _cross(to_o: np.ndarray, to_q: np.ndarray) -> np.ndarray:
    """``(n, m)`` cross products of ``to_o (m, 2)`` with ``to_q (n, 2)``."""
    return to_o[None, :, 0] * to_q[:, None, 1] - to_o[None, :, 1] * to_q[:, None, 0]


def _unit_scale(a: np.ndarray) -> np.ndarray:
    """Rows divided by their largest absolute component (zero rows stay zero)."""
    m = np.abs(a).max(axis=1, keepdims=True)
    return a / np.where(m > 0.0, m, 1.0)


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
