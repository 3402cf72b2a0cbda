"""A recorded run read back: its scenario (from inside the file) and the robots' odometry.

Used by ``formation-ros report`` and ``formation-ros plot``: a bag from any machine can
be re-scored and drawn without the original config, and without ROS: messages are
decoded with ``mcap_ros2`` from the schemas inside the file, not with rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..core.metrics import listed
from ..core.plausible import WorldBound, plausible_samples, world_bound
from ..core.scenario import Scenario, parse_scenario, yaml_load
from ..core.schema import ScenarioError
from ..core.stamps import stamp_ns
from ..core.unicycle import planar_pose
from .bag import METADATA_NAME, RECOVERED, BagContents, BagError, read_bag

__all__ = ["RecordedRun", "load_recorded_run", "decoder", "scenario_bound", "REFUSED", "GAP_PERIODS"]

ODOMETRY = "nav_msgs/msg/Odometry"


#: An interval between two odometry instants longer than this many times their median is
#: a gap in the recording (a discontinuity).
GAP_PERIODS = 10.0
#: How many median odometry periods before the planned end a recording may end and still
#: count as reaching it.
END_PERIODS = 2.5
#: Why a robot's sample is refused, as the report words it (the keys: :meth:`PoseGate.check`
#: verdicts, and what the reader itself finds).
REFUSED = {"nonfinite": "non-finite", "bound": "outside the world bound", "jump": "beyond its limits (a jump)",
           "absent": "missing (no odometry at an instant the others have)",
           "late": "stamped before its previous one", "conflict": "a second pose at one stamp"}


@dataclass
class RecordedRun:
    """``times (K,)`` s and ``poses (K, n, 3)`` at the odometry instants at which every
    robot has an accepted sample; ``bag`` has everything else.  Times are the simulated
    time in lock-step (the stamps), in real time from the first odometry stamp with a pose
    inside the world bound.

    What the recording does not show: ``refused`` (robot -> reason (:data:`REFUSED`) ->
    count of samples refused) and ``first_refused`` (robot -> the time of its first);
    ``breaks``, one line per discontinuity (a gap in the odometry, a robot taken up on a
    new track); ``continuous (K - 1,)``, whether each sample follows the one before in
    one piece; ``bound``, the world bound the poses were judged by."""

    scenario: Scenario
    times: np.ndarray
    poses: np.ndarray
    names: tuple[str, ...]
    bag: BagContents
    path: str
    refused: dict = field(default_factory=dict)
    first_refused: dict = field(default_factory=dict)
    breaks: tuple[str, ...] = ()
    continuous: np.ndarray | None = None
    bound: WorldBound | None = None

    @property
    def version(self) -> str:
        return self.bag.metadata.get(METADATA_NAME, {}).get("version", "?")

    @property
    def mode(self) -> str:
        return self.bag.metadata.get(METADATA_NAME, {}).get("mode", self.scenario.mode)

    @property
    def unseen(self) -> dict[str, str]:
        """Robot -> what of it was refused, for :func:`~formation_ros.core.metrics.score`."""
        return {r: ", ".join(f"{n} {REFUSED[why]}" for why, n in counts.items())
                + f" (from t = {self.first_refused[r]:.2f} s)" for r, counts in self.refused.items()}

    @property
    def cut(self) -> str:
        """Why the end of the planned run is not in the samples ("" when it is)."""
        planned, end = self.scenario.duration, float(self.times[-1])
        period = float(np.median(np.diff(self.times))) if len(self.times) > 1 else 0.0
        if end >= planned - END_PERIODS * period:
            return ""
        return f"the samples scored end at {end:.2f} s of the planned {planned:g} s"

    @property
    def degraded(self) -> list[str]:
        """What makes the recording other than one clean whole run, one phrase each."""
        out = [f"file damaged: {self.bag.damage}"] if self.bag.damaged else []
        recovered = self.bag.metadata.get(RECOVERED, {})
        if recovered.get("damaged") == "true":
            out.append(f"recovered from a damaged file: {recovered.get('damage', '?')}")
        if self.refused:
            total = sum(sum(c.values()) for c in self.refused.values())
            out.append(f"{total} samples refused: " + listed([f"{r}: {why}" for r, why in self.unseen.items()]))
        out += [f"discontinuity: {b}" for b in self.breaks[:3]]
        if len(self.breaks) > 3:
            out.append(f"and {len(self.breaks) - 3} more discontinuities")
        if self.cut:
            out.append(self.cut)
        return out


def scenario_bound(scenario: Scenario) -> WorldBound:
    """The world a recorded run's poses must lie in (:func:`world_bound`): the starts, the
    target's path over the run, the obstacles, grown by the robots' reach."""
    law = scenario.law
    path = law.target_state(np.linspace(0.0, scenario.duration, 256))[0]
    circles = [(x, y, r) for (x, y), r in zip(law.obstacle_centers, law.obstacle_radii)]
    return world_bound([*scenario.initial_poses[:, :2], *path, *circles], scenario.robot_limits[0] * scenario.duration)


def decoder(bag: BagContents, type_name: str, path: str = ""):
    """A function decoding CDR bytes of ``type_name`` with the bag's own ``ros2msg``
    schema (``mcap_ros2``, no rclpy)."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    data = bag.schemas.get(type_name)
    if data is None:
        raise BagError(f"{path}: no schema for {type_name} in the file")
    try:
        return DecoderFactory().decoder_for("cdr", Schema(id=1, name=type_name, encoding="ros2msg", data=data))
    except Exception as err:  # a schema the parser refuses
        raise BagError(f"{path}: the schema of {type_name} cannot be read ({err})") from None


def load_recorded_run(path: str | Path) -> RecordedRun:
    """Read ``path``; raises :class:`BagError` (one line) when it is not a formation run.

    Every robot's odometry is taken in the order of the file; a sample is refused (and
    counted) when it is not finite, outside the scenario's world bound, beyond the
    robot's limits from its last accepted pose (:func:`plausible_samples`, the agents'
    rules), stamped before the robot's previous one, a second, different pose at one
    stamp, or missing at an instant the others have.  A gap in the odometry
    (:data:`GAP_PERIODS`) and a robot taken up on a new track are discontinuities: the
    plausibility of each piece is judged on its own."""
    bag = read_bag(path)
    try:
        text = bag.scenario_text
    except BagError as err:
        raise BagError(f"{path}: {err}") from None
    if text is None:
        raise BagError(f"{path}: no scenario inside (attachment 'scenario.yaml'): "
                       "was it recorded by formation_ros?")
    try:
        scenario = parse_scenario(yaml_load(text), text=text, path=str(path))
    except ScenarioError as err:
        raise BagError(f"{path}: the scenario inside is invalid: {err}") from None
    names = tuple(scenario.names)
    series, refused, first = _odometry(bag, names, str(path))
    stamps = np.array(sorted(set().union(*(s for s in series))), dtype=np.int64)
    if not len(stamps):
        raise BagError(f"{path}: the robots' odometry has no common stamps")
    row = {ns: k for k, ns in enumerate(stamps.tolist())}
    poses = np.full((len(stamps), len(names), 3), np.nan)
    present = np.zeros(poses.shape[:2], dtype=bool)
    for i, s in enumerate(series):
        for ns, pose in s.items():
            present[row[ns], i] = True
            if pose is not None:
                poses[row[ns], i] = pose
    lockstep = bag.metadata.get(METADATA_NAME, {}).get("mode", scenario.mode) == "lockstep"
    bound = scenario_bound(scenario)
    # real time: from the first instant with a pose inside the world (not an early stamp of nonsense)
    inside = bound.inside(poses[..., :2]).any(axis=1)
    origin = 0 if lockstep else int(stamps[np.argmax(inside)])
    t_all = (stamps - origin) * 1e-9
    verdicts, breaks, piece = _judge(t_all, poses, present, names, scenario, bound)
    accepted = (verdicts == "ok") | (verdicts == "rebased")
    scored = np.nonzero(accepted.all(axis=1))[0]
    if not len(scored):
        raise BagError(f"{path}: the robots' odometry has no common stamps at which every pose is plausible")
    _tally(verdicts, accepted, present, stamps, names, refused, first)
    first_refused = {r: (first[i] - origin) * 1e-9 for i, r in enumerate(names) if r in refused}
    refused = {r: refused[r] for r in names if r in refused}
    return RecordedRun(scenario, t_all[scored], poses[scored], names, bag, str(path), refused, first_refused,
                       tuple(breaks), piece[scored][1:] == piece[scored][:-1], bound)


def _tally(verdicts: np.ndarray, accepted: np.ndarray, present: np.ndarray, stamps: np.ndarray, names,
           refused: dict, first: list[int]) -> None:
    """Add the samples the verdicts refuse to ``refused`` (robot -> reason -> count) and
    each robot's first refused stamp to ``first``.  A robot without a sample at an instant
    another robot has is ``absent``; an instant only refused samples have (a foreign
    publisher's own stamps) is no robot's missing sample."""
    seen = np.broadcast_to(accepted.any(axis=1)[:, None], present.shape)
    verdicts = np.where(~present, np.where(seen, "absent", "ok"), verdicts)
    for i, r in enumerate(names):
        bad = np.nonzero(~accepted[:, i] & (verdicts[:, i] != "ok"))[0]
        for why in verdicts[bad, i]:
            counts = refused.setdefault(r, {})
            counts[why] = counts.get(why, 0) + 1
        if len(bad):
            first[i] = min(first[i], int(stamps[bad[0]]))


def _odometry(bag: BagContents, names: tuple[str, ...], path: str) -> tuple[list[dict], dict, list[int]]:
    """Per robot, ``{stamp (ns): (x, y, theta) or None (not finite)}`` in file order, the
    samples refused on the way (robot -> reason -> count): a stamp before the robot's
    previous one (``late``), a second, different pose at one stamp (``conflict``), and
    per robot the stamp (ns) of the first of them; a pose sent again at its stamp (a
    lock-step step resent) is the same sample."""
    index = {}
    for i, r in enumerate(names):
        topic = f"/{r}/odom"
        if bag.channels.get(topic) != ODOMETRY:
            raise BagError(f"{path}: no odometry of {r} ({topic}) in the file")
        index[topic] = i
    decode = decoder(bag, ODOMETRY, path)
    series: list[dict[int, tuple | None]] = [{} for _ in names]
    last = [None] * len(names)
    refused: dict[str, dict[str, int]] = {}
    first = [2 ** 63] * len(names)
    for m in bag.messages:
        i = index.get(m.topic)
        if i is None:
            continue
        try:
            msg = decode(m.data)
        except Exception as err:  # bytes the schema does not describe: a damaged file
            raise BagError(f"{path}: a message on {m.topic} cannot be decoded ({type(err).__name__}: {err})") from None
        pose = planar_pose(msg.pose.pose)
        ns = stamp_ns(msg.header.stamp)
        why = None
        if ns in series[i]:
            if series[i][ns] != pose:
                why = "conflict"
        elif last[i] is not None and ns < last[i]:
            why = "late"
        else:
            series[i][ns] = pose
            last[i] = ns
        if why:
            counts = refused.setdefault(names[i], {})
            counts[why] = counts.get(why, 0) + 1
            first[i] = min(first[i], ns)
    return series, refused, first


def _judge(times: np.ndarray, poses: np.ndarray, present: np.ndarray, names, scenario: Scenario,
           bound: WorldBound) -> tuple[np.ndarray, list[str], np.ndarray]:
    """The plausibility verdicts ``(T, n)`` of every robot's samples (:func:`plausible_samples`,
    each piece between gaps on its own), the discontinuities found (one line each), and
    the piece ``(T,)`` each instant belongs to."""
    v_max, w_max = scenario.robot_limits
    T = len(times)
    dt = np.diff(times)
    period = float(np.median(dt)) if T > 1 else 0.0
    gap = np.concatenate([[False], dt > GAP_PERIODS * period]) if period > 0 else np.zeros(T, dtype=bool)
    starts = [0, *np.nonzero(gap)[0].tolist(), T]
    verdicts = np.empty(poses.shape[:2], dtype=object)
    for a, b in zip(starts[:-1], starts[1:]):
        verdicts[a:b] = plausible_samples(times[a:b], poses[a:b], bound, v_max, w_max)
    breaks = []
    accepted = (verdicts == "ok") | (verdicts == "rebased")
    for k in starts[1:-1]:
        before, after = _last_accepted(accepted, k, -1), _last_accepted(accepted, k, 1)
        home = [r for i, r in enumerate(names) if before[i] >= 0 and after[i] >= 0
                and np.allclose(poses[after[i], i], scenario.initial_poses[i], atol=1e-6)
                and not np.allclose(poses[before[i], i], scenario.initial_poses[i], atol=1e-6)]
        line = f"no odometry from {times[k - 1]:.2f} to {times[k]:.2f} s"
        if home:
            line += f", then {_robots(home)} back at their start poses (the simulator restarted?)"
        breaks.append(line)
    rebased = verdicts == "rebased"
    for k, i in zip(*np.nonzero(rebased)):
        breaks.append(f"{names[i]} taken up on a new track at {times[k]:.2f} s (its poses jumped there)")
    piece = np.cumsum(gap | rebased.any(axis=1))
    return verdicts, breaks, piece


def _last_accepted(accepted: np.ndarray, k: int, step: int) -> np.ndarray:
    """Per robot, the nearest row before ``k`` (``step`` -1) or from ``k`` on (``step`` 1)
    with an accepted sample, -1 when none."""
    rows = np.arange(k - 1, -1, -1) if step < 0 else np.arange(k, accepted.shape[0])
    out = np.full(accepted.shape[1], -1)
    for i in range(accepted.shape[1]):
        hit = rows[accepted[rows, i]]
        if len(hit):
            out[i] = hit[0]
    return out


def _robots(names: list[str]) -> str:
    return ", ".join(names) if len(names) <= 4 else f"{names[0]}, {names[1]} and {len(names) - 2} other robots"
