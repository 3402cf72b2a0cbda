"""The loop over an imperfect network, headless (core.network): delay, loss, prediction."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from formation_ros.core.metrics import score_poses
from formation_ros.core.network import NetworkModel, delay_margin, simulate_network
from formation_ros.core.simulation import simulate


def scored(sc, traj):
    k = sc.substeps
    return score_poses(traj.times[::k], traj.poses[::k], traj.names, sc)


def test_a_perfect_network_is_the_headless_simulation(paper):
    traj, stats = simulate_network(paper, NetworkModel.of(paper))
    ref = simulate(paper)
    assert np.max(np.abs(traj.poses - ref.poses)) < 1e-9
    assert stats.odom_lost == stats.cmd_lost == stats.stale_steps == stats.stopped_samples == 0
    assert stats.cmd_sent == len(paper.names) * paper.control_steps


def test_50_ms_breaks_the_paper_law_and_prediction_restores_it(paper):
    """The issue's finding, headless: 50 ms one-way (+ 10 % loss) diverges without
    prediction; with it every claim holds and the clearance stays above 0.20 m."""
    for loss in (0.0, 0.1):
        raw = scored(paper, simulate_network(paper, NetworkModel.of(paper, 0.05, loss, 1, prediction=False))[0])
        assert not raw.claims["convergence"]["pass"]
        traj, stats = simulate_network(paper, NetworkModel.of(paper, 0.05, loss, 1, prediction=True))
        rep = scored(paper, traj)
        assert rep.passed, rep.format_table()
        assert min(r.min_clearance for r in rep.robots) > 0.2
        if loss:
            assert 0.07 < stats.odom_lost / stats.odom_sent < 0.13 and 0.07 < stats.cmd_lost / stats.cmd_sent < 0.13


def test_a_pose_older_than_max_pose_age_gives_zero_commands(paper):
    sc = paper.with_values(max_pose_age=0.03)
    traj, stats = simulate_network(sc, NetworkModel.of(sc, 0.05, 0.0, 0))
    assert stats.stale_steps == stats.cmd_sent  # every pose arrives 50 ms old: never a blind command
    assert np.all(traj.commands == 0.0) and np.all(traj.poses == traj.poses[0])


def test_lost_commands_stop_the_robot_after_cmd_timeout(paper):
    """90 % loss: a robot holds each command it receives for at most cmd_timeout (five
    control periods by default, 0.1 s), then stops: it never drives blind longer."""
    assert paper.cmd_timeout == pytest.approx(0.1)
    traj, stats = simulate_network(paper, NetworkModel.of(paper, 0.0, 0.9, 3))
    assert stats.stopped_samples > 0
    dt = 1.0 / paper.simulation_rate
    longest = 0
    for i in range(len(paper.names)):
        c = traj.commands[:-1, i]
        run = 0
        for k in range(len(c)):
            same = k > 0 and np.array_equal(c[k], c[k - 1])
            run = run + 1 if same else 1
            if np.any(c[k] != 0.0):
                longest = max(longest, run)
    # one command held for 0.1 s = 20 samples, then zero; none held longer
    assert 0.1 - 1e-9 <= longest * dt <= 0.1 + dt + 1e-9


def test_delay_margin_of_the_paper_scenario(paper):
    short = paper.with_values(duration=15.0)
    margin, failing = delay_margin(short, prediction=False, grid=(0.0, 0.01, 0.02, 0.03, 0.05))
    assert margin == 0.02 and failing == 0.03
    margin, failing = delay_margin(short, prediction=True, grid=(0.0, 0.05, 0.1, 0.2))
    assert margin == 0.2 and failing is None


@pytest.mark.processes
def test_simulate_and_margin_commands(paper_path):
    def cli(*args):
        return subprocess.run([sys.executable, "-m", "formation_ros.cli", *args], capture_output=True,
                              text=True, timeout=300)

    r = cli("simulate", str(paper_path), "--latency", "0.05", "--loss", "0.1", "--seed", "2", "--json", "-q")
    assert r.returncode == 0, r.stderr
    assert all(c["pass"] for c in json.loads(r.stdout)["claims"].values())
    r = cli("simulate", str(paper_path), "--latency", "0.05", "--no-prediction", "--strict", "-q")
    assert r.returncode == 1 and "FAIL  convergence" in r.stdout and "prediction off" in r.stdout
    for bad, msg in ((["--latency", "-0.1"], "--latency: must be"), (["--latency", "nan"], "--latency: must be"),
                     (["--loss", "1.0"], "--loss: must be"), (["--loss", "-0.5"], "--loss: must be")):
        r = cli("simulate", str(paper_path), *bad)
        assert r.returncode == 2 and r.stderr.startswith(f"formation-ros: error: {msg}"), r.stderr
        assert len(r.stderr.strip().splitlines()) == 1
    r = cli("margin", str(paper_path), "--json", "-q")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["without_prediction"] == {"margin": 0.02, "first_failing": 0.03}
    assert out["with_prediction"]["margin"] >= 0.3
