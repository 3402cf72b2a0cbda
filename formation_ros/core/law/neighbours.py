"""Which robots are within a radius of which: the pairs, found with a grid of cells (numpy,
no Python loop over robots), so that the safety filter scales to thousands of agents.
numpy only."""
from __future__ import annotations

import numpy as np

__all__ = ['pairs_within', 'BRUTE_FORCE_BELOW']

#: Below this many points every pair is tested directly (faster than building the grid).
BRUTE_FORCE_BELOW = 96

#: The half neighbourhood of a cell: each pair of neighbouring cells is visited once.
_HALF = ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1))


def pairs_within(q: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)``, ``i < j``, of the points ``q (n, 2)`` (m) with
    ``dx*dx + dy*dy <= radius*radius``, sorted by ``(i, j)``.

    The test is written exactly as the one-agent form writes it, so both select the
    same neighbours.  With ``n >= BRUTE_FORCE_BELOW`` the points are binned in square
    cells of side ``radius`` and only neighbouring cells are compared: O(n + pairs).
    """
    q = np.asarray(q, dtype=float)
    n = q.shape[0]
    r2 = radius * radius
    if n < 2 or not radius > 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    if n < BRUTE_FORCE_BELOW:
        i, j = np.triu_indices(n, 1)
    else:
        cell = np.floor((q - q.min(axis=0)) / radius).astype(np.int64)
        height = int(cell[:, 1].max()) + 3  # room for the -1 .. +1 row offsets
        key = cell[:, 0] * height + cell[:, 1] + 1
        order = np.argsort(key, kind="stable")
        sorted_key = key[order]
        ii, jj = [], []
        for dx, dy in _HALF:
            other = key + dx * height + dy
            lo = np.searchsorted(sorted_key, other, side="left")
            hi = np.searchsorted(sorted_key, other, side="right")
            count = hi - lo
            total = int(count.sum())
            if total == 0:
                continue
            src = np.repeat(np.arange(n), count)
            first = np.repeat(lo - np.cumsum(count) + count, count)  # lo of each row, repeated
            dst = order[first + np.arange(total)]
            if (dx, dy) == (0, 0):
                keep = src < dst
                src, dst = src[keep], dst[keep]
            ii.append(src)
            jj.append(dst)
        if not ii:
            return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
        a, b = np.concatenate(ii), np.concatenate(jj)
        i, j = np.minimum(a, b), np.maximum(a, b)
    dx = q[i, 0] - q[j, 0]
    dy = q[i, 1] - q[j, 1]
    keep = dx * dx + dy * dy <= r2
    i, j = i[keep], j[keep]
    if n >= BRUTE_FORCE_BELOW:
        o = np.lexsort((j, i))
        i, j = i[o], j[o]
    return i.astype(np.intp), j.astype(np.intp)
