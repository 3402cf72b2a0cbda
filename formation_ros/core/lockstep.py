"""Lock-step bookkeeping and start gating, pure: who answered this step, who is absent,
when to resend a step and when to stop waiting.  Times are monotonic seconds given by the
caller, so every rule is tested without DDS or a clock.  No ROS import.
"""
from __future__ import annotations

import math

__all__ = ["StepBook", "StartGate", "NeighbourBook", "RESEND_AFTER", "ALIVE_WAIT", "describe_missed",
           "StallWatch", "missed_rows", "missed_of_rows"]

#: Wall time (s) after which a step's odometry is sent again to the agents that have not
#: answered (they answer each stamp once), in case it went out before they matched.
RESEND_AFTER = 0.5
#: A step waits this many ``step_timeout`` for an agent that is still alive (its
#: ``cmd_vel`` publisher is on the ROS graph) before it goes on without it.
ALIVE_WAIT = 12


class StepBook:
    """One lock-step step at a time for ``n`` robots.

    :meth:`begin` opens a step; :meth:`answer` records robot ``i``'s command and says
    when every awaited robot has answered; :meth:`overdue` gives up on the robots still
    silent after ``step_timeout`` whose agent is not alive, and on every robot still silent
    after ``alive_wait`` times that (they become *absent*: stopped for the step and not
    waited for again until they answer); :meth:`to_report` says when to name the robots a
    step still waits for; :meth:`to_resend` says who should get the step's odometry again;
    :meth:`close` notes, per robot, the steps taken without its command (``missed``:
    ``[first, last]`` ranges): a run with any is not lock-step.
    """

    def __init__(self, n: int, step_timeout: float, resend_after: float = RESEND_AFTER,
                 alive_wait: float = ALIVE_WAIT):
        self.n = n
        self.step_timeout = step_timeout
        self.resend_after = resend_after
        self.alive_wait = alive_wait
        self.answered = [False] * n
        self.absent: set[int] = set()
        self.pending = n  # answers still awaited this step
        self.opened_at = -math.inf
        self.sent_at = -math.inf
        self.said_at = -math.inf
        self.missed: list[list[list[int]]] = [[] for _ in range(n)]

    def begin(self, now: float) -> None:
        """A new step: nobody has answered; the absent are not awaited."""
        self.answered = [False] * self.n
        self.pending = self.n - len(self.absent)
        self.opened_at = self.sent_at = self.said_at = now

    def answer(self, i: int) -> tuple[bool, bool]:
        """Robot ``i`` answered: ``(first answer this step, it was absent until now)``.

        A returning absent robot is awaited again from the next step on."""
        if self.answered[i]:
            return False, False
        self.answered[i] = True
        if i in self.absent:
            self.absent.discard(i)
            return True, True
        self.pending -= 1
        return True, False

    @property
    def complete(self) -> bool:
        """Every awaited robot has answered this step."""
        return self.pending <= 0

    def waiting(self) -> list[int]:
        """Robots awaited this step that have not answered."""
        return [j for j in range(self.n) if not self.answered[j] and j not in self.absent]

    def overdue(self, now: float, alive=frozenset) -> list[int]:
        """The awaited robots given up on now (the caller stops them for this step): silent
        ``step_timeout`` after the step opened and not in ``alive()`` (the robots whose
        agent is alive; asked only then), or silent ``alive_wait`` times that long.  They
        are now absent."""
        elapsed = now - self.opened_at
        waiting = self.waiting() if elapsed > self.step_timeout else []
        if not waiting:
            return []
        living = alive() if elapsed <= self.alive_wait * self.step_timeout else ()
        late = [j for j in waiting if j not in living]
        self.absent.update(late)
        self.pending -= len(late)
        return late

    def to_report(self, now: float) -> list[int]:
        """The awaited robots to name as still awaited: every ``step_timeout`` s of a wait."""
        waiting = self.waiting()
        if not waiting or now - self.said_at <= self.step_timeout:
            return []
        self.said_at = now
        return waiting

    def close(self, step: int) -> None:
        """Step ``step`` is taken: note it for every robot that did not answer it."""
        for j, answered in enumerate(self.answered):
            if answered:
                continue
            ranges = self.missed[j]
            if ranges and ranges[-1][1] == step - 1:
                ranges[-1][1] = step
            else:
                ranges.append([step, step])

    def to_resend(self, now: float) -> list[int]:
        """The awaited robots to send the step's odometry again (every ``resend_after`` s)."""
        waiting = self.waiting()
        if not waiting or now - self.sent_at <= self.resend_after:
            return []
        self.sent_at = now
        return waiting


def missed_rows(missed) -> list[list[int]]:
    """Per-robot step ranges as rows ``[robot, first, last]`` (what a trajectory file holds)."""
    return [[j, a, b] for j, ranges in enumerate(missed) for a, b in ranges]


def missed_of_rows(rows, n: int) -> list[list[list[int]]]:
    """The inverse of :func:`missed_rows` for ``n`` robots."""
    missed = [[] for _ in range(n)]
    for j, a, b in rows:
        missed[int(j)].append([int(a), int(b)])
    return missed


def describe_missed(names, missed) -> str:
    """``missed`` (per robot, ``[first, last]`` step ranges) as one phrase: ``robot_0
    steps 311-312 (2), robot_3 step 40 (1)``; "" when there are none."""
    parts = []
    for name, ranges in zip(names, missed):
        if len(ranges):
            steps = ", ".join(f"{a}" if a == b else f"{a}-{b}" for a, b in ranges)
            count = sum(b - a + 1 for a, b in ranges)
            parts.append(f"{name} step{'s' if count > 1 else ''} {steps} ({count})")
    return ", ".join(parts)


class StallWatch:
    """Real time: the moments every driven robot is stopped by ``cmd_timeout`` at once (a
    stall: no agent is in control).  :meth:`update` takes, each tick, which robots are
    stale and which have ever been commanded; ``stalls`` holds the times they began.  A
    stall needs two driven robots (one late command of a lone robot is a timeout)."""

    def __init__(self):
        self.stalls: list[float] = []
        self.stalled = False

    def update(self, t: float, stale, driven) -> bool:
        """Whether a stall begins at time ``t`` (s); ``stale``, ``driven``: bools per robot."""
        both = [s for s, d in zip(stale, driven) if d]
        now = len(both) >= 2 and all(both)
        begins = now and not self.stalled
        self.stalled = now
        if begins:
            self.stalls.append(t)
        return begins


class StartGate:
    """When a run may start: once nothing is missing and nothing holds it, or once
    ``timeout`` s have passed since ``created`` (then with the reasons, to warn)."""

    def __init__(self, created: float, timeout: float):
        self.created = created
        self.timeout = timeout
        self.started_at: float | None = None

    @property
    def started(self) -> bool:
        return self.started_at is not None

    def check(self, now: float, missing: list[str], holding: bool) -> tuple[bool, list[str]]:
        """``(start now or already started, warnings)``: ``missing`` are the robots whose
        agent is not matched yet, ``holding`` whether a recorder is still getting ready."""
        if self.started:
            return True, []
        if (missing or holding) and now - self.created < self.timeout:
            return False, []
        warnings = []
        if missing:
            warnings.append(f"starting without agents for {', '.join(missing)} "
                            f"(not matched in {self.timeout:g} s)")
        if holding:
            warnings.append(f"starting without the recorder (not ready in {self.timeout:g} s)")
        self.started_at = now
        return True, warnings


class NeighbourBook:
    """What one agent knows of the other sources it uses (the other robots' poses, a live
    target): the latest sample of each (``latest``: name -> ``(stamp_ns, value,
    arrived_at)``, possibly shared by every agent of a process), and who is dropped.

    A source is *dropped* from the neighbour set when it falls silent for ``timeout``
    seconds: in real time, when its latest sample is older than that (:meth:`stale`); in
    lock-step, when the agent has waited that long for its sample of the step
    (:meth:`overdue`).  It rejoins with its next sample (:meth:`rejoined`).  Times are
    monotonic seconds given by the caller.
    """

    def __init__(self, names, timeout: float, latest: dict | None = None):
        self.timeout = timeout
        self.names: list[str] = []
        self.latest = {} if latest is None else latest
        self.dropped: dict[str, float] = {}  # name -> arrival time of its latest sample when dropped
        self._first_check = math.inf
        self.add(names)

    def add(self, names) -> None:
        """Use these sources too (already known ones are kept)."""
        for name in names:
            if name not in self.names:
                self.names.append(name)
                self.latest.setdefault(name, None)

    def put(self, name: str, stamp: int, value, now: float) -> None:
        """A sample of ``name`` stamped ``stamp`` (ns) arrived (older stamps are ignored)."""
        last = self.latest.get(name)
        if last is not None and stamp < last[0]:
            return
        self.latest[name] = (stamp, value, now)

    def value(self, name: str):
        last = self.latest.get(name)
        return None if last is None else last[1]

    def rejoined(self) -> list[str]:
        """The dropped sources that sent a sample since they were dropped: in use again."""
        back = []
        for n, mark in list(self.dropped.items()):
            last = self.latest.get(n)
            if last is not None and last[2] > mark:
                del self.dropped[n]
                back.append(n)
        return back

    def used(self) -> list[str]:
        """The sources not dropped, in the order they were added."""
        return [n for n in self.names if n not in self.dropped]

    def missing(self, stamp: int) -> list[str]:
        """Lock-step: the sources in use that have no sample stamped ``stamp`` yet."""
        out = []
        for n in self.names:
            if n in self.dropped:
                continue
            last = self.latest.get(n)
            if last is None or last[0] != stamp:
                out.append(n)
        return out

    def _drop(self, names) -> None:
        for n in names:
            last = self.latest.get(n)
            self.dropped[n] = -math.inf if last is None else last[2]

    def overdue(self, stamp: int, waiting_since: float, now: float) -> list[str]:
        """Lock-step: after ``timeout`` s of waiting for step ``stamp``, drop the sources
        still missing and return them (empty while within time)."""
        if now - waiting_since <= self.timeout:
            return []
        late = self.missing(stamp)
        self._drop(late)
        return late

    def stale(self, now: float) -> list[str]:
        """Real time: drop the sources whose latest sample is older than ``timeout`` s
        (one that never sent counts from :meth:`start_clock`) and return them."""
        out = []
        for n in self.names:
            if n in self.dropped:
                continue
            last = self.latest.get(n)
            arrived = self._first_check if last is None else last[2]
            if now - arrived > self.timeout:
                out.append(n)
        self._drop(out)
        return out

    def start_clock(self, now: float) -> None:
        """Real time: a source that never sends counts as silent from ``now`` on."""
        if self._first_check == math.inf:
            self._first_check = now
