"""Both saturations, by uniform scaling so that the direction is kept.  numpy only.

Norms are taken with ``hypot`` (no overflow of the squares) and a vector whose norm is
beyond the float range is scaled down by its largest component first, so that a finite
``u`` of any size saturates to ``u_max`` in its own direction (never to zero or NaN).
"""
from __future__ import annotations

import numpy as np

__all__ = ['saturate_planar', 'saturate_unicycle']


def saturate_planar(u: np.ndarray, u_max: float) -> np.ndarray:
    """Saturation 1: where ``|u| > u_max``, scale ``u`` to ``u_max`` keeping its direction."""
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        norm = np.hypot(u[:, 0], u[:, 1])
        f = np.where(norm > u_max, u_max / norm, 1.0)
        out = u * f[:, None]
        huge = np.isinf(norm) & np.isfinite(u).all(axis=1)  # finite u, norm past the float range
        if huge.any():
            unit = u[huge] / np.abs(u[huge]).max(axis=1, keepdims=True)
            out[huge] = unit * (u_max / np.hypot(unit[:, 0], unit[:, 1]))[:, None]
    return out


def saturate_unicycle(
    v: np.ndarray, w: np.ndarray, v_max: float, w_max: float
) -> tuple[np.ndarray, np.ndarray]:
    """Saturation 2: ``f = min(1, v_max/|v|, w_max/|w|)``, ``(v, w) <- f (v, w)``."""
    with np.errstate(divide="ignore"):
        f = np.minimum(1.0, np.minimum(v_max / np.abs(v), w_max / np.abs(w)))
    return f * v, f * w
