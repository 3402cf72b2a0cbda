"""Headless closed loop, no DDS: the law with zero-order hold, the unicycle along exact arcs.

The law is applied every control period ``1/control_rate`` from the poses at that
instant; ``(v, w)`` is held while the unicycle is integrated ``substeps`` times at
``simulation_rate`` (each sample exact along the period's arc).  Every agent sees every
other robot (the spacing and safety terms), and a moving target is where its path puts
it at the control instant ``k / control_rate`` (:func:`step_time`), as the simulator
node publishes it.  numpy only, no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .fleet import clamp_to_limits
from .law import LawParams, control_point, control_status, side_sign
from .memory import check_fits
from .scenario import Scenario
from .unicycle import integrate_period

__all__ = ["Trajectory", "simulate", "run_loop", "simulate_bytes", "check_simulate_memory", "step_time"]


def step_time(step: int, control_rate: float) -> float:
    """The time (s) of control step ``step``: ``step / control_rate``, the one formula the
    headless loop and the simulator node both use for the target's path."""
    return step / control_rate


@dataclass(frozen=True)
class Trajectory:
    """A run as arrays: ``times (T,)`` s, ``poses (T, n, 3)``, ``control_points (T, n, 2)`` m,
    ``commands (T, n, 2)`` = the ``(v, w)`` held from each sample on (m/s, rad/s; the
    last row repeats the one before), ``names`` the robots, ``clamped (n,)`` the commands
    beyond the robots' own limits (clamped to them); ``targets (T, 2)`` the target C at
    each sample (m) and ``filter_status (K, n)`` the safety filter's status at each
    control step (0 inactive, 1 acted, 2 infeasible: braked)."""

    times: np.ndarray
    poses: np.ndarray
    control_points: np.ndarray
    commands: np.ndarray
    names: tuple[str, ...]
    clamped: np.ndarray = None
    targets: np.ndarray | None = None
    filter_status: np.ndarray | None = None


def run_loop(
    poses0: np.ndarray,
    law: LawParams,
    control_steps: int,
    substeps: int,
    dt: float,
    record: bool = True,
    progress: Callable[[int, int], None] | None = None,
    robot_limits: tuple[float, float] = (np.inf, np.inf),
    clamped: np.ndarray | None = None,
    control_rate: float | None = None,
    status: np.ndarray | None = None,
):
    """The loop itself: ``control_steps`` periods of ``substeps`` arcs of ``dt`` s each.
    The law's commands are clamped to ``robot_limits`` ``(v_max, w_max)``, the robots'
    own, as the simulator node does; ``clamped (n,)``, when given, counts the commands
    that were beyond them.

    Returns ``(poses_history (T, n, 3), commands (T, n, 2))`` with
    ``T = control_steps * substeps + 1`` when ``record``, else the final poses only.
    ``control_rate`` (Hz, default ``1 / (substeps dt)``) times the target's path;
    ``status``, an ``(control_steps, n)`` array when given, receives the safety filter's
    status of every step.
    """
    poses = np.array(poses0, dtype=float)
    n = poses.shape[0]
    v_lim, w_lim = robot_limits
    sign = side_sign(control_point(poses, law.control_point_offset), law.target, law.obstacle_centers)
    rate = control_rate if control_rate is not None else 1.0 / (substeps * dt)
    moving = law.motion.moving
    if record:
        total = control_steps * substeps + 1
        hist = np.empty((total, n, 3))
        cmds = np.empty((total, n, 2))
        hist[0] = poses
    every = max(1, control_steps // 100)
    k = 0
    for step in range(control_steps):
        if moving:
            C, C_dot = law.target_state(step_time(step, rate))
            v, w, st = control_status(poses, sign, law, C, C_dot)
        else:
            v, w, st = control_status(poses, sign, law)
        if status is not None:
            status[step] = st
        v, w, beyond = clamp_to_limits(v, w, v_lim, w_lim)
        if clamped is not None:
            clamped += beyond
        period = integrate_period(poses, v, w, dt, substeps)
        poses = period[-1]
        if record:
            cmds[k:k + substeps, :, 0], cmds[k:k + substeps, :, 1] = v, w
            hist[k + 1:k + 1 + substeps] = period
            k += substeps
        if progress is not None and (step % every == 0 or step == control_steps - 1):
            progress(step + 1, control_steps)
    if not record:
        return poses
    cmds[k] = cmds[k - 1] if k else 0.0
    return hist, cmds


def simulate(scenario: Scenario, progress: Callable[[int, int], None] | None = None,
             law: LawParams | None = None) -> Trajectory:
    """Run ``scenario`` headless for its ``duration``; ``law`` overrides its law parameters
    (tests use it to switch the regulator off, which a scenario file may not)."""
    law = scenario.law if law is None else law
    check_simulate_memory(scenario)
    sub = scenario.substeps
    dt = 1.0 / scenario.simulation_rate
    steps = scenario.control_steps
    clamped = np.zeros(len(scenario.names), dtype=int)
    status = np.zeros((steps, len(scenario.names)), dtype=np.int8)
    hist, cmds = run_loop(scenario.initial_poses, law, steps, sub, dt, progress=progress,
                          robot_limits=scenario.robot_limits, clamped=clamped,
                          control_rate=scenario.control_rate, status=status)
    times = np.arange(hist.shape[0]) * dt
    q = control_point(hist, law.control_point_offset)
    targets = law.target_state(times)[0]
    return Trajectory(times=times, poses=hist, control_points=q, commands=cmds,
                      names=tuple(scenario.names), clamped=clamped, targets=targets, filter_status=status)


def simulate_bytes(scenario: Scenario) -> float:
    """Memory (bytes) :func:`simulate` and scoring its result take: per integration sample
    and robot, the pose, the command and the control point (7 floats) and about as much
    again in temporaries; per control instant a few more for the scores."""
    n = len(scenario.names)
    samples = float(scenario.control_steps) * scenario.substeps + 1
    return 8.0 * n * (14 * samples + 12 * (scenario.control_steps + 1))


def check_simulate_memory(scenario: Scenario, available: int | None = None) -> None:
    """Refuse, before allocating, a scenario whose headless run does not fit in memory;
    the field blamed is the larger factor (``duration`` or ``simulator.simulation_rate``)."""
    field = "simulator.simulation_rate" if scenario.substeps > scenario.control_steps else "duration"
    samples = float(scenario.control_steps) * scenario.substeps + 1
    check_fits(simulate_bytes(scenario), field,
               f"simulate: {samples:.3g} samples x {len(scenario.names)} robots "
               f"({scenario.duration:g} s at {scenario.simulation_rate:g} Hz)", available)
