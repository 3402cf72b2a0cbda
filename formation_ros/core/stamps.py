"""Stamps: ``builtin_interfaces/Time``-shaped values (``sec``, ``nanosec``) <-> integer
nanoseconds <-> seconds.  Duck-typed, so the same functions serve ROS messages and
messages decoded from a recording.  No ROS import."""
from __future__ import annotations

__all__ = ["NS", "stamp_ns", "split_ns", "seconds_ns"]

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
