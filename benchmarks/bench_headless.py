#!/usr/bin/env python3
"""Headless agent-steps per second against a minimal vectorised numpy loop (the floor).

For n = 1, 10, 100, 1 000, 10 000 agents, times ``formation_ros.core.simulation.run_loop``
(the package's law, saturations, mapping and the period's exact arcs, not recording)
and a minimal loop written inline doing the same arithmetic, in the same run, alternating
the two to share the machine's noise.  Prints agent-steps/s for both and the ratio
package/floor (goal: >= 0.5 at n >= 1 000).  Run on demand::

    .venv/bin/python benchmarks/bench_headless.py [--repeats 5]
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from formation_ros.core.law import LawParams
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each, best kept")
    ap.add_argument("--sizes", type=int, nargs="*", default=[1, 10, 100, 1000, 10000])
    args = ap.parse_args()

    p = LawParams(target=[0.0, 0.0], circle_radius=0.1, obstacle_centers=[[1.2, 0.0]],
                  obstacle_radii=[0.2], k_a=20.0, k_nu=5.0, control_point_offset=0.05,
                  u_max=1.0, v_max=1.0, w_max=20.0)
    substeps, dt = 4, 1 / 200
    rng = np.random.default_rng(1)
    print(f"{'n':>6} {'steps':>6} {'package [agent-steps/s]':>24} {'floor [agent-steps/s]':>22} {'ratio':>6}")
    for n in args.sizes:
        steps = max(20, min(2000, 2_000_000 // (n * substeps)))
        poses = np.column_stack((rng.uniform(2, 4, n), rng.uniform(-1, 1, n), np.full(n, np.pi)))
        # same arithmetic: both give the same final poses
        a = run_loop(poses, p, 5, substeps, dt, record=False)
        b = floor_loop(poses, p, 5, substeps, dt)
        assert np.allclose(a, b, atol=1e-9), "floor loop and package disagree"
        best_pkg = best_floor = np.inf
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            run_loop(poses, p, steps, substeps, dt, record=False)
            best_pkg = min(best_pkg, time.perf_counter() - t0)
            t0 = time.perf_counter()
            floor_loop(poses, p, steps, substeps, dt)
            best_floor = min(best_floor, time.perf_counter() - t0)
        work = n * steps  # agent control steps: the law once, then `substeps` arcs
        pkg, flo = work / best_pkg, work / best_floor
        print(f"{n:>6} {steps:>6} {pkg:>24.3e} {flo:>22.3e} {pkg / flo:>6.2f}")


if __name__ == "__main__":
    main()
