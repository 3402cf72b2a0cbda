"""Headless closed loop, no DDS: the law with zero-order hold, the unicycle along exact arcs.

The law is applied every control period ``1/control_rate`` from the poses at that
instant; ``(v, w)`` is held while the unicycle is integrated ``substeps`` times at
``simulation_rate`` (each sample exact along the period's arc).  numpy only, no ROS.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from .law import LawParams, control, control_point, side_sign
from .scenario import Scenario
from .unicycle import integrate_period

__all__ = ["Trajectory", "simulate", "run_loop"]


@dataclass(frozen=True)
class Trajectory:
    """A run as arrays: ``times (T,)`` s, ``poses (T, n, 3)``, ``control_points (T, n, 2)`` m,
    ``commands (T, n, 2)`` = the ``(v, w)`` held from each sample on (m/s, rad/s; the
    last row repeats the one before), ``names`` the robots."""

    times: np.ndarray
    poses: np.ndarray
    control_points: np.ndarray
    commands: np.ndarray
    names: tuple[str, ...]


def run_loop(
    poses0: np.ndarray,
    law: LawParams,
    control_steps: int,
    substeps: int,
    dt: float,
    record: bool = True,
    progress: Callable[[int, int], None] | None = None,
):
    """The loop itself: ``control_steps`` periods of ``substeps`` arcs of ``dt`` s each.

    Returns ``(poses_history (T, n, 3), commands (T, n, 2))`` with
    ``T = control_steps * substeps + 1`` when ``record``, else the final poses only.
    """
    poses = np.array(poses0, dtype=float)
    n = poses.shape[0]
    sign = side_sign(control_point(poses, law.control_point_offset), law.target, law.obstacle_centers)
    if record:
        total = control_steps * substeps + 1
        hist = np.empty((total, n, 3))
        cmds = np.empty((total, n, 2))
        hist[0] = poses
    every = max(1, control_steps // 100)
    k = 0
    for step in range(control_steps):
        v, w = control(poses, sign, law)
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
    sub = scenario.substeps
    dt = 1.0 / scenario.simulation_rate
    steps = scenario.control_steps
    hist, cmds = run_loop(scenario.initial_poses, law, steps, sub, dt, progress=progress)
    times = np.arange(hist.shape[0]) * dt
    q = control_point(hist, law.control_point_offset)
    return Trajectory(times=times, poses=hist, control_points=q, commands=cmds,
                      names=tuple(scenario.names))
