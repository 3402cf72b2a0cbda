"""The headless closed loop and its metrics, against the paper's claims and known limits."""
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from formation_ros.core.law import LawParams, control_point
from formation_ros.core.metrics import score
from formation_ros.core.scenario import load_scenario, parse_scenario
from formation_ros.core.simulation import simulate


def report_of(sc, law=None):
    tr = simulate(sc, law=law)
    return tr, score(tr.times, tr.control_points, tr.names, law or sc.law,
                     sc.min_clearance, sc.radius_tolerance)


def test_paper_scenario_meets_the_papers_claims(paper):
    tr, rep = report_of(paper)
    assert len(rep.robots) == 6
    for r in rep.robots:
        assert r.min_clearance > 0.20, r  # Fig. 4
        assert r.final_radius_error < 1e-3, r  # Fig. 5: distance to the target -> 0.10 m
        assert r.side_changes == 0, r  # Corollary 1
    assert rep.lyapunov_nonincreasing  # Theorem 1
    assert rep.passed
    # the obstacle really lies across some straight paths: aimed at C, the middle agents would hit it
    q0 = tr.control_points[0]
    O, r_obs = paper.law.obstacle_centers[0], paper.law.obstacle_radii[0]
    hits = 0
    for q in q0:
        d = paper.law.target - q
        s = np.clip(np.dot(O - q, d) / np.dot(d, d), 0, 1)
        hits += np.linalg.norm(q + s * d - O) < r_obs
    assert hits >= 2


def test_turtlebot_scenario_respects_robot_limits(root):
    sc = load_scenario(root / "config" / "turtlebot3.yaml")
    tr, rep = report_of(sc)
    assert rep.passed, rep.format_table()
    assert np.max(np.abs(tr.commands[..., 0])) <= 0.22 + 1e-12
    assert np.max(np.abs(tr.commands[..., 1])) <= 2.84 + 1e-12


def straight_at_obstacle(k_nu):
    """One agent aimed at the target straight through the obstacle's centre."""
    doc = {
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": 0.1,
            "obstacles": {"x": [1.0], "y": [0.0], "radius": [0.2]},
            "k_a": 20.0, "k_nu": 5.0, "control_point_offset": 0.05, "u_max": 1.0, "v_max": 1.0,
            "w_max": 20.0, "duration": 15.0, "robots": ["r"]}},
        "simulator": {"ros__parameters": {"initial_poses": {"r": [2.5, 0.0, np.pi]}}},
    }
    sc = parse_scenario(doc)
    law = dataclasses.replace(sc.law, k_nu=k_nu) if k_nu is not None else None
    return report_of(sc, law)[1]


def test_without_the_regulator_the_agent_hits_the_obstacle():
    without = straight_at_obstacle(0.0)
    assert without.robots[0].min_clearance < -0.1  # went right through the circle
    with_reg = straight_at_obstacle(None)
    assert with_reg.robots[0].min_clearance > 0.05
    assert with_reg.robots[0].final_radius_error < 1e-3


def vertical_line_scenario():
    doc = {
        "/**": {"ros__parameters": {
            "target": [0.0, 0.0], "circle_radius": 0.1,
            "obstacles": {"x": [0.0], "y": [1.2], "radius": [0.2]},
            "k_a": 20.0, "k_nu": 5.0, "control_point_offset": 0.05, "u_max": 1.0, "v_max": 1.0,
            "w_max": 20.0, "duration": 15.0, "robots": ["left", "right"],
            "claims": {"min_clearance": 0.05}}},
        "simulator": {"ros__parameters": {"initial_poses": {
            "left": [-0.2, 3.0, -np.pi / 2], "right": [0.2, 3.0, -np.pi / 2]}}},
    }
    return parse_scenario(doc)


def test_vertical_line_agents_on_both_sides_avoid_the_obstacle():
    sc = vertical_line_scenario()
    tr, rep = report_of(sc)
    assert rep.passed, rep.format_table()
    # each stays on its own side of x = 0 (the line through C and O)
    assert np.all(tr.control_points[:, 0, 0] < 1e-9) and np.all(tr.control_points[:, 1, 0] > -1e-9)


def test_large_k_nu_breaks_the_corollary_but_not_theorem_1(paper):
    law = dataclasses.replace(paper.law, k_nu=20.0)
    _, rep = report_of(paper, law)
    assert not rep.claims["side_of_line"]["pass"]  # known limit: turned more than half a turn
    assert any(r.side_changes > 0 for r in rep.robots)
    assert rep.lyapunov_nonincreasing and rep.claims["convergence"]["pass"]


def test_metrics_detect_violations():
    law = LawParams(target=[0, 0], circle_radius=1.0, obstacle_centers=[[3.0, 0.0]], obstacle_radii=[0.5])
    t = np.linspace(0, 3, 4)
    # robot a: radius error grows once (Lyapunov broken), crosses the line y = 0 twice
    a = np.array([[2.0, 1.0], [1.5, -0.5], [2.5, 0.5], [1.0, 0.0]])
    # robot b: converges at t = 2, passes 0.1 m from the obstacle circle
    b = np.array([[3.0, 0.7], [2.0, 0.5], [1.0, 0.0005], [1.0, 0.0004]])
    q = np.stack([a, b], axis=1)
    rep = score(t, q, ["a", "b"], law, min_clearance=0.2, radius_tolerance=1e-3)
    ra, rb = rep.robots
    assert not ra.lyapunov_nonincreasing and rb.lyapunov_nonincreasing
    assert ra.side_changes == 2 and rb.side_changes == 0
    assert rb.convergence_time == 2.0 and ra.convergence_time == 3.0
    assert rb.min_clearance == pytest.approx(0.2)  # |(3, 0.7) - (3, 0)| - 0.5
    assert not rep.claims["obstacle_clearance"]["pass"]
    assert not rep.claims["lyapunov"]["pass"] and rep.claims["lyapunov"]["robots_failing"] == ["a"]


def test_control_points_and_commands_are_consistent(paper):
    tr = simulate(paper)
    n = len(paper.robots)
    assert tr.poses.shape == (paper.control_steps * paper.substeps + 1, n, 3)
    np.testing.assert_allclose(tr.times[1] - tr.times[0], 1 / paper.simulation_rate)
    np.testing.assert_allclose(tr.control_points[17], control_point(tr.poses[17], 0.05))
    # zero-order hold: the command changes only at control instants
    changes = np.nonzero(np.any(np.diff(tr.commands[:-1, :, 0], axis=0) != 0, axis=1))[0] + 1
    assert np.all(changes % paper.substeps == 0)


@pytest.mark.processes
def test_cli_simulate_json_shape(paper_path):
    r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "simulate", str(paper_path), "--json"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert set(out) >= {"robots", "lyapunov_nonincreasing", "claims"}
    assert [x["name"] for x in out["robots"]] == [f"robot_{i}" for i in range(6)]
    for x in out["robots"]:
        assert set(x) >= {"name", "min_clearance", "final_radius_error", "convergence_time", "side_changes"}
        assert x["min_clearance"] > 0.2 and x["final_radius_error"] < 1e-3
    assert out["lyapunov_nonincreasing"] is True
    assert all(c["pass"] for c in out["claims"].values())


@pytest.mark.processes
def test_cli_table_prints_claims(paper_path):
    r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "simulate", str(paper_path), "-q", "--strict"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.count("PASS") == 4 and "FAIL" not in r.stdout
    assert "robot_5" in r.stdout


def test_robot_limits_below_the_laws_are_clamped_and_counted(paper):
    """The simulated robots' own limits (simulator v_max, w_max): the law's commands beyond
    them are clamped, each on its own, and counted; the law's own limits are not counts."""
    from formation_ros.core.fleet import Fleet, clamp_to_limits

    assert paper.robot_limits == (paper.law.v_max, paper.law.w_max)
    assert simulate(paper).clamped.sum() == 0  # the law saturates at the same limits
    doc = {"/**": {"ros__parameters": {**{k: list(v) if isinstance(v, tuple) else v
                                          for k, v in paper.shared.items()}}},
           "simulator": {"ros__parameters": {**{k: list(v) if isinstance(v, tuple) else v
                                                for k, v in paper.simulator.items()}, "v_max": 0.5, "w_max": 2.0}}}
    sc = parse_scenario(doc)
    assert sc.robot_limits == (0.5, 2.0)
    tr = simulate(sc)
    assert np.abs(tr.commands[..., 0]).max() == 0.5 and np.abs(tr.commands[..., 1]).max() <= 2.0
    assert tr.clamped.min() > 0
    v, w, beyond = clamp_to_limits(np.array([0.5 * (1 + 1e-12), 0.6, -3.0]), np.array([0.0, 0.0, 0.1]), 0.5, 2.0)
    assert beyond.tolist() == [False, True, True] and v.tolist() == [0.5, 0.5, -0.5]
    fleet = Fleet(np.zeros((2, 3)), 0.01, 1, v_max=1.0, w_max=1.0)
    assert fleet.command(1, 1e300, -1e300) and fleet.cmd[1].tolist() == [1.0, -1.0]
    assert not fleet.command(0, 0.5, 0.5) and fleet.clamped.tolist() == [0, 1]


def test_memory_estimate_refuses_what_does_not_fit(paper):
    from formation_ros.core.schema import ScenarioError
    from formation_ros.core.simulation import check_simulate_memory, simulate_bytes

    need = simulate_bytes(paper)
    tr = simulate(paper)
    actual = tr.poses.nbytes + tr.commands.nbytes + tr.control_points.nbytes
    assert actual <= need <= 4 * actual  # an estimate on the safe side, not a wild one
    check_simulate_memory(paper, available=int(2 * need))
    with pytest.raises(ScenarioError) as info:
        check_simulate_memory(paper, available=int(need))
    assert info.value.field == "duration" and "MiB of memory, more than the" in str(info.value)
