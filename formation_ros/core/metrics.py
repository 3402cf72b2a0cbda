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
    """One robot's metrics (m, s).  ``nonfinite_at``: the first time (s) at which its
    control point is not finite (NaN or infinite), ``None`` when it always is; a figure
    computed from such a trajectory is not finite either, and every claim on it fails."""

    name: str
    clearances: tuple[float, ...]  # minimum over time of |q - O_j| - r_j, one per obstacle
    final_radius_error: float  # | |q(T) - C| - l |
    convergence_time: float | None  # first time after which the radius error stays < tolerance
    side_changes: int  # sign changes of the side of the line C-O_j, summed over obstacles
    lyapunov_nonincreasing: bool  # |e_i| never increased
    nonfinite_at: float | None = None
    lyapunov_finite: bool = True  # |e_i| could be compared at every sample

    @property
    def min_clearance(self) -> float:
        return min(self.clearances) if self.clearances else math.inf

    @property
    def finite(self) -> bool:
        """Every figure of this robot is a finite number."""
        return (self.nonfinite_at is None and self.lyapunov_finite
                and math.isfinite(self.final_radius_error) and all(math.isfinite(c) for c in self.clearances))


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "non-finite"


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
                    "finite": r.finite,
                    "nonfinite_at": r.nonfinite_at,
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
            clear = "no obstacle" if not r.clearances else _fmt(r.min_clearance, ".4f")
            sides = "non-finite" if r.nonfinite_at is not None and r.clearances else f"{r.side_changes:d}"
            lines.append(f"{r.name:<12} {clear:>18} {_fmt(r.final_radius_error, '.3e'):>23} {conv:>17} "
                         f"{sides:>13}")
        bad = [r for r in self.robots if r.nonfinite_at is not None]
        if bad:
            lines.append("non-finite trajectory: " + ", ".join(f"{r.name} from t = {r.nonfinite_at:.2f} s"
                                                               for r in bad))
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


def _distance(q: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``|q - point|`` over the last axis, without overflow short of the float range."""
    dq = 0.25 * q - 0.25 * point
    return 4.0 * np.hypot(dq[..., 0], dq[..., 1])


def _lyapunov(rho: np.ndarray, l: float) -> tuple[np.ndarray, np.ndarray]:
    """Per robot: ``|e| = |rho^2 - l^2|`` never grew by more than ``LYAPUNOV_TOLERANCE``
    times the largest ``|e|`` (at least 1 m^2), and whether every ``|e|`` could be compared.

    ``|e|`` is compared divided by that scale; past the float range (``rho`` > 1e154 m)
    the quotient is formed from logarithms, so a finite trajectory always gets a verdict."""
    e_abs = np.abs(rho - l) * (rho + l)
    if np.isfinite(e_abs).all():
        scaled = e_abs / max(1.0, float(e_abs.max(initial=0.0)))
    else:
        with np.errstate(divide="ignore", invalid="ignore"):
            log_e = np.log(np.abs(rho - l)) + np.where(rho > 0, np.log(rho) + np.log1p(l / rho), np.log(l))
        finite_log = log_e[np.isfinite(log_e) | (log_e == -np.inf)]
        log_scale = max(0.0, float(finite_log.max(initial=0.0)))
        scaled = np.exp(log_e - log_scale)
    comparable = np.isfinite(scaled).all(axis=0)
    growth = np.diff(scaled, axis=0)
    return ~(growth > LYAPUNOV_TOLERANCE).any(axis=0) & comparable, comparable


def score(times: np.ndarray, q: np.ndarray, names, law: LawParams,
          min_clearance: float = 0.0, radius_tolerance: float = 1e-3) -> Report:
    """Score a run: ``times (T,)`` s, control points ``q (T, n, 2)`` m.

    ``min_clearance`` is the claimed bound (m) for the obstacle claim; ``radius_tolerance``
    (m) defines convergence.  See :class:`RobotScore` for each metric.  A claim on a
    figure that is not finite (a robot whose trajectory is not, or an ``|e_i|`` that
    cannot be compared) fails and names the robots and the reason.
    """
    times = np.asarray(times, dtype=float)
    q = np.asarray(q, dtype=float)
    C, l = law.target, law.circle_radius
    with np.errstate(over="ignore", invalid="ignore"):
        finite_q = np.isfinite(q).all(axis=-1)  # (T, n)
        rho = _distance(q, C)  # (T, n)
        radius_err = np.abs(rho - l)
        lyap, comparable = _lyapunov(rho, l)
        if len(law.obstacle_radii):
            clear = np.stack([(_distance(q, o) - r).min(axis=0)
                              for o, r in zip(law.obstacle_centers, law.obstacle_radii)], axis=1)  # (n, m)
            sides = _side_changes(q, C, law.obstacle_centers)
        else:
            clear = np.zeros((q.shape[1], 0))
            sides = np.zeros(q.shape[1], dtype=int)

    robots = []
    for i, name in enumerate(names):
        outside = np.nonzero(~(radius_err[:, i] < radius_tolerance))[0]  # NaN counts as outside
        if len(outside) == 0:
            conv = float(times[0])
        elif outside[-1] == len(times) - 1:
            conv = None
        else:
            conv = float(times[outside[-1] + 1])
        bad = np.nonzero(~finite_q[:, i])[0]
        robots.append(RobotScore(
            name=name, clearances=tuple(float(c) for c in clear[i]),
            final_radius_error=float(radius_err[-1, i]), convergence_time=conv,
            side_changes=int(sides[i]), lyapunov_nonincreasing=bool(lyap[i]),
            nonfinite_at=float(times[bad[0]]) if len(bad) else None, lyapunov_finite=bool(comparable[i])))

    def not_finite(figure) -> list[str]:
        return [r.name for r in robots if r.nonfinite_at is not None or not figure(r)]

    by_name = {r.name: r for r in robots}

    def why(names_bad: list[str], what: str) -> str:
        """The reason a claim fails on figures that are not finite."""
        if not names_bad:
            return ""
        parts = [f"{n} (trajectory not finite from t = {by_name[n].nonfinite_at:.2f} s)"
                 if by_name[n].nonfinite_at is not None else f"{n} (beyond the float range)" for n in names_bad]
        return f"; {what} is not finite for {', '.join(parts)}"

    has_obs = bool(len(law.obstacle_radii))
    claims = {}
    if has_obs:
        nf = not_finite(lambda r: all(math.isfinite(c) for c in r.clearances))
        ok = [r for r in robots if r.name not in nf]
        worst = min(ok, key=lambda r: r.min_clearance) if ok else None
        worst_text = f"worst {worst.min_clearance:.4f} m, {worst.name}" if worst else "no finite clearance"
        claims["obstacle_clearance"] = {
            "pass": bool(not nf and worst.min_clearance > min_clearance),
            "bound": min_clearance, "worst": worst.min_clearance if worst else None,
            "robot": worst.name if worst else None, "nonfinite": nf,
            "text": f"obstacle avoidance: every control point stayed more than {min_clearance:.3f} m "
                    f"from every obstacle circle ({worst_text})" + why(nf, "the clearance"),
        }
    nf = not_finite(lambda r: math.isfinite(r.final_radius_error))
    ok = [r for r in robots if r.name not in nf]
    worst = max(ok, key=lambda r: r.final_radius_error) if ok else None
    worst_text = f"worst {worst.final_radius_error:.2e} m, {worst.name}" if worst else "no finite radius error"
    claims["convergence"] = {
        "pass": bool(not nf and all(r.convergence_time is not None for r in robots)),
        "tolerance": radius_tolerance, "worst": worst.final_radius_error if worst else None,
        "robot": worst.name if worst else None, "nonfinite": nf,
        "text": f"convergence: every robot ends within {radius_tolerance:g} m of the circle "
                f"of radius {l:g} m ({worst_text})" + why(nf, "the radius error"),
    }
    nf = not_finite(lambda r: r.lyapunov_finite)
    bad = [r.name for r in robots if not r.lyapunov_nonincreasing and r.name not in nf]
    claims["lyapunov"] = {
        "pass": not bad and not nf, "robots_failing": bad + nf, "nonfinite": nf,
        "text": "Theorem 1: every |e_i| = | |q_i - C|^2 - l^2 | never increased"
                + (f" (increased for {', '.join(bad)})" if bad else "") + why(nf, "|e_i|"),
    }
    if has_obs:
        nf = not_finite(lambda r: True)
        bad = [r.name for r in robots if r.side_changes and r.name not in nf]
        claims["side_of_line"] = {
            "pass": not bad and not nf, "robots_failing": bad + nf, "nonfinite": nf,
            "text": "Corollary 1: every robot stayed on its side of the line through C and O"
                    + (f" (crossed: {', '.join(bad)})" if bad else "") + why(nf, "the side of the line"),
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
