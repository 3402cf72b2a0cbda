#!/usr/bin/env python3
"""Headless agent-steps per second against a minimal vectorised numpy loop (the floor).

Two tables, each for n = 1, 10, 100, 1 000, 10 000 agents:

1. the paper's law: ``formation_ros.core.simulation.run_loop`` (the law, saturations,
   mapping and the period's exact arcs, not recording) against a minimal loop written
   inline doing the same arithmetic;
2. every term on: ring-gap spacing, the safety filter (neighbours within the sensing
   radius found with a grid of cells, the exact two-variable QP for the agents whose
   nominal command is refused, obstacle rows), the moving target's feed-forward and its
   saturation, against an inline floor doing that same arithmetic (the same grid, the
   same candidates), on a crowded ring (every agent a few neighbours within reach).

Both in the same run, alternating package and floor to share the machine's noise, best
of ``--repeats``.  Prints agent-steps/s for both, the ratio package/floor (goal: >= 0.5
at n >= 1 000) and the real-time factor at 50 Hz control (simulated s per wall s).  Run
on demand::

    .venv/bin/python benchmarks/bench_headless.py [--repeats 5] [--tables paper all]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from formation_ros.core.law import LawParams, SafetyParams, SpacingParams, TargetMotion
from formation_ros.core.simulation import run_loop


def floor_loop(poses, p: LawParams, steps: int, substeps: int, dt: float):
    """The same law and integration as one inline numpy loop, nothing else."""
    d = p.control_point_offset
    C = p.target
    O = p.obstacle_centers[0]
    r = p.obstacle_radii[0]
    l2 = p.circle_radius ** 2
    x, y, th = poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy()
    qx, qy = x + d * np.cos(th), y + d * np.sin(th)
    s = np.where((O[0] - C[0]) * (qy - C[1]) - (O[1] - C[1]) * (qx - C[0]) > 0, 1.0, -1.0)
    t = dt * np.arange(1, substeps + 1)[:, None]
    for _ in range(steps):
        c, sn = np.cos(th), np.sin(th)
        qx, qy = x + d * c, y + d * sn
        dx, dy = qx - C[0], qy - C[1]
        e = dx * dx + dy * dy - l2
        delta = np.maximum(np.abs(np.sqrt((qx - O[0]) ** 2 + (qy - O[1]) ** 2) - r), p.distance_epsilon)
        nu = p.k_nu * s * e / delta
        ux = -p.k_a * e * dx - nu * dy
        uy = -p.k_a * e * dy + nu * dx
        nrm = np.sqrt(ux * ux + uy * uy)
        f = np.minimum(1.0, p.u_max / np.maximum(nrm, 1e-300))
        ux, uy = ux * f, uy * f
        v = c * ux + sn * uy
        w = (c * uy - sn * ux) / d
        g = np.minimum(1.0, np.minimum(p.v_max / np.maximum(np.abs(v), 1e-300),
                                       p.w_max / np.maximum(np.abs(w), 1e-300)))
        v, w = v * g, w * g
        # the period's samples, each exact from its start (what the package records)
        a = w[None, :] * t
        half = th[None, :] + 0.5 * a
        chord = v[None, :] * t * np.sinc(a / (2 * np.pi))
        xs = x[None, :] + chord * np.cos(half)
        ys = y[None, :] + chord * np.sin(half)
        x, y, th = xs[-1], ys[-1], th + a[-1]
    return np.column_stack((x, y, th))


# -- every term on --------------------------------------------------------------------------

def all_terms_params(n: int) -> LawParams:
    """A ring big enough for n robots D = 0.05 m apart, three obstacles outside it, the
    target moving: every term on."""
    l = max(0.5, 0.016 * n)
    return LawParams(
        target=[0.0, 0.0], circle_radius=l,
        obstacle_centers=[[l + 2.0, 0.0], [-(l + 2.5), 1.0], [0.0, l + 3.0]], obstacle_radii=[0.5, 0.4, 0.6],
        k_a=1.0 / l ** 2, k_nu=1.0, control_point_offset=0.05, u_max=1.0, v_max=1.0, w_max=20.0,
        spacing=SpacingParams(1.0), safety=SafetyParams(True, 0.05, 1e4, 0.3, True, 0.2),
        motion=TargetMotion(velocity=(0.05, 0.0)))


def crowded_ring(n: int, p: LawParams, rng) -> np.ndarray:
    """Poses scattered around the circle (+-0.5 m), headings random."""
    a = rng.uniform(-np.pi, np.pi, n)
    r = p.circle_radius + rng.uniform(-0.5, 0.5, n)
    return np.column_stack((r * np.cos(a), r * np.sin(a), rng.uniform(-np.pi, np.pi, n)))


def _floor_pairs(q, radius):
    """Pairs i < j within radius, by a grid of cells (the same method as the package)."""
    n = len(q)
    if n < 96:
        i, j = np.triu_indices(n, 1)
    else:
        cell = np.floor((q - q.min(axis=0)) / radius).astype(np.int64)
        h = int(cell[:, 1].max()) + 3
        key = cell[:, 0] * h + cell[:, 1] + 1
        order = np.argsort(key, kind="stable")
        sk = key[order]
        ii, jj = [], []
        for dx, dy in ((0, 0), (1, -1), (1, 0), (1, 1), (0, 1)):
            o = key + dx * h + dy
            lo = np.searchsorted(sk, o, "left")
            c = np.searchsorted(sk, o, "right") - lo
            tot = int(c.sum())
            src = np.repeat(np.arange(n), c)
            dst = order[np.repeat(lo - np.cumsum(c) + c, c) + np.arange(tot)]
            if dx == 0 and dy == 0:
                k = src < dst
                src, dst = src[k], dst[k]
            ii.append(src)
            jj.append(dst)
        a, b = np.concatenate(ii), np.concatenate(jj)
        i, j = np.minimum(a, b), np.maximum(a, b)
    d = q[i] - q[j]
    k = d[:, 0] ** 2 + d[:, 1] ** 2 <= radius * radius
    i, j = i[k], j[k]
    o = np.lexsort((j, i))
    return i[o], j[o]


def floor_all_terms(poses, p: LawParams, steps: int, substeps: int, dt: float):
    """The law with every term as one inline numpy loop: the same arithmetic, no slots."""
    d, l2, k_s, sf = p.control_point_offset, p.circle_radius ** 2, p.spacing.k_s, p.safety
    O, R = p.obstacle_centers, p.obstacle_radii
    x, y, th = poses[:, 0].copy(), poses[:, 1].copy(), poses[:, 2].copy()
    n = len(x)
    C0, V = p.target, np.array(p.motion.velocity)
    q0 = np.column_stack((x + d * np.cos(th), y + d * np.sin(th)))
    to_o, to_q = O - C0, q0 - C0
    s = np.where(to_o[None, :, 0] * to_q[:, None, 1] - to_o[None, :, 1] * to_q[:, None, 0] > 0, 1.0, -1.0)
    t = dt * np.arange(1, substeps + 1)[:, None]
    for step in range(steps):
        C = C0 + V * (step * substeps * dt)
        c, sn = np.cos(th), np.sin(th)
        q = np.column_stack((x + d * c, y + d * sn))
        dq = q - C
        e = dq[:, 0] ** 2 + dq[:, 1] ** 2 - l2
        ux, uy = -p.k_a * e * dq[:, 0], -p.k_a * e * dq[:, 1]
        do = q[:, None, :] - O[None]
        delta = np.maximum(np.abs(np.sqrt(do[..., 0] ** 2 + do[..., 1] ** 2) - R), p.distance_epsilon)
        nu = p.k_nu * e * np.sum(s / delta, axis=1)
        sig = np.arctan2(dq[:, 1], dq[:, 0])
        order = np.lexsort((np.arange(n), sig))
        ss = sig[order]
        ahead = np.append(ss[1:] - ss[:-1], ss[0] - ss[-1] + 2 * np.pi)
        gp, gm = np.empty(n), np.empty(n)
        gp[order], gm[order] = ahead, np.roll(ahead, 1)
        nu = nu + k_s * (gp - gm)
        ux, uy = ux - nu * dq[:, 1], uy + nu * dq[:, 0]
        # safety filter: rows, the violators, their QP
        i, j = _floor_pairs(q, sf.sensing_radius)
        ag, ot = np.concatenate((i, j)), np.concatenate((j, i))
        o = np.lexsort((ot, ag))
        ag, ot = ag[o], ot[o]
        rd = q[ag] - q[ot]
        h = rd[:, 0] ** 2 + rd[:, 1] ** 2 - sf.distance ** 2
        ra, rb = -2.0 * rd, 0.5 * sf.gamma * h ** 3
        oa = -2.0 * do
        hb = do[..., 0] ** 2 + do[..., 1] ** 2 - (R + sf.obstacle_margin) ** 2
        ob = sf.gamma * hb ** 3 - (oa[..., 0] * V[0] + oa[..., 1] * V[1])
        bad = np.zeros(n, bool)
        bad[ag[ra[:, 0] * ux[ag] + ra[:, 1] * uy[ag] > rb]] = True
        bad |= (oa[..., 0] * ux[:, None] + oa[..., 1] * uy[:, None] > ob).any(axis=1)
        who = np.nonzero(bad)[0]
        brake = np.zeros(n, bool)
        if who.size:
            sel = bad[ag]
            a2 = np.concatenate((ag[sel], np.repeat(who, len(R))))
            ra2 = np.concatenate((ra[sel], oa[who].reshape(-1, 2)))
            rb2 = np.concatenate((rb[sel], ob[who].reshape(-1)))
            o = np.argsort(a2, kind="stable")
            a2, ra2, rb2 = a2[o], ra2[o], rb2[o]
            neg = np.zeros(n, bool)
            neg[a2[rb2 < 0]] = True  # rows that cannot be active left out, as the package does
            keep = neg[a2] | (rb2 <= 2.0 * (1.0 + 1e-9) * np.hypot(ra2[:, 0], ra2[:, 1]) * np.hypot(ux[a2], uy[a2]))
            a2, ra2, rb2 = a2[keep], ra2[keep], rb2[keep]
            cnt = np.bincount(a2, minlength=n)[who]
            first = np.cumsum(cnt) - cnt
            for K in np.unique(cnt):  # agents with as many rows together
                idx = np.nonzero(cnt == K)[0]
                rows = first[idx, None] + np.arange(K)
                A, B = ra2[rows], rb2[rows]
                m = idx.size
                u0 = np.column_stack((ux[who[idx]], uy[who[idx]]))
                aa = A[..., 0] ** 2 + A[..., 1] ** 2
                with np.errstate(divide="ignore", invalid="ignore"):
                    tt = (A[..., 0] * u0[:, None, 0] + A[..., 1] * u0[:, None, 1] - B) / aa
                    P = np.stack((u0[:, None, 0] - tt * A[..., 0], u0[:, None, 1] - tt * A[..., 1]), axis=2)
                    k1, k2 = np.triu_indices(K, 1)
                    a1, a2_, b1, b2 = A[:, k1], A[:, k2], B[:, k1], B[:, k2]
                    det = a1[..., 0] * a2_[..., 1] - a1[..., 1] * a2_[..., 0]
                    X = np.stack(((b1 * a2_[..., 1] - b2 * a1[..., 1]) / det,
                                  (a1[..., 0] * b2 - a2_[..., 0] * b1) / det), 2)
                cand = np.concatenate((P, X), axis=1)
                okc = np.concatenate((aa > 0, np.abs(det) > 1e-12 * np.sqrt(aa[:, k1] * aa[:, k2])), 1)
                cand = np.where(okc[..., None], cand, 0.0)
                lhs = A[:, None, :, 0] * cand[..., None, 0] + A[:, None, :, 1] * cand[..., None, 1]
                sc = np.abs(B[:, None]) + np.sqrt(aa[:, None]) * np.sqrt(cand[..., None, 0] ** 2 + cand[..., None, 1] ** 2)
                feas = (lhs <= B[:, None] + 1e-12 * sc).all(axis=2) & okc
                cost = np.where(feas, (cand[..., 0] - u0[:, None, 0]) ** 2 + (cand[..., 1] - u0[:, None, 1]) ** 2,
                                np.inf)
                best = np.argmin(cost, axis=1)
                good = np.isfinite(cost[np.arange(m), best])
                uf = np.where(good[:, None], cand[np.arange(m), best], 0.0)
                ux[who[idx]], uy[who[idx]] = uf[:, 0], uf[:, 1]
                brake[who[idx]] = ~good
        # feed-forward with only the feedback saturated
        tx, ty = V[0] + ux, V[1] + uy
        over = tx * tx + ty * ty > p.u_max ** 2
        aa = ux * ux + uy * uy
        bq = V[0] * ux + V[1] * uy
        cc = V @ V - p.u_max ** 2
        with np.errstate(divide="ignore", invalid="ignore"):
            f = np.where(over, np.minimum((-bq + np.sqrt(bq * bq - aa * cc)) / aa, 1.0), 1.0)
            vc, wc = c * V[0] + sn * V[1], (c * V[1] - sn * V[0]) / d
            vf, wf = c * ux + sn * uy, (c * uy - sn * ux) / d
            f = np.where(np.abs(vc + f * vf) > p.v_max, (np.copysign(p.v_max, vf) - vc) / vf, f)
            f = np.where(np.abs(wc + f * wf) > p.w_max, (np.copysign(p.w_max, wf) - wc) / wf, f)
        v = np.clip(vc + f * vf, -p.v_max, p.v_max)
        w = np.clip(wc + f * wf, -p.w_max, p.w_max)
        v, w = np.where(brake, 0.0, v), np.where(brake, 0.0, w)
        a = w[None, :] * t
        half = th[None, :] + 0.5 * a
        chord = v[None, :] * t * np.sinc(a / (2 * np.pi))
        x, y, th = x + chord[-1] * np.cos(half[-1]), y + chord[-1] * np.sin(half[-1]), th + a[-1]
    return np.column_stack((x, y, th))


def table_all_terms(sizes, repeats) -> None:
    substeps, dt = 4, 1 / 200
    rng = np.random.default_rng(2)
    print("every term on (spacing, safety filter with obstacle rows, moving target), crowded ring:")
    print(f"{'n':>6} {'steps':>6} {'package [agent-steps/s]':>24} {'floor [agent-steps/s]':>22} {'ratio':>6} "
          f"{'real-time factor':>17} {'filter acted':>13}")
    for n in sizes:
        p = all_terms_params(n)
        steps = max(10, min(1000, 400_000 // (n * substeps)))
        poses = crowded_ring(n, p, rng)
        status = np.zeros((5, n), dtype=np.int8)
        a = run_loop(poses, p, 5, substeps, dt, record=False, control_rate=50.0, status=status)
        b = floor_all_terms(poses, p, 5, substeps, dt)
        assert np.allclose(a, b, atol=1e-9), ("floor loop and package disagree", np.abs(a - b).max())
        best_pkg = best_floor = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            run_loop(poses, p, steps, substeps, dt, record=False, control_rate=50.0)
            best_pkg = min(best_pkg, time.perf_counter() - t0)
            t0 = time.perf_counter()
            floor_all_terms(poses, p, steps, substeps, dt)
            best_floor = min(best_floor, time.perf_counter() - t0)
        work = n * steps
        pkg, flo = work / best_pkg, work / best_floor
        rtf = steps * substeps * dt / best_pkg
        acted = np.count_nonzero(status) / status.size
        print(f"{n:>6} {steps:>6} {pkg:>24.3e} {flo:>22.3e} {pkg / flo:>6.2f} {rtf:>16.1f}x {100 * acted:>12.0f}%",
              flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each, best kept")
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 10, 100, 1000, 10000])
    ap.add_argument("--tables", nargs="*", default=["paper", "all"], choices=["paper", "all"])
    args = ap.parse_args()
    if "paper" in args.tables:
        table_paper(args.sizes, args.repeats)
    if "all" in args.tables:
        table_all_terms(args.sizes, args.repeats)


def table_paper(sizes, repeats) -> None:
    p = LawParams(target=[0.0, 0.0], circle_radius=0.1, obstacle_centers=[[1.2, 0.0]],
                  obstacle_radii=[0.2], k_a=20.0, k_nu=5.0, control_point_offset=0.05,
                  u_max=1.0, v_max=1.0, w_max=20.0)
    substeps, dt = 4, 1 / 200
    rng = np.random.default_rng(1)
    print("the paper's law:")
    print(f"{'n':>6} {'steps':>6} {'package [agent-steps/s]':>24} {'floor [agent-steps/s]':>22} {'ratio':>6}")
    for n in sizes:
        steps = max(20, min(2000, 2_000_000 // (n * substeps)))
        poses = np.column_stack((rng.uniform(2, 4, n), rng.uniform(-1, 1, n), np.full(n, np.pi)))
        # same arithmetic: both give the same final poses
        a = run_loop(poses, p, 5, substeps, dt, record=False)
        b = floor_loop(poses, p, 5, substeps, dt)
        assert np.allclose(a, b, atol=1e-9), "floor loop and package disagree"
        best_pkg = best_floor = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            run_loop(poses, p, steps, substeps, dt, record=False)
            best_pkg = min(best_pkg, time.perf_counter() - t0)
            t0 = time.perf_counter()
            floor_loop(poses, p, steps, substeps, dt)
            best_floor = min(best_floor, time.perf_counter() - t0)
        work = n * steps  # agent control steps: the law once, then `substeps` arcs
        pkg, flo = work / best_pkg, work / best_floor
        print(f"{n:>6} {steps:>6} {pkg:>24.3e} {flo:>22.3e} {pkg / flo:>6.2f}", flush=True)


if __name__ == "__main__":
    main()
