"""Both saturations, by uniform scaling so that the direction is kept.  numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = ['saturate_planar', 'saturate_unicycle']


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
