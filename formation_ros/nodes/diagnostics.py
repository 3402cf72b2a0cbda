"""``/diagnostics`` for one agent: a small publisher of ``diagnostic_msgs/DiagnosticArray``
with one ``DiagnosticStatus`` for its robot (diagnostic_updater is not on PyPI; the message
is what the tools read: ``ros2 topic echo``, rqt_robot_monitor, Foxglove's Diagnostics panels).

Status: name ``<robot>: formation agent``, hardware_id the robot's name, level and message
from :func:`formation_ros.core.health.assess` (OK: commanding; WARN: no odometry yet,
stale odometry, dropped messages; ERROR: stopped), values: e, the radius error, the
distance to the target, delta and the side sign per obstacle, nu, |u| before saturation,
which saturation acted, v, w, the odometry's age, dropped odometry, commands sent.

Sent every ``1 / diagnostics_rate`` s of odometry stamps (simulated time in lock-step),
and by a wall-clock timer when odometry stops coming (so a stale or stopped agent is
reported while nothing else happens).
"""
from __future__ import annotations

import math
import time

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType

from ..core.health import AgentState, Health, assess
from ..core.stamps import StampGrid, seconds_ns
from .interfaces import DIAGNOSTICS_QOS, DIAGNOSTICS_TOPIC, quiet_events

__all__ = ["status_message", "AgentDiagnostics"]

_LEVELS = (DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR)


def status_message(robot: str, health: Health) -> DiagnosticStatus:
    """A :class:`~formation_ros.core.health.Health` as a ``DiagnosticStatus``."""
    return DiagnosticStatus(level=_LEVELS[health.level], name=f"{robot}: formation agent",
                            message=health.message, hardware_id=robot,
                            values=[KeyValue(key=k, value=v) for k, v in health.values])


class AgentDiagnostics:
    """Diagnostics of one agent.  ``state()`` returns its current
    :class:`~formation_ros.core.health.AgentState`; :meth:`configure` with the validated
    values (again after a live change); :meth:`on_odometry` from the odometry callback."""

    def __init__(self, node, robot: str, state, law):
        self.node, self.robot, self._state, self._law = node, robot, state, law
        self.enabled = False
        self._pub = None
        self._timer = None
        self._grid = StampGrid()
        self._last_sent = -float("inf")  # monotonic s
        self.sent = 0
        self.last: Health | None = None

    def configure(self, values: dict) -> None:
        self.enabled = bool(values["diagnostics"])
        self.period = 1.0 / values["diagnostics_rate"]
        self._grid.period_ns = seconds_ns(self.period)
        if self._timer is not None:
            self.node.destroy_timer(self._timer)
            self._timer = None
        if not self.enabled:
            return
        if self._pub is None:
            self._pub = self.node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, DIAGNOSTICS_QOS,
                                                   event_callbacks=quiet_events())
        self._grid.restart()
        # wall time, whatever the node's clock: it reports an agent that receives nothing
        self._timer = self.node.create_timer(self.period, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def on_odometry(self, stamp_ns: int) -> None:
        if self.enabled and self._grid.take(stamp_ns):
            self.publish()

    def _on_timer(self) -> None:
        if time.monotonic() - self._last_sent >= 0.999 * self.period:
            self.publish()

    def publish(self) -> None:
        state: AgentState = self._state()
        self.last = assess(state, self._law())
        msg = DiagnosticArray()
        msg.header.stamp = self.node.get_clock().now().to_msg()
        msg.status = [status_message(self.robot, self.last)]
        self._pub.publish(msg)
        self._last_sent = time.monotonic()
        self.sent += 1

    def restart(self) -> None:
        """Time went back (a new run, a replay): report at the next odometry."""
        self._grid.restart()

    def due_ns(self) -> float:
        """The odometry stamp (ns) from which the next call may publish: the caller may skip
        the calls before it (``inf`` when off)."""
        return self._grid.due_ns() if self.enabled else math.inf

    def publishers(self) -> list:
        return [self._pub] if self._pub is not None else []
