"""Runs that were not what they say, say so (issue 17): a lock-step step taken without an
agent's command, a real-time stall.  A slow agent that is alive is waited for, so the
run stays the headless one; a dead one is given up on, and its steps are named in the
run's header, the claims marked, exit code 3."""
import json
import re
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import parse_with_step_timeout, poll, process_with, wait_for
from rclpy.clock import Clock, ClockType

from formation_ros.cli import _not_as_said
from formation_ros.core.metrics import score_poses
from formation_ros.core.simulation import simulate
from formation_ros.runner import RunOptions, RunResult, run_in_process



def test_a_slow_agent_that_is_alive_is_waited_for_and_the_run_is_the_headless_one(paper, domain_id):
    """robot_1's agent answers step 10 four step_timeouts late (its node alive all along):
    the simulator waits on that step, names nobody as given up, and the trajectory is the
    headless one to 1e-9 m."""
    sc = parse_with_step_timeout(paper.with_values(duration=0.6), 0.5)
    seen = {}

    def slow_agent(sim, agents, ctx, ex):
        agent = agents[1]
        original = agent.publish_command
        calls = []

        def late(pose=None):
            calls.append(sim.driver.step)
            if len(calls) != 10:
                return original(pose)
            seen["held_at"] = sim.driver.step

            def fire():
                timer.cancel()
                seen["fired_at"] = sim.driver.step  # the simulator did not go on meanwhile
                original(pose)

            timer = agent.create_timer(2.0, fire, clock=Clock(clock_type=ClockType.STEADY_TIME))

        agent.publish_command = late

    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id), on_nodes=slow_agent)
    assert seen["fired_at"] == seen["held_at"] == 9
    assert res.missed_steps == [[] for _ in range(6)] and res.lockstep
    ref = simulate(sc)
    assert np.max(np.abs(res.poses[..., :2] - ref.poses[..., :2])) < 1e-9


@pytest.mark.parametrize("alive", [True, False])
def test_a_silent_agent_makes_every_step_named_and_the_run_not_lockstep(paper, domain_id, alive):
    """robot_1's agent never answers: alive (its cmd_vel publisher there, a hung node), the
    first step waits 12 step_timeouts for it; gone (no publisher: allow_missing_agents),
    one.  Either way every step is taken without it, in RunResult; the header names the
    range, every claim is marked not lock-step, the run is degraded."""
    sc = parse_with_step_timeout(paper.with_values(duration=0.4), 0.5)

    def silence(sim, agents, ctx, ex):
        agents[1].publish_command = lambda pose=None: None
        if not alive:
            agents[1].destroy_publisher(agents[1].cmd.pub)

    t0 = time.monotonic()
    res = run_in_process(sc, RunOptions("lockstep", domain=domain_id, allow_missing_agents=not alive),
                         on_nodes=silence)
    wall = time.monotonic() - t0
    assert wall > 12 * 0.5 if alive else wall < 12 * 0.5
    assert res.missed_steps == [[], [[0, 19]], [], [], [], []] and not res.lockstep
    report = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    text, degraded = _not_as_said(res, report)
    assert degraded
    assert text == ", DEGRADED: not lock-step: steps taken without the agent's command: robot_1 steps 0-19 (20)"
    assert all(c["text"].endswith(" [not lock-step]") and c["not_lockstep"] == "robot_1 steps 0-19 (20)"
               for c in report.claims.values())
    assert "[not lock-step]" in report.format_table()


def test_realtime_stops_and_stalls_are_counted_in_the_header_and_a_stall_degrades():
    names = ("a", "b")
    res = RunResult(np.zeros(1), np.zeros((1, 2, 3)), names, "realtime", np.zeros(2, int), 1.0,
                    timeouts=np.array([3, 0]), stalls=[])
    from formation_ros.core.metrics import Report

    assert _not_as_said(res, Report(robots=())) == (", 3 stops by cmd_timeout (a: 3)", False)
    res.stalls = [2.5, 7.25]
    text, degraded = _not_as_said(res, Report(robots=()))
    assert degraded and text.endswith(", DEGRADED: stalled 2 times (every robot stopped by cmd_timeout at once, "
                                      "at t = 2.50, 7.25 s)")


def _cli(args, domain_id):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    return subprocess.Popen([sys.executable, "-m", "formation_ros.cli", "run", *map(str, args)], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _scenario(tmp_path, paper, duration, step_timeout, trajectory=True):
    import yaml

    doc = yaml.safe_load(paper.text)
    doc["/**"]["ros__parameters"]["duration"] = duration
    doc["simulator"]["ros__parameters"]["step_timeout"] = step_timeout
    if trajectory:
        doc["simulator"]["ros__parameters"]["trajectory_file"] = str(tmp_path / "traj.npz")
    path = tmp_path / "sc.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def _agent_pids(cli, names):
    return [poll(lambda n=n: process_with(cli.pid, f"__ns:=/{n}"), timeout=60, what=f"{n}'s agent") for n in names]


class _Watch:
    """What a probe of the test's domain sees of a run: /clock (s) and the time it last
    moved, and each robot's commanded twist in its odometry."""

    def __init__(self, ros, names):
        from nav_msgs.msg import Odometry
        from rosgraph_msgs.msg import Clock as ClockMsg

        from formation_ros.nodes.interfaces import CLOCK_QOS, QOS

        self.ros, self.t, self.moved_at, self.twist = ros, 0.0, time.monotonic(), {}
        probe = ros.probe()
        probe.create_subscription(ClockMsg, "/clock", self._on_clock, CLOCK_QOS)
        for n in names:
            probe.create_subscription(Odometry, f"/{n}/odom", lambda m, n=n: self.twist.__setitem__(
                n, (m.twist.twist.linear.x, m.twist.twist.angular.z)), QOS)

    def _on_clock(self, msg):
        self.t, self.moved_at = msg.clock.sec + msg.clock.nanosec * 1e-9, time.monotonic()

    def until(self, condition, what, timeout=120.0):
        wait_for(self.ros.executor, condition, timeout=timeout, what=what)


@pytest.mark.processes
def test_processes_lockstep_waits_for_a_stopped_agent_and_equals_headless(ros, paper, tmp_path, domain_id,
                                                                          shm_clean):
    """run --processes, lock-step: robot_0's agent process is SIGSTOPped mid-run (alive, on
    the graph, silent: a loaded machine) until /clock has stood still for 7 s (past
    step_timeout, 5 s, which also bounds the start), then resumed: the simulator waited
    for it, exit code 0, the trajectory is the headless one."""
    path = _scenario(tmp_path, paper, 4.0, 5.0)
    watch = _Watch(ros, [])
    cli = _cli([path, "--processes", "--mode", "lockstep", "--json", "-q"], domain_id)
    try:
        (pid,) = _agent_pids(cli, ["robot_0"])
        watch.until(lambda: watch.t > 1.0, "the run to pass t = 1 s")
        os.kill(pid, signal.SIGSTOP)
        watch.until(lambda: time.monotonic() - watch.moved_at > 7.0, "/clock to stand still for 7 s")
        os.kill(pid, signal.SIGCONT)
        out, err = cli.communicate(timeout=300)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 0, err
    assert "not lock-step" not in err and "Traceback" not in err
    poses = np.load(tmp_path / "traj.npz")["poses"]
    from formation_ros.core.scenario import load_scenario

    ref = simulate(load_scenario(path))
    assert np.max(np.abs(poses[..., :2] - ref.poses[..., :2])) < 1e-9


@pytest.mark.processes
def test_processes_lockstep_with_a_killed_agent_names_its_steps_and_exits_3(ros, paper, tmp_path, domain_id,
                                                                            shm_clean):
    """run --processes, lock-step: robot_0's agent is SIGKILLed mid-run; the simulator
    goes on without it once it is off the graph (about 20 s; at most 12 step_timeouts); exit 3,
    the stderr line names robot_0's steps up to the last, every claim is marked."""
    path = _scenario(tmp_path, paper, 20.0, 5.0, trajectory=False)
    watch = _Watch(ros, [])
    cli = _cli([path, "--processes", "--mode", "lockstep", "--json", "-q"], domain_id)
    try:
        (pid,) = _agent_pids(cli, ["robot_0"])
        watch.until(lambda: watch.t > 1.0, "the run to pass t = 1 s")
        os.kill(pid, signal.SIGKILL)
        out, err = cli.communicate(timeout=400)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 3, err
    assert "no command from robot_0 within " in err  # the simulator's error when it gave up
    line = next(x for x in err.splitlines() if x.startswith("formation-ros: warning: DEGRADED: not lock-step"))
    assert "robot_0 steps " in line and "-999 (" in line, line  # from its death to the last step
    assert "the agent process of robot_0 exited during the run" in err and "Traceback" not in err
    rep = json.loads(out)
    assert all("robot_0 steps" in c["not_lockstep"] for c in rep["claims"].values())


@pytest.mark.processes
@pytest.mark.realtime
def test_processes_realtime_every_agent_stopped_at_once_is_a_stall_exit_3(ros, paper, tmp_path, domain_id,
                                                                          shm_clean):
    """run --processes, real time: every agent process SIGSTOPped until every robot's
    odometry says it is stopped (cmd_timeout), then resumed: the run counts the stops and
    the stall, says so, exits 3."""
    names = [f"robot_{i}" for i in range(6)]
    path = _scenario(tmp_path, paper, 10.0, 5.0, trajectory=False)
    watch = _Watch(ros, names)
    cli = _cli([path, "--processes", "--mode", "realtime", "--json", "-q"], domain_id)
    try:
        pids = _agent_pids(cli, names)
        watch.until(lambda: len(watch.twist) == 6 and all(v != 0.0 for v, _ in watch.twist.values()),
                    "every robot driving")
        for pid in pids:
            os.kill(pid, signal.SIGSTOP)
        watch.until(lambda: all(t == (0.0, 0.0) for t in watch.twist.values()), "every robot stopped", 30)
        for pid in pids:
            os.kill(pid, signal.SIGCONT)
        out, err = cli.communicate(timeout=300)
    finally:
        if cli.poll() is None:
            cli.kill()
    assert cli.returncode == 3, err
    line = next(x for x in err.splitlines() if "stalled" in x)
    assert "stops by cmd_timeout (" in line and re.search(r"DEGRADED: stalled \d+ times? \(every robot", line), line
    assert json.loads(out)["robots"]


@pytest.mark.parametrize("x,frame,resumed", [(1.0, "odom", True), (1e300, "odom", False), (float("nan"), "odom", False),
                                             (1.0, "map", False)])
def test_a_new_simulator_takes_only_a_plausible_latched_last_pose(ros, x, frame, resumed):
    """A latched pose on /a/pose before the simulator starts: taken when finite, in odom
    and inside the world bound (robot a starts there, control point minus the offset);
    otherwise ignored, and a starts at initial_poses."""
    import math

    from geometry_msgs.msg import PoseStamped
    from helpers import AGENT_PARAMS, params

    from formation_ros.nodes.interfaces import LATCHED_QOS
    from formation_ros.nodes.simulator import SimulatorNode

    pub = ros.probe().create_publisher(PoseStamped, "/a/pose", LATCHED_QOS)
    msg = PoseStamped()
    msg.header.frame_id = frame
    msg.pose.position.x, msg.pose.position.y = x, 0.5
    msg.pose.orientation.w = 1.0  # heading 0: the robot is 0.05 m behind its control point
    pub.publish(msg)
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        **AGENT_PARAMS, robots=["a", "b"], mode="lockstep", duration=0.1, control_rate=50.0,
        step_timeout=1.0, allow_missing_agents=True,
        **{"initial_poses.a": [2.0, 0.5, math.pi], "initial_poses.b": [2.0, -0.5, math.pi]})))
    wait_for(ros.executor, lambda: sim.started, timeout=20, what="the simulator's start")
    assert sim.resumed == (["a"] if resumed else [])
    start = sim.trajectory()[1][0]
    assert start[0].tolist() == ([1.0 - 0.05, 0.5, 0.0] if resumed else [2.0, 0.5, math.pi])
    assert start[1].tolist() == [2.0, -0.5, math.pi]
