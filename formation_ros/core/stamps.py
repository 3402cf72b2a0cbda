"""Stamps: ``builtin_interfaces/Time``-shaped values (``sec``, ``nanosec``) <-> integer
nanoseconds <-> seconds.  Duck-typed, so the same functions serve ROS messages and
messages decoded from a recording.  No ROS import."""
from __future__ import annotations

__all__ = ["NS", "stamp_ns", "split_ns", "seconds_ns", "StampGrid"]

NS = 1_000_000_000  # nanoseconds per second


def stamp_ns(stamp) -> int:
    """A stamp (anything with ``sec`` and ``nanosec``) as integer nanoseconds."""
    return stamp.sec * NS + stamp.nanosec


def split_ns(ns: int) -> tuple[int, int]:
    """Integer nanoseconds as ``(sec, nanosec)``, ``0 <= nanosec < 1e9``."""
    return divmod(int(ns), NS)


def seconds_ns(t: float) -> int:
    """Seconds (a simulated time) as integer nanoseconds, rounded."""
    return int(round(t * 1e9))


class StampGrid:
    """Something done every ``period_ns`` of message stamps (an agent's markers, its
    diagnostics): on a grid of the period, so jittery stamps keep the rate, started
    again after a gap longer than a period or by :meth:`restart`."""

    __slots__ = ("period_ns", "next_ns")

    def __init__(self, period_ns: int = 0):
        self.period_ns = period_ns
        self.next_ns: int | None = None  # the stamp from which the next one is due

    def take(self, stamp_ns: int) -> bool:
        """Whether one is due at ``stamp_ns``; if so, the next one is scheduled."""
        nxt = self.next_ns
        if nxt is not None and stamp_ns < nxt:
            return False
        if nxt is not None and stamp_ns - nxt < self.period_ns:
            self.next_ns = nxt + self.period_ns
        else:
            self.next_ns = stamp_ns + self.period_ns
        return True

    def restart(self) -> None:
        """Time went back (a new run, a replay): due at the next stamp."""
        self.next_ns = None

    def due_ns(self) -> float:
        """The stamp (ns) from which :meth:`take` returns True."""
        return -float("inf") if self.next_ns is None else self.next_ns
