"""The ``formation-ros`` command line: ``formation-ros SUBCOMMAND ...``.

A user mistake (bad scenario, bad option, bad bag) prints one line
``formation-ros: error: ...`` and exits with code 2; never a traceback.  Exit codes (the
README's table): 0 done, 1 a claim failed with ``--strict`` or the run could not finish,
2 bad input, 130 interrupted (SIGINT or SIGTERM), 141 stdout closed early (``| head``).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys

from . import __version__
from .core.scenario import load_scenario
from .core.schema import CLOCK_RATE, REPLAY_RATE, Key, ScenarioError, check_value, nonnegative, positive
from .animate import MAX_SIZE, AnimateError
from .recording.bag import BagError

__all__ = ["main", "Progress", "print_report", "OPTIONS", "EXIT_CODES"]

#: Exit codes, the same for every command and both layouts of ``run``.
EXIT_CODES = {0: "done", 1: "a claim failed (--strict) or the run could not finish",
              2: "bad input: scenario, option, bag, node argument", 130: "interrupted (SIGINT or SIGTERM)",
              141: "stdout closed before the output was written (e.g. | head)"}

#: Every numeric option, checked as a scenario value is (finite, typed, in range), by one
#: table for every command that takes it; errors name the option, never the scenario file.
OPTIONS = {
    "duration": ("--duration", Key("float", None, positive, "s", "length of the run", "> 0")),
    "rate": ("--rate", REPLAY_RATE),
    "clock_rate": ("--clock-rate", CLOCK_RATE),
    "wait": ("--wait", Key("float", None, nonnegative, "s", "wait for subscribers", ">= 0")),
    "domain": ("--domain", Key("int", None, lambda d: None if 0 <= d <= 232 else
                               "must be a ROS domain id from 0 to 232", "", "ROS domain", "0 to 232")),
    "seed": ("--seed", Key("int", None, nonnegative, "", "seed of the losses", ">= 0")),
    "fps": ("--fps", Key("float", None, lambda x: positive(x) or (None if 0.01 <= x <= 100.0 else
                         "must be from 0.01 to 100: a GIF's frame time is in hundredths of a second"),
                         "1/s", "frames per second", "0.01 to 100")),
    "speed": ("--speed", Key("float", None, positive, "", "seconds of the run per second", "> 0")),
    "size": ("--size", Key("int", None, lambda x: None if 64 <= x <= MAX_SIZE else
                           f"must be from 64 to {MAX_SIZE} pixels", "px", "frame side", f"64 to {MAX_SIZE}")),
}


class OptionError(ScenarioError):
    """A bad command-line option: named by its flag, never blamed on the scenario file."""


def check_options(args) -> None:
    """Check every numeric option ``args`` has (see :data:`OPTIONS`)."""
    for attr, (flag, key) in OPTIONS.items():
        value = getattr(args, attr, None)
        if value is None:
            continue
        try:
            check_value(flag, key, float(value) if key.kind == "float" else value)
        except ScenarioError as err:
            raise OptionError(flag, err.reason) from None


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line like every other error here."""

    def error(self, message):
        self.exit(2, f"formation-ros: error: {message} (see {self.prog} --help)\n")


class Progress:
    """Progress on stderr: a live bar on a terminal, a line every 25 % otherwise."""

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.tty = self.enabled and self.stream.isatty()
        self.reset()

    def reset(self) -> None:
        """Start again from 0 % (a new pass)."""
        self._next = 0.25

    def __call__(self, done: float, total: float, extra: str = "") -> None:
        if not self.enabled or total <= 0 or self._next > 1.0:
            return
        frac = min(1.0, done / total)
        if self.tty:
            bar = "#" * int(30 * frac)
            self.stream.write(f"\r{self.label} [{bar:<30}] {100 * frac:5.1f}% {extra}")
            if frac >= 1.0:
                self.stream.write("\n")
                self._next = 2.0
            self.stream.flush()
        elif frac >= self._next:
            while self._next <= frac:
                self._next += 0.25
            self.stream.write(f"{self.label}: {100 * frac:.0f}% {extra}\n")
            self.stream.flush()


def print_report(report, as_json: bool, header: str = "", extra: dict | None = None) -> None:
    """Print a :class:`formation_ros.core.metrics.Report` as the table or as one JSON object
    (with the keys of ``extra`` too)."""
    if as_json:
        print(json.dumps({**report.to_dict(), **(extra or {})}, indent=2))
    else:
        if header:
            print(header)
        print(report.format_table())


def _cmd_simulate(args) -> int:
    from .core.metrics import score_poses
    from .core.simulation import simulate

    check_options(args)
    sc = load_scenario(args.scenario)
    _check_network_options(args)
    prog = Progress("simulate", enabled=not args.quiet)
    what = "headless simulation"
    if args.latency or args.loss:
        from .core.network import NetworkModel, simulate_network

        net = NetworkModel.of(sc, args.latency, args.loss, args.seed, False if args.no_prediction else None)
        traj, stats = simulate_network(sc, net, progress=prog)
        what += (f", {1000 * args.latency:g} ms one-way latency, {100 * args.loss:g} % loss (seed {args.seed}), "
                 f"prediction {'on' if net.prediction else 'off'}; lost {stats.odom_lost} of {stats.odom_sent} "
                 f"odometry and {stats.cmd_lost} of {stats.cmd_sent} commands, {stats.stale_steps} agent steps "
                 f"on a too old pose")
    else:
        traj = simulate(sc, progress=prog)
    k = sc.substeps  # scored at the control instants, where the simulator node publishes odometry
    report = score_poses(traj.times[::k], traj.poses[::k], traj.names, sc,
                         progress=Progress("scoring", enabled=not args.quiet))
    clamped = int(traj.clamped.sum())
    print_report(report, args.json,
                 f"{sc.path}: {len(sc.robots)} robots, {sc.duration:g} s, {what}"
                 + (f", {clamped} commands clamped to the robots' limits" if clamped else ""))
    return 1 if args.strict and not report.passed else 0


def _counts(res) -> str:
    """What a run dropped and clamped, for its header line ("" when nothing)."""
    parts = []
    cmd = int(res.dropped.sum())
    agents = res.agent_dropped or []
    odom = sum(x for x in agents if x is not None)
    if cmd or odom:
        parts.append(f"{cmd + odom} messages dropped ({cmd} non-finite cmd_vel by the simulator, "
                     f"{odom} odom by the agents: non-finite or implausible)")
    unknown = sum(1 for x in agents if x is None)
    if unknown:
        parts.append(f"{unknown} agents' drop counts unknown (killed)")
    clamped = 0 if res.clamped is None else int(res.clamped.sum())
    if clamped:
        parts.append(f"{clamped} commands clamped to the robots' limits")
    return "".join(f", {p}" for p in parts)

#: ``run`` exit code when a node died during the run and it went on without it, or the run
#: was not what it says (a foreign source drove a robot, a lock-step step without an agent's
#: command, a real-time stall).
EXIT_DEGRADED = 3


def _not_as_said(res, report) -> tuple[str, bool]:
    """``(header text, degraded)``: the robot topics a foreign source published on
    (degraded), the steps a lock-step run took without an agent's command (then every
    claim of ``report`` is marked not lock-step), the real-time stops by ``cmd_timeout``
    (counted) and stalls (every robot stopped at once: degraded)."""
    from .core.lockstep import describe_missed

    parts = []
    if res.foreign:
        parts.append(f"DEGRADED: a foreign source drove the robots ({'; '.join(res.foreign)})")
    missed = describe_missed(res.names, res.missed_steps)
    if missed:
        parts.append(f"DEGRADED: not lock-step: steps taken without the agent's command: {missed}")
        for claim in report.claims.values():
            claim["not_lockstep"] = missed
            claim["text"] += " [not lock-step]"
    stops = [] if res.timeouts is None else [(r, int(c)) for r, c in zip(res.names, res.timeouts) if c]
    if stops:
        parts.append(f"{sum(c for _, c in stops)} stops by cmd_timeout ({', '.join(f'{r}: {c}' for r, c in stops)})")
    if res.stalls:
        parts.append(f"DEGRADED: stalled {len(res.stalls)} time{'s' if len(res.stalls) > 1 else ''} (every robot "
                     f"stopped by cmd_timeout at once, at t = {', '.join(f'{t:.2f}' for t in res.stalls)} s)")
    return "".join(f", {p}" for p in parts), bool(res.foreign or missed or res.stalls)


def _check_network_options(args) -> None:
    import math

    if not (math.isfinite(args.latency) and 0.0 <= args.latency <= 10.0):
        raise ScenarioError("--latency", f"must be a one-way delay from 0 to 10 s (got {args.latency})")
    if not (math.isfinite(args.loss) and 0.0 <= args.loss < 1.0):
        raise ScenarioError("--loss", f"must be a probability from 0 to below 1 (got {args.loss})")


def _cmd_margin(args) -> int:
    from .core.network import delay_margin

    check_options(args)
    sc = load_scenario(args.scenario)
    args.latency = 0.0
    _check_network_options(args)
    out = {}
    for prediction in (True, False):
        prog = Progress(f"margin, prediction {'on' if prediction else 'off'}", enabled=not args.quiet)
        margin, failing = delay_margin(sc, args.loss, args.seed, prediction, progress=prog)
        out["with_prediction" if prediction else "without_prediction"] = {"margin": margin, "first_failing": failing}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"{sc.path}: delay margin (one-way latency on both links, {100 * args.loss:g} % loss, every claim PASS)")
    for key, label in (("with_prediction", "with prediction   "), ("without_prediction", "without prediction")):
        m, f = out[key]["margin"], out[key]["first_failing"]
        text = "fails even without delay" if m is None else f"{1000 * m:.0f} ms"
        more = f" (a claim fails at {1000 * f:.0f} ms)" if f is not None and m is not None else \
            (" (the largest tried)" if m is not None else "")
        print(f"  {label}: {text}{more}")
    return 0


def _cmd_run(args) -> int:
    import os

    from .core.metrics import score_poses
    from .runner import RunError, RunOptions, check_static_peers, preflight, resolve_domain, run_in_process, \
        run_processes

    check_options(args)
    sc = load_scenario(args.scenario)
    if args.duration is not None:
        try:
            sc = sc.with_values(duration=args.duration)
        except ScenarioError as err:  # e.g. shorter than one control period: the option's fault
            raise OptionError("--duration", err.reason) from None
    mode = args.mode or sc.mode
    _check_network_options(args)
    if (args.latency or args.loss) and mode != "realtime":
        raise ScenarioError("--latency", "a delayed or lossy network needs --mode realtime (lock-step "
                                         "time waits for every message)")
    resolve_domain(sc, args.domain)  # ROS_DOMAIN_ID too, before anything starts
    if args.static_peers is not None:
        check_static_peers(args.static_peers)
    else:
        check_static_peers([p for p in os.environ.get("ROS_STATIC_PEERS", "").split(";") if p], "ROS_STATIC_PEERS")
    preflight(sc, args.processes, args.bag, mode)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    prog = Progress("run", enabled=not args.quiet)
    layout = "one process per node" if args.processes else "one process"
    if not args.quiet:
        print(f"run: {len(sc.robots)} agents + simulator over DDS, {mode}, {layout}", file=sys.stderr)
    try:
        opts = RunOptions(mode=mode, domain=args.domain, executor=args.executor, progress=prog,
                          log_level="info" if args.verbose else "warn", bag=args.bag,
                          latency=args.latency, loss=args.loss, seed=args.seed,
                          allow_missing_agents=args.allow_missing_agents,
                          discovery_range=args.discovery_range, static_peers=tuple(args.static_peers or ()),
                          start_progress=Progress("starting nodes", enabled=not args.quiet),
                          visualize=not args.no_visualize)
        res = (run_processes if args.processes else run_in_process)(sc, opts)
    except RunError as err:
        print(f"formation-ros: error: {err}", file=sys.stderr)
        return err.code
    report = score_poses(res.odom_times, res.odom_poses, res.names, sc)
    net = (f", relay: {1000 * args.latency:g} ms one-way, {100 * args.loss:g} % loss" if opts.relayed else "")
    lost = f", DEGRADED: {', '.join(res.lost_nodes)} died during the run" if res.lost_nodes else ""
    honesty, degraded = _not_as_said(res, report)
    if honesty and args.json:  # no header line in JSON: the same words on stderr
        print(f"formation-ros: warning: {honesty[2:]}", file=sys.stderr)
    print_report(report, args.json,
                 f"{sc.path}: {len(sc.robots)} robots, {res.odom_times[-1]:.2f} s, DDS {mode} ({layout}), "
                 f"{res.wall_time:.1f} s wall" + _counts(res) + net + lost + honesty)
    if args.strict and not report.passed:
        return 1
    return EXIT_DEGRADED if res.lost_nodes or degraded else 0


def _cmd_report(args) -> int:
    from .core.metrics import score_poses
    from .recording.recorded import load_recorded_run

    run = load_recorded_run(args.bag)
    report = score_poses(run.times, run.poses, run.names, run.scenario, unseen=run.unseen, cut=run.cut,
                         continuous=run.continuous, progress=Progress("scoring", enabled=not args.quiet))
    degraded = run.degraded
    start, end = float(run.times[0]), float(run.times[-1])
    recording = {"complete": run.bag.complete, "damage": run.bag.damage, "covers": [start, end], "planned": run.scenario.duration,
                 "refused": run.refused, "first_refused": run.first_refused, "discontinuities": list(run.breaks),
                 "degraded": degraded}
    print_report(report, args.json,
                 f"{args.bag}: {len(run.names)} robots, covers {start:.2f} to {end:.2f} s of the planned "
                 f"{run.scenario.duration:g} s, recorded {run.mode} (formation_ros {run.version}), "
                 f"{len(run.bag.messages)} messages"
                 + ("" if run.bag.complete or run.bag.damaged else f", file not finished: {run.bag.damage}")
                 + (f", DEGRADED: {'; '.join(degraded)}" if degraded else ""), {"recording": recording})
    if args.strict and not report.passed:
        return 1
    return EXIT_DEGRADED if degraded else 0


def _cmd_plot(args) -> int:
    from .core.law import control_point
    from .plot import check_output, plot_run
    from .recording.recorded import load_recorded_run

    check_output(args.output)
    run = load_recorded_run(args.bag)
    sc = run.scenario
    law = sc.law
    q = control_point(run.poses, law.control_point_offset)
    targets = law.target_state(run.times)[0] if law.motion.moving else None
    status = None
    if law.safety.active:
        from .core.metrics import filter_status_of

        status = filter_status_of(run.times, run.poses, law, sc.control_rate,
                                  control_point(sc.initial_poses, law.control_point_offset))
    plot_run(args.output, run.times, q, run.names, law, min_clearance=sc.min_clearance,
             title=args.title or f"{args.bag}: {len(run.names)} robots, recorded {run.mode}",
             targets=targets, min_separation=sc.shared["claims.min_separation"], filter_status=status)
    print(f"plot: wrote {args.output}", file=sys.stderr)
    return 0


def _cmd_animate(args) -> int:
    from pathlib import Path

    from .animate import animate_run, check_output
    from .recording.recorded import load_recorded_run

    check_options(args)
    check_output(Path(args.output))
    run = load_recorded_run(args.bag)
    sc = run.scenario
    prog = Progress("animate", enabled=not args.quiet)
    a = animate_run(args.output, run.times, run.poses, run.names, sc.law, min_clearance=sc.min_clearance,
                    fps=args.fps, speed=args.speed, size=args.size,
                    title=args.title if args.title is not None else f"{len(run.names)} robots, recorded {run.mode}",
                    progress=prog)
    print(f"animate: wrote {a.frames} frames ({run.times[-1]:.2f} s of the run at {args.speed:g}x, "
          f"{args.fps:g} fps, {a.width}x{a.height}) to {args.output}", file=sys.stderr)
    return 0


def _cmd_layout(args) -> int:
    from .layout import write_layout

    sc = load_scenario(args.scenario)
    write_layout(sc, args.output)
    print(f"layout: wrote the Foxglove layout for {len(sc.names)} robots to {args.output}", file=sys.stderr)
    return 0


def _cmd_replay(args) -> int:
    check_options(args)
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node
    from rclpy.signals import SignalHandlerOptions

    from .nodes.replay import Replayer
    from .recording.bag import read_bag
    from .runner import _signals_to_flag, resolve_domain

    domain = resolve_domain(None, args.domain)
    bag = read_bag(args.bag)
    with _signals_to_flag() as caught:  # Ctrl-C ends the replay (a loop ends so): exit code 0
        ctx = Context()
        rclpy.init(context=ctx, domain_id=domain, args=[], signal_handler_options=SignalHandlerOptions.NO)
        node = None

        def ok() -> bool:
            return ctx.ok() and not caught

        try:
            node = Node("replay", context=ctx)
            r = Replayer(node, bag, args.rate, args.topics, args.clock, args.clock_rate)
            if args.wait > 0:
                r.wait_for_subscribers(args.wait, ok)
            prog = Progress("replay", enabled=not args.quiet)
            passes = 0
            while True:
                prog.reset()
                if not r.play(ok, prog) or not args.loop:
                    break
                passes += 1
            r.delivered()
            print(f"replay: published {r.published} messages on {len(r.publishers)} topics"
                  + (f" ({passes + 1} passes)" if args.loop else ""), file=sys.stderr)
        finally:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown(context=ctx)
    return 0


def _cmd_recover(args) -> int:
    from .recording.bag import recover

    n, complete = recover(args.bag, args.output)
    state = "was already complete" if complete else "ended early (an unfinished recording)"
    print(f"recover: {args.bag} {state}; wrote {n} messages to {args.output}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="formation-ros",
        description="Decentralised formation control around a target (El Kamel, Beji, Abichou 2009).")
    p.add_argument("--version", action="version", version=f"formation-ros {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    s = sub.add_parser("simulate", help="run a scenario in the headless simulator (no DDS) and score it")
    s.add_argument("scenario", help="scenario file (ROS 2 parameters YAML)")
    _common_report_options(s)
    s.add_argument("--latency", type=float, default=0.0, metavar="S",
                   help="one-way delay of every odometry message and command [s] (default 0)")
    s.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="probability that a message is lost, on both links (default 0)")
    s.add_argument("--seed", type=int, default=0, help="seed of the losses (default 0)")
    s.add_argument("--no-prediction", action="store_true",
                   help="agents act on the delayed pose as it is (no delay compensation)")
    s.set_defaults(func=_cmd_simulate)

    s = sub.add_parser("margin", help="the largest network delay at which a scenario keeps every claim "
                                      "(headless, with and without prediction)")
    s.add_argument("scenario", help="scenario file (ROS 2 parameters YAML)")
    s.add_argument("--loss", type=float, default=0.0, metavar="P", help="loss probability on both links")
    s.add_argument("--seed", type=int, default=0, help="seed of the losses (default 0)")
    s.add_argument("--json", action="store_true", help="print one JSON object")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    s.set_defaults(func=_cmd_margin)

    r = sub.add_parser("run", help="run a scenario over ROS 2 (simulator node + one agent node per robot)")
    r.add_argument("scenario", help="scenario file (ROS 2 parameters YAML)")
    r.add_argument("--mode", choices=["lockstep", "realtime"], help="clock (default: the scenario's mode)")
    r.add_argument("--processes", action="store_true",
                   help="start every node as its own OS process (default: all in this process)")
    r.add_argument("--domain", type=int, help="ROS domain id (default: scenario domain_id, ROS_DOMAIN_ID, 0)")
    r.add_argument("--executor", choices=["events", "single"],
                   help="rclpy executor (default: events = rclpy.experimental.EventsExecutor)")
    r.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    r.add_argument("-v", "--verbose", action="store_true", help="the nodes' INFO log lines too (default: warnings)")
    r.add_argument("--bag", metavar="FILE.mcap", help="record the run to this MCAP file (a recorder node)")
    r.add_argument("--no-visualize", action="store_true",
                   help="no markers, trails or distance topics (default: the agents publish them)")
    _common_report_options(r)
    r.add_argument("--latency", type=float, default=0.0, metavar="S",
                   help="realtime: a relay node delays every odometry message and command by S seconds")
    r.add_argument("--loss", type=float, default=0.0, metavar="P",
                   help="realtime: the relay drops each message with probability P")
    r.add_argument("--seed", type=int, default=0, help="seed of the relay's losses (default 0)")
    r.add_argument("--allow-missing-agents", action="store_true",
                   help="start after step_timeout without agents that are not matched (default: an error)")
    r.add_argument("--discovery-range", choices=["LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF"],
                   help="ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes (default: the environment's, else LOCALHOST)")
    r.add_argument("--static-peers", nargs="+", metavar="ADDRESS",
                   help="ROS_STATIC_PEERS of the nodes: hosts to discover beyond the range")
    r.set_defaults(func=_cmd_run)

    s = sub.add_parser("report", help="score a recorded run (the scenario is read from inside the file)")
    s.add_argument("bag", help="MCAP file written by the recorder")
    _common_report_options(s)
    s.set_defaults(func=_cmd_report)

    s = sub.add_parser("plot", help="draw a recorded run like the paper's Figs. 3-5")
    s.add_argument("bag", help="MCAP file written by the recorder")
    s.add_argument("-o", "--output", required=True, metavar="FILE.png",
                   help="file to write, in the format its extension names (.png, .pdf, .svg, ...)")
    s.add_argument("--title", help="figure title")
    s.set_defaults(func=_cmd_plot)

    s = sub.add_parser("animate", help="draw a recorded run as a moving picture (GIF, or MP4 with ffmpeg)")
    s.add_argument("bag", help="MCAP file written by the recorder")
    s.add_argument("-o", "--output", required=True, metavar="FILE.gif|FILE.mp4", help="file to write")
    s.add_argument("--fps", type=float, default=10.0, help="frames per second of the picture (default 10)")
    s.add_argument("--speed", type=float, default=2.0,
                   help="seconds of the run per second of the picture (default 2)")
    s.add_argument("--size", type=int, default=480, help="frame width and height in pixels (default 480)")
    s.add_argument("--title", help="caption (default: robots and mode)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    s.set_defaults(func=_cmd_animate)

    s = sub.add_parser("layout", help="write a Foxglove layout for a scenario's robots")
    s.add_argument("scenario", help="scenario file (ROS 2 parameters YAML)")
    s.add_argument("-o", "--output", required=True, metavar="FILE.json", help="layout file to write")
    s.set_defaults(func=_cmd_layout)

    s = sub.add_parser("replay", help="republish a recording onto DDS with its original timing")
    s.add_argument("bag", help="MCAP file written by the recorder")
    s.add_argument("--rate", type=float, default=1.0, help="playback speed factor (default 1)")
    s.add_argument("--loop", action="store_true", help="start again at the end, until Ctrl-C")
    s.add_argument("--topics", nargs="+", metavar="TOPIC", help="only these topics")
    s.add_argument("--clock", action="store_true", help="publish /clock from the bag's time")
    s.add_argument("--clock-rate", type=float, default=100.0, help="/clock rate [Hz] (default 100)")
    s.add_argument("--wait", type=float, default=2.0, metavar="S",
                   help="wait up to S seconds for a subscriber on every topic before starting (default 2)")
    s.add_argument("--domain", type=int, help="ROS domain id (default: ROS_DOMAIN_ID or 0)")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress display")
    s.set_defaults(func=_cmd_replay)

    s = sub.add_parser("recover", help="rewrite an unfinished recording (recorder killed) as a finished file")
    s.add_argument("bag", help="the unfinished MCAP file")
    s.add_argument("-o", "--output", required=True, help="the finished MCAP file to write")
    s.set_defaults(func=_cmd_recover)
    return p


def _common_report_options(s: argparse.ArgumentParser) -> None:
    s.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    s.add_argument("--strict", action="store_true", help="exit with code 1 when a claim fails")
    s.add_argument("-q", "--quiet", action="store_true", help="no progress display")


def _on_sigterm(signum, frame):
    from .runner import Interrupted

    raise Interrupted(signum)


def _is_option(field: str) -> bool:
    """An option (``--bag``) or an environment variable (``ROS_DOMAIN_ID``), not a key of
    the scenario file."""
    return field.startswith("-") or field.isupper()


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        previous = signal.signal(signal.SIGTERM, _on_sigterm)  # SIGTERM ends it as Ctrl-C does
    except ValueError:  # not the main thread (a test calling main())
        previous = None
    try:
        return args.func(args)
    except BrokenPipeError:  # `formation-ros ... | head`: the reader is gone, say nothing more
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 141
    except (BagError, AnimateError) as err:
        print(f"formation-ros: error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # a file the user named cannot be read or written
        where = f"{err.filename}: " if err.filename else ""
        print(f"formation-ros: error: {where}{err.strerror or err}", file=sys.stderr)
        return 2
    except ScenarioError as err:
        where = getattr(args, "scenario", None)
        blame = where and not isinstance(err, OptionError) and not _is_option(err.field) \
            and not str(err).startswith(str(where))
        print(f"formation-ros: error: {where + ': ' if blame else ''}{err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as err:
        name = getattr(err, "signal_name", "SIGINT")
        print(f"formation-ros: interrupted ({name})", file=sys.stderr)
        return 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
