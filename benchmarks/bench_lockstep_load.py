"""Lock-step under load: is every run the headless one, or does it say it is not?

Runs ``formation-ros run SCENARIO --mode lockstep --processes`` ``--runs`` times with
``--busy`` busy loops (``python3 -c "while True: pass"``) beside it, and checks each
against ``formation-ros simulate``'s trajectory (the headless simulation, no DDS): a run
is honest when it exits 0 with every pose within 1e-9 m of the headless one, or exits 3
with its "not lock-step" line naming the steps.  Prints one line per run and the counts;
exit code 1 when a run was neither.

    .venv/bin/python benchmarks/bench_lockstep_load.py --runs 3 --busy 2
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from formation_ros.core.scenario import load_scenario  # noqa: E402
from formation_ros.core.simulation import simulate  # noqa: E402

#: Largest distance (m) from the headless trajectory of a run that claims lock-step.
TOLERANCE = 1e-9


def with_trajectory_file(scenario: Path, folder: Path) -> tuple[Path, Path]:
    """A copy of ``scenario`` whose simulator writes its trajectory file into ``folder``."""
    doc = yaml.safe_load(scenario.read_text())
    traj = folder / "trajectory.npz"
    doc.setdefault("simulator", {}).setdefault("ros__parameters", {})["trajectory_file"] = str(traj)
    path = folder / scenario.name
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path, traj


def one_run(scenario: Path, reference: np.ndarray, domain: int) -> tuple[bool, str]:
    """``(honest, what happened)`` for one lock-step run in processes."""
    with tempfile.TemporaryDirectory(prefix="bench_lockstep_") as tmp:
        path, traj = with_trajectory_file(scenario, Path(tmp))
        env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "run", str(path), "--mode", "lockstep",
                            "--processes", "--json", "-q"], env=env, capture_output=True, text=True, timeout=900)
        wall = time.monotonic() - t0
        said = [line for line in r.stderr.splitlines() if "not lock-step" in line]
        if r.returncode not in (0, 3) or not traj.is_file():
            return False, f"exit code {r.returncode}, {wall:.0f} s: {r.stderr.strip()[-300:]}"
        poses = np.load(traj)["poses"]
        gap = float(np.max(np.abs(poses[..., :2] - reference[..., :2]))) if poses.shape == reference.shape \
            else float("inf")
        text = f"exit code {r.returncode}, {wall:.0f} s wall, max |run - headless| = {gap:.1e} m"
        if r.returncode == 0:
            return gap < TOLERANCE and not said, text
        text += "; " + (said[0] if said else "no 'not lock-step' line: " + r.stderr.strip()[-300:])
        return bool(said) and "step" in said[0], text


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", type=Path, default=ROOT / "config" / "paper.yaml")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--busy", type=int, default=2, help="busy loops beside each run")
    p.add_argument("--domain", type=int, default=140)
    args = p.parse_args()
    reference = simulate(load_scenario(args.scenario)).poses
    loops = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(args.busy)]
    counts = {"equal": 0, "said not lock-step": 0, "neither": 0}
    try:
        for k in range(args.runs):
            honest, text = one_run(args.scenario, reference, args.domain)
            kind = "neither" if not honest else ("equal" if text.startswith("exit code 0") else "said not lock-step")
            counts[kind] += 1
            print(f"run {k + 1}/{args.runs}: {kind}: {text}", flush=True)
    finally:
        for loop in loops:
            loop.kill()
            loop.wait()
    print(f"{args.runs} runs with {args.busy} busy loops: " + ", ".join(f"{v} {k}" for k, v in counts.items()))
    return 1 if counts["neither"] else 0


if __name__ == "__main__":
    sys.exit(main())
