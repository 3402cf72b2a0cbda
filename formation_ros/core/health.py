"""An agent's health as ROS diagnostics read it: a level, one line, and named values.
Pure (no ROS): :mod:`formation_ros.nodes.diagnostics` turns it into a
``diagnostic_msgs/DiagnosticStatus``.

Levels and what they mean:

- ``OK``: the agent has odometry and commands its robot;
- ``WARN``: no odometry yet, odometry older than half of ``odom_timeout`` (stale),
  pose messages ignored since the last report (each reason of :data:`IGNORED` named
  with its count), or other robots (or a live target) dropped from the neighbour set for
  silence;
- ``ERROR``: a foreign source: another node than the one driving it publishes on the
  robot's ``cmd_vel`` or ``odom`` (its commands or poses are not the formation's), or
  the agent stopped its robot (real time: no odometry for longer than ``odom_timeout``,
  it commanded zero and waits).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from .law import LawParams, LawTerms

__all__ = ["OK", "WARN", "ERROR", "LEVEL_NAMES", "IGNORED", "AgentState", "Health", "assess"]

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}

#: Why an agent ignores a pose message (its own, or with ``others `` in front, another
#: robot's or the live target's), and what each reason says in a report.
IGNORED = {
    "non-finite": "not a pose (a non-finite field, or an orientation that is no rotation)",
    "out-of-order": "stamped before the newest one",
    "stale": "stamped more than odom_timeout ago",
    "future": "stamped beyond this node's clock plus the tolerance",
    "frame": "in another frame than the first pose",
    "bound": "outside the world bound",
    "jump": "farther from the last pose than the robot's limits allow",
    "speed": "a target velocity beyond the robots' limits",
}


@dataclass(frozen=True)
class AgentState:
    """What an agent knows when it reports: ``odom_age`` (s since its last odometry,
    ``None`` before the first), ``stopped`` (it commanded zero for stale odometry),
    ``dropped`` (non-finite odometry messages so far) and ``new_drops`` (since the last
    report): pose messages ignored (non-finite, out of order, stale), the law's terms at
    its latest pose (``None`` before the first), its side sign per obstacle, the commands
    sent, how many other robots it uses (``neighbours``), the sources dropped for
    silence (``silent``), the pose messages ignored since the last report by reason
    (``ignored``) and the robot topics with a foreign source (``foreign``)."""

    robot: str
    mode: str
    odom_timeout: float
    odom_age: float | None
    stopped: bool
    dropped: int
    new_drops: int
    commands_sent: int
    terms: LawTerms | None = None
    sign: tuple[float, ...] = ()
    neighbours: int | None = None  # robots whose poses the spacing / safety terms use (None: no such term)
    silent: tuple[str, ...] = ()  # sources dropped from the neighbour set for silence
    ignored: tuple[tuple[str, int], ...] = ()  # (reason of IGNORED, count) since the last report
    foreign: tuple[str, ...] = ()  # "<topic>: <nodes>" for each robot topic with a foreign source


@dataclass(frozen=True)
class Health:
    level: int
    message: str
    values: tuple[tuple[str, str], ...]


def _num(x: float) -> str:
    return f"{x:.6g}" if math.isfinite(x) else str(x)


def assess(state: AgentState, law: LawParams) -> Health:
    """The level, message and values of one report (see the module docstring)."""
    values: list[tuple[str, str]] = [("robot", state.robot), ("mode", state.mode)]
    t = state.terms
    if t is not None:
        cx, cy = t.target if t.target is not None else law.target
        rho = math.hypot(t.q[0] - cx, t.q[1] - cy)
        values += [
            ("e [m^2]", _num(t.e)),
            ("radius error [m]", _num(abs(rho - law.circle_radius))),
            ("distance to target [m]", _num(rho)),
        ]
        for j, (dj, sj) in enumerate(zip(t.delta, state.sign)):
            values += [(f"delta {j} [m]", _num(dj)), (f"side {j}", f"{int(sj):+d}")]
        values += [
            ("nu [1/s]", _num(t.nu)),
            ("|u| [m/s]", _num(t.u_norm)),
            ("saturation", t.saturation),
            ("v [m/s]", _num(t.v)),
            ("w [rad/s]", _num(t.w)),
        ]
        if law.safety.active:
            values.append(("safety filter", ("inactive", "acted", "infeasible (braking)")[t.safety]))
    if state.neighbours is not None:
        values.append(("neighbours", str(state.neighbours)))
    if state.silent:
        values.append(("dropped for silence", ", ".join(state.silent)))
    age = state.odom_age
    values += [
        ("odometry age [s]", "none yet" if age is None else _num(age)),
        ("ignored pose messages", str(state.dropped)),
        ("commands sent", str(state.commands_sent)),
    ]
    if state.foreign:
        values.append(("foreign sources", "; ".join(state.foreign)))
    if state.foreign:
        level, msg = ERROR, f"foreign source: {'; '.join(state.foreign)} (not the formation's)"
    elif state.stopped:
        level, msg = ERROR, (f"stopped: no odometry for {age:.2f} s (> odom_timeout {state.odom_timeout:g} s)"
                             if age is not None else "stopped")
    elif age is None:
        level, msg = WARN, "waiting for odometry"
    elif age > 0.5 * state.odom_timeout:
        level, msg = WARN, f"odometry stale: the last one is {age:.2f} s old (odom_timeout {state.odom_timeout:g} s)"
    elif state.new_drops:
        why = ", ".join(f"{n} {reason}" for reason, n in state.ignored) or "non-finite, out of order or stale"
        level, msg = WARN, f"ignored {state.new_drops} pose message(s): {why}"
    elif state.silent:
        level, msg = WARN, f"no poses from {', '.join(state.silent)}: dropped from the neighbour set"
    else:
        level = OK
        msg = "commanding" if t is None or t.saturation == "none" else f"commanding (saturated: {t.saturation})"
    return Health(level, msg, tuple(values))
