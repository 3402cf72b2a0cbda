"""Scores of a run from its arrays, and the paper's claims as PASS/FAIL.  numpy only, no ROS.

Inputs are what :func:`formation_ros.core.simulation.simulate` returns (or what a recorded
run is turned into): ``times (T,)`` in s and control points ``(T, n, 2)`` in m.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .law import LawParams, control_point

__all__ = ["RobotScore", "Report", "score", "score_poses", "LYAPUNOV_TOLERANCE"]

#: Allowed growth of |e_i| between two samples (m^2), relative to the largest |e_i|:
#: floating-point noise, not a property of the law.
LYAPUNOV_TOLERANCE = 1e-9


@dataclass(frozen=True)
class RobotScore:
    """One robot's metrics (m, s)."""

    name: str
    clearances: tuple[float, ...]  # minimum over time of |q - O_j| - r_j, one per obstacle
    final_radius_error: float  # | |q(T) - C| - l |
    convergence_time: float | None  # first time after which the radius error stays < tolerance
    side_changes: int  # sign changes of the side of the line C-O_j, summed over obstacles
    lyapunov_nonincreasing: bool  # |e_i| never increased

    @property
    def min_clearance(self) -> float:
        return min(self.clearances) if self.clearances else math.inf


@dataclass(frozen=True)
class Report:
    """Per-robot scores and the claims; ``to_dict()`` is the ``--json`` shape."""

    robots: tuple[RobotScore, ...]
    claims: dict = field(default_factory=dict)

    @property
    def lyapunov_nonincreasing(self) -> bool:
        return all(r.lyapunov_nonincreasing for r in self.robots)

    @property
    def passed(self) -> bool:
        return all(c["pass"] for c in self.claims.values())

    def to_dict(self) -> dict:
        def num(x):
            return None if x is None or not math.isfinite(x) else float(x)

        return {
            "robots": [
                {
                    "name": r.name,
                    "min_clearance": num(r.min_clearance),
                    "clearances": [num(c) for c in r.clearances],
                    "final_radius_error": num(r.final_radius_error),
                    "convergence_time": num(r.convergence_time),
                    "side_changes": r.side_changes,
                }
                for r in self.robots
            ],
            "lyapunov_nonincreasing": self.lyapunov_nonincreasing,
            "claims": self.claims,
        }

    def format_table(self) -> str:
        head = f"{'robot':<12} {'min clearance [m]':>18} {'final radius error [m]':>23} " \
               f"{'converged at [s]':>17} {'side changes':>13}"
        lines = [head, "-" * len(head)]
        for r in self.robots:
            conv = "never" if r.convergence_time is None else f"{r.convergence_time:.2f}"
            clear = "no obstacle" if not r.clearances else f"{r.min_clearance:.4f}"
            lines.append(f"{r.name:<12} {clear:>18} {r.final_radius_error:>23.3e} {conv:>17} "
                         f"{r.side_changes:>13d}")
        lines.append("")
        for c in self.claims.values():
            lines.append(f"{'PASS' if c['pass'] else 'FAIL'}  {c['text']}")
        return "\n".join(lines)


def _side_changes(q: np.ndarray, target: np.ndarray, centers: np.ndarray) -> np.ndarray:
    """Sign changes over time of the side of each line C-O_j, summed over j; ``(n,)``."""
    n = q.shape[1]
    total = np.zeros(n, dtype=int)
    dq = q - target  # (T, n, 2)
    for o in centers:
        to_o = o - target
        side = np.sign(to_o[0] * dq[..., 1] - to_o[1] * dq[..., 0])  # (T, n)
        for i in range(n):
            s = side[:, i]
            s = s[s != 0]
            total[i] += int(np.count_nonzero(s[1:] != s[:-1]))
    return total


def score(times: np.ndarray, q: np.ndarray, names, law: LawParams,
          min_clearance: float = 0.0, radius_tolerance: float = 1e-3) -> Report:
    """Score a run: ``times (T,)`` s, control points ``q (T, n, 2)`` m.

    ``min_clearance`` is the claimed bound (m) for the obstacle claim; ``radius_tolerance``
    (m) defines convergence.  See :class:`RobotScore` for each metric.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    C, l = law.target, law.circle_radius
    dq = q - C
    rho = np.hypot(dq[..., 0], dq[..., 1])  # (T, n)
    radius_err = np.abs(rho - l)
    e_abs = np.abs(rho**2 - l * l)
    growth = np.diff(e_abs, axis=0)
    scale = max(1.0, float(e_abs.max(initial=0.0)))
    lyap = ~(growth > LYAPUNOV_TOLERANCE * scale).any(axis=0)

    if len(law.obstacle_radii):
        diff = q[:, :, None, :] - law.obstacle_centers[None, None, :, :]
        clear = (np.hypot(diff[..., 0], diff[..., 1]) - law.obstacle_radii).min(axis=0)  # (n, m)
        sides = _side_changes(q, C, law.obstacle_centers)
    else:
        clear = np.zeros((q.shape[1], 0))
        sides = np.zeros(q.shape[1], dtype=int)

    robots = []
    for i, name in enumerate(names):
        outside = np.nonzero(radius_err[:, i] >= radius_tolerance)[0]
        if len(outside) == 0:
            conv = float(times[0])
        elif outside[-1] == len(times) - 1:
            conv = None
        else:
            conv = float(times[outside[-1] + 1])
        robots.append(RobotScore(
            name=name, clearances=tuple(float(c) for c in clear[i]),
            final_radius_error=float(radius_err[-1, i]), convergence_time=conv,
            side_changes=int(sides[i]), lyapunov_nonincreasing=bool(lyap[i])))

    has_obs = bool(len(law.obstacle_radii))
    claims = {}
    if has_obs:
        worst = min(robots, key=lambda r: r.min_clearance)
        claims["obstacle_clearance"] = {
            "pass": bool(worst.min_clearance > min_clearance),
            "bound": min_clearance, "worst": worst.min_clearance, "robot": worst.name,
            "text": f"obstacle avoidance: every control point stayed more than {min_clearance:.3f} m "
                    f"from every obstacle circle (worst {worst.min_clearance:.4f} m, {worst.name})",
        }
    worst = max(robots, key=lambda r: r.final_radius_error)
    claims["convergence"] = {
        "pass": bool(all(r.convergence_time is not None for r in robots)),
        "tolerance": radius_tolerance, "worst": worst.final_radius_error, "robot": worst.name,
        "text": f"convergence: every robot ends within {radius_tolerance:g} m of the circle "
                f"of radius {l:g} m (worst {worst.final_radius_error:.2e} m, {worst.name})",
    }
    bad = [r.name for r in robots if not r.lyapunov_nonincreasing]
    claims["lyapunov"] = {
        "pass": not bad, "robots_failing": bad,
        "text": "Theorem 1: every |e_i| = | |q_i - C|^2 - l^2 | never increased"
                + (f" (increased for {', '.join(bad)})" if bad else ""),
    }
    if has_obs:
        bad = [r.name for r in robots if r.side_changes]
        claims["side_of_line"] = {
            "pass": not bad, "robots_failing": bad,
            "text": "Corollary 1: every robot stayed on its side of the line through C and O"
                    + (f" (crossed: {', '.join(bad)})" if bad else ""),
        }
    return Report(robots=tuple(robots), claims=claims)


def score_poses(times: np.ndarray, poses: np.ndarray, names, scenario) -> Report:
    """Score robot poses ``(T, n, 3)`` of a :class:`~formation_ros.core.scenario.Scenario`: the
    control points are computed with its offset ``d``, the bounds are its claims.

    Runs are scored at the odometry instants (once per control period in lock-step and
    headless, at ``odom_rate`` in real time), which is also what a recording holds, so a
    live run and its recording give the same numbers."""
    poses = np.asarray(poses, dtype=float)
    q = control_point(poses, scenario.law.control_point_offset)
    return score(times, q, names, scenario.law, scenario.min_clearance, scenario.radius_tolerance)
