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

Nested maps are flattened to dotted names (``obstacles.x``), as ROS 2 does.  Every
key, its unit, default and valid range is in :data:`SHARED_KEYS` and
:data:`SIMULATOR_KEYS`; the README's scenario reference is the same table.

Bad input raises :class:`ScenarioError` (a ``ValueError``) whose message is one line
naming the field and the reason (DESIGN.md section 2).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .law import LawParams, control_point

__all__ = [
    "ScenarioError",
    "Key",
    "SHARED_KEYS",
    "SIMULATOR_KEYS",
    "RECORDER_KEYS",
    "Robot",
    "Scenario",
    "load_scenario",
    "parse_scenario",
    "law_params_from",
    "flatten",
    "substeps_of",
    "check_robot_names",
    "check_value",
    "LAW_KEYS",
    "MODES",
]

SHARED = "/**"
SIMULATOR = "simulator"
RECORDER = "recorder"
NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*$")
MODES = ("lockstep", "realtime")


class ScenarioError(ValueError):
    """Invalid scenario or parameter: ``str(err)`` is ``"<field>: <reason>"``, one line."""

    def __init__(self, field: str, reason: str):
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


@dataclass(frozen=True)
class Key:
    """One parameter: its type, default (``None`` = required), check, unit and meaning."""

    kind: str  # "float", "int", "bool", "float_list", "point", "pose", "string_list", "string"
    default: Any
    check: Callable[[Any], str | None] | None
    unit: str
    doc: str
    range: str = ""


def _positive(x):
    return None if x > 0 else "must be > 0"


def _nonnegative(x):
    return None if x >= 0 else "must be >= 0"


def _mode(x):
    return None if x in MODES else f"must be one of {', '.join(MODES)}"


def _domain_id(x):
    return None if x == -1 or 0 <= x <= 232 else "must be -1 or a ROS domain id from 0 to 232"


def _compression(x):
    return None if x in ("zstd", "lz4", "none") else "must be zstd, lz4 or none"


def _regex(x):
    try:
        re.compile(x)
    except re.error as err:
        return f"is not a valid regular expression ({err})"
    return None


def _nonzero(x):
    return None if x != 0 else "must be nonzero (the control point must be off the wheel axis)"


SHARED_KEYS: dict[str, Key] = {
    "target": Key("point", None, None, "m", "target C = [x, y], centre of the circle to surround", "finite"),
    "circle_radius": Key("float", None, _positive, "m", "radius l of the circle around the target", "> 0"),
    "obstacles.x": Key("float_list", [], None, "m", "x of each obstacle circle's centre O", "finite"),
    "obstacles.y": Key("float_list", [], None, "m", "y of each obstacle circle's centre O", "finite"),
    "obstacles.radius": Key("float_list", [], _nonnegative, "m",
                            "radius r of each obstacle circle (inflate it by the body radius and abs(d))", ">= 0"),
    "k_a": Key("float", 1.0, _positive, "1/(m^2 s)", "gain of the attractive term (eq. 12)", "> 0"),
    "k_nu": Key("float", 1.0, _positive, "1/(m s)", "gain of the regulator nu (eq. 29)", "> 0"),
    "control_point_offset": Key("float", 0.1, _nonzero, "m",
                                "offset d of the control point along the robot's axis (eq. 3)", "!= 0"),
    "u_max": Key("float", 1.0, _positive, "m/s", "limit on the control point speed norm(u)", "> 0"),
    "v_max": Key("float", 1.0, _positive, "m/s", "limit on the linear velocity abs(v)", "> 0"),
    "w_max": Key("float", 5.0, _positive, "rad/s", "limit on the angular velocity abs(w)", "> 0"),
    "distance_epsilon": Key("float", 1e-6, _positive, "m",
                            "lower clamp on the obstacle distance delta (eq. 26)", "> 0"),
    "control_rate": Key("float", 50.0, _positive, "Hz", "rate at which agents compute commands", "> 0"),
    "odom_timeout": Key("float", 0.5, _positive, "s",
                        "an agent with no odometry for this long commands zero and waits", "> 0"),
    "mode": Key("string", "lockstep", _mode, "",
                "lockstep: simulated time, the simulator waits for every agent each step; "
                "realtime: wall-clock timers, as on real robots", "lockstep or realtime"),
    "robots": Key("string_list", None, None, "", "names of the robots (one agent and namespace each)",
                  "unique ROS names, at least one"),
    "duration": Key("float", None, _positive, "s", "length of a run", "> 0"),
    "domain_id": Key("int", -1, _domain_id, "", "ROS domain of `formation-ros run`; -1: ROS_DOMAIN_ID or 0",
                     "-1 or 0 to 232"),
    "claims.min_clearance": Key("float", 0.0, _nonnegative, "m",
                                "clearance to every obstacle circle a run must keep (paper: 0.20)", ">= 0"),
    "claims.radius_tolerance": Key("float", 1e-3, _positive, "m",
                                   "a robot has converged once its radius error stays below this", "> 0"),
}

SIMULATOR_KEYS: dict[str, Key] = {
    "simulation_rate": Key("float", 200.0, _positive, "Hz",
                           "integration rate; an integer multiple of control_rate", "> 0"),
    "cmd_timeout": Key("float", 0.5, _positive, "s",
                       "realtime: a robot whose last command is older than this stops", "> 0"),
    "odom_rate": Key("float", 50.0, _positive, "Hz",
                     "realtime: rate of each robot's odometry (lockstep: once per step)", "> 0"),
    "step_timeout": Key("float", 5.0, _positive, "s",
                        "lockstep: wall time to wait for an agent's command before the step "
                        "proceeds with that robot stopped", "> 0"),
    "wait_subscribers": Key("int", 1, lambda x: None if x >= 1 else "must be >= 1", "",
                            "subscriptions each robot's odom must have before the run starts "
                            "(2 with a recorder)", ">= 1"),
    "wait_for_recorder": Key("bool", False, None, "",
                             "hold the start until a recorder announces on /recorder/ready that it "
                             "has matched every topic", "true or false"),
    "trajectory_file": Key("string", "", None, "",
                           "if set, the simulator writes the run's times and poses there (.npz) when it ends",
                           "a writable path or empty"),
    "initial_poses.<robot>": Key("pose", None, None, "m, m, rad",
                                 "start pose [x, y, theta] of each robot in robots", "finite"),
}

RECORDER_KEYS: dict[str, Key] = {
    "output": Key("string", "formation.mcap", None, "", "the MCAP file to write", "a writable path"),
    "topics": Key("string_list", [], None, "",
                  "topics to record instead of the scenario's (types from the ROS graph)", "topic names"),
    "topic_pattern": Key("string", "", _regex, "",
                         "record every topic whose name matches this regular expression", "a Python regex"),
    "scenario_file": Key("string", "", None, "",
                         "scenario file stored inside the recording (the run's own by default)", "a path"),
    "chunk_size": Key("int", 1048576, lambda x: None if x > 0 else "must be > 0", "bytes",
                      "uncompressed size at which a chunk is closed", "> 0"),
    "flush_period": Key("float", 1.0, _positive, "s",
                        "the open chunk is closed and written at least this often (what a SIGKILL can lose)",
                        "> 0"),
    "compression": Key("string", "zstd", _compression, "", "chunk compression", "zstd, lz4 or none"),
}

LAW_KEYS = (
    "target", "circle_radius", "obstacles.x", "obstacles.y", "obstacles.radius", "k_a", "k_nu",
    "control_point_offset", "u_max", "v_max", "w_max", "distance_epsilon",
)


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Flatten nested maps to dotted names, as ROS 2 reads a parameters file."""
    out: dict[str, Any] = {}
    for k, v in tree.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _is_float(x) -> bool:
    return isinstance(x, float)


def check_value(name: str, key: Key, value: Any) -> Any:
    """Type-check and range-check one value; return it in its canonical Python type."""
    kind = key.kind

    def number(x, where):
        if isinstance(x, bool) or not isinstance(x, (int, float)):
            raise ScenarioError(where, f"must be a number (got {x!r})")
        if not _is_float(x):
            raise ScenarioError(
                where, f"must be written as a floating-point number, e.g. {x}.0 "
                "(ROS 2 parameters are typed)")
        if not math.isfinite(x):
            raise ScenarioError(where, f"must be finite (got {x})")
        if key.check is not None:
            reason = key.check(x)
            if reason:
                raise ScenarioError(where, f"{reason} (got {x})")
        return float(x)

    if kind == "float":
        return number(value, name)
    if kind == "bool":
        if not isinstance(value, bool):
            raise ScenarioError(name, f"must be true or false (got {value!r})")
        return value
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(name, f"must be an integer (got {value!r})")
        reason = key.check(value) if key.check else None
        if reason:
            raise ScenarioError(name, f"{reason} (got {value})")
        return value
    if kind in ("float_list", "point", "pose"):
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(name, f"must be a list of numbers (got {value!r})")
        want = {"point": 2, "pose": 3}.get(kind)
        if want is not None and len(value) != want:
            raise ScenarioError(name, f"must have {want} numbers (got {len(value)})")
        return tuple(number(x, f"{name}[{i}]") for i, x in enumerate(value))
    if kind == "string_list":
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) for x in value):
            raise ScenarioError(name, f"must be a list of strings (got {value!r})")
        return tuple(value)
    if kind == "string":
        if not isinstance(value, str):
            raise ScenarioError(name, f"must be a string (got {value!r})")
        reason = key.check(value) if key.check else None
        if reason:
            raise ScenarioError(name, f"{reason} (got {value!r})")
        return value
    raise AssertionError(kind)  # pragma: no cover - table is static


def _read_section(flat: Mapping[str, Any], keys: Mapping[str, Key], section: str,
                  extra: Callable[[str], Key | None] = lambda k: None,
                  required: bool = True) -> dict[str, Any]:
    """Check every key of a flat section against ``keys``; fill defaults."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        key = keys.get(name) or extra(name)
        if key is None:
            raise ScenarioError(f"{section}.{name}" if section else name, "unknown key")
        out[name] = check_value(name, key, value)
    for name, key in keys.items():
        if "<" in name or name in out:
            continue
        if key.default is None:
            if required:
                raise ScenarioError(name, "is required")
            continue
        out[name] = key.default if not isinstance(key.default, list) else tuple(key.default)
    return out


def check_robot_names(names) -> None:
    """At least one robot, each a valid ROS name, no two alike."""
    if not names:
        raise ScenarioError("robots", "must name at least one robot")
    seen: set[str] = set()
    for name in names:
        if not NAME_RE.match(name):
            raise ScenarioError("robots", f"{name!r} is not a valid ROS name (letters, digits, _; starts with a letter)")
        if name in seen:
            raise ScenarioError("robots", f"two robots share the name {name!r}")
        seen.add(name)


def substeps_of(simulation_rate: float, control_rate: float) -> int:
    """Integration steps per control period; refused unless a whole number >= 1."""
    ratio = simulation_rate / control_rate
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ScenarioError(
            "simulator.simulation_rate",
            f"must be an integer multiple of control_rate ({simulation_rate:g} / {control_rate:g} = {ratio:g})")
    return int(round(ratio))


def law_params_from(values: Mapping[str, Any]) -> LawParams:
    """Validate the law's parameters (flat dotted names) and build :class:`LawParams`.

    Used by scenario files and by the agent node for live parameter changes, so both
    refuse the same things with the same messages.
    """
    v = {k: values[k] for k in LAW_KEYS if k in values}
    v = _read_section(v, {k: SHARED_KEYS[k] for k in LAW_KEYS}, "")
    ox, oy, orad = v["obstacles.x"], v["obstacles.y"], v["obstacles.radius"]
    if not len(ox) == len(oy) == len(orad):
        raise ScenarioError(
            "obstacles", f"x, y and radius must have the same length (got {len(ox)}, {len(oy)}, {len(orad)})")
    target = np.array(v["target"])
    l = v["circle_radius"]
    centers = np.array([ox, oy], dtype=float).T.reshape(-1, 2)
    radii = np.array(orad, dtype=float)
    for j in range(len(radii)):
        gap = float(np.hypot(*(centers[j] - target))) - radii[j]
        if gap <= l:
            raise ScenarioError(
                f"obstacles[{j}]",
                f"obstacle circle reaches the target circle (|O - C| - r = {gap:.6g} m <= circle_radius {l:g} m)")
    return LawParams(
        target=target, circle_radius=l, obstacle_centers=centers, obstacle_radii=radii,
        k_a=v["k_a"], k_nu=v["k_nu"], control_point_offset=v["control_point_offset"],
        u_max=v["u_max"], v_max=v["v_max"], w_max=v["w_max"], distance_epsilon=v["distance_epsilon"],
    )


@dataclass(frozen=True)
class Robot:
    """A robot of the scenario: its name (namespace) and start pose (m, m, rad)."""

    name: str
    pose: tuple[float, float, float]


@dataclass(frozen=True)
class Scenario:
    """A validated run.  Rates in Hz, times in s, lengths in m."""

    law: LawParams
    robots: tuple[Robot, ...]
    control_rate: float
    simulation_rate: float
    duration: float
    odom_timeout: float
    cmd_timeout: float
    mode: str
    domain_id: int
    min_clearance: float
    radius_tolerance: float
    shared: Mapping[str, Any]
    simulator: Mapping[str, Any]
    recorder: Mapping[str, Any] = None
    text: str = ""
    path: str = ""

    @property
    def names(self) -> list[str]:
        return [r.name for r in self.robots]

    @property
    def initial_poses(self) -> np.ndarray:
        """``(n, 3)`` start poses."""
        return np.array([r.pose for r in self.robots], dtype=float).reshape(-1, 3)

    @property
    def substeps(self) -> int:
        """Integration steps per control period."""
        return int(round(self.simulation_rate / self.control_rate))

    @property
    def control_steps(self) -> int:
        """Number of control periods in ``duration``."""
        return int(round(self.duration * self.control_rate))


def parse_scenario(doc: Any, text: str = "", path: str = "") -> Scenario:
    """Validate a parsed parameters file (the YAML mapping) and build a :class:`Scenario`."""
    if not isinstance(doc, Mapping):
        raise ScenarioError("(file)", "must be a ROS 2 parameters file: a mapping of node names")
    sections: dict[str, dict[str, Any]] = {}
    for node, body in doc.items():
        if node not in (SHARED, SIMULATOR, RECORDER):
            raise ScenarioError(str(node), f"unknown section (expected '{SHARED}', '{SIMULATOR}' or '{RECORDER}')")
        if not isinstance(body, Mapping) or set(body) != {"ros__parameters"} \
                or not isinstance(body["ros__parameters"], Mapping):
            raise ScenarioError(str(node), "must hold exactly one mapping 'ros__parameters:'")
        sections[node] = flatten(body["ros__parameters"])
    if SHARED not in sections:
        raise ScenarioError(SHARED, "section is required (what every node shares)")
    shared = _read_section(sections[SHARED], SHARED_KEYS, "")
    law = law_params_from(shared)

    names = shared["robots"]
    check_robot_names(names)
    seen = set(names)

    pose_key = SIMULATOR_KEYS["initial_poses.<robot>"]

    def pose_of(name: str) -> Key | None:
        if name.startswith("initial_poses.") and name[len("initial_poses."):] in seen:
            return pose_key
        return None

    sim = _read_section(sections.get(SIMULATOR, {}), SIMULATOR_KEYS, SIMULATOR, extra=pose_of)
    recorder = _read_section(sections.get(RECORDER, {}), RECORDER_KEYS, RECORDER)
    substeps_of(sim["simulation_rate"], shared["control_rate"])

    robots = []
    for name in names:
        pose = sim.get(f"initial_poses.{name}")
        if pose is None:
            raise ScenarioError(f"simulator.initial_poses.{name}", "is required for every robot")
        robots.append(Robot(name, pose))
    q0 = control_point(np.array([r.pose for r in robots]), law.control_point_offset)
    for i, r in enumerate(robots):
        for j, (c, rad) in enumerate(zip(law.obstacle_centers, law.obstacle_radii)):
            dist = float(np.hypot(*(q0[i] - c)))
            if dist <= rad:
                raise ScenarioError(
                    f"simulator.initial_poses.{r.name}",
                    f"control point starts inside obstacle {j} ({dist:.6g} m from its centre, radius {rad:g} m)")

    if not text:  # a scenario built in memory still travels inside recordings as YAML
        import yaml

        text = yaml.safe_dump(doc, sort_keys=False)
    return Scenario(
        law=law, robots=tuple(robots), control_rate=shared["control_rate"],
        simulation_rate=sim["simulation_rate"], duration=shared["duration"],
        odom_timeout=shared["odom_timeout"], cmd_timeout=sim["cmd_timeout"],
        mode=shared["mode"], domain_id=shared["domain_id"],
        min_clearance=shared["claims.min_clearance"], radius_tolerance=shared["claims.radius_tolerance"],
        shared=shared, simulator=sim, recorder=recorder, text=text, path=path,
    )


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file.  Raises :class:`ScenarioError` on any problem."""
    import yaml  # PyYAML comes with rclpy; imported here so the law needs only numpy

    p = Path(path)
    try:
        text = p.read_text()
    except OSError as err:
        raise ScenarioError(str(p), f"cannot read the file ({err.strerror or err})") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "YAML"
        problem = getattr(err, "problem", None) or str(err).splitlines()[0]
        raise ScenarioError(f"{p}:{where}", f"not valid YAML ({problem})") from None
    return parse_scenario(doc, text=text, path=str(p))
