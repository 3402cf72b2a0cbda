#!/usr/bin/env python3
"""How many robots ``formation-ros run`` handles, in one process and with ``--processes``.

For each robot count ``n``: a lock-step scenario of ``n`` robots spread on a 3 m circle
around the target (one obstacle, the paper's law), 1 s long (50 control steps), run over
DDS through :func:`~formation_ros.runner.run_in_process` or
:func:`~formation_ros.runner.run_processes`.  A count is *handled* when the run finishes
within the run's own deadline (120 s + 2 x duration in lock-step) and its trajectory is
the headless simulation's to 1e-9 m (so every agent answered every step: none was
dropped by ``step_timeout``).  Printed per count: the wall time to start every node, the
steps/s once started, the whole wall time and the peak memory (this process's RSS in one
process; the sum of the node processes' VmHWM with ``--processes``).  The search stops at
the first count not handled; the largest handled one is what ``runner.MAX_ROBOTS`` holds.

    .venv/bin/python benchmarks/bench_scale.py [--layout in_process processes] [--sizes 50 100 ...]
"""
from __future__ import annotations

import argparse
import math
import os
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_ros_log_"))

from formation_ros.core.scenario import load_scenario  # noqa: E402
from formation_ros.core.simulation import simulate  # noqa: E402
from formation_ros.runner import RunError, RunOptions, _deadline, run_in_process, run_processes  # noqa: E402


def scenario_file(n: int, folder: Path, duration: float = 1.0) -> Path:
    """``n`` robots on a circle of 3 m around the target, facing it."""
    robots = [f"r{i}" for i in range(n)]
    lines = ["/**:", "  ros__parameters:", "    target: [0.0, 0.0]", "    circle_radius: 0.5",
             "    obstacles: {x: [1.3], y: [0.0], radius: [0.3]}", "    k_a: 20.0", "    k_nu: 5.0",
             "    control_point_offset: 0.05", "    u_max: 1.0", "    v_max: 1.0", "    w_max: 20.0",
             f"    duration: {duration!r}", f"    robots: [{', '.join(robots)}]", "simulator:",
             "  ros__parameters:", "    initial_poses:"]
    for i, r in enumerate(robots):
        a = 2 * math.pi * (i + 0.5) / n
        lines.append(f"      {r}: [{3 * math.cos(a)!r}, {3 * math.sin(a)!r}, {a + math.pi!r}]")
    path = folder / f"scale_{n}.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def vm_hwm_kb(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def measure(n: int, layout: str, folder: Path, domain: int) -> dict:
    sc = load_scenario(scenario_file(n, folder))
    marks: dict[str, float] = {}
    t0 = time.monotonic()

    def started(done, total, text=""):
        if done >= total and "started" not in marks:
            marks["started"] = time.monotonic() - t0

    opts = RunOptions("lockstep", domain=domain, start_progress=started,
                      timeout=_deadline(sc, "lockstep"))
    peak = [0]
    try:
        if layout == "in_process":
            res = run_in_process(sc, opts)
            peak[0] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        else:
            pids: list[int] = []
            stop = threading.Event()

            def sample():
                while not stop.is_set():
                    peak[0] = max(peak[0], sum(vm_hwm_kb(p) for p in pids))
                    stop.wait(0.5)

            th = threading.Thread(target=sample, daemon=True)
            th.start()
            try:
                res = run_processes(sc, opts, on_start=pids.extend)
            finally:
                stop.set()
                th.join(2)
    except RunError as err:
        return {"n": n, "handled": False, "why": str(err), "wall": time.monotonic() - t0}
    wall = time.monotonic() - t0
    ref = simulate(sc)
    err = float(np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2]))) if res.poses.shape == ref.poses.shape \
        else math.inf
    start = marks.get("started", 0.0)
    return {"n": n, "handled": err < 1e-9, "why": "" if err < 1e-9 else f"differs from headless by {err:.3g} m",
            "wall": wall, "start": start, "steps_per_s": sc.control_steps / max(1e-9, res.wall_time - start),
            "peak_mb": peak[0] / 1024}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--layout", nargs="+", default=["in_process", "processes"], choices=["in_process", "processes"])
    ap.add_argument("--sizes", nargs="+", type=int, help="robot counts to try, in order")
    args = ap.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="bench_scale_"))
    domain = 60 + os.getpid() % 40
    for layout in args.layout:
        sizes = args.sizes or ([50, 100, 200, 300, 400, 600] if layout == "in_process" else [12, 24, 48, 96, 144, 192])
        print(f"\n{layout}: a 1 s lock-step run (50 steps) per robot count", flush=True)
        print(f"{'n':>6} {'handled':>8} {'start [s]':>10} {'steps/s':>8} {'wall [s]':>9} {'peak [MB]':>10}  note")
        best = 0
        for n in sizes:
            domain += 1
            r = measure(n, layout, folder, domain)
            print(f"{n:>6} {'yes' if r['handled'] else 'no':>8} {r.get('start', math.nan):>10.1f} "
                  f"{r.get('steps_per_s', math.nan):>8.1f} {r['wall']:>9.1f} {r.get('peak_mb', math.nan):>10.0f}  "
                  f"{r['why']}", flush=True)
            if not r["handled"]:
                break
            best = n
        print(f"largest robot count handled ({layout}): {best}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
