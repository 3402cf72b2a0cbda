"""Run a scenario over DDS: the simulator node and one agent node per robot.

Two process layouts from the same node classes:

- :func:`run_in_process`: every node in this process, one private ``Context`` (one DDS
  participant per node), one executor driven by ``spin_once``;
- :func:`run_processes`: every node its own OS process, started through the same
  executables ``ros2 run`` uses, each in its own process group; all of them are stopped
  on return, on Ctrl-C and on SIGTERM.

Both return a :class:`RunResult` with the simulator's trajectory (times, poses).
"""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .law import control_point
from .scenario import Scenario, ScenarioError

__all__ = ["RunResult", "RunError", "resolve_domain", "env_domain", "run_in_process", "run_processes",
           "node_parameters", "executable"]


class RunError(RuntimeError):
    """A run that could not complete (a node failed, a deadline passed)."""


@dataclass
class RunResult:
    """A finished run: the simulator's ``times (T,)`` s and ``poses (T, n, 3)`` at every
    integration step, the published odometry ``odom_times (K,)``, ``odom_poses (K, n, 3)``
    (what is scored and recorded), per-robot dropped commands."""

    times: np.ndarray
    poses: np.ndarray
    names: tuple[str, ...]
    mode: str
    dropped: np.ndarray
    wall_time: float
    odom_times: np.ndarray = None
    odom_poses: np.ndarray = None

    def control_points(self, d: float) -> np.ndarray:
        return control_point(self.poses, d)


def resolve_domain(scenario: Scenario, domain: int | None) -> int:
    """The option, else the scenario's ``domain_id``, else ``ROS_DOMAIN_ID``, else 0."""
    if domain is not None:
        if not 0 <= domain <= 232:
            raise ScenarioError("--domain", f"must be a ROS domain id from 0 to 232 (got {domain})")
        return domain
    if scenario.domain_id >= 0:
        return scenario.domain_id
    return env_domain()


def env_domain() -> int:
    """``ROS_DOMAIN_ID`` when it is a number, else 0."""
    env = os.environ.get("ROS_DOMAIN_ID", "")
    return int(env) if env.isdigit() else 0


def _deadline(scenario: Scenario, mode: str) -> float:
    """Wall seconds a run may take before it is declared stuck."""
    if mode == "realtime":
        return scenario.duration + 60.0
    return 120.0 + 2.0 * scenario.duration


def node_parameters(scenario: Scenario, mode: str):
    """``(simulator_overrides, agent_overrides)`` as lists of ``rclpy.parameter.Parameter``."""
    def conv(v):
        return list(v) if isinstance(v, tuple) else v

    shared = {k: conv(v) for k, v in scenario.shared.items()}
    shared["mode"] = mode
    sim = dict(shared)
    sim.update({k: conv(v) for k, v in scenario.simulator.items()})
    agent = dict(shared, use_sim_time=(mode == "lockstep"))
    return to_parameters(sim), to_parameters(agent)


def to_parameters(values: dict):
    """``rclpy.parameter.Parameter`` overrides; empty lists are left out (their type cannot
    be told from an empty value, and every list key defaults to empty)."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in values.items()
            if not (isinstance(v, (list, tuple)) and len(v) == 0)]


def run_in_process(scenario: Scenario, mode: str | None = None, domain: int | None = None,
                   executor: str | None = None, progress: Callable | None = None,
                   timeout: float | None = None, on_nodes: Callable | None = None,
                   log_level: str = "warn", bag: str | None = None) -> RunResult:
    """Run ``scenario`` with all nodes in this process.  ``on_nodes(sim, agents, context,
    executor)`` is called once the nodes exist (tests hook in there).  ``log_level``
    (debug, info, warn, error) applies to every node's logger.  With ``bag``, a recorder
    node writes the run to that MCAP file: the run starts once it is ready, and ends once
    it has every odometry message and command that was sent."""
    import rclpy
    from rclpy.context import Context

    from .agent_node import AgentNode
    from .ros_main import make_executor, spin_until
    from .simulator_node import SimulatorNode

    mode = mode or scenario.mode
    ctx = Context()
    rclpy.init(context=ctx, domain_id=resolve_domain(scenario, domain), args=[])
    nodes = []
    t0 = time.monotonic()
    try:
        from rclpy.logging import LoggingSeverity, set_logger_level

        level = getattr(LoggingSeverity, log_level.upper())
        for logger in ["simulator"] + [f"{name}.agent" for name in scenario.names]:
            set_logger_level(logger, level)
        sim_params, agent_params = node_parameters(scenario, mode)
        if bag is not None:  # start once the recorder has matched everything, and it the simulator
            sim_params += to_parameters({"wait_for_recorder": True, "wait_subscribers": 2})
        sim = SimulatorNode(context=ctx, parameter_overrides=sim_params)
        nodes.append(sim)
        agents = []
        for name in scenario.names:
            agents.append(AgentNode(context=ctx, namespace=f"/{name}", parameter_overrides=agent_params))
            nodes.append(agents[-1])
        recorder = None
        if bag is not None:
            from .recorder_node import RecorderNode

            set_logger_level("recorder", level)
            rec_params = dict(scenario.recorder or {}, robots=list(scenario.names), mode=mode, output=str(bag))
            rec_params.pop("scenario_file", None)
            recorder = RecorderNode(context=ctx, scenario_text=scenario.text, scenario_path=scenario.path,
                                    parameter_overrides=to_parameters(rec_params))
            nodes.append(recorder)
        ex = make_executor(executor, ctx)
        for node in nodes:
            ex.add_node(node)
        if on_nodes is not None:
            on_nodes(sim, agents, ctx, ex)
        deadline = time.monotonic() + (timeout or _deadline(scenario, mode))

        def finished():
            if progress is not None:
                progress(sim.t, scenario.duration, f"t = {sim.t:6.2f} s")
            return sim.done

        while ctx.ok() and not sim.done:
            if time.monotonic() > deadline:
                raise RunError(f"the run did not finish within {deadline - t0:.0f} s "
                               f"(simulated {sim.t:.2f} of {scenario.duration:g} s)")
            spin_until(ex, finished, ctx, timeout=0.2)
        if not sim.done:
            raise KeyboardInterrupt
        if recorder is not None:
            _drain(ex, ctx, recorder, sim, agents)
        times, poses = sim.trajectory()
        odom_times, odom_poses = sim.odometry()
        return RunResult(times, poses, tuple(scenario.names), mode, sim.dropped.copy(),
                         time.monotonic() - t0, odom_times, odom_poses)
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _drain(ex, ctx, recorder, sim, agents, timeout: float = 5.0) -> None:
    """Spin until the recorder holds every odometry message, command and pose that was sent."""
    from .ros_main import spin_until

    counts = recorder.writer.counts

    def complete():
        return (all(counts.get(f"/{r}/odom", 0) >= sim.odom_sent[i] for i, r in enumerate(sim.names))
                and all(counts.get(f"/{r}/{t}", 0) >= a.commands_sent
                        for r, a in zip(sim.names, agents) for t in ("cmd_vel", "pose")))

    if not spin_until(ex, complete, ctx, timeout=timeout):
        print(f"formation-ros: warning: the recorder missed messages within {timeout:g} s", file=sys.stderr)


# -- one process per node ---------------------------------------------------------------

def executable(name: str) -> list[str]:
    """The command that starts executable ``name`` (``agent``, ``simulator``, ...).

    As ``ros2 run`` would: ``lib/formation_ros/<name>`` under an ament prefix; on plain
    Python the console script pip installed beside this interpreter; else
    ``python -m formation_ros.<name>_node`` (the same ``main``)."""
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        exe = Path(prefix) / "lib" / "formation_ros" / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    exe = Path(sys.executable).parent / name
    if exe.is_file() and os.access(exe, os.X_OK) and (exe.read_bytes()[:200].find(b"python") >= 0):
        return [str(exe)]
    return [sys.executable, "-m", f"formation_ros.{name}_node"]


def _signal_group(p: subprocess.Popen, sig: int) -> None:
    """Send ``sig`` to the process group of ``p`` if it still runs."""
    if p.poll() is None:
        try:
            os.killpg(p.pid, sig)
        except ProcessLookupError:
            pass


def _stop(procs: list[subprocess.Popen], grace: float = 20.0) -> list[int]:
    """SIGTERM every still-running process group (a node shuts down cleanly on it, and a
    process still starting Python just ends), wait, SIGKILL what is left; returns the pids
    that had to be killed."""
    for p in procs:
        _signal_group(p, signal.SIGTERM)
    deadline = time.monotonic() + grace
    killed = []
    for p in procs:
        try:
            p.wait(timeout=max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            killed.append(p.pid)
            try:
                os.killpg(p.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            p.wait()
    return killed


class _ClockWatch:
    """Simulated time for the progress display of a lock-step run in other processes: a
    small node of this process on /clock."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rosgraph_msgs.msg import Clock

        from .ros_main import make_executor

        from rclpy.signals import SignalHandlerOptions

        self.t = 0.0
        self.ctx = Context()  # no signal handlers: Ctrl-C/SIGTERM stay with the runner
        rclpy.init(context=self.ctx, domain_id=domain, args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("run_progress", context=self.ctx)
        self.node.create_subscription(Clock, "/clock", self._on_clock, 10)
        self.ex = make_executor(None, self.ctx)
        self.ex.add_node(self.node)

    def _on_clock(self, msg) -> None:
        self.t = msg.clock.sec + msg.clock.nanosec * 1e-9

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.ctx.ok():
            self.ex.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_processes(scenario: Scenario, mode: str | None = None, domain: int | None = None,
                  executor: str | None = None, progress: Callable | None = None,
                  timeout: float | None = None, log=None,
                  on_start: Callable[[list[int]], None] | None = None,
                  log_level: str = "warn", bag: str | None = None) -> RunResult:
    """Run ``scenario`` with every node as its own OS process (needs ``scenario.path``).
    ``on_start(pids)`` gets the node processes' pids once they are all started."""
    if not scenario.path:
        raise ScenarioError("scenario", "--processes needs the scenario as a file")
    mode = mode or scenario.mode
    tmp = Path(tempfile.mkdtemp(prefix="formation_ros_run_"))
    traj = tmp / "trajectory.npz"
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(resolve_domain(scenario, domain))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONWARNINGS", "ignore::DeprecationWarning")  # libraries' import-time noise
    if executor:
        env["FORMATION_ROS_EXECUTOR"] = executor
    params = ["--ros-args", "--log-level", log_level, "--params-file", str(Path(scenario.path).resolve()),
              "-p", f"mode:={mode}"]
    # the nodes' log lines (stderr) go to this process's stderr; their stdout is not ours
    out, err = (log, log) if log is not None else (subprocess.DEVNULL, None)
    procs: list[subprocess.Popen] = []
    names = ["simulator"] + list(scenario.names)
    t0 = time.monotonic()
    old_term = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    if hasattr(signal, "SIGTERM"):
        try:
            signal.signal(signal.SIGTERM, on_term)
        except ValueError:  # not the main thread
            old_term = None
    recorder = None
    watch = None
    try:
        if progress is not None and mode == "lockstep":
            watch = _ClockWatch(int(env["ROS_DOMAIN_ID"]))
        if bag is not None:  # first, so that the simulator can wait for it (wait_subscribers)
            rec_cmd = executable("recorder") + params + [
                "-p", f"output:={Path(bag).resolve()}", "-p", f"scenario_file:={Path(scenario.path).resolve()}"]
            recorder = subprocess.Popen(rec_cmd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                        start_new_session=True)
        for name in scenario.names:
            cmd = executable("agent") + params + [
                "-r", f"__ns:=/{name}", "-p", f"use_sim_time:={'true' if mode == 'lockstep' else 'false'}"]
            procs.append(subprocess.Popen(cmd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                          start_new_session=True))
        sim_cmd = executable("simulator") + params + ["-p", f"trajectory_file:={traj}"]
        if recorder is not None:
            sim_cmd += ["-p", "wait_subscribers:=2", "-p", "wait_for_recorder:=true"]
        sim = subprocess.Popen(sim_cmd, env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                               start_new_session=True)
        procs.insert(0, sim)
        if on_start is not None:
            on_start([p.pid for p in procs] + ([recorder.pid] if recorder else []))
        deadline = t0 + (timeout or _deadline(scenario, mode))
        agents_stopping = False
        while sim.poll() is None:
            if traj.is_file() and not agents_stopping:  # the run is over: stop the agents at
                agents_stopping = True  # once, before their odometry goes stale
                for p in procs[1:]:
                    _signal_group(p, signal.SIGTERM)
            if time.monotonic() > deadline:
                raise RunError(f"the simulator process did not finish within {deadline - t0:.0f} s")
            for name, p in zip(names[1:], procs[1:]):
                if p.poll() is not None and not agents_stopping:
                    raise RunError(f"the agent process of {name} exited early (code {p.returncode})")
            if recorder is not None and recorder.poll() is not None:
                raise RunError(f"the recorder process exited early (code {recorder.returncode})")
            if progress is not None and mode == "realtime":
                progress(time.monotonic() - t0, scenario.duration, f"{time.monotonic() - t0:5.1f} s wall")
            if watch is not None:
                watch.spin(0.1)
                progress(watch.t, scenario.duration, f"t = {watch.t:6.2f} s")
            else:
                time.sleep(0.1)
        if sim.returncode != 0 or not traj.is_file():
            raise RunError(f"the simulator process failed (exit code {sim.returncode})")
        if progress is not None:
            progress(1, 1)
        data = np.load(traj)
        return RunResult(data["times"], data["poses"], tuple(scenario.names), mode, data["dropped"],
                         time.monotonic() - t0, data["odom_times"], data["odom_poses"])
    finally:
        if watch is not None:
            watch.close()
        killed = _stop(procs)
        if recorder is not None:  # last: it gets every message the others sent
            killed += _stop([recorder])
        if old_term is not None:
            signal.signal(signal.SIGTERM, old_term)
        shutil.rmtree(tmp, ignore_errors=True)
        if killed:
            print(f"formation-ros: killed {len(killed)} node process(es) that did not stop on SIGINT",
                  file=sys.stderr)
