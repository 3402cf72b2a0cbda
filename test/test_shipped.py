"""The shipped scenarios beyond the paper (config/spacing.yaml, config/swarm24.yaml): what
their comments and the README say they do, headless and on the command line."""
import subprocess
import sys

import numpy as np
import pytest

from formation_ros.core.law import control_point
from formation_ros.core.metrics import score_poses
from formation_ros.core.scenario import load_scenario
from formation_ros.core.simulation import simulate


def report(sc):
    tr = simulate(sc)
    k = sc.substeps
    return tr, score_poses(tr.times[::k], tr.poses[::k], tr.names, sc)


@pytest.fixture(scope="module")
def spacing(root):
    sc = load_scenario(root / "config" / "spacing.yaml")
    return (sc, *report(sc))


@pytest.fixture(scope="module")
def swarm(root):
    sc = load_scenario(root / "config" / "swarm24.yaml")
    return (sc, *report(sc))


def test_spacing_scenario_spreads_the_paper_robots_and_keeps_them_apart(spacing):
    sc, tr, rep = spacing
    assert rep.passed, rep.format_table()
    gaps = np.array(rep.final_gaps)
    assert np.all(np.abs(gaps - 60.0) < 1.0)  # final gaps within 1 deg of 60 deg
    D = sc.law.safety.distance
    assert min(r.min_separation for r in rep.robots) > D  # above the chosen D
    assert min(r.min_clearance for r in rep.robots) > 0.20  # obstacle clearance still above 0.20 m
    assert rep.claims["lyapunov"]["pass"]  # Theorem 1 (while the filter is inactive) ...
    e = np.abs(np.sum((tr.control_points[::sc.substeps] - sc.law.target) ** 2, axis=2) - sc.law.circle_radius ** 2)
    assert np.all(np.diff(e, axis=0) <= 1e-9 * e.max())  # ... and here even at every sample, filter or not
    assert set(rep.claims) == {"obstacle_clearance", "convergence", "lyapunov", "min_separation", "spacing"}
    assert "side_of_line" in rep.not_claimed
    assert sum(r.filter_active for r in rep.robots) > 0 and sum(r.filter_infeasible for r in rep.robots) == 0


def test_spacing_scenario_needs_the_obstacle_rows(spacing):
    """Measured: the inter-robot rows push robots towards the obstacle; the obstacle rows
    restore the paper's clearance."""
    import dataclasses

    sc, _, rep = spacing
    law = dataclasses.replace(sc.law, safety=dataclasses.replace(sc.law.safety, obstacles=False))
    tr = simulate(sc, law=law)
    q = tr.control_points
    clear = np.hypot(*(q - sc.law.obstacle_centers[0]).transpose(2, 0, 1)) - sc.law.obstacle_radii[0]
    assert clear.min() < 0.2 < min(r.min_clearance for r in rep.robots)


def draw_swarm_starts(obstacles, seed=24, n=24, rmin=3.0, rmax=6.0, gap=0.5, clear=0.5, d=0.1):
    """The recipe in config/swarm24.yaml's comment."""
    rng = np.random.default_rng(seed)
    poses = []
    while len(poses) < n:
        r, a, th = rng.uniform(rmin, rmax), rng.uniform(-np.pi, np.pi), rng.uniform(-np.pi, np.pi)
        p = np.array([r * np.cos(a), r * np.sin(a), th])
        q = control_point(p, d)
        if all(np.hypot(*(q - control_point(x, d))) > gap for x in poses) and \
                all(np.hypot(*(q - o[:2])) > o[2] + clear for o in obstacles):
            poses.append(p)
    return np.round(np.array(poses), 3)


def test_swarm24_starts_are_the_seeded_draw(swarm):
    sc = swarm[0]
    law = sc.law
    obstacles = np.column_stack((law.obstacle_centers, law.obstacle_radii))
    np.testing.assert_array_equal(sc.initial_poses, draw_swarm_starts(obstacles, d=law.control_point_offset))
    assert len(sc.names) == 24 and len(law.obstacle_radii) >= 3 and law.motion.moving


def test_swarm24_all_claims_pass(swarm):
    sc, tr, rep = swarm
    assert rep.passed, rep.format_table()
    assert set(rep.claims) == {"obstacle_clearance", "convergence", "lyapunov", "min_separation", "spacing"}
    assert "while its safety filter is inactive" in rep.claims["lyapunov"]["text"]
    assert sum(r.filter_active for r in rep.robots) > 1000  # the filter did work ...
    assert sum(r.filter_infeasible for r in rep.robots) == 0  # ... and always had a safe command
    assert np.max(np.abs(tr.commands[..., 0])) <= sc.law.v_max and np.max(np.abs(tr.commands[..., 1])) <= sc.law.w_max
    # the ring followed the target: it ends 2.4 m from where it started, robots on the moved circle
    np.testing.assert_allclose(tr.targets[-1], [2.4, -0.6])
    # and came close to an obstacle on the way (the circle passes 0.35 m from the one at (2.4, -2.3))
    assert min(r.min_clearance for r in rep.robots) < 0.5


def test_headless_filter_status_equals_the_one_recomputed_from_the_poses(swarm):
    """What the metrics count for a recorded run (the law again on the scored poses) is
    what the headless run did."""
    from formation_ros.core.metrics import filter_status_of

    sc, tr, _ = swarm
    k = sc.substeps
    again = filter_status_of(tr.times[::k], tr.poses[::k], sc.law, sc.control_rate)
    np.testing.assert_array_equal(again[:-1], tr.filter_status)


@pytest.mark.processes
def test_cli_simulate_spacing_prints_the_new_claims_as_pass(root):
    r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "simulate", str(root / "config" / "spacing.yaml"),
                        "-q", "--strict"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    for line in ("PASS  separation: every pair of control points stayed at least 0.050 m apart",
                 "PASS  spacing: every final angular gap within 1 deg of 60.00 deg",
                 "PASS  Theorem 1:", "PASS  obstacle avoidance:", "PASS  convergence:"):
        assert line in r.stdout, r.stdout
    assert "FAIL" not in r.stdout and "--    Corollary 1 not claimed: the spacing term" in r.stdout


@pytest.mark.processes
def test_cli_run_spacing_over_dds_prints_the_new_claims_as_pass(root, domain_id):
    import os

    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    r = subprocess.run([sys.executable, "-m", "formation_ros.cli", "run", str(root / "config" / "spacing.yaml"),
                        "-q", "--strict", "--duration", "15"], capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    for line in ("PASS  separation: every pair of control points stayed at least 0.050 m apart",
                 "PASS  spacing: every final angular gap within 1 deg of 60.00 deg", "PASS  Theorem 1:"):
        assert line in r.stdout, r.stdout
    assert "FAIL" not in r.stdout and "DDS lockstep" in r.stdout


def test_theorem_1_check_sees_the_filter_break_it(swarm):
    """The zero-order-hold allowance is second order: where the safety filter acted, |e_i|
    grows beyond it, so a run scored as if the filter had never acted fails Theorem 1."""
    from formation_ros.core.metrics import hold_allowance, score

    sc, tr, rep = swarm
    k = sc.substeps
    t, poses = tr.times[::k], tr.poses[::k]
    law = sc.law
    C, C_dot = law.target_state(t)
    hold = hold_allowance(t, poses, law.control_point_offset, C, np.hypot(C_dot[:, 0], C_dot[:, 1]))
    q = control_point(poses, law.control_point_offset)
    honest = score(t, q, tr.names, law, targets=C, filter_status=tr.filter_status, hold=hold)
    blind = score(t, q, tr.names, law, targets=C, filter_status=np.zeros_like(tr.filter_status), hold=hold)
    assert honest.claims["lyapunov"]["pass"] and not blind.claims["lyapunov"]["pass"]
