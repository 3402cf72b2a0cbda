"""Scenario files: one ROS 2 parameters YAML file describes a whole run.  No ROS import.

Layout (the same file serves ``ros2 run ... --ros-args --params-file``)::

    /**:                      # what every node shares
      ros__parameters:
        target: [0.0, 0.0]
        circle_radius: 0.1
        obstacles: {x: [2.0], y: [0.0], radius: [0.3]}
        ...
    simulator:                # the simulator node's own part
      ros__parameters:
        simulation_rate: 200.0
        initial_poses: {robot_0: [4.0, 1.0, 3.14], ...}

Nested maps are flattened to dotted names (``obstacles.x``), as ROS 2 does.  Every key,
its unit, default and valid range is in :mod:`formation_ros.core.schema`, which also
holds the checks; a :class:`Scenario` keeps the validated values once and derives the
rest from them.
"""
from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .law import LawParams
from .schema import (
    RECORDER_KEYS, SHARED_KEYS, cmd_timeout_of, SIMULATOR_KEYS, SIMULATOR_NODE_KEYS, ScenarioError, apply_rules, flatten,
    law_from_valid, read_keys, pose_key_of, rule_obstacle_off_target_circle, rule_obstacles, rule_poses,
    rule_robot_names, rule_robot_topics,
)

__all__ = ["Robot", "Scenario", "load_scenario", "parse_scenario", "read_text", "yaml_load", "MAX_BYTES", "MAX_DEPTH",
           "MAX_ITEMS", "SHARED", "SIMULATOR", "RECORDER"]

SHARED = "/**"
SIMULATOR = "simulator"
RECORDER = "recorder"
#: Every key a scenario file's simulator section may hold.
SIMULATOR_SECTION_KEYS = {**SIMULATOR_KEYS, **SIMULATOR_NODE_KEYS}


@dataclass(frozen=True)
class Robot:
    """A robot of the scenario: its name (namespace) and start pose (m, m, rad)."""

    name: str
    pose: tuple[float, float, float]


@dataclass(frozen=True)
class Scenario:
    """A validated run: the validated values of each section, once (``shared``,
    ``simulator``, ``recorder``: flat dotted names), the law built from them, and the
    file's text and path.  Rates in Hz, times in s, lengths in m.  Change a value with
    :meth:`with_values`, which validates again."""

    law: LawParams
    shared: Mapping[str, Any]
    simulator: Mapping[str, Any]
    recorder: Mapping[str, Any]
    text: str = ""
    path: str = ""

    # -- derived ---------------------------------------------------------------------
    @property
    def names(self) -> list[str]:
        return list(self.shared["robots"])

    @property
    def robots(self) -> tuple[Robot, ...]:
        return tuple(Robot(r, self.simulator[f"initial_poses.{r}"]) for r in self.names)

    @property
    def initial_poses(self) -> np.ndarray:
        """``(n, 3)`` start poses."""
        return np.array([self.simulator[f"initial_poses.{r}"] for r in self.names], dtype=float).reshape(-1, 3)

    control_rate = property(lambda self: self.shared["control_rate"])
    duration = property(lambda self: self.shared["duration"])
    odom_timeout = property(lambda self: self.shared["odom_timeout"])
    mode = property(lambda self: self.shared["mode"])
    min_clearance = property(lambda self: self.shared["claims.min_clearance"])
    radius_tolerance = property(lambda self: self.shared["claims.radius_tolerance"])
    simulation_rate = property(lambda self: self.simulator["simulation_rate"])
    max_pose_age = property(lambda self: self.shared["max_pose_age"])
    delay_compensation = property(lambda self: self.shared["delay_compensation"])

    @property
    def cmd_timeout(self) -> float:
        """The command timeout in force (s; ``cmd_timeout: 0`` = five control periods)."""
        return cmd_timeout_of(self.simulator["cmd_timeout"], self.control_rate)

    @property
    def robot_limits(self) -> tuple[float, float]:
        """The simulated robots' own ``(v_max, w_max)`` (m/s, rad/s): the simulator
        section's, else the law's."""
        return (self.simulator.get("v_max", self.shared["v_max"]),
                self.simulator.get("w_max", self.shared["w_max"]))

    @property
    def substeps(self) -> int:
        """Integration steps per control period."""
        return int(round(self.simulation_rate / self.control_rate))

    @property
    def control_steps(self) -> int:
        """Number of control periods in ``duration``."""
        return int(round(self.duration * self.control_rate))

    def with_values(self, **shared) -> "Scenario":
        """The same scenario with some shared values changed (e.g. ``duration``), checked
        by the same validator as a file; its ``text`` is then the YAML of the new values
        (what a recording stores and what node processes read)."""
        doc = {SHARED: {"ros__parameters": {**self.shared, **shared}},
               SIMULATOR: {"ros__parameters": dict(self.simulator)},
               RECORDER: {"ros__parameters": dict(self.recorder)}}
        return parse_scenario(_plain(doc), path=self.path)  # its text: the new values as YAML


def _plain(doc):
    """Tuples back to lists (what a YAML file holds)."""
    if isinstance(doc, Mapping):
        return {k: _plain(v) for k, v in doc.items()}
    if isinstance(doc, tuple):
        return list(doc)
    return doc


def _simulator_field(name: str) -> str:
    return f"{SIMULATOR}.{name}"


def parse_scenario(doc: Any, text: str = "", path: str = "") -> Scenario:
    """Validate a parsed parameters file (the YAML mapping) and build a :class:`Scenario`."""
    if not isinstance(doc, Mapping):
        raise ScenarioError("(file)", "must be a ROS 2 parameters file: a mapping of node names")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if node not in (SHARED, SIMULATOR, RECORDER):
            raise ScenarioError(repr(node) if not str(node).strip() else str(node),
                                f"unknown section (expected '{SHARED}', '{SIMULATOR}' or '{RECORDER}')")
        if not isinstance(body, Mapping) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], Mapping):
            raise ScenarioError(str(node), "must hold exactly one mapping 'ros__parameters:'")
        sections[node] = flatten(body["ros__parameters"])
    if SHARED not in sections:
        raise ScenarioError(SHARED, "section is required (what every node shares)")
    shared = read_keys(sections[SHARED], SHARED_KEYS, "")
    apply_rules(shared, skip=(rule_poses,))  # the law and the names, before the other sections
    sim = read_keys(sections.get(SIMULATOR, {}), SIMULATOR_SECTION_KEYS, SIMULATOR,
                    extra=pose_key_of(shared["robots"]))
    recorder = read_keys(sections.get(RECORDER, {}), RECORDER_KEYS, RECORDER)
    apply_rules({**shared, **sim}, _simulator_field,
                skip=(rule_obstacles, rule_obstacle_off_target_circle, rule_robot_names, rule_robot_topics))
    if not text:  # a scenario built in memory still travels inside recordings as YAML
        import yaml

        text = yaml.safe_dump(_plain(doc), sort_keys=False)
    return Scenario(law=law_from_valid(shared), shared=shared, simulator=sim, recorder=recorder,
                    text=text, path=path)


_FLOAT_RE = (r"^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)[eE][-+]?[0-9]+"
             r"|[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+)"
             r"|[-+]?(?:[iI][nN][fF](?:[iI][nN][iI][tT][yY])?|[nN][aA][nN])"
             r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_LOADER = None

#: What reading a scenario may take: the size of the file (bytes; a 40 000-robot file is
#: about 4 MB) and the nesting depth of its YAML (a scenario nests 4 deep).
MAX_BYTES = 4 << 20
MAX_DEPTH = 32
#: Entries of one list or map (the robots, an obstacle list: see schema.MAX_OBSTACLES).
MAX_ITEMS = 100_000


def _loader():
    """PyYAML's safe loader (libyaml's parser when PyYAML has it: ten times faster),
    reading numbers as ROS 2 does."""
    global _LOADER
    if _LOADER is None:
        import re

        import yaml  # PyYAML comes with rclpy; imported here so the law needs only numpy

        class Loader(getattr(yaml, "CSafeLoader", yaml.SafeLoader)):
            pass

        Loader.add_implicit_resolver("tag:yaml.org,2002:float", re.compile(_FLOAT_RE),
                                     list("-+0123456789.iInN"))
        _LOADER = Loader
    return _LOADER


def _field(path: tuple) -> str:
    """A key of a parameters file named as the validator names it: ``k_a`` in the shared
    section, ``simulator.step_timeout``, else the dotted path."""
    if len(path) > 2 and path[1] == "ros__parameters" and path[0] in (SHARED, SIMULATOR, RECORDER):
        path = path[2:] if path[0] == SHARED else path[:1] + path[2:]
    name = ".".join(path)
    return name if name.strip() and all(path) else repr(name)


def _check_structure(text: str, where: str) -> None:
    """Refuse, from the parser's events and before anything is built, what a ROS 2
    parameters file cannot hold or what would make building it explode: aliases (rcl:
    "Will not support aliasing"; an alias bomb of 2 KB expands to gigabytes), merge keys
    (``<<``), keys that are lists or maps, nesting deeper than :data:`MAX_DEPTH`, a list or
    map of more than :data:`MAX_ITEMS` entries, and a
    key given twice (PyYAML and rcl keep the last one silently; also a dotted name given
    as well as nested, ``obstacles.x`` and ``obstacles: {x: ...}``), naming both lines."""
    import yaml

    seen: dict[tuple, int] = {}
    stack: list[list] = []  # ["map", path, key, entries] or ["seq", path, items]
    for event in yaml.parse(text, Loader=_loader()):
        line = event.start_mark.line + 1
        if isinstance(event, yaml.DocumentStartEvent):
            seen.clear()
        elif isinstance(event, yaml.AliasEvent):
            raise ScenarioError(f"{where}:line {line}", f"an alias (*{event.anchor}): a ROS 2 parameters file "
                                                        "has none (rcl refuses them too); write the values out")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            stack.pop()
        elif isinstance(event, yaml.NodeEvent):
            top = stack[-1] if stack else None
            if top is not None and top[0] == "map" and top[2] is None:  # a key
                if not isinstance(event, yaml.ScalarEvent):
                    raise ScenarioError(f"{where}:line {line}", "a key must be a name, not a list or a map")
                if event.value == "<<" and event.implicit[0]:
                    raise ScenarioError(f"{where}:line {line}", "a merge key (<<): a ROS 2 parameters file "
                                                                "has none; write the values out")
                path = top[1] + tuple(event.value.split("."))
                if path in seen:
                    raise ScenarioError(_field(path), f"is given twice (lines {seen[path]} and {line}): "
                                                      "ROS 2 would keep the last one silently; keep one")
                seen[path] = line
                top[2] = path
                top[3] += 1
                if top[3] > MAX_ITEMS:
                    raise ScenarioError(_field(top[1]), f"has more than the {MAX_ITEMS} entries a map may hold")
                continue
            if top is None:
                path = ()
            elif top[0] == "map":
                path, top[2] = top[2], None
            else:
                path, top[2] = top[1] + (f"[{top[2]}]",), top[2] + 1
                if top[2] > MAX_ITEMS:
                    raise ScenarioError(_field(top[1]), f"has more than the {MAX_ITEMS} entries a list may hold")
            if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
                if len(stack) >= MAX_DEPTH:
                    raise ScenarioError(f"{where}:line {line}", f"nested more than {MAX_DEPTH} deep "
                                                                "(a scenario nests 4 deep)")
                stack.append(["map", path, None, 0] if isinstance(event, yaml.MappingStartEvent)
                             else ["seq", path, 0])


def yaml_load(text: str, where: str = "(file)"):
    """Parse a parameters file as ROS 2 reads it: PyYAML's safe loader, except that a
    number ROS 2 reads as a double is a float here too (``1e9``, ``1.0e9``, ``inf``,
    ``nan``: YAML 1.1, which PyYAML follows, makes them strings), so that a file means
    the same to ``simulate`` as to the nodes; bounded (:data:`MAX_BYTES`, and
    :func:`_check_structure` before anything is built)."""
    import yaml

    if len(text) > MAX_BYTES:
        raise ScenarioError(where, f"is {len(text)} characters, more than the {MAX_BYTES} a scenario may take")
    try:
        _check_structure(text, where)
        return yaml.load(text, Loader=_loader())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        at = f"line {mark.line + 1}" if mark is not None else "YAML"
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"{where}:{at}", f"not valid YAML ({problem})") from None


def read_text(path: str | Path) -> str:
    """The text of a scenario file, read only if it is a regular file of at most
    :data:`MAX_BYTES` (a FIFO, ``/dev/zero`` or a huge file is refused without waiting)."""
    p = Path(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO opens at once, with or without a writer
    except OSError as err:
        raise ScenarioError(str(p), f"cannot read the file ({err.strerror or err})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise ScenarioError(str(p), "is not a regular file (a scenario is a YAML file)")
        with os.fdopen(fd, "rb") as f:
            fd = None  # the file object closes it
            data = f.read(MAX_BYTES + 1)
    except OSError as err:
        raise ScenarioError(str(p), f"cannot read the file ({err.strerror or err})") from None
    finally:
        if fd is not None:
            os.close(fd)
    if len(data) > MAX_BYTES:
        raise ScenarioError(str(p), f"is more than the {MAX_BYTES} bytes a scenario may take")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise ScenarioError(str(p), "not a text file (a ROS 2 parameters file is YAML in UTF-8)") from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.  Raises :class:`ScenarioError` on any problem."""
    text = read_text(path)
    return parse_scenario(yaml_load(text, str(path)), text=text, path=str(path))
