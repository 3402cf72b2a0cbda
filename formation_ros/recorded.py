"""A recorded run read back: its scenario (from inside the file) and the robots' odometry.

Used by ``formation-ros report`` and ``formation-ros plot``: a bag from any machine can
be re-scored and drawn without the original config.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .bag import METADATA_NAME, BagContents, BagError, read_bag
from .scenario import Scenario, ScenarioError, parse_scenario

__all__ = ["RecordedRun", "load_recorded_run"]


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


def load_recorded_run(path: str | Path) -> RecordedRun:
    """Read ``path``; raises :class:`BagError` (one line) when it is not a formation run."""
    import yaml
    from nav_msgs.msg import Odometry
    from rclpy.serialization import deserialize_message

    from .agent_node import odom_pose

    bag = read_bag(path)
    text = bag.scenario_text
    if text is None:
        raise BagError(f"{path}: no scenario inside (attachment 'scenario.yaml'): "
                       "was it recorded by formation_ros?")
    try:
        scenario = parse_scenario(yaml.safe_load(text), text=text, path=str(path))
    except ScenarioError as err:
        raise BagError(f"{path}: the scenario inside is invalid: {err}") from None
    names = tuple(scenario.names)
    index = {}
    for i, r in enumerate(names):
        topic = f"/{r}/odom"
        if bag.channels.get(topic) != "nav_msgs/msg/Odometry":
            raise BagError(f"{path}: no odometry of {r} ({topic}) in the file")
        index[topic] = i
    series: list[dict[int, tuple]] = [{} for _ in names]  # per robot: stamp (ns) -> pose
    for m in bag.messages:
        i = index.get(m.topic)
        if i is None:
            continue
        msg = deserialize_message(m.data, Odometry)
        pose = odom_pose(msg)
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if pose is not None and ns not in series[i]:  # a resent step is the same sample
            series[i][ns] = pose
    common = sorted(set.intersection(*(set(s) for s in series)))
    if not common:
        raise BagError(f"{path}: the robots' odometry has no common stamps")
    poses = np.array([[s[ns] for s in series] for ns in common], dtype=float)
    stamps = np.array(common, dtype=np.int64)
    times = (stamps - stamps[0]) * 1e-9
    return RecordedRun(scenario, times, poses, names, bag, str(path))
