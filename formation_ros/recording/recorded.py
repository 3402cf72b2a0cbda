"""A recorded run read back: its scenario (from inside the file) and the robots' odometry.

Used by ``formation-ros report`` and ``formation-ros plot``: a bag from any machine can
be re-scored and drawn without the original config, and without ROS: messages are
decoded with ``mcap_ros2`` from the schemas inside the file, not with rclpy.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..core.scenario import Scenario, parse_scenario, yaml_load
from ..core.schema import ScenarioError
from ..core.stamps import stamp_ns
from ..core.unicycle import planar_pose
from .bag import METADATA_NAME, BagContents, BagError, read_bag

__all__ = ["RecordedRun", "load_recorded_run", "decoder"]

ODOMETRY = "nav_msgs/msg/Odometry"


@dataclass
class RecordedRun:
    """``times (K,)`` s from the first odometry stamp and ``poses (K, n, 3)`` at the
    stamps every robot has; ``bag`` has everything else."""

    scenario: Scenario
    times: np.ndarray
    poses: np.ndarray
    names: tuple[str, ...]
    bag: BagContents
    path: str

    @property
    def version(self) -> str:
        return self.bag.metadata.get(METADATA_NAME, {}).get("version", "?")

    @property
    def mode(self) -> str:
        return self.bag.metadata.get(METADATA_NAME, {}).get("mode", self.scenario.mode)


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
    """Read ``path``; raises :class:`BagError` (one line) when it is not a formation run."""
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
    index = {}
    for i, r in enumerate(names):
        topic = f"/{r}/odom"
        if bag.channels.get(topic) != ODOMETRY:
            raise BagError(f"{path}: no odometry of {r} ({topic}) in the file")
        index[topic] = i
    decode = decoder(bag, ODOMETRY, str(path))
    series: list[dict[int, tuple]] = [{} for _ in names]  # per robot: stamp (ns) -> pose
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
        if pose is not None and ns not in series[i]:  # a resent step is the same sample
            series[i][ns] = pose
    common = sorted(set.intersection(*(set(s) for s in series)))
    if not common:
        raise BagError(f"{path}: the robots' odometry has no common stamps")
    poses = np.array([[s[ns] for s in series] for ns in common], dtype=float)
    stamps = np.array(common, dtype=np.int64)
    times = (stamps - stamps[0]) * 1e-9
    return RecordedRun(scenario, times, poses, names, bag, str(path))
