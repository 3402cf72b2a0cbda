"""The decentralised inter-robot safety filter: a control barrier function, two variables,
solved exactly (DESIGN.md section 5; Wang, Ames, Egerstedt, IEEE T-RO 33(3), 2017).

Robot i replaces its nominal command ``u_nom`` (before saturation) by the solution of::

    min |u - u_nom|^2   subject to   a_k . u <= b_k   for every row k

with one row per robot j within ``sensing_radius`` (each robot takes half the
responsibility)::

    a = -2 (q_i - q_j),   b = (gamma / 2) (|q_i - q_j|^2 - D^2)^3

and, with ``obstacles``, one per obstacle circle (full responsibility; the filter works
on the feedback part ``u - C_dot`` of the command, so the obstacle rows subtract the
target's feed-forward ``f``)::

    a = -2 (q_i - O_k),   b = gamma (|q_i - O_k|^2 - (r_k + margin)^2)^3 - a . f

Exact active set: the minimiser is ``u_nom`` when it is feasible, else the projection on
one row's line or the intersection of two rows' lines; every such candidate is computed
and the feasible one nearest ``u_nom`` is the solution (deterministic: lock-step needs
that).  Rows that cannot be active are left out first: when every ``b >= 0``, ``u = 0``
is feasible, so the solution is within ``|u_nom|`` of ``u_nom`` and a row with
``b > 2 |a| |u_nom|`` holds there anyway (:func:`prune`).  When no candidate is feasible the QP is infeasible and the robot brakes
(``u = 0``), counted.  Status per agent: :data:`INACTIVE`, :data:`ACTIVE` (the filter
changed the command), :data:`INFEASIBLE`.  numpy only.
"""
from __future__ import annotations

import math

import numpy as np

from .neighbours import pairs_within

__all__ = ['INACTIVE', 'ACTIVE', 'INFEASIBLE', 'robot_rows', 'obstacle_rows', 'solve_qp', 'solve_qp_one',
           'safety_filter', 'safety_filter_one', 'FEASIBILITY_TOLERANCE']

INACTIVE, ACTIVE, INFEASIBLE = 0, 1, 2

#: A candidate satisfies a row when ``a . u <= b + tol (|b| + |a| |u|)``: the rounding of
#: a point computed on that row's line, not slack of the law.
FEASIBILITY_TOLERANCE = 1e-12


def robot_rows(q: np.ndarray, distance: float, gamma: float, radius: float):
    """Rows of every robot for every neighbour within ``radius``: ``(agent, a (k, 2), b (k,))``,
    sorted by (agent, neighbour index)."""
    i, j = pairs_within(q, radius)
    agent = np.concatenate((i, j))
    other = np.concatenate((j, i))
    o = np.lexsort((other, agent))
    agent, other = agent[o], other[o]
    dx = q[agent, 0] - q[other, 0]
    dy = q[agent, 1] - q[other, 1]
    h = dx * dx + dy * dy - distance * distance
    a = np.stack((-2.0 * dx, -2.0 * dy), axis=1)
    b = (0.5 * gamma) * (h * h * h)
    return agent, a, b


def obstacle_rows(q: np.ndarray, centers: np.ndarray, radii: np.ndarray, margin: float, gamma: float,
                  ff: np.ndarray | None):
    """Obstacle rows ``(a (n, m, 2), b (n, m))`` for the feedback part of the command."""
    dx = q[:, None, 0] - centers[None, :, 0]
    dy = q[:, None, 1] - centers[None, :, 1]
    rr = radii + margin
    h = dx * dx + dy * dy - rr * rr
    a = np.stack((-2.0 * dx, -2.0 * dy), axis=2)
    b = gamma * (h * h * h)
    if ff is not None:
        b = b - (a[..., 0] * ff[0] + a[..., 1] * ff[1])
    return a, b


#: Rows with ``b > PRUNE_FACTOR |a| |u_nom|`` are left out when every ``b >= 0`` (exact: 2,
#: with a margin for rounding).
PRUNE_FACTOR = 2.0 * (1.0 + 1e-9)


def prune(agent: np.ndarray, a: np.ndarray, b: np.ndarray, u0: np.ndarray, n: int) -> np.ndarray:
    """Which rows (of agents ``agent``, normals ``a``, bounds ``b``) may be active at the
    solution for nominal commands ``u0 (n, 2)``: all of an agent's rows when one of its
    ``b`` is negative, else those with ``b <= PRUNE_FACTOR |a| |u0|``."""
    negative = np.zeros(n, dtype=bool)
    negative[agent[b < 0.0]] = True
    un = np.sqrt(u0[agent, 0] * u0[agent, 0] + u0[agent, 1] * u0[agent, 1])
    an = np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1])
    return negative[agent] | (b <= PRUNE_FACTOR * an * un)


def _feasible(a, b, u, tol=FEASIBILITY_TOLERANCE):
    """``(..., K)``: row k satisfied by ``u (..., 2)`` for rows ``a (..., K, 2)``, ``b (..., K)``."""
    lhs = a[..., 0] * u[..., None, 0] + a[..., 1] * u[..., None, 1]
    scale = np.abs(b) + np.sqrt(a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1]) * \
        np.sqrt(u[..., None, 0] * u[..., None, 0] + u[..., None, 1] * u[..., None, 1])
    return lhs <= b + tol * scale


def solve_qp(u0: np.ndarray, a: np.ndarray, b: np.ndarray, valid: np.ndarray):
    """The exact solution for ``m`` agents whose nominal ``u0 (m, 2)`` violates a row of
    ``a (m, K, 2)``, ``b (m, K)`` (``valid (m, K)`` marks the real rows of the padding).

    Returns ``(u (m, 2), feasible (m,))``; infeasible agents get ``u = 0``."""
    m, K = b.shape
    aa = a[..., 0] * a[..., 0] + a[..., 1] * a[..., 1]  # (m, K)
    viol = a[..., 0] * u0[:, None, 0] + a[..., 1] * u0[:, None, 1] - b
    with np.errstate(divide="ignore", invalid="ignore"):
        t = viol / aa
    ok1 = valid & (aa > 0.0)
    proj = np.stack((u0[:, None, 0] - t * a[..., 0], u0[:, None, 1] - t * a[..., 1]), axis=2)  # (m, K, 2)
    cands, okc = [proj], [ok1]
    if K >= 2:
        k, l = np.triu_indices(K, 1)
        a1, a2 = a[:, k], a[:, l]  # (m, P, 2)
        b1, b2 = b[:, k], b[:, l]
        det = a1[..., 0] * a2[..., 1] - a1[..., 1] * a2[..., 0]
        scale = np.sqrt(aa[:, k] * aa[:, l])
        ok2 = valid[:, k] & valid[:, l] & (np.abs(det) > 1e-12 * scale)
        with np.errstate(divide="ignore", invalid="ignore"):
            vx = (b1 * a2[..., 1] - b2 * a1[..., 1]) / det
            vy = (a1[..., 0] * b2 - a2[..., 0] * b1) / det
        cands.append(np.stack((vx, vy), axis=2))
        okc.append(ok2)
    cand = np.concatenate(cands, axis=1)  # (m, C, 2)
    okc = np.concatenate(okc, axis=1)
    cand = np.where(okc[..., None], cand, 0.0)
    feas = _feasible(a[:, None, :, :], b[:, None, :], cand) | ~valid[:, None, :]  # (m, C, K)
    good = okc & feas.all(axis=2)
    dxu = cand[..., 0] - u0[:, None, 0]
    dyu = cand[..., 1] - u0[:, None, 1]
    cost = np.where(good, dxu * dxu + dyu * dyu, np.inf)
    best = np.argmin(cost, axis=1)
    feasible = np.isfinite(cost[np.arange(m), best])
    u = np.where(feasible[:, None], cand[np.arange(m), best], 0.0)
    return u, feasible


def safety_filter(q: np.ndarray, u: np.ndarray, safety, centers: np.ndarray, radii: np.ndarray,
                  ff: np.ndarray | None = None):
    """The filter for ``n`` agents seeing each other: ``(u (n, 2), status (n,))``.

    ``u`` is the nominal feedback command ``(n, 2)`` (m/s), ``safety`` the
    :class:`~formation_ros.core.law.params.SafetyParams`, ``ff`` the target velocity
    added to the command after the filter (or ``None``)."""
    n = q.shape[0]
    status = np.zeros(n, dtype=np.int8)
    agent, ra, rb = robot_rows(q, safety.distance, safety.gamma, safety.sensing_radius)
    viol_rows = ra[:, 0] * u[agent, 0] + ra[:, 1] * u[agent, 1] > rb
    violated = np.zeros(n, dtype=bool)
    violated[agent[viol_rows]] = True
    use_obs = safety.obstacles and radii.size > 0
    if use_obs:
        oa, ob = obstacle_rows(q, centers, radii, safety.obstacle_margin, safety.gamma, ff)
        violated |= (oa[..., 0] * u[:, None, 0] + oa[..., 1] * u[:, None, 1] > ob).any(axis=1)
    who = np.nonzero(violated)[0]
    if who.size == 0:
        return u, status
    # the rows of the agents whose nominal command is refused: robot rows then obstacle
    # rows (the one-agent form's order), those that may be active, padded to one count
    sel = violated[agent]
    ag, ra, rb = agent[sel], ra[sel], rb[sel]
    if use_obs:
        m_obs = radii.size
        ag = np.concatenate((ag, np.repeat(who, m_obs)))
        ra = np.concatenate((ra, oa[who].reshape(-1, 2)))
        rb = np.concatenate((rb, ob[who].reshape(-1)))
        o = np.argsort(ag, kind="stable")
        ag, ra, rb = ag[o], ra[o], rb[o]
    keep = prune(ag, ra, rb, u, n)
    ag, ra, rb = ag[keep], ra[keep], rb[keep]
    counts = np.bincount(ag, minlength=n)[who]
    starts = np.cumsum(counts) - counts  # each agent's first row in ag
    out = u.copy()
    # agents with the same number of rows are solved together (no padding)
    for K in np.unique(counts):
        idx = np.nonzero(counts == K)[0]
        agents = who[idx]  # K >= 1: a refused row is never left out (it has b < a.u <= |a| |u|)
        rows = starts[idx, None] + np.arange(K)[None, :]
        uf, feasible = solve_qp(u[agents], ra[rows], rb[rows], np.ones((idx.size, K), dtype=bool))
        out[agents] = uf
        status[agents] = np.where(feasible, ACTIVE, INFEASIBLE)
    return out, status


# -- one agent, plain floats ------------------------------------------------------------------

def _feasible_one(rows, ux, uy, tol=FEASIBILITY_TOLERANCE) -> bool:
    nu = math.sqrt(ux * ux + uy * uy)
    for ax, ay, b in rows:
        if ax * ux + ay * uy > b + tol * (abs(b) + math.sqrt(ax * ax + ay * ay) * nu):
            return False
    return True


def solve_qp_one(ux: float, uy: float, rows) -> tuple[float, float, bool]:
    """:func:`solve_qp` for one agent: ``rows`` is a list of ``(ax, ay, b)``; returns
    ``(ux, uy, feasible)``.  The same candidates in the same order, so the same choice."""
    cands = []
    for ax, ay, b in rows:
        aa = ax * ax + ay * ay
        if aa > 0.0:
            t = (ax * ux + ay * uy - b) / aa
            cands.append((ux - t * ax, uy - t * ay))
        else:
            cands.append(None)
    K = len(rows)
    for k in range(K):
        a1x, a1y, b1 = rows[k]
        for l in range(k + 1, K):
            a2x, a2y, b2 = rows[l]
            det = a1x * a2y - a1y * a2x
            if abs(det) > 1e-12 * math.sqrt((a1x * a1x + a1y * a1y) * (a2x * a2x + a2y * a2y)):
                cands.append(((b1 * a2y - b2 * a1y) / det, (a1x * b2 - a2x * b1) / det))
            else:
                cands.append(None)
    best, best_cost = None, math.inf
    for c in cands:
        if c is None:
            continue
        dx, dy = c[0] - ux, c[1] - uy
        cost = dx * dx + dy * dy
        if cost < best_cost and _feasible_one(rows, c[0], c[1]):
            best, best_cost = c, cost
    if best is None:
        return 0.0, 0.0, False
    return best[0], best[1], True


def safety_filter_one(qx: float, qy: float, ux: float, uy: float, others, safety, obstacles, radii,
                      ffx: float = 0.0, ffy: float = 0.0) -> tuple[float, float, int]:
    """:func:`safety_filter` for one agent: ``others`` = ``(j, qx_j, qy_j)`` sorted by ``j``,
    ``obstacles``/``radii`` plain lists; returns ``(ux, uy, status)``."""
    r2 = safety.sensing_radius * safety.sensing_radius
    dd = safety.distance * safety.distance
    half = 0.5 * safety.gamma
    rows = []
    violated = False
    for _, ox, oy in others:
        dx, dy = qx - ox, qy - oy
        d2 = dx * dx + dy * dy
        if d2 <= r2:
            h = d2 - dd
            ax, ay, b = -2.0 * dx, -2.0 * dy, half * (h * h * h)
            rows.append((ax, ay, b))
            if ax * ux + ay * uy > b:
                violated = True
    if safety.obstacles:
        g = safety.gamma
        for (ox, oy), r in zip(obstacles, radii):
            dx, dy = qx - ox, qy - oy
            rr = r + safety.obstacle_margin
            h = dx * dx + dy * dy - rr * rr
            ax, ay = -2.0 * dx, -2.0 * dy
            b = g * (h * h * h) - (ax * ffx + ay * ffy)
            rows.append((ax, ay, b))
            if ax * ux + ay * uy > b:
                violated = True
    if not violated:
        return ux, uy, INACTIVE
    if all(b >= 0.0 for _, _, b in rows):  # the rows that may be active (see prune)
        un = math.sqrt(ux * ux + uy * uy)
        rows = [r for r in rows if r[2] <= PRUNE_FACTOR * math.sqrt(r[0] * r[0] + r[1] * r[1]) * un]
    vx, vy, ok = solve_qp_one(ux, uy, rows)
    return vx, vy, ACTIVE if ok else INFEASIBLE
