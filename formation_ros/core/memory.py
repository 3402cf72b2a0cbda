"""Memory a run will take, estimated before anything is allocated, and the refusal when it
does not fit.  numpy only, no ROS.

``formation-ros simulate`` keeps every integration sample of every robot; the simulator
node logs them too.  A scenario whose arrays would not fit in the memory available is
refused with the estimate, before the allocation that would fail (or swap the machine
to a halt).
"""
from __future__ import annotations

import os

from .schema import ScenarioError

__all__ = ["available_bytes", "format_bytes", "check_fits", "FRACTION"]

#: Share of the available memory a run may plan to use.
FRACTION = 0.8


def available_bytes() -> int:
    """Memory available to a new allocation without swapping (``MemAvailable`` of
    ``/proc/meminfo``; else the free physical pages)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - not Linux
        return 1 << 62


def format_bytes(n: float) -> str:
    """``26.2 TiB``-style size."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB", "EiB"):
        if abs(n) < 1024 or unit == "EiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024.0
    return f"{n:.1f} EiB"  # pragma: no cover


def check_fits(needed: float, field: str, what: str, available: int | None = None,
               remedy: str = "shorten duration or lower simulator.simulation_rate") -> None:
    """Refuse (a :class:`ScenarioError` on ``field``) when ``needed`` bytes are more than
    :data:`FRACTION` of the memory available; ``what`` says what takes them, ``remedy``
    what to change."""
    avail = available_bytes() if available is None else available
    if needed > FRACTION * avail:
        raise ScenarioError(field, f"{what} would need about {format_bytes(needed)} of memory, more than the "
                                   f"{format_bytes(avail)} available: {remedy}")
