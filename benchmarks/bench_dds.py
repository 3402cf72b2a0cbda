#!/usr/bin/env python3
"""The closed loop over DDS against raw rclpy baselines measured in the same run.

For each executor (``events`` = rclpy.experimental.EventsExecutor, ``single`` =
SingleThreadedExecutor, both driven by ``spin_once`` loops):

1. lock-step, 6 robots, one process: formation steps/s ÷ a raw ping-pong that sends
   the same messages per step (/clock + 6 Odometry out, 6 Twist + 6 PoseStamped back,
   no law, no integration) as message objects, and ÷ the same ping-pong sending them as
   CDR bytes as the formation does, and the paper scenario's real-time factor; then the same
   scenario with every term beyond the paper on (spacing, the safety filter with
   obstacle rows, a moving target: config/spacing.yaml plus a target velocity), whose
   agents also listen to each other's odometry and to the target's two topics;
   then the cost of what the agents show: steps/s with markers, trails, distances and
   diagnostics on (``visualize``, ``diagnostics``) ÷ with both off (goal >= 0.9);
2. real time, one process: achieved control rate ÷ commanded at 50 Hz for 6 robots,
   then the largest number of robots still at >= 0.95 of 50 Hz and of 10 Hz, next
   to the raw in-process message throughput (Twist, publish -> callback); the 50 Hz
   search again with every term on;
3. the same real-time search with one process per node (``--processes``).

Peak memory: the benchmark process's own peak RSS (in-process runs) and the largest
peak RSS of one node process.  Run on demand (a few minutes)::

    .venv/bin/python benchmarks/bench_dds.py [--executors events single] [--quick]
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

import rclpy  # noqa: E402
from geometry_msgs.msg import PoseStamped, Twist  # noqa: E402
from nav_msgs.msg import Odometry  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402

from formation_ros.nodes.cdr import odometry_bytes, odometry_cdr, pose_stamped_bytes, twist_bytes  # noqa: E402
from formation_ros.nodes.interfaces import QOS  # noqa: E402
from formation_ros.nodes.process import make_executor  # noqa: E402
from formation_ros.runner import RunOptions, run_in_process, run_processes  # noqa: E402
from formation_ros.core.scenario import load_scenario  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
_domain = [40 + os.getpid() % 50]


def next_domain() -> int:
    _domain[0] += 1
    return _domain[0]


def context() -> Context:
    ctx = Context()
    rclpy.init(context=ctx, domain_id=next_domain(), args=[])
    return ctx


# -- raw baselines -----------------------------------------------------------------------

def raw_pingpong(n: int, steps: int, kind: str, as_bytes: bool = False) -> float:
    """Steps/s of a lock-step ping-pong with the formation's messages and no computation:
    message objects, as plain rclpy code sends them (the baseline of the 0.7 goal), or
    ``as_bytes``: sent and read as the formation does, odometry, commands and poses as CDR
    bytes (formation_ros.nodes.cdr) and raw subscriptions (the floor of that technique)."""
    ctx = context()
    hub = Node("hub", context=ctx)
    clock_pub = hub.create_publisher(Clock, "/clock", QOS)
    odom_pubs = [hub.create_publisher(Odometry, f"/r{i}/odom", QOS) for i in range(n)]
    state = {"got": 0, "step": 0, "t0": None, "t1": None}
    children = [f"r{i}/base_link" for i in range(n)]
    odoms = [Odometry() for _ in range(n)]

    def send():
        c = Clock()
        c.clock.sec = k = state["step"]
        clock_pub.publish(c)
        for i, p in enumerate(odom_pubs):
            if as_bytes:
                p.publish(odometry_bytes(k, 0, "odom", children[i], float(k), 0.0, 0.0, 1.0, 0.0, 0.0))
            else:
                m = odoms[i]
                m.header.stamp.sec = k
                m.pose.pose.position.x = float(k)
                p.publish(m)

    def on_cmd(_msg):
        state["got"] += 1
        if state["got"] == n:
            state["got"] = 0
            state["step"] += 1
            if state["step"] >= steps:
                state["t1"] = time.monotonic()
            else:
                send()

    for i in range(n):
        hub.create_subscription(Twist, f"/r{i}/cmd_vel", on_cmd, QOS, raw=as_bytes)
    agents = []
    for i in range(n):
        a = Node("agent", namespace=f"/r{i}", context=ctx)
        cmd_pub = a.create_publisher(Twist, "cmd_vel", QOS)
        pose_pub = a.create_publisher(PoseStamped, "pose", QOS)
        tw, ps = Twist(), PoseStamped()

        def on_odom(m, cmd_pub=cmd_pub, pose_pub=pose_pub, tw=tw, ps=ps):
            if as_bytes:
                sec, nsec, frame, _, (x, y, _) = odometry_cdr(m)
                cmd_pub.publish(twist_bytes(x, 0.0))
                pose_pub.publish(pose_stamped_bytes(sec, nsec, frame, x, y, 0.0, 1.0))
            else:
                tw.linear.x = m.pose.pose.position.x
                cmd_pub.publish(tw)
                ps.header.stamp = m.header.stamp
                pose_pub.publish(ps)

        a.create_subscription(Odometry, "odom", on_odom, QOS, raw=as_bytes)
        # the formation's agents run on /clock (use_sim_time): the same messages arrive here
        a.create_subscription(Clock, "/clock", lambda _m: None, QOS)
        agents.append(a)
    ex = make_executor(kind, ctx)
    for node in [hub, *agents]:
        ex.add_node(node)
    try:
        deadline = time.monotonic() + 20
        while not all(p.get_subscription_count() for p in odom_pubs) and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        state["t0"] = time.monotonic()
        send()
        while state["t1"] is None and time.monotonic() < deadline + 120:
            ex.spin_once(timeout_sec=0.1)
        return steps / (state["t1"] - state["t0"])
    finally:
        for node in [hub, *agents]:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def raw_throughput(kind: str, seconds: float = 2.0) -> float:
    """Twist messages/s from a publisher to a subscription in one process (batches of 20,
    reliable, a queue deep enough to hold a batch)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    ctx = context()
    node = Node("thr", context=ctx)
    pub = node.create_publisher(Twist, "/thr", qos)
    got = [0]
    node.create_subscription(Twist, "/thr", lambda m: got.__setitem__(0, got[0] + 1), qos)
    ex = make_executor(kind, ctx)
    ex.add_node(node)
    try:
        msg, sent = Twist(), 0
        deadline = time.monotonic() + 10
        while got[0] == 0 and time.monotonic() < deadline:  # until matched both ways
            pub.publish(msg)
            ex.spin_once(timeout_sec=0.05)
        while True:  # drain the warm-up messages
            before = got[0]
            ex.spin_once(timeout_sec=0.1)
            if got[0] == before:
                break
        got[0] = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            for _ in range(20):
                pub.publish(msg)
            sent += 20
            while got[0] < sent and time.monotonic() - t0 < seconds + 5:
                ex.spin_once(timeout_sec=0.05)
        return got[0] / (time.monotonic() - t0)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


# -- the formation -----------------------------------------------------------------------

def scenario_file(n: int, rate: float, duration: float, mode: str, tmp: Path) -> Path:
    """The paper's law with ``n`` robots in a column 3 m from the target."""
    poses = "\n".join(f"      r{i}: [3.0, {0.15 * (i - (n - 1) / 2):.3f}, 3.14159]" for i in range(n))
    text = (ROOT / "config" / "paper.yaml").read_text().split("simulator:")[0]
    text = text.replace("control_rate: 50.0", f"control_rate: {rate:.1f}")
    text = text.replace("duration: 25.0", f"duration: {duration:.1f}")
    robots = ", ".join(f"r{i}" for i in range(n))
    text = text.replace("robots: [robot_0, robot_1, robot_2, robot_3, robot_4, robot_5]", f"robots: [{robots}]")
    text = text.replace("ros__parameters:", f"ros__parameters:\n    mode: {mode}", 1)
    text += (f"simulator:\n  ros__parameters:\n    simulation_rate: {2 * rate:.1f}\n"
             f"    odom_rate: {rate:.1f}\n    initial_poses:\n{poses}\n")
    path = tmp / f"bench_{n}_{rate:g}_{mode}.yaml"
    path.write_text(text)
    return path


def all_terms_file(n: int, rate: float, duration: float, mode: str, tmp: Path) -> Path:
    """config/spacing.yaml's terms (spacing, safety filter with obstacle rows) and a moving
    target, for ``n`` robots in a column: the circle grows with n so that D = 0.05 m fits
    (D < 2 l sin(pi/N)), the obstacle stays 1 m beyond it."""
    l = max(0.1, 0.05 * n / math.pi * 1.3)
    x0 = l + 2.9
    poses = "\n".join(f"      r{i}: [{x0:.3f}, {0.15 * (i - (n - 1) / 2):.3f}, 3.14159]" for i in range(n))
    robots = ", ".join(f"r{i}" for i in range(n))
    text = f"""/**:
  ros__parameters:
    mode: {mode}
    target: [0.0, 0.0]
    circle_radius: {l:.4f}
    obstacles: {{x: [{l + 1.1:.4f}], y: [0.0], radius: [0.2]}}
    k_a: {20.0 * (0.1 / l) ** 2:.6f}
    k_nu: 5.0
    k_s: 1.0
    safety: {{enabled: true, distance: 0.05, gamma: 10000.0, sensing_radius: 0.3, obstacles: true,
              obstacle_margin: 0.25}}
    target_motion: {{velocity: [0.0, 0.02]}}
    control_point_offset: 0.05
    u_max: 1.0
    v_max: 1.0
    w_max: 20.0
    control_rate: {rate:.1f}
    duration: {duration:.1f}
    robots: [{robots}]
simulator:
  ros__parameters:
    simulation_rate: {2 * rate:.1f}
    odom_rate: {rate:.1f}
    initial_poses:
{poses}
"""
    path = tmp / f"bench_all_{n}_{rate:g}_{mode}.yaml"
    path.write_text(text)
    return path


def every_term_paper(steps: int):
    """The paper scenario with every term on: config/spacing.yaml and a moving target."""
    sc = load_scenario(ROOT / "config" / "spacing.yaml")
    return sc.with_values(duration=steps / sc.control_rate, **{"target_motion.velocity": [0.0, 0.02]})


def formation_lockstep(kind: str, steps: int, every_term: bool = False, view: bool | None = None,
                       cpu: bool = False):
    """(steps/s, real-time factor) of the paper scenario in lock-step, one process (with
    every term on: :func:`every_term_paper`; with ``cpu``, also the CPU time per step, in
    us, of the thread that spins every node: what the work costs, whatever else the
    machine runs).  ``view``: markers, trails, distances and diagnostics all on (True) or
    all off (False); None keeps the defaults (diagnostics on, markers off)."""
    sc = load_scenario(ROOT / "config" / "paper.yaml")
    dur = steps / sc.control_rate
    sc = every_term_paper(steps) if every_term else sc.with_values(duration=dur)
    if view is not None:
        sc = sc.with_values(visualize=view, diagnostics=view)
    nodes = {}
    run_in_process(sc, RunOptions("lockstep", domain=next_domain(), executor=kind),
                   on_nodes=lambda sim, agents, ctx, ex: nodes.update(sim=sim))
    sim = nodes["sim"]
    wall = sim.wall_finished - sim.wall_started
    if cpu:
        return steps / wall, dur / wall, (sim.cpu_finished - sim.cpu_started) / steps * 1e6
    return steps / wall, dur / wall


def view_code_share(kind: str, steps: int) -> float:
    """The share of a lock-step run's wall time spent in the agents' view code (markers,
    trails, distances, diagnostics: the calls the agent makes after its command, and the
    diagnostics' wall timer), timed from inside: a floor of the cost, free of the noise of
    comparing two runs on a busy machine."""
    from formation_ros.nodes.diagnostics import AgentDiagnostics
    from formation_ros.nodes.visualization import Visualizer

    spent = [0.0]
    originals = {}

    def timed(cls, name):
        fn = getattr(cls, name)
        originals[(cls, name)] = fn

        def wrapper(*a, **k):
            t0 = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                spent[0] += time.perf_counter() - t0
        setattr(cls, name, wrapper)

    for cls, name in ((Visualizer, "on_odometry"), (AgentDiagnostics, "on_odometry"),
                      (AgentDiagnostics, "_on_timer")):
        timed(cls, name)
    try:
        sc = load_scenario(ROOT / "config" / "paper.yaml")
        sc = sc.with_values(duration=steps / sc.control_rate, visualize=True, diagnostics=True)
        nodes = {}
        run_in_process(sc, RunOptions("lockstep", domain=next_domain(), executor=kind),
                       on_nodes=lambda sim, agents, ctx, ex: (nodes.update(sim=sim), spent.__setitem__(0, 0.0)))
        sim = nodes["sim"]
        return spent[0] / (sim.wall_finished - sim.wall_started)
    finally:
        for (cls, name), fn in originals.items():
            setattr(cls, name, fn)


def realtime_in_process(kind: str, n: int, rate: float, duration: float, tmp: Path,
                        every_term: bool = False) -> float:
    """Mean over robots of achieved ÷ commanded control rate, all nodes in this process."""
    make = all_terms_file if every_term else scenario_file
    sc = load_scenario(make(n, rate, duration, "realtime", tmp))
    nodes = {}
    run_in_process(sc, RunOptions("realtime", domain=next_domain(), executor=kind),
                   on_nodes=lambda sim, agents, ctx, ex: nodes.update(agents=agents))
    ratios = []
    for a in nodes["agents"]:
        if a.commands_sent < 2:
            ratios.append(0.0)
            continue
        ratios.append((a.commands_sent - 1) / (a.last_command_at - a.first_command_at) / rate)
    return float(np.mean(ratios))


def vm_hwm_kb(pid: int) -> int:
    """Peak resident set (VmHWM, kB) of a running process, 0 once it is gone."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def realtime_processes(kind: str, n: int, rate: float, duration: float, tmp: Path) -> tuple[float, int]:
    """(mean achieved ÷ commanded rate, largest peak RSS in kB of one node process), a
    process per node.  A raw counter in this process timestamps every cmd_vel (its own
    context and thread), which also samples the node processes' VmHWM."""
    path = scenario_file(n, rate, duration, "realtime", tmp)
    sc = load_scenario(path)
    domain = next_domain()
    ctx = Context()
    rclpy.init(context=ctx, domain_id=domain, args=[])
    node = Node("counter", context=ctx)
    stamps = {f"r{i}": [] for i in range(n)}
    for r in stamps:
        node.create_subscription(Twist, f"/{r}/cmd_vel", lambda _m, r=r: stamps[r].append(time.monotonic()),
                                 QOS, raw=True)
    ex = make_executor(kind, ctx)
    ex.add_node(node)
    stop = threading.Event()
    pids: list[int] = []
    peak = [0]

    def spin():
        last = 0.0
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
            if time.monotonic() - last > 0.5:
                last = time.monotonic()
                peak[0] = max([peak[0]] + [vm_hwm_kb(p) for p in pids])

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    try:
        run_processes(sc, RunOptions("realtime", domain=domain, executor=kind), on_start=pids.extend)
    finally:
        stop.set()
        th.join(5)
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)
    ratios = []
    for r, ts in stamps.items():
        # the steady part: skip the first second of each robot (process start-up)
        ts = [t for t in ts if ts and t > ts[0] + 1.0]
        ratios.append(0.0 if len(ts) < 2 else (len(ts) - 1) / (ts[-1] - ts[0]) / rate)
    return float(np.mean(ratios)), peak[0]


def largest(fn, sizes, threshold=0.95, trials: int = 1):
    """Grow n along ``sizes`` while ``fn(n) >= threshold`` (the best of ``trials`` runs
    at a size that the first does not pass: one 6 s run on this noisy machine moves by
    +-5 % near the knee); returns (largest passing n as text, log): ">= N" when even the
    largest size tried passed."""
    best, log = 0, []
    for n in sizes:
        r = fn(n)
        for _ in range(trials - 1):
            if r >= threshold:
                break
            r = max(r, fn(n))
        log.append((n, r))
        if r < threshold:
            return str(best), log
        best = n
    return f">= {best} (the largest tried)", log


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--executors", nargs="*", default=["events", "single"], choices=["events", "single"])
    ap.add_argument("--steps", type=int, default=1000, help="lock-step steps per measurement")
    ap.add_argument("--rounds", type=int, default=3, help="lock-step rounds (best kept)")
    ap.add_argument("--duration", type=float, default=6.0, help="seconds per real-time trial")
    ap.add_argument("--quick", action="store_true", help="fewer sizes in the searches")
    ap.add_argument("--trials", type=int, default=2, help="in-process real-time searches: runs at a size "
                    "before it counts as failed (best kept)")
    ap.add_argument("--only", choices=["lockstep", "knee"], help="only the lock-step figures, or only the "
                    "in-process 50 Hz searches (paper's law and every term), skipping the rest")
    ap.add_argument("--lockstep-only", action="store_true", help="the same as --only lockstep")
    args = ap.parse_args()
    if args.lockstep_only:
        args.only = "lockstep"
    tmp = Path(tempfile.mkdtemp(prefix="bench_dds_"))
    sizes_in = [6, 12, 24, 48] if args.quick else [6, 12, 18, 24, 36, 48, 72, 96, 144, 192]
    sizes_proc = [6, 12, 24] if args.quick else [6, 12, 18, 24, 36, 48]

    for kind in args.executors:
        print(f"== executor: {kind}")
        if args.only in (None, "lockstep"):
            lockstep_figures(kind, args)
            view_figures(kind, args)
        if args.only == "knee":
            knees(kind, args, tmp, sizes_in, rates=(50.0,))
        elif args.only is None:
            thr = raw_throughput(kind)
            print(f"raw in-process throughput: {thr:9.0f} Twist msgs/s")
            r6 = realtime_in_process(kind, 6, 50.0, args.duration, tmp)
            print(f"real time, 6 robots at 50 Hz, one process: achieved/commanded {r6:.3f} (goal >= 0.99)")
            knees(kind, args, tmp, sizes_in, rates=(50.0, 10.0))
            print(f"peak RSS of this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
            process_knees(kind, args, tmp, sizes_proc)
        sys.stdout.flush()


def lockstep_figures(kind: str, args) -> None:
    raws, floors, ours, rtfs, all_steps, all_rtfs = [], [], [], [], [], []
    for _ in range(args.rounds):  # interleaved, best of each: the machine is noisy
        raws.append(raw_pingpong(6, args.steps, kind))
        floors.append(raw_pingpong(6, args.steps, kind, as_bytes=True))
        o, rtf = formation_lockstep(kind, args.steps, view=False)
        ours.append(o)
        rtfs.append(rtf)
        o, rtf = formation_lockstep(kind, args.steps, every_term=True, view=False)
        all_steps.append(o)
        all_rtfs.append(rtf)
    pairs = sorted(o / r for o, r in zip(ours, raws))
    print(f"lock-step, 6 robots: formation {max(ours):7.1f} steps/s, raw ping-pong {max(raws):7.1f} steps/s "
          f"(best of {args.rounds}), ratio {max(ours) / max(raws):.2f} (goal >= 0.7; per-round "
          f"{', '.join(f'{p:.2f}' for p in pairs)}); paper scenario real-time factor {max(rtfs):.1f}x "
          f"(goal >= 10)")
    print(f"  the same ping-pong with the messages as CDR bytes, as the formation sends them: "
          f"{max(floors):7.1f} steps/s, ratio {max(ours) / max(floors):.2f} (what the law, the integration "
          f"and the nodes' bookkeeping cost beside the messages)")
    per_round = ", ".join(f"{a / o:.2f}" for a, o in zip(all_steps, ours))
    print(f"lock-step, paper scenario with every term on: {max(all_steps):7.1f} steps/s (best of {args.rounds}; "
          f"{max(all_steps) / max(ours):.2f} of the paper's law's, per round {per_round}), real-time factor "
          f"{max(all_rtfs):.1f}x (goal >= 15)")
    sys.stdout.flush()


def view_figures(kind: str, args) -> None:
    """The cost of the views: lock-step steps/s with them all on ÷ all off, interleaved."""
    on, off, cpu_on, cpu_off = [], [], [], []
    for _ in range(2 * args.rounds):  # interleaved, best of each
        r = formation_lockstep(kind, args.steps, view=False, cpu=True)
        off.append(r[0])
        cpu_off.append(r[2])
        r = formation_lockstep(kind, args.steps, view=True, cpu=True)
        on.append(r[0])
        cpu_on.append(r[2])
    per = sorted(a / b for a, b in zip(on, off))
    print(f"lock-step, 6 robots, markers + trails + distances + diagnostics on: {max(on):7.1f} steps/s, "
          f"all off: {max(off):7.1f} steps/s (best of {len(on)}), ratio {max(on) / max(off):.2f} "
          f"(goal >= 0.9; per-round {', '.join(f'{p:.2f}' for p in per)}, median {np.median(per):.2f}); "
          f"CPU of the spinning thread per step: on {min(cpu_on):.0f} us, off {min(cpu_off):.0f} us "
          f"(least of {len(on)}), ratio off/on {min(cpu_off) / min(cpu_on):.2f}")
    shares = [view_code_share(kind, args.steps) for _ in range(3)]
    print(f"time in the view code (timed inside the agents): {100 * min(shares):.1f} % of the run's wall time "
          f"(least of 3; {', '.join(f'{100 * x:.1f}' for x in shares)} %)")
    sys.stdout.flush()


def knees(kind: str, args, tmp: Path, sizes, rates) -> None:
    for rate in rates:
        for every_term in (False, True):
            best, log = largest(lambda n: realtime_in_process(kind, n, rate, args.duration, tmp, every_term), sizes,
                                trials=args.trials)
            steps = ", ".join(f"{n}: {r:.3f}" for n, r in log)
            what = ", every term on" if every_term else ""
            goal = " (goal >= 48)" if every_term and rate == 50.0 else ""
            print(f"real time at {rate:g} Hz, one process{what}: largest n with >= 0.95 = {best}  ({steps}){goal}")
            sys.stdout.flush()


def process_knees(kind: str, args, tmp: Path, sizes) -> None:
    peak = [0]
    for rate in (50.0, 10.0):
        def trial(n):
            r, p = realtime_processes(kind, n, rate, args.duration, tmp)
            peak[0] = max(peak[0], p)
            return r

        best, log = largest(trial, sizes)
        steps = ", ".join(f"{n}: {r:.3f}" for n, r in log)
        print(f"real time at {rate:g} Hz, --processes: largest n with >= 0.95 = {best}  ({steps})")
        sys.stdout.flush()
    print(f"peak RSS of one node process: {peak[0] / 1024:.0f} MB")


if __name__ == "__main__":
    main()
