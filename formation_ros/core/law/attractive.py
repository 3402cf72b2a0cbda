"""The paper's attractive term (eq. 12), with a gain.  numpy only.
"""
from __future__ import annotations

import numpy as np

__all__ = ['attractive_term']


def attractive_term(dq: np.ndarray, e: np.ndarray, k_a: float) -> np.ndarray:
    """Eq. 12 with a gain: ``u_a = -k_a e (q - C)`` (m/s), ``(n, 2)``.

    ``dq = q - C`` (m) and ``e`` is :func:`radius_error` (m^2).
    """
    return (-k_a * e)[:, None] * dq
