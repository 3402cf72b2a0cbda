"""Run a scenario over DDS: the simulator node and one agent node per robot (and a
recorder with ``bag``).

:func:`plan_nodes` says which nodes a run has and with which parameters; two layouts
start that same plan from the same node classes:

- :func:`run_in_process`: every node in this process, one private ``Context`` (one DDS
  participant per node), one executor driven by ``spin_once``;
- :func:`run_processes`: every node its own OS process, started through the same
  executables ``ros2 run`` uses, each in its own process group; all of them are stopped
  on return, on Ctrl-C and on SIGTERM.

Both take :class:`RunOptions` and return a :class:`RunResult` with the simulator's
trajectory (times, poses), the published odometry and what was dropped or clamped.
Before anything starts, :func:`preflight` refuses (one line) what would fail later: more
robots than the layout handles (:data:`MAX_ROBOTS`), logs that do not fit in memory, an
output path that cannot be written.  SIGINT and SIGTERM end a run in either layout with
:class:`Interrupted` (no exception is raised inside a callback).
"""
from __future__ import annotations

import contextlib
import copy
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .core.fleet import log_bytes
from .core.law import control_point
from .core.lockstep import missed_of_rows
from .core.memory import check_fits
from .core.plausible import WorldBound, world_bound
from .core.scenario import Scenario
from .core.stamps import stamp_ns
from .core.schema import ScenarioError, path_problem

__all__ = ["RunResult", "RunError", "RunOptions", "NodeSpec", "plan_nodes", "odom_listeners", "resolve_domain",
           "env_domain",
           "run_in_process", "run_processes", "executable", "command_line", "PIP_PREFIX", "preflight",
           "Interrupted", "MAX_ROBOTS", "check_domain"]

#: The largest number of robots ``run`` takes, per layout (``benchmarks/bench_scale.py``
#: measures what this machine handles; beyond it, use ``formation-ros simulate``).
MAX_ROBOTS = {"in_process": 400, "processes": 24}


class RunError(RuntimeError):
    """A run that could not complete (a node failed, a deadline passed).  ``code`` is the
    exit code of the command line: 1, or 2 when a node refused its arguments."""

    def __init__(self, message: str, code: int = 1):
        super().__init__(message)
        self.code = code


class Interrupted(KeyboardInterrupt):
    """The run was stopped by SIGINT or SIGTERM (``signal_name``)."""

    def __init__(self, signum: int):
        self.signal_name = signal.Signals(signum).name
        super().__init__(self.signal_name)


@contextlib.contextmanager
def _signals_to_flag():
    """SIGINT and SIGTERM only append to the yielded list while the block runs (no
    exception inside a callback: the loops look at the list); restored afterwards.
    Outside the main thread, signals are left alone."""
    caught: list[int] = []
    old = {}
    try:
        for sig in (signal.SIGINT, signal.SIGTERM):
            old[sig] = signal.signal(sig, lambda signum, frame: caught.append(signum))
    except ValueError:  # not the main thread
        pass
    try:
        yield caught
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)


@dataclass
class RunResult:
    """A finished run: the simulator's ``times (T,)`` s and ``poses (T, n, 3)`` at every
    integration step, the published odometry ``odom_times (K,)``, ``odom_poses (K, n, 3)``
    (what is scored and recorded), per-robot commands dropped (non-finite) and clamped
    (beyond the robots' limits) by the simulator, and per-robot odometry messages dropped
    (non-finite or implausible) by the agents (``None`` for an agent whose count is unknown: its process was killed),
    the nodes that died during the run (``lost_nodes``: the run went on without them), and
    the robot topics another node than the formation's published on (``foreign``:
    ``"<topic>: <nodes>"``, what the simulator's PublisherWatch saw).
    ``missed_steps``: lock-step, per robot, the ``[first, last]`` ranges of steps the
    simulator took without its command (any: the run is not lock-step); ``timeouts``: real
    time, per robot, the stops by ``cmd_timeout``; ``stalls``: real time, the simulated
    times (s) every driven robot was stopped by it at once."""

    times: np.ndarray
    poses: np.ndarray
    names: tuple[str, ...]
    mode: str
    dropped: np.ndarray
    wall_time: float
    odom_times: np.ndarray = None
    odom_poses: np.ndarray = None
    clamped: np.ndarray = None
    agent_dropped: list = None
    lost_nodes: list = field(default_factory=list)  # died during the run: it went on without them
    foreign: list = field(default_factory=list)  # robot topics with a foreign source: not the formation's run
    missed_steps: list = field(default_factory=list)
    timeouts: np.ndarray = None
    stalls: list = field(default_factory=list)

    @property
    def lockstep(self) -> bool:
        """A lock-step run in which every step had every agent's command."""
        return self.mode == "lockstep" and not any(len(r) for r in self.missed_steps)

    def control_points(self, d: float) -> np.ndarray:
        return control_point(self.poses, d)


@dataclass
class RunOptions:
    """How to run a scenario (every field optional).

    ``mode``: lockstep or realtime (default: the scenario's); ``domain``: ROS domain
    (default: the scenario's ``domain_id``, ``ROS_DOMAIN_ID``, 0); ``executor``: events or
    single; ``progress(done, total, text)``; ``timeout``: wall seconds before the run is
    declared stuck; ``log_level``: the nodes' (debug, info, warn, error); ``bag``: record
    the run to this MCAP file; ``start_progress(done, total, text)``: the nodes coming up;
    ``latency`` (s, one-way) and ``loss`` (probability): a relay node between the robots
    and the agents delays and drops messages (``seed``); ``allow_missing_agents``: start
    without agents not matched within ``step_timeout`` instead of failing;
    ``discovery_range`` (LOCALHOST, SUBNET, SYSTEM_DEFAULT, OFF) and ``static_peers``: how
    the nodes find each other (``ROS_AUTOMATIC_DISCOVERY_RANGE``, ``ROS_STATIC_PEERS``;
    default LOCALHOST unless the environment says otherwise); ``visualize``: the agents
    publish markers, trails and distances (default: the scenario's ``visualize``, off
    unless set; ``formation-ros run`` turns it on)."""

    mode: str | None = None
    domain: int | None = None
    executor: str | None = None
    progress: Callable | None = None
    timeout: float | None = None
    log_level: str = "warn"
    bag: str | None = None
    start_progress: Callable | None = None
    latency: float = 0.0
    loss: float = 0.0
    seed: int = 0
    allow_missing_agents: bool = False
    discovery_range: str | None = None
    static_peers: tuple[str, ...] = ()
    visualize: bool | None = None

    @property
    def relayed(self) -> bool:
        return self.latency > 0.0 or self.loss > 0.0

    def environment(self, env) -> dict:
        """``env`` with the discovery settings of these options."""
        env = dict(env)
        if self.discovery_range:
            env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = self.discovery_range
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        if self.static_peers:
            env["ROS_STATIC_PEERS"] = ";".join(self.static_peers)
        return env


@dataclass
class NodeSpec:
    """One node of a run: its executable (``ros2 run formation_ros <executable>``), its
    namespace, and the parameters it gets on top of the scenario file."""

    executable: str
    namespace: str = ""
    parameters: dict[str, Any] = field(default_factory=dict)
    remaps: dict[str, str] = field(default_factory=dict)

    @property
    def label(self) -> str:
        return self.namespace.strip("/") or self.executable


#: Namespace of the agents' side of a relay.
RELAY_PREFIX = "/net"


def odom_listeners(scenario: Scenario, shared_feed: bool, relayed: bool = False) -> int:
    """Subscriptions each robot's odometry has once every agent is up: its own agent (or
    the relay, ``relayed``), and with the spacing term or the safety filter on the other
    agents too: one per other agent, or with ``shared_feed`` one for the whole process,
    which is also the agent's own (an agent takes its odometry from its feed)."""
    law = scenario.law
    if not (law.spacing.active or law.safety.active) or len(scenario.names) < 2:
        return 1
    if shared_feed:
        return 2 if relayed else 1
    return len(scenario.names)


def scenario_bound(scenario: Scenario) -> WorldBound:
    """The world bound of a run (:func:`~formation_ros.core.plausible.world_bound`): the
    robots' starts, the target's path over the run (its waypoints and where it is at the
    end), the obstacles, grown by how far the fastest robot drives in the run."""
    law = scenario.law
    _, waypoints, _ = law.motion.segments(law.target)
    end, _ = law.motion.state(law.target, scenario.duration)
    obstacles = [(*o, r) for o, r in zip(law.obstacle_centers.tolist(), law.obstacle_radii.tolist())]
    points = [*scenario.initial_poses[:, :2].tolist(), *waypoints.tolist(), end.tolist(), *obstacles]
    return world_bound(points, max(scenario.robot_limits[0], law.v_max) * scenario.duration)


def plan_nodes(scenario: Scenario, mode: str, bag: str | None = None, simulator: bool = True,
               options: RunOptions | None = None, shared_feed: bool = False) -> list[NodeSpec]:
    """The nodes of a run, in start order: the recorder (first, so that the simulator can
    wait for it), the relay (``options`` with a latency or a loss), one agent per robot,
    the simulator.  Their parameters are the scenario file's plus these overrides.  What
    ``run``, ``run --processes`` and the launch file (``launch/formation.launch.py``) start.

    ``simulator=False`` is a run on real robots: no simulator; each robot stands at its
    ``initial_poses`` entry when its driver starts, so with ``pose_source: odom`` its agent
    gets that pose as ``odom_origin`` (its odometry starts at (0, 0, 0) there).
    ``shared_feed``: the agents share one subscription per topic (all in one process)."""
    if not simulator and mode == "lockstep":
        raise ScenarioError("mode", "real robots (no simulator) run in realtime, not lockstep")
    opts = options or RunOptions()
    view = {} if opts.visualize is None else {"visualize": bool(opts.visualize)}
    bound = scenario_bound(scenario).as_list()  # a copy per agent: no YAML alias in run.yaml
    nodes = []
    if bag is not None:
        rec = {"mode": mode, "output": str(bag), **view}
        if scenario.path:
            rec["scenario_file"] = str(Path(scenario.path).resolve())
        nodes.append(NodeSpec("recorder", parameters=rec))
    if opts.relayed:
        nodes.append(NodeSpec("relay", parameters={"robots": list(scenario.names), "delay": opts.latency,
                                                   "loss": opts.loss, "seed": opts.seed,
                                                   "prefix": RELAY_PREFIX}))
    for name in scenario.names:
        agent = {"mode": mode, "use_sim_time": mode == "lockstep", "world_bound": list(bound), **view}
        if not simulator and scenario.shared["pose_source"] == "odom":
            agent["odom_origin"] = list(scenario.simulator[f"initial_poses.{name}"])
        remaps = ({"odom": f"{RELAY_PREFIX}/{name}/odom", "cmd_vel": f"{RELAY_PREFIX}/{name}/cmd_vel"}
                  if opts.relayed else {})
        nodes.append(NodeSpec("agent", f"/{name}", agent, remaps))
    if simulator:
        listeners = odom_listeners(scenario, shared_feed, opts.relayed)
        sim = {"mode": mode, "resume_wait": 0.0}  # its agents start with it: nothing to resume
        if listeners > 1:  # start once every agent listens to every robot it uses
            sim.update(min_odom_subscribers=listeners)
        if bag is not None:  # start once the recorder has matched everything, and it the simulator
            sim.update(min_odom_subscribers=listeners + 1, wait_for_recorder=True)
        if opts.allow_missing_agents:
            sim["allow_missing_agents"] = True
        nodes.append(NodeSpec("simulator", parameters=sim))
    return nodes


def check_static_peers(peers, where: str = "--static-peers") -> None:
    """Each of ``peers`` an IPv4 address or a host name that resolves to one: the middleware
    (Fast DDS) refuses to create any node otherwise ("Unable to resolve peer"); refused
    here in one line naming ``where`` (the option or ``ROS_STATIC_PEERS``)."""
    import ipaddress
    import socket

    for peer in peers:
        try:
            if isinstance(ipaddress.ip_address(peer), ipaddress.IPv4Address):
                continue
            raise ScenarioError(where, f"{peer!r}: an IPv6 address, which the middleware cannot reach; "
                                       "give an IPv4 address or a host name")
        except ValueError:
            pass
        if not peer or ";" in peer:
            raise ScenarioError(where, f"{peer!r} is not one address (give each address as its own argument)")
        try:
            socket.getaddrinfo(peer, None, socket.AF_INET)
        except (OSError, UnicodeError) as err:
            raise ScenarioError(where, f"{peer!r} is not an IPv4 address nor a host name that resolves to one "
                                       f"({getattr(err, 'strerror', None) or err})") from None


def check_domain(domain: int, where: str = "--domain") -> int:
    """A ROS domain id, 0 to 232 (what Fast DDS maps to ports); else refused, naming
    ``where`` (the option or variable it came from)."""
    if isinstance(domain, bool) or not isinstance(domain, int) or not 0 <= domain <= 232:
        raise ScenarioError(where, f"must be a ROS domain id from 0 to 232 (got {domain})")
    return domain


def resolve_domain(scenario: Scenario | None, domain: int | None) -> int:
    """The option, else the scenario's ``domain_id``, else ``ROS_DOMAIN_ID``, else 0."""
    if domain is not None:
        return check_domain(domain)
    if scenario is not None and scenario.shared["domain_id"] >= 0:
        return scenario.shared["domain_id"]
    return env_domain()


def env_domain() -> int:
    """``ROS_DOMAIN_ID`` (0 to 232), else 0 when unset or empty; anything else is refused."""
    env = os.environ.get("ROS_DOMAIN_ID", "").strip()
    if not env:
        return 0
    try:
        value = int(env)
    except ValueError:
        raise ScenarioError("ROS_DOMAIN_ID", f"must be a ROS domain id from 0 to 232 (got {env!r})") from None
    return check_domain(value, "ROS_DOMAIN_ID")


def preflight(scenario: Scenario, processes: bool, bag: str | None = None, mode: str | None = None) -> None:
    """Refuse, before any node starts, what would fail later (:class:`ScenarioError`, one
    line): more robots than the layout handles, the simulator's logs beyond the memory
    available, a trajectory file or bag that cannot be written."""
    layout = "processes" if processes else "in_process"
    n, limit = len(scenario.names), MAX_ROBOTS[layout]
    if n > limit:
        where = "with --processes" if processes else "in one process"
        raise ScenarioError("robots", f"{n} robots is more than run handles {where} ({limit}, measured by "
                            "benchmarks/bench_scale.py); use formation-ros simulate for large fleets (no DDS)")
    steps, sub = scenario.control_steps, scenario.substeps
    samples = steps * sub + 1 if (mode or scenario.mode) == "lockstep" else \
        int(scenario.duration * scenario.simulation_rate) + 1
    check_fits(log_bytes(n, samples, steps + 1), "duration",
               f"run: the simulator's logs of {n} robots for {scenario.duration:g} s at "
               f"{scenario.simulation_rate:g} Hz")
    if scenario.simulator["trajectory_file"]:
        problem = path_problem(scenario.simulator["trajectory_file"])
        if problem:
            raise ScenarioError("simulator.trajectory_file", problem)
    if bag is not None:
        problem = path_problem(bag)
        if problem:
            raise ScenarioError("--bag", problem)


def _deadline(scenario: Scenario, mode: str) -> float:
    """Wall seconds a run may take before it is declared stuck."""
    if mode == "realtime":
        return scenario.duration + 60.0
    return 120.0 + 2.0 * scenario.duration


def to_parameters(values: dict):
    """``rclpy.parameter.Parameter`` overrides; empty lists are left out (their type cannot
    be told from an empty value, and every list key defaults to empty)."""
    from rclpy.parameter import Parameter

    return [Parameter(k, value=list(v) if isinstance(v, tuple) else v) for k, v in values.items()
            if not (isinstance(v, (list, tuple)) and len(v) == 0)]


def _file_values(scenario: Scenario, executable: str) -> dict[str, Any]:
    """What a node gets from the scenario file (``/**`` plus its own section)."""
    own = {"simulator": scenario.simulator, "recorder": scenario.recorder}.get(executable, {})
    return {**scenario.shared, **own}


def run_in_process(scenario: Scenario, options: RunOptions | None = None,
                   on_nodes: Callable | None = None) -> RunResult:
    """Run ``scenario`` with all nodes in this process.  ``on_nodes(sim, agents, context,
    executor)`` is called once the nodes exist (tests hook in there).  With
    ``options.bag``, the run starts once the recorder is ready, and ends once it has every
    odometry message and command that was sent.  SIGINT/SIGTERM (main thread) raise
    :class:`Interrupted` from the loop, never inside a callback."""
    import rclpy
    from rclpy.context import Context
    from rclpy.logging import LoggingSeverity, set_logger_level
    from rclpy.signals import SignalHandlerOptions

    from .nodes.agent import AgentNode
    from .nodes.process import make_executor, spin_until
    from .nodes.recorder import RecorderNode
    from .nodes.relay import RelayNode
    from .nodes.simulator import SimulatorNode

    opts = options or RunOptions()
    mode = opts.mode or scenario.mode
    classes = {"agent": AgentNode, "simulator": SimulatorNode, "recorder": RecorderNode, "relay": RelayNode}
    domain = resolve_domain(scenario, opts.domain)
    if opts.discovery_range or opts.static_peers:  # read by the middleware when the context starts
        os.environ.update(opts.environment(os.environ))
    nodes = []
    t0 = time.monotonic()
    with _signals_to_flag() as caught:
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain, args=[], signal_handler_options=SignalHandlerOptions.NO)
        try:
            level = getattr(LoggingSeverity, opts.log_level.upper())
            sim, agents, recorder = None, [], None
            specs = plan_nodes(scenario, mode, opts.bag, options=opts, shared_feed=True)
            for k, spec in enumerate(specs):
                if caught:
                    raise Interrupted(caught[0])
                values = {**_file_values(scenario, spec.executable), **spec.parameters}
                kwargs = {}
                if spec.executable == "agent" and agents:  # one subscription per topic for all agents
                    kwargs = dict(feed=agents[0].feed)
                if spec.executable == "recorder":
                    shared = {k: scenario.shared[k] for k in ("visualize", "diagnostics", "obstacles.radius")}
                    values = {**scenario.recorder, **shared, "robots": list(scenario.names),
                              "cmd_vel_type": scenario.shared["cmd_vel_type"], **spec.parameters}
                    values.pop("scenario_file", None)
                    kwargs = dict(scenario_text=scenario.text, scenario_path=scenario.path)
                elif spec.executable == "relay":
                    values = dict(spec.parameters)
                if spec.remaps:
                    kwargs["cli_args"] = ["--ros-args"] + [a for k_, v in spec.remaps.items()
                                                           for a in ("-r", f"{k_}:={v}")]
                set_logger_level(f"{spec.namespace.strip('/')}.agent" if spec.namespace else spec.executable,
                                 level)
                node = classes[spec.executable](context=ctx, namespace=spec.namespace or None,
                                                parameter_overrides=to_parameters(values), **kwargs)
                nodes.append(node)
                if spec.executable == "agent":
                    agents.append(node)
                elif spec.executable == "simulator":
                    sim = node
                elif spec.executable == "recorder":
                    recorder = node
                if opts.start_progress is not None:
                    opts.start_progress(k + 1, len(specs), f"{k + 1}/{len(specs)} nodes")
            ex = make_executor(opts.executor, ctx)
            for node in nodes:
                ex.add_node(node)
            if on_nodes is not None:
                on_nodes(sim, agents, ctx, ex)
            deadline = time.monotonic() + (opts.timeout or _deadline(scenario, mode))

            def finished():
                if opts.progress is not None:
                    opts.progress(sim.t, scenario.duration, f"t = {sim.t:6.2f} s")
                return sim.done or bool(caught)

            while ctx.ok() and not sim.done and not caught:
                if time.monotonic() > deadline:
                    raise RunError(f"the run did not finish within {deadline - t0:.0f} s "
                                   f"(simulated {sim.t:.2f} of {scenario.duration:g} s)")
                spin_until(ex, finished, ctx, timeout=0.2)
            if caught:
                raise Interrupted(caught[0])
            if not sim.done:
                raise Interrupted(signal.SIGINT)
            if sim.trajectory_error:
                raise RunError(sim.trajectory_error)
            if sim.failed:
                raise RunError(sim.failed)
            if recorder is not None:
                _drain(ex, ctx, recorder, sim, agents)
            times, poses = sim.trajectory()
            odom_times, odom_poses = sim.odometry()
            return RunResult(times, poses, tuple(scenario.names), mode, sim.dropped.copy(),
                             time.monotonic() - t0, odom_times, odom_poses, sim.clamped.copy(),
                             [a.dropped + sum(a.refused.values()) for a in agents], foreign=sim.publisher_watch.foreign,
                             missed_steps=copy.deepcopy(sim.missed_steps),
                             timeouts=sim.timeouts.copy(), stalls=list(sim.stalls))
        finally:
            for node in nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)


def _drain(ex, ctx, recorder, sim, agents, timeout: float = 5.0) -> None:
    """Spin until the recorder holds every odometry message, command and pose that was
    sent, and every robot-marker array and diagnostics report the agents sent."""
    from .nodes.interfaces import DIAGNOSTICS_TOPIC, MARKERS_TOPIC
    from .nodes.process import spin_until

    counts = recorder.writer.counts

    def complete():
        return (all(counts.get(f"/{r}/odom", 0) >= sim.odom_sent[i] for i, r in enumerate(sim.names))
                and all(counts.get(f"/{r}/{t}", 0) >= a.commands_sent
                        for r, a in zip(sim.names, agents) for t in ("cmd_vel", "pose"))
                and counts.get(MARKERS_TOPIC, 0) >= sum(a.visual.published for a in agents)
                and (DIAGNOSTICS_TOPIC not in recorder.subscriptions_by_topic
                     or counts.get(DIAGNOSTICS_TOPIC, 0) >= sum(a.diagnostics.sent for a in agents)))

    if not spin_until(ex, complete, ctx, timeout=timeout):
        print(f"formation-ros: warning: the recorder missed messages within {timeout:g} s", file=sys.stderr)


# -- one process per node ---------------------------------------------------------------

#: pip puts the node executables on PATH with this prefix (``formation-ros-agent``); a
#: colcon install has them as ``lib/formation_ros/agent`` (``ros2 run formation_ros agent``).
PIP_PREFIX = "formation-ros-"


def executable(name: str) -> list[str]:
    """The command that starts executable ``name`` (``agent``, ``simulator``, ...).

    As ``ros2 run`` would: ``lib/formation_ros/<name>`` under an ament prefix; on plain
    Python the console script pip installed beside this interpreter
    (``formation-ros-<name>``); else ``python -m formation_ros.nodes.<name>`` (the same ``main``)."""
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        exe = Path(prefix) / "lib" / "formation_ros" / name
        if exe.is_file() and os.access(exe, os.X_OK):
            return [str(exe)]
    for exe in (Path(sys.executable).parent / f"{PIP_PREFIX}{name}", Path(sys.executable).parent / name):
        if exe.is_file() and os.access(exe, os.X_OK) and b"formation_ros" in exe.read_bytes()[:2000]:
            return [str(exe)]
    return [sys.executable, "-m", f"formation_ros.nodes.{name}"]


def _ros_value(v: Any) -> str:
    """A ``-p name:=value`` value as ``ros2 run`` takes it (YAML)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return str(v)


def node_name(spec: NodeSpec) -> str:
    """The fully qualified name of ``spec``'s node (``/robot_0/agent``, ``/simulator``)."""
    return f"{spec.namespace.rstrip('/')}/{spec.executable}" if spec.namespace else f"/{spec.executable}"


def write_overrides(specs: list[NodeSpec], path: Path) -> Path:
    """The run's own values as a parameters file, one section per node by its fully
    qualified name, passed after the scenario file: ROS 2 takes, for each node, the
    entries of its files in the order they first appear, so a section of the scenario
    (``simulator: trajectory_file: ...``) would otherwise beat a ``-p``."""
    import yaml

    doc = {node_name(spec): {"ros__parameters": dict(spec.parameters)} for spec in specs if spec.parameters}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def command_line(spec: NodeSpec, scenario: Scenario, log_level: str = "warn",
                 overrides: Path | None = None) -> list[str]:
    """The command line that starts ``spec`` with the scenario file (what ``ros2 run``
    would run), then ``overrides`` (:func:`write_overrides`) or, without it, ``-p`` rules."""
    cmd = executable(spec.executable) + ["--ros-args", "--log-level", log_level,
                                         "--params-file", str(Path(scenario.path).resolve())]
    if spec.namespace:
        cmd += ["-r", f"__ns:={spec.namespace}"]
    for k, v in spec.remaps.items():
        cmd += ["-r", f"{k}:={v}"]
    if overrides is not None:
        cmd += ["--params-file", str(overrides)]
    else:
        for k, v in spec.parameters.items():
            cmd += ["-p", f"{k}:={_ros_value(v)}"]
    return cmd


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
    """The progress display of a run in other processes: a small node of this process
    that counts the run's nodes on the ROS graph and follows ``/clock`` (lock-step)."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.context import Context
        from rclpy.node import Node
        from rclpy.signals import SignalHandlerOptions
        from rosgraph_msgs.msg import Clock

        from .nodes.interfaces import CLOCK_QOS, CLOCK_TOPIC
        from .nodes.process import make_executor

        self.t = 0.0
        self.ctx = Context()  # no signal handlers: Ctrl-C/SIGTERM stay with the runner
        rclpy.init(context=self.ctx, domain_id=domain, args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.node = Node("run_progress", context=self.ctx)
        self.node.create_subscription(Clock, CLOCK_TOPIC, self._on_clock, CLOCK_QOS)
        self.ex = make_executor(None, self.ctx)
        self.ex.add_node(self.node)

    def _on_clock(self, msg) -> None:
        self.t = stamp_ns(msg.clock) * 1e-9

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end and self.ctx.ok():
            self.ex.spin_once(timeout_sec=max(0.0, end - time.monotonic()))

    def nodes_up(self, names) -> int:
        """How many of the nodes ``names`` (fully qualified) are on the ROS graph."""
        seen = {f"{ns.rstrip('/')}/{n}" for n, ns in self.node.get_node_names_and_namespaces()}
        return len(seen & set(names))

    def close(self) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_processes(scenario: Scenario, options: RunOptions | None = None, log=None,
                  on_start: Callable[[list[int]], None] | None = None) -> RunResult:
    """Run ``scenario`` with every node as its own OS process (needs ``scenario.path``).
    The agents (and the recorder) start first, the simulator once they are all on the
    ROS graph (or after 30 s + 1 s per node: then its start gate names the missing).
    ``on_start(pids)`` gets the node processes' pids once they are all started; ``log``
    is a file for the nodes' output (default: their stderr is this process's).  A node
    process that refuses its parameters (exit code 2) makes a :class:`RunError` with
    code 2, as the same refusal does in one process."""
    if not scenario.path:
        raise ScenarioError("scenario", "--processes needs the scenario as a file")
    opts = options or RunOptions()
    mode = opts.mode or scenario.mode
    progress = opts.progress
    domain = resolve_domain(scenario, opts.domain)
    tmp = Path(tempfile.mkdtemp(prefix="formation_ros_run_"))
    traj = tmp / "trajectory.npz"
    stats = tmp / "stats"
    stats.mkdir()
    env = opts.environment(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["FORMATION_ROS_STATS"] = str(stats)
    if opts.executor:
        env["FORMATION_ROS_EXECUTOR"] = opts.executor
    # the nodes' log lines (stderr) go to this process's stderr; their stdout is not ours
    out, err = (log, log) if log is not None else (subprocess.DEVNULL, None)
    specs = plan_nodes(scenario, mode, opts.bag, options=opts)
    changed = _changed_values(scenario)
    for spec in specs:
        if spec.executable == "simulator":
            spec.parameters["trajectory_file"] = str(traj)
        for k, v in changed.get(spec.executable, {}).items():
            spec.parameters.setdefault(k, v)
    overrides = write_overrides(specs, tmp / "run.yaml")
    t0 = time.monotonic()
    started: list[tuple[NodeSpec, subprocess.Popen]] = []
    watch = None
    with _signals_to_flag() as caught:
        try:
            watch = _ClockWatch(domain)

            def start(spec):
                started.append((spec, subprocess.Popen(command_line(spec, scenario, opts.log_level, overrides),
                                                       env=env, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                                       start_new_session=True)))

            # the agents (and recorder) first, the simulator once they are on the graph: its
            # start gate waits step_timeout for them, and many processes starting at once
            # on a few cores take longer than that
            others = [spec for spec in specs if spec.executable != "simulator"]
            for spec in others:
                if caught:
                    raise Interrupted(caught[0])
                start(spec)
            names = [node_name(spec) for spec in others]
            start_by = time.monotonic() + 30.0 + 1.0 * len(others)
            up = 0
            while up < len(names) and time.monotonic() < start_by:
                if caught:
                    raise Interrupted(caught[0])
                for spec, p in started:
                    if p.poll() is not None:
                        what = f"the agent process of {spec.label}" if spec.executable == "agent" else \
                            f"the {spec.executable} process"
                        raise RunError(f"{what} exited early (code {p.returncode})", 2 if p.returncode == 2 else 1)
                watch.spin(0.1)
                up = watch.nodes_up(names)
                if opts.start_progress is not None:
                    opts.start_progress(up, len(specs), f"{up}/{len(specs)} nodes up")
            start(next(spec for spec in specs if spec.executable == "simulator"))
            sim = next(p for s, p in started if s.executable == "simulator")
            agents = [(s, p) for s, p in started if s.executable == "agent"]
            recorder = next((p for s, p in started if s.executable == "recorder"), None)
            if on_start is not None:
                on_start([sim.pid] + [p.pid for _, p in agents] + ([recorder.pid] if recorder else []))
            deadline = t0 + (opts.timeout or _deadline(scenario, mode))
            agents_stopping = False
            names = [node_name(spec) for spec in specs]
            lost: list[str] = []  # nodes that died during the run: it goes on without them
            while sim.poll() is None:
                if caught:
                    raise Interrupted(caught[0])
                if traj.is_file() and not agents_stopping:  # the run is over: stop the agents at
                    agents_stopping = True  # once, before their odometry goes stale
                    for _, p in agents:
                        _signal_group(p, signal.SIGTERM)
                if time.monotonic() > deadline:
                    raise RunError(f"the simulator process did not finish within {deadline - t0:.0f} s")
                for spec, p in started:
                    if spec.executable == "simulator" or p.poll() is None or spec.label in lost \
                            or (agents_stopping and spec.executable == "agent"):
                        continue
                    what = f"the agent process of {spec.label}" if spec.executable == "agent" else \
                        f"the {spec.executable} process"
                    if p.returncode == 2:  # refused its parameters: bad input, not a fault
                        raise RunError(f"{what} exited early (code 2)", 2)
                    lost.append(spec.label)
                    print(f"formation-ros: warning: {what} exited during the run (code {p.returncode}); "
                          "the run goes on without it", file=sys.stderr)
                watch.spin(0.1)
                if up < len(names) and opts.start_progress is not None:
                    up = max(up, watch.nodes_up(names))
                    opts.start_progress(up, len(names), f"{up}/{len(names)} nodes up")
                if progress is not None:
                    if mode == "realtime":
                        progress(time.monotonic() - t0, scenario.duration, f"{time.monotonic() - t0:5.1f} s wall")
                    else:
                        progress(watch.t, scenario.duration, f"t = {watch.t:6.2f} s")
            if caught:
                raise Interrupted(caught[0])
            if sim.returncode == 2:
                raise RunError("the simulator process refused its parameters (exit code 2)", 2)
            if sim.returncode != 0 or not traj.is_file():
                raise RunError(f"the simulator process failed (exit code {sim.returncode})")
            if progress is not None:
                progress(1, 1)
            data = np.load(traj)
            own = scenario.simulator["trajectory_file"]
            if own:  # the scenario asked for the trajectory file too: as in one process
                try:
                    shutil.copyfile(traj, own)
                except OSError as err_:
                    raise RunError(f"simulator.trajectory_file: cannot write {own} ({err_.strerror or err_})")
            result = RunResult(data["times"], data["poses"], tuple(scenario.names), mode, data["dropped"],
                               time.monotonic() - t0, data["odom_times"], data["odom_poses"], data["clamped"],
                               lost_nodes=lost, foreign=data["foreign"].tolist(),
                               missed_steps=missed_of_rows(data["missed"], len(scenario.names)),
                               timeouts=data["timeouts"], stalls=data["stalls"].tolist())
            _stop_all(started)  # the agents write their counters as they exit
            result.agent_dropped = _agent_counters(specs, stats)
            return result
        finally:
            if watch is not None:
                watch.close()
            _stop_all(started)
            shutil.rmtree(tmp, ignore_errors=True)


def _changed_values(scenario: Scenario) -> dict[str, dict[str, Any]]:
    """Per executable, the shared values of ``scenario`` that differ from its file (what
    ``run --duration`` changes) and that the node declares: the node processes read the
    file, so they get these on top of it."""
    from .core.scenario import load_scenario
    from .core.schema import AGENT_KEYS, SIMULATOR_NODE_PARAMS

    on_file = load_scenario(scenario.path).shared
    changed = {k: list(v) if isinstance(v, tuple) else v for k, v in scenario.shared.items() if on_file.get(k) != v}
    return {"simulator": {k: v for k, v in changed.items() if k in SIMULATOR_NODE_PARAMS},
            "agent": {k: v for k, v in changed.items() if k in AGENT_KEYS}}


def _stop_all(started) -> None:
    """Stop every node process still running, the recorder last (it gets every message)."""
    killed = _stop([p for s, p in started if s.executable != "recorder"])
    killed += _stop([p for s, p in started if s.executable == "recorder"])
    if killed:
        names = [node_name(s) for s, p in started if p.pid in killed]
        print(f"formation-ros: killed {len(killed)} node process(es) that did not stop within 20 s of SIGTERM "
              f"({', '.join(names)})", file=sys.stderr)


def _agent_counters(specs, folder: Path) -> list:
    """Each agent's odometry drops (non-finite or implausible) from its ``counters()`` file
    (written at exit, see :func:`formation_ros.nodes.process.run_node`); ``None`` where
    there is none."""
    dropped = []
    for spec in specs:
        if spec.executable != "agent":
            continue
        f = folder / (node_name(spec).strip("/").replace("/", ".") + ".json")
        try:
            got = json.loads(f.read_text())
            dropped.append(int(got["dropped"]) + sum(int(n) for n in got["refused"].values()))
        except (OSError, ValueError, KeyError, TypeError):
            dropped.append(None)
    return dropped
