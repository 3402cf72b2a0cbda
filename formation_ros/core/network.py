"""The closed loop over an imperfect network, headless: each odometry message (robot ->
agent) and each command (agent -> robot) is delayed by a one-way ``latency`` and lost
with probability ``loss`` (seeded).  What the nodes do in real time, modelled exactly
on the integration grid ``1/simulation_rate``:

- the robot drives its latest *received* command and stops when that is older than
  ``cmd_timeout``; it publishes its odometry once per control period;
- each agent, once per control period, takes its latest pose; when that pose is older
  than ``max_pose_age`` it commands zero; otherwise, with ``prediction``, it predicts the
  pose forward to when its command will act (now + the latency the pose came with: the
  way back is taken as long as the way here; :mod:`.prediction`) and applies the law.

With ``latency = 0`` and ``loss = 0`` this is :func:`~.simulation.simulate` (tested to
1e-9 m).  numpy only, no ROS.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .law import LawParams, control_one, control_point, side_sign
from .prediction import CommandLog, predict
from .scenario import Scenario
from .fleet import clamp_to_limits
from .simulation import Trajectory
from .unicycle import integrate_arc

__all__ = ["NetworkModel", "NetworkStats", "simulate_network", "delay_margin", "MARGIN_GRID"]

#: One-way latencies (s) tried by :func:`delay_margin`.
MARGIN_GRID = tuple(round(0.01 * k, 2) for k in range(0, 51))


@dataclass(frozen=True)
class NetworkModel:
    """One-way ``latency`` (s, rounded to the integration step) and ``loss`` probability
    on both links, ``seed`` for the losses; the agents' ``prediction`` and
    ``max_pose_age`` (s), the robots' ``cmd_timeout`` (s)."""

    latency: float = 0.0
    loss: float = 0.0
    seed: int = 0
    prediction: bool = True
    max_pose_age: float = math.inf
    cmd_timeout: float = math.inf

    @classmethod
    def of(cls, scenario: Scenario, latency: float = 0.0, loss: float = 0.0, seed: int = 0,
           prediction: bool | None = None) -> "NetworkModel":
        """The scenario's agents and robots (``delay_compensation``, ``max_pose_age``,
        ``cmd_timeout``) on links with ``latency`` and ``loss``; ``prediction`` overrides
        the scenario's ``delay_compensation``."""
        return cls(latency=latency, loss=loss, seed=seed,
                   prediction=scenario.delay_compensation if prediction is None else prediction,
                   max_pose_age=scenario.max_pose_age, cmd_timeout=scenario.cmd_timeout)


@dataclass
class NetworkStats:
    """What happened on the links: messages sent and lost per direction, agent steps with a
    pose too old (zero command), robot samples stopped by ``cmd_timeout``."""

    odom_sent: int = 0
    odom_lost: int = 0
    cmd_sent: int = 0
    cmd_lost: int = 0
    stale_steps: int = 0
    stopped_samples: int = 0


def simulate_network(scenario: Scenario, net: NetworkModel, law: LawParams | None = None,
                     progress: Callable[[int, int], None] | None = None) -> tuple[Trajectory, NetworkStats]:
    """Run ``scenario`` headless over the network ``net``.  Returns the trajectory sampled at
    every integration step (as :func:`~.simulation.simulate`) and the link statistics."""
    law = scenario.law if law is None else law
    rng = np.random.default_rng(net.seed)
    dt = 1.0 / scenario.simulation_rate
    k = scenario.substeps
    lag = int(round(net.latency / dt))  # in integration steps
    steps = scenario.control_steps
    total = steps * k
    poses = np.array(scenario.initial_poses, dtype=float)
    n = poses.shape[0]
    held = np.zeros((n, 2))
    last_rx = np.full(n, -math.inf)  # time the robot last received a command
    hist = np.empty((total + 1, n, 3))
    cmds = np.zeros((total + 1, n, 2))
    hist[0] = poses
    odom_queue: dict[int, list[tuple[int, int, tuple]]] = {}  # arrival step -> [(robot, stamp step, pose)]
    cmd_queue: dict[int, list[tuple[int, float, float]]] = {}  # arrival step -> [(robot, v, w)]
    known: list[tuple[int, tuple] | None] = [None] * n  # agent's latest (stamp step, pose)
    sign: list = [None] * n
    logs = [CommandLog() for _ in range(n)]
    stats = NetworkStats()
    clamped = np.zeros(n, dtype=int)
    every = max(1, steps // 100)

    def lost() -> bool:
        return net.loss > 0 and rng.random() < net.loss

    for s in range(total + 1):
        t = s * dt
        if s % k == 0:  # the robots publish odometry (the agents compute at the same instant)
            for i in range(n):
                stats.odom_sent += 1
                if lost():
                    stats.odom_lost += 1
                else:
                    odom_queue.setdefault(s + lag, []).append((i, s, tuple(poses[i])))
        for i, stamp, pose in odom_queue.pop(s, []):  # what reaches the agents now
            if known[i] is None or stamp > known[i][0]:
                known[i] = (stamp, pose, (s - stamp) * dt)  # and the latency it came with
        if s == total:
            break
        if s % k == 0:
            for i in range(n):
                if known[i] is None:
                    continue
                stamp, pose, latency = known[i]
                if sign[i] is None:
                    q0 = control_point(np.array([pose]), law.control_point_offset)
                    sign[i] = side_sign(q0, law.target, law.obstacle_centers)[0].tolist()
                age = (s - stamp) * dt
                if age > net.max_pose_age:
                    stats.stale_steps += 1
                    v = w = 0.0
                else:
                    if net.prediction and age > 0:  # to when this command acts: the way back = the way here
                        pose = predict(pose, stamp * dt, t + latency, logs[i], latency)
                    v, w, _, _ = control_one(*pose, sign[i], law)
                logs[i].add(t, v, w)
                stats.cmd_sent += 1
                if lost():
                    stats.cmd_lost += 1
                else:
                    cmd_queue.setdefault(s + lag, []).append((i, v, w))
        for i, v, w in cmd_queue.pop(s, []):  # the robot's driver clamps to its own limits
            cv, cw, beyond = clamp_to_limits(v, w, *scenario.robot_limits)
            held[i] = (cv, cw)
            clamped[i] += int(beyond)
            last_rx[i] = t
        stale = t - last_rx > net.cmd_timeout
        if stale.any():
            held[stale] = 0.0
            stats.stopped_samples += int(stale.sum())
        cmds[s] = held
        poses = integrate_arc(poses, held[:, 0], held[:, 1], dt)
        hist[s + 1] = poses
        if progress is not None and (s // k) % every == 0 and s % k == 0:
            progress(s // k + 1, steps)
    times = np.arange(total + 1) * dt
    cmds[total] = cmds[total - 1] if total else 0.0
    q = control_point(hist, law.control_point_offset)
    return Trajectory(times=times, poses=hist, control_points=q, commands=cmds,
                      names=tuple(scenario.names), clamped=clamped), stats


def delay_margin(scenario: Scenario, loss: float = 0.0, seed: int = 0, prediction: bool | None = None,
                 grid=MARGIN_GRID, progress: Callable[[int, int], None] | None = None) -> tuple[float | None, float | None]:
    """``(margin, first failing latency)``: the largest one-way latency of ``grid`` (s) up to
    which every claim of ``scenario`` still passes at every grid point, and the first
    latency where one fails (``None`` when none does); ``margin`` is ``None`` when the
    scenario fails even without delay."""
    from .metrics import score_poses

    k = scenario.substeps
    margin = None
    for j, latency in enumerate(grid):
        traj, _ = simulate_network(scenario, NetworkModel.of(scenario, latency, loss, seed, prediction))
        rep = score_poses(traj.times[::k], traj.poses[::k], traj.names, scenario)
        if progress is not None:
            progress(j + 1, len(grid))
        if not rep.passed:
            return margin, latency
        margin = latency
    return margin, None
