"""Faults the paper's decentralisation should survive: a slow, lossy network (a relay
node), an agent killed and restarted, a node dying under the runner, agents that never
come up."""
import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from geometry_msgs.msg import Twist
from helpers import params, parse_with_step_timeout, poll, process_with, wait_for
from nav_msgs.msg import Odometry

from formation_ros.core.metrics import score_poses
from formation_ros.nodes.interfaces import QOS
from formation_ros.nodes.relay import RelayNode
from formation_ros.runner import RunError, RunOptions, executable, run_in_process, run_processes


@pytest.mark.realtime
def test_relay_delays_by_its_delay_and_drops_its_share(ros):
    """Twists through a relay of 50 ms and 30 % loss: each arrives 50 ms (+ a few ms)
    after it was sent, in order, and about 30 % never do."""
    relay = ros.add(RelayNode(context=ros.context, parameter_overrides=params(
        robots=["r"], delay=0.05, loss=0.3, seed=4)))
    probe = ros.probe()
    got = []
    probe.create_subscription(Twist, "/r/cmd_vel", lambda m: got.append((time.monotonic(), m.linear.x)), QOS)
    pub = probe.create_publisher(Twist, "/net/r/cmd_vel", QOS)
    wait_for(ros.executor, lambda: pub.get_subscription_count() and relay._pubs[1].get_subscription_count(),
             what="discovery through the relay")
    sent = {}
    msg = Twist()
    for k in range(200):
        msg.linear.x = float(k)
        sent[float(k)] = time.monotonic()
        pub.publish(msg)
        wait_for(ros.executor, lambda: True)  # one spin between two messages
        t_end = time.monotonic() + 0.005
        while time.monotonic() < t_end:
            ros.executor.spin_once(timeout_sec=0.001)
    wait_for(ros.executor, lambda: relay.forwarded + relay.dropped >= 200 and not relay._queue,
             timeout=60, what="everything through the relay")
    wait_for(ros.executor, lambda: len(got) >= relay.forwarded, timeout=60, what="every forwarded message")
    values = [v for _, v in got]
    assert values == sorted(values)
    assert 0.2 < relay.dropped / 200 < 0.4
    delays = np.array([t - sent[v] for t, v in got])
    assert np.median(delays) == pytest.approx(0.05, abs=0.01) and delays.min() >= 0.05


@pytest.mark.realtime
def test_50_ms_and_10_percent_loss_keep_every_claim(paper, domain_id):
    """The essential case: simulator and agents on two sides of a relay with 50 ms one-way
    delay and 10 % loss; in real time, with delay compensation, every claim holds."""
    sc = paper.with_values(duration=15.0)
    res = run_in_process(sc, RunOptions("realtime", domain=domain_id, latency=0.05, loss=0.1, seed=7))
    rep = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    assert rep.passed, rep.format_table()
    assert min(r.min_clearance for r in rep.robots) > 0.2
    assert res.foreign == []  # the relay is the one source of the robots' topics


def test_missing_agents_at_start_are_an_error_unless_allowed(paper, domain_id):
    """Agents that never match (another domain, another discovery range) used to give a
    run in which no robot moves, with exit code 0: now an error naming them."""
    from formation_ros.nodes.simulator import SimulatorNode

    sc = paper.with_values(duration=0.2)
    sim_only = {}

    def drop_agents(sim, agents, ctx, ex):
        for a in agents:
            ex.remove_node(a)
            a.destroy_node()
        sim_only["sim"] = sim

    sc2 = parse_with_step_timeout(sc, 0.5)
    with pytest.raises(RunError) as info:
        run_in_process(sc2, RunOptions("lockstep", domain=domain_id), on_nodes=drop_agents)
    assert "agents for robot_0, robot_1" in str(info.value) and "allow_missing_agents" in str(info.value)


def _kill_once_robot_2_moves(ros, paper_path, domain_id, args, victim, what, before_kill=None):
    """``run paper --processes --mode realtime --json -q`` plus ``args``; SIGKILL the node
    process whose command line holds ``victim`` once robot_2 has moved 0.3 m (the start
    is over) and ``before_kill()``, when given, returned true; ``(returncode, out, err)``."""
    xs = []
    ros.probe().create_subscription(Odometry, "/robot_2/odom", lambda m: xs.append(m.pose.pose.position.x), QOS)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain_id))
    proc = subprocess.Popen([sys.executable, "-m", "formation_ros.cli", "run", str(paper_path), "--processes",
                             "--mode", "realtime", "--json", "-q", *args],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pid = poll(lambda: process_with(proc.pid, victim), timeout=60, what=what)
        wait_for(ros.executor, lambda: xs and xs[-1] < 2.7, timeout=60, what="robot_2 to move 0.3 m")
        if before_kill is not None:
            poll(before_kill, timeout=60, what="the moment to kill " + what)
        os.kill(pid, signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, out, err


@pytest.mark.processes
@pytest.mark.realtime
def test_runner_survives_a_dead_agent_and_scores_every_robot(paper_path, ros, domain_id, shm_clean):
    """run --processes, real time: robot_2's agent is SIGKILLed once its robot has moved;
    the run goes on, names it, scores all six robots and exits 3 (degraded); the other
    five still converge, robot_2 stops where it was (cmd_timeout)."""
    import json

    code, out, err = _kill_once_robot_2_moves(ros, paper_path, domain_id, ["--duration", "15"], "__ns:=/robot_2",
                                              "robot_2's agent")
    assert code == 3, err
    assert "the agent process of robot_2 exited during the run" in err and "Traceback" not in err
    rep = json.loads(out)
    assert [r["name"] for r in rep["robots"]] == [f"robot_{i}" for i in range(6)]
    assert all(r["final_radius_error"] < 1e-3 for r in rep["robots"] if r["name"] != "robot_2"), out
    stuck = next(r for r in rep["robots"] if r["name"] == "robot_2")
    assert stuck["final_radius_error"] > 0.05  # it stopped where its agent died


@pytest.mark.processes
@pytest.mark.realtime
def test_runner_survives_a_dead_recorder_and_the_file_stays_readable(paper_path, ros, tmp_path, domain_id,
                                                                     shm_clean):
    """run --processes --bag, real time: the recorder is SIGKILLed once the robots move
    (the simulator is up, so the start is over): the run goes on with one warning naming
    it, scores every robot, exits 3 (degraded), and the file is readable up to its last
    chunk."""
    import json

    from formation_ros.recording.bag import read_bag

    bag = tmp_path / "k.mcap"
    before = []

    def on_disk():  # robot_2's odometry in the chunks flushed so far
        return [m for m in read_bag(bag).messages if m.topic == "/robot_2/odom"]

    def flushed():  # a chunk with robot_2's odometry is on disk: kill now
        before[:] = on_disk()
        return bool(before)

    code, out, err = _kill_once_robot_2_moves(ros, paper_path, domain_id, ["--duration", "10", "--bag", str(bag)],
                                              executable("recorder")[-1], "the recorder process", flushed)
    assert code == 3, err
    warned = [x for x in err.splitlines() if "exited during the run" in x]
    assert warned == ["formation-ros: warning: the recorder process exited during the run (code -9); "
                      "the run goes on without it"], err
    assert "Traceback" not in err
    rep = json.loads(out)
    assert [r["name"] for r in rep["robots"]] == [f"robot_{i}" for i in range(6)]
    assert before and len(on_disk()) >= len(before)  # nothing flushed before the kill is lost


@pytest.mark.processes
@pytest.mark.realtime
def test_agent_killed_and_restarted_its_robot_stops_then_converges(ros, tmp_path, shm_clean):
    """An agent process SIGKILLed while its robot drives: the simulator stops the robot
    within cmd_timeout (blind travel bounded) and says so; a new agent process picks the
    robot up and brings it to the circle."""
    from helpers import realtime_scenario

    from formation_ros.nodes.simulator import SimulatorNode

    sc = realtime_scenario(duration=30.0)
    path = tmp_path / "two.yaml"
    path.write_text(sc.text)
    sim = ros.add(SimulatorNode(context=ros.context, parameter_overrides=params(
        **{k: v for k, v in {**sc.shared, **sc.simulator}.items() if not (isinstance(v, tuple) and not v)})))
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.context.get_domain_id()),
               PYTHONWARNINGS="ignore::DeprecationWarning")
    from formation_ros.runner import executable

    exe = executable("agent") + ["--ros-args", "--params-file", str(path)]

    def agent(name):
        return subprocess.Popen(exe + ["-r", f"__ns:=/{name}"], env=env, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL, start_new_session=True)

    procs = [agent("a"), agent("b")]
    try:
        wait_for(ros.executor, lambda: sim.started and sim.poses[0, 0] < 2.3, timeout=90, what="robot a driving")
        procs[0].send_signal(signal.SIGKILL)
        procs[0].wait(10)
        x_kill = sim.poses[0, :2].copy()
        wait_for(ros.executor, lambda: sim.cmd[0].tolist() == [0.0, 0.0], timeout=5, what="robot a stopped")
        blind = float(np.hypot(*(sim.poses[0, :2] - x_kill)))
        assert blind < 0.1 + 0.05  # at most about cmd_timeout (0.1 s) at 1 m/s
        assert sim.driver.timeouts.tolist() == [1, 0]  # counted where the stop is logged
        procs[0] = agent("a")
        target = sc.law.target
        wait_for(ros.executor, lambda: abs(np.hypot(*(sim.poses[0, :2] + 0.05 * np.array(
            [math.cos(sim.poses[0, 2]), math.sin(sim.poses[0, 2])]) - target)) - sc.law.circle_radius) < 1e-3,
            timeout=60, what="robot a on the circle, driven by the new agent")
        # the dead agent's endpoints may linger in the graph: the same node restarted, not a foreign source
        assert sim.publisher_watch.foreign == [] and sim.publisher_watch.warnings == 0
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)


@pytest.mark.processes
@pytest.mark.realtime
def test_a_restarted_simulator_resumes_from_the_robots_last_poses(ros, tmp_path, shm_clean):
    """The simulator process SIGKILLed while the agents drive, a new one started: it takes
    each robot's last pose from its agent's latched ``pose`` and its first odometry is
    where the robots were (not initial_poses), said in one line; the agents drive on."""
    from geometry_msgs.msg import PoseStamped
    from helpers import realtime_scenario

    from formation_ros.core.unicycle import quaternion_to_yaw
    from formation_ros.nodes.interfaces import LATCHED_QOS

    sc = realtime_scenario(duration=60.0)
    path = tmp_path / "two.yaml"
    path.write_text(sc.text)
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros.context.get_domain_id()),
               PYTHONWARNINGS="ignore::DeprecationWarning")
    base = ["--ros-args", "--params-file", str(path)]
    seen = {"a": [], "b": []}
    probe = ros.probe()
    for r in seen:
        probe.create_subscription(Odometry, f"/{r}/odom", lambda m, r=r: seen[r].append(
            (m.pose.pose.position.x, m.pose.pose.position.y, m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)),
            QOS)

    def start(name, *args, ns=None):
        return subprocess.Popen(executable(name) + base + list(args) + (["-r", f"__ns:=/{ns}"] if ns else []),
                                env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)

    procs = [start("agent", ns="a"), start("agent", ns="b"), start("simulator")]
    try:
        wait_for(ros.executor, lambda: seen["b"] and seen["a"] and seen["a"][-1][0] < 2.2, timeout=90,
                 what="robot a driving")
        procs[2].kill()
        procs[2].communicate(timeout=10)
        last = {}  # each agent's last pose (latched), as the robot's position
        for r in seen:
            probe.create_subscription(PoseStamped, f"/{r}/pose", lambda m, r=r: last.__setitem__(r, (
                m.pose.position.x - 0.05 * math.cos(quaternion_to_yaw(0.0, 0.0, m.pose.orientation.z,
                                                                      m.pose.orientation.w)),
                m.pose.position.y - 0.05 * math.sin(quaternion_to_yaw(0.0, 0.0, m.pose.orientation.z,
                                                                      m.pose.orientation.w)))), LATCHED_QOS)
        wait_for(ros.executor, lambda: len(last) == 2, timeout=30, what="the agents' latched last poses")
        restarted = time.time()  # the new simulator's odometry is stamped after this

        def new(r):
            return [p[:2] for p in seen[r] if p[2] > restarted]

        procs[2] = start("simulator")
        wait_for(ros.executor, lambda: all(new(r) for r in seen), timeout=90, what="odometry of the new simulator")
        for r, start_pose in (("a", (2.5, 0.2)), ("b", (2.5, -0.3))):
            first = new(r)[0]
            assert math.dist(first, last[r]) < 0.02, (r, first, last[r])  # where it was, give or take a tick
            assert math.dist(first, start_pose) > 0.2  # not teleported back to its start
        wait_for(ros.executor, lambda: all(abs(math.hypot(*new(r)[-1]) - 0.5) < 0.06 for r in seen), timeout=60,
                 what="the robots on the circle, driven on the new simulator")
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        outs = []
        for p in procs:
            try:
                outs.append(p.communicate(timeout=20)[1])
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                outs.append("")
    said = [x for x in outs[2].splitlines() if "resumed" in x]
    assert len(said) == 1 and "resumed a, b from their agents' last poses (a restarted simulator)" in said[0], outs[2]
    assert "a: commands again: driving" in outs[2] and "b: commands again: driving" in outs[2]
