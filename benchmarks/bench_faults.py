#!/usr/bin/env python3
"""The fault table, measured: what the formation does when nodes die, links are slow or
lossy, the CPU is starved, and the nodes live on several hosts.

Every case runs the paper scenario (config/paper.yaml) in real time with one process per
node, as on robots, and prints one row: the fault, what was measured, and whether the
wanted behaviour holds.  Run on demand (about ten minutes; the hosts cases need root and
``ip netns``, and are skipped otherwise)::

    .venv/bin/python benchmarks/bench_faults.py [--only NAME ...] [--duration S]

Cases: ``agent_restart``, ``agent_dead``, ``recorder_dead``, ``simulator_restart``,
``agent_stop``, ``loss``, ``delay``, ``delay_loss``, ``bad_link``, ``busy``,
``hosts_subnet``, ``hosts_peers``, ``hosts_localhost``.  All traffic stays on loopback or
inside the network namespaces this script creates (and removes).
"""
from __future__ import annotations

import argparse
import glob
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_LOG_DIR", tempfile.mkdtemp(prefix="bench_faults_log_"))

import yaml  # noqa: E402

from helpers import process_with  # noqa: E402

from formation_ros.runner import executable  # noqa: E402

PAPER = ROOT / "config" / "paper.yaml"
PY = sys.executable
_domain = [20 + os.getpid() % 60]


def next_domain() -> int:
    _domain[0] += 1
    return _domain[0]


def cli(*args, env=None, timeout=300) -> subprocess.CompletedProcess:
    return subprocess.run([PY, "-m", "formation_ros.cli", *args], capture_output=True, text=True,
                          timeout=timeout, env=env)


def run_cmd(*args, domain, **popen) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), PYTHONWARNINGS="ignore::DeprecationWarning")
    return subprocess.Popen([PY, "-m", "formation_ros.cli", "run", *args], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **popen)


def summary(report: dict) -> str:
    rs = report["robots"]
    clear = min(r["min_clearance"] for r in rs)
    err = max(r["final_radius_error"] for r in rs)
    failed = [c for c, v in report["claims"].items() if not v["pass"]]
    return (f"clearance >= {clear:.3f} m, radius error <= {err:.1e} m, "
            + ("all claims PASS" if not failed else f"FAIL: {', '.join(failed)}"))


class Monitor:
    """A node of this process on the run's domain: each robot's odometry and commands."""

    def __init__(self, domain: int, robots):
        import rclpy
        from geometry_msgs.msg import Twist
        from nav_msgs.msg import Odometry
        from rclpy.context import Context
        from rclpy.node import Node

        from formation_ros.nodes.interfaces import QOS
        from formation_ros.nodes.process import make_executor

        self.ctx = Context()
        rclpy.init(context=self.ctx, domain_id=domain, args=[])
        self.node = Node("fault_monitor", context=self.ctx)
        self.odom = {r: [] for r in robots}
        self.cmds = {r: [] for r in robots}
        for r in robots:
            self.node.create_subscription(Odometry, f"/{r}/odom", lambda m, r=r: self.odom[r].append(
                (time.monotonic(), m.pose.pose.position.x, m.pose.pose.position.y)), QOS)
            self.node.create_subscription(Twist, f"/{r}/cmd_vel", lambda m, r=r: self.cmds[r].append(
                (time.monotonic(), m.linear.x, m.angular.z)), QOS)
        self.ex = make_executor("events", self.ctx)
        self.ex.add_node(self.node)

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.01)

    def until(self, cond, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return True
            self.ex.spin_once(timeout_sec=0.01)
        return cond()

    def travel_after(self, robot: str, t0: float) -> float:
        """Distance (m) ``robot`` drove after ``t0`` until it stood still (by its odometry)."""
        pts = [(x, y) for t, x, y in self.odom[robot] if t >= t0]
        dist = 0.0
        for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
            step = math.hypot(x1 - x0, y1 - y0)
            if step < 1e-9:
                break
            dist += step
        return dist

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def clean_shm() -> None:
    for f in glob.glob("/dev/shm/fastrtps_*") + glob.glob("/dev/shm/sem.fastrtps_*"):
        try:
            os.unlink(f)
        except OSError:
            pass


# -- cases ------------------------------------------------------------------------------------

def agent_once_driving(proc, mon: Monitor) -> int:
    """The pid of robot_2's agent process, once robot_2 has driven 0.3 m."""
    pid = None
    deadline = time.monotonic() + 120
    while pid is None:
        if time.monotonic() > deadline or proc.poll() is not None:
            raise RuntimeError("robot_2's agent process did not start")
        pid = process_with(proc.pid, "__ns:=/robot_2")
        mon.spin(0.1)
    if not mon.until(lambda: mon.odom["robot_2"] and mon.odom["robot_2"][-1][1] < 2.7, 120):
        raise RuntimeError("robot_2 did not move")
    return pid


def case_agent_restart(args) -> tuple[str, str, bool]:
    """Kill robot_2's agent (SIGKILL) once it drives, restart it 2 s later."""
    dom = next_domain()
    mon = Monitor(dom, ["robot_2"])
    # 30 s: the restarted robot loses about 3 s and still has time to reach the circle
    proc = run_cmd(str(PAPER), "--processes", "--mode", "realtime", "--duration", "30", "--json", "-q",
                   domain=dom)
    try:
        victim = agent_once_driving(proc, mon)
        cmdline = open(f"/proc/{victim}/cmdline", "rb").read().split(b"\0")[:-1]
        t_kill = time.monotonic()
        os.kill(victim, signal.SIGKILL)
        mon.spin(2.0)
        travel = mon.travel_after("robot_2", t_kill)
        env = dict(os.environ, ROS_DOMAIN_ID=str(dom), PYTHONWARNINGS="ignore::DeprecationWarning")
        again = subprocess.Popen([c.decode() for c in cmdline], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
        out, err = proc.communicate(timeout=120)
        again.send_signal(signal.SIGTERM)
        again.wait(20)
    finally:
        mon.close()
    rep = json.loads(out)
    r2 = next(r for r in rep["robots"] if r["name"] == "robot_2")
    logged = "robot_2: no command for" in err
    ok = travel < 0.15 and logged and r2["final_radius_error"] < 1e-3
    return ("agent SIGKILL, restarted 2 s later",
            f"blind travel {travel:.3f} m after the kill, simulator logged the stop: {logged}; restarted agent "
            f"brought robot_2 to the circle (error {r2['final_radius_error']:.1e} m); {summary(rep)}", ok)


def case_agent_dead(args) -> tuple[str, str, bool]:
    """Kill robot_2's agent, never restart it: the run goes on and is scored (exit 3)."""
    dom = next_domain()
    mon = Monitor(dom, ["robot_2"])
    proc = run_cmd(str(PAPER), "--processes", "--mode", "realtime", "--json", "-q", domain=dom)
    try:
        os.kill(agent_once_driving(proc, mon), signal.SIGKILL)
        out, err = proc.communicate(timeout=120)
    finally:
        mon.close()
    rep = json.loads(out)
    others = [r for r in rep["robots"] if r["name"] != "robot_2"]
    conv = sum(r["final_radius_error"] < 1e-3 for r in others)
    ok = proc.returncode == 3 and conv == 5 and len(rep["robots"]) == 6 and "robot_2" in err
    return ("agent killed, never restarted (run --processes)",
            f"exit code {proc.returncode} (3 = degraded), {len(rep['robots'])} robots scored, {conv} of the other 5 "
            f"converged, the dead agent named: {'robot_2' in err}", ok)


def case_recorder_dead(args) -> tuple[str, str, bool]:
    """SIGKILL the recorder during run --processes --bag."""
    from formation_ros.recording.bag import BagError, read_bag

    dom = next_domain()
    tmp = Path(tempfile.mkdtemp(prefix="bench_faults_"))
    bag = tmp / "run.mcap"
    proc = run_cmd(str(PAPER), "--processes", "--mode", "realtime", "--json", "-q", "--bag", str(bag), domain=dom)
    rec = None
    deadline = time.monotonic() + 60
    while rec is None and time.monotonic() < deadline:
        rec = process_with(proc.pid, executable("recorder")[-1])
        time.sleep(0.1)
    # kill it during the run, not while the nodes start: once odometry is in a flushed chunk
    while time.monotonic() < deadline + 60:
        try:
            if bag.is_file() and any(m.topic == "/robot_0/odom" for m in read_bag(bag).messages):
                break
        except BagError:  # its first bytes are being written: read it again
            pass
        time.sleep(0.2)
    os.kill(rec, signal.SIGKILL)
    out, err = proc.communicate(timeout=120)
    n = len(read_bag(bag).messages)
    rep = json.loads(out)
    ok = proc.returncode == 3 and n > 0 and "recorder" in err and rep["claims"]["convergence"]["pass"]
    shutil.rmtree(tmp, ignore_errors=True)
    clean_shm()
    return ("recorder SIGKILL during run --processes --bag",
            f"exit code {proc.returncode}, run went on ({summary(rep)}); {n} messages readable in the file", ok)


def sim_and_agents(dom: int, tmp: Path, duration: float = 60.0):
    """The paper scenario's simulator and agents as processes of this script (no runner)."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(dom), PYTHONWARNINGS="ignore::DeprecationWarning")
    base = ["--ros-args", "--params-file", str(PAPER), "-p", "mode:=realtime"]
    agents = [subprocess.Popen([*executable("agent"), *base, "-r", f"__ns:=/robot_{i}"], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
              for i in range(6)]

    def simulator():
        return subprocess.Popen([*executable("simulator"), *base, "-p", f"duration:={duration}"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)

    return agents, simulator


def stop_all(procs) -> None:
    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGTERM)
    for p in procs:
        try:
            p.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def case_simulator_restart(args) -> tuple[str, str, bool]:
    """SIGKILL the simulator, start a new one 2 s later: agents zero, wait, resume."""
    dom = next_domain()
    tmp = Path(tempfile.mkdtemp(prefix="bench_faults_"))
    mon = Monitor(dom, ["robot_0"])
    agents, simulator = sim_and_agents(dom, tmp)
    sim = simulator()
    try:
        mon.until(lambda: len(mon.cmds["robot_0"]) > 20, 60)
        os.kill(sim.pid, signal.SIGKILL)
        t_kill = time.monotonic()
        mon.spin(2.0)
        after = [c for c in mon.cmds["robot_0"] if c[0] > t_kill]
        zero_then_quiet = bool(after) and after[-1][1:] == (0.0, 0.0) and sum(c[1:] == (0.0, 0.0) for c in after) == 1
        sim = simulator()
        resumed = mon.until(lambda: any(c[0] > t_kill + 2.0 and c[1] != 0.0 for c in mon.cmds["robot_0"]), 30)
    finally:
        stop_all(agents + [sim])
        mon.close()
        clean_shm()
    return ("simulator SIGKILL + restart",
            f"agents sent one zero command and waited: {zero_then_quiet}; resumed on the new simulator: {resumed}",
            zero_then_quiet and resumed)


def case_agent_stop(args) -> tuple[str, str, bool]:
    """SIGINT and SIGTERM to a driving agent: the last command its robot gets is zero."""
    out = []
    ok = True
    for sig in (signal.SIGINT, signal.SIGTERM):
        dom = next_domain()
        tmp = Path(tempfile.mkdtemp(prefix="bench_faults_"))
        mon = Monitor(dom, ["robot_0"])
        agents, simulator = sim_and_agents(dom, tmp)
        sim = simulator()
        try:
            mon.until(lambda: len(mon.cmds["robot_0"]) > 20, 60)
            os.killpg(agents[0].pid, sig)
            agents[0].wait(20)
            mon.spin(0.5)
            last = mon.cmds["robot_0"][-1][1:]
        finally:
            stop_all(agents + [sim])
            mon.close()
            clean_shm()
        out.append(f"{signal.Signals(sig).name}: last cmd_vel (v, w) = ({last[0]:g}, {last[1]:g})")
        ok = ok and last == (0.0, 0.0)
    return ("Ctrl-C / SIGTERM of an agent", "; ".join(out), ok)


def network_case(name: str, latency: float, loss: float, want_converge: bool):
    def case(args) -> tuple[str, str, bool]:
        rows, ok = [], True
        for prediction in (True, False):
            path = PAPER
            if not prediction:
                doc = yaml.safe_load(PAPER.read_text())
                doc["/**"]["ros__parameters"]["delay_compensation"] = False
                path = Path(tempfile.mkdtemp(prefix="bench_faults_")) / "paper_no_prediction.yaml"
                path.write_text(yaml.safe_dump(doc))
            dom = next_domain()
            proc = run_cmd(str(path), "--processes", "--mode", "realtime", "--json", "-q",
                           "--latency", str(latency), "--loss", str(loss), "--seed", "1", domain=dom)
            out, err = proc.communicate(timeout=300)
            clean_shm()
            if proc.returncode not in (0, 3) or not out.strip():
                rows.append(f"prediction {'on' if prediction else 'off'}: run failed ({err.strip()[-200:]})")
                ok = False
                continue
            rep = json.loads(out)
            rows.append(f"prediction {'on' if prediction else 'off'}: {summary(rep)}")
            if prediction:
                inside = min(r["min_clearance"] for r in rep["robots"]) <= 0.0
                passed = all(c["pass"] for c in rep["claims"].values())
                ok = ok and not inside and (passed or not want_converge)
        return name, "; ".join(rows), ok
    return case


def case_busy(args) -> tuple[str, str, bool]:
    """Two busy loops beside a real-time run."""
    loops = [subprocess.Popen([PY, "-c", "while True: pass"]) for _ in range(2)]
    try:
        dom = next_domain()
        mon = Monitor(dom, ["robot_0"])
        proc = run_cmd(str(PAPER), "--processes", "--mode", "realtime", "--json", "-q", domain=dom)
        try:
            mon.until(lambda: proc.poll() is not None, 200)
            out, err = proc.communicate(timeout=60)
        finally:
            mon.close()
    finally:
        for p in loops:
            p.kill()
    rep = json.loads(out)
    cmds = mon.cmds["robot_0"]
    rate = (len(cmds) - 1) / (cmds[-1][0] - cmds[0][0]) if len(cmds) > 1 else 0.0
    return ("two busy loops beside a run", f"robot_0 got {rate:.1f} commands/s (50 commanded); {summary(rep)}",
            all(c["pass"] for c in rep["claims"].values()))


# -- several hosts: network namespaces ---------------------------------------------------------

HOSTS = ("fr_sim", "fr_a", "fr_b")
HUB = "fr_hub"
SUBNET = "10.77.0"


def ip(*args) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


def make_hosts() -> dict[str, str]:
    """Three namespaces on a bridge (in a fourth namespace): {namespace: address}."""
    remove_hosts()
    ip("netns", "add", HUB)
    ip("-n", HUB, "link", "add", "br0", "type", "bridge")
    ip("-n", HUB, "link", "set", "br0", "up")
    addrs = {}
    for i, h in enumerate(HOSTS, start=1):
        ip("netns", "add", h)
        ip("-n", HUB, "link", "add", f"v{i}", "type", "veth", "peer", "name", "eth0", "netns", h)
        ip("-n", HUB, "link", "set", f"v{i}", "master", "br0", "up")
        ip("-n", h, "addr", "add", f"{SUBNET}.{i}/24", "dev", "eth0")
        ip("-n", h, "link", "set", "eth0", "up", "multicast", "on")
        ip("-n", h, "link", "set", "lo", "up")
        ip("-n", h, "route", "add", "224.0.0.0/4", "dev", "eth0")
        addrs[h] = f"{SUBNET}.{i}"
    return addrs


def remove_hosts() -> None:
    for h in HOSTS + (HUB,):
        subprocess.run(["ip", "netns", "del", h], capture_output=True)


def hosts_available() -> bool:
    return os.geteuid() == 0 and shutil.which("ip") is not None


def hosts_case(name: str, discovery: str, peers: bool, want_ok: bool):
    def case(args) -> tuple[str, str, bool]:
        if not hosts_available():
            return name, "skipped: needs root and ip netns", True
        from formation_ros.core.metrics import score_poses
        from formation_ros.core.scenario import load_scenario
        import numpy as np

        addrs = make_hosts()
        tmp = Path(tempfile.mkdtemp(prefix="bench_faults_hosts_"))
        traj = tmp / "traj.npz"
        dom = next_domain()
        procs = []
        try:
            def env_for(h):
                env = dict(os.environ, ROS_DOMAIN_ID=str(dom), ROS_AUTOMATIC_DISCOVERY_RANGE=discovery,
                           PYTHONWARNINGS="ignore::DeprecationWarning")
                if peers:
                    env["ROS_STATIC_PEERS"] = ";".join(a for k, a in addrs.items() if k != h)
                return env

            base = ["--ros-args", "--params-file", str(PAPER), "-p", "mode:=realtime"]
            for i in range(6):
                h = HOSTS[1 + i % 2]
                procs.append(subprocess.Popen(["ip", "netns", "exec", h, *executable("agent"), *base, "-r",
                                               f"__ns:=/robot_{i}"], env=env_for(h), stdout=subprocess.DEVNULL,
                                              stderr=subprocess.DEVNULL, start_new_session=True))
            t0 = time.monotonic()
            sim = subprocess.Popen(["ip", "netns", "exec", HOSTS[0], *executable("simulator"), *base,
                                    "-p", f"trajectory_file:={traj}", "-p", "step_timeout:=10.0"],
                                   env=env_for(HOSTS[0]), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                   text=True, start_new_session=True)
            procs.append(sim)
            _, err = sim.communicate(timeout=200)
            wall = time.monotonic() - t0
        finally:
            stop_all(procs)
            remove_hosts()
            clean_shm()
        if not traj.is_file():
            line = next((ln for ln in err.splitlines() if "not matched" in ln), err.strip()[-200:])
            text = f"simulator exit code {sim.returncode}: {line.strip()[:160]}"
            return name, text, (not want_ok) and sim.returncode == 1
        sc = load_scenario(PAPER)
        data = np.load(traj)
        rep = score_poses(data["odom_times"], data["odom_poses"], sc.names, sc).to_dict()
        return name, f"{summary(rep)}; {wall:.1f} s wall for a {sc.duration:g} s run", \
            want_ok and all(c["pass"] for c in rep["claims"].values())
    return case


CASES = {
    "agent_restart": case_agent_restart,
    "agent_dead": case_agent_dead,
    "recorder_dead": case_recorder_dead,
    "simulator_restart": case_simulator_restart,
    "agent_stop": case_agent_stop,
    "hosts_subnet": hosts_case("3 hosts, discovery range SUBNET", "SUBNET", False, True),
    "hosts_peers": hosts_case("3 hosts, LOCALHOST + static peers", "LOCALHOST", True, True),
    "hosts_localhost": hosts_case("3 hosts, range LOCALHOST (no peers)", "LOCALHOST", False, False),
    "loss": network_case("10 % loss", 0.0, 0.1, True),
    "delay": network_case("50 ms one-way delay", 0.05, 0.0, True),
    "delay_loss": network_case("50 ms + 10 % loss", 0.05, 0.1, True),
    "bad_link": network_case("200 ms + 20 % loss", 0.2, 0.2, False),
    "busy": case_busy,
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="+", choices=list(CASES), help="run only these cases")
    args = ap.parse_args()
    names = args.only or list(CASES)
    results = []
    for i, name in enumerate(names, start=1):
        print(f"[{i}/{len(names)}] {name} ...", file=sys.stderr, flush=True)
        t0 = time.monotonic()
        try:
            fault, measured, ok = CASES[name](args)
        except Exception as err:  # a case that broke is a finding, not the end of the table
            fault, measured, ok = name, f"the case itself failed: {type(err).__name__}: {err}", False
        results.append((fault, measured, ok))
        print(f"    {'OK  ' if ok else 'FAIL'} {measured} ({time.monotonic() - t0:.0f} s)", file=sys.stderr,
              flush=True)
    print("\n| fault | measured | wanted holds |\n|---|---|---|")
    for fault, measured, ok in results:
        print(f"| {fault} | {measured} | {'yes' if ok else '**no**'} |")


if __name__ == "__main__":
    main()
