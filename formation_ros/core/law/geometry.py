"""Geometry of the law: the control point (eq. 3), the unicycle mapping (eq. 2), the radius
error (eq. 13), the perpendicular.  ``(n, 2)`` arrays in m and m/s; numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = ['control_point', 'unicycle_mapping', 'radius_error', 'perp']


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


def perp(a: np.ndarray) -> np.ndarray:
    """``(a, b)^perp = (-b, a)``: rotation by +90 degrees, ``(n, 2)``."""
    return np.stack((-a[:, 1], a[:, 0]), axis=1)
