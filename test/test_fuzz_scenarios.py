"""Property-based fuzzing (Hypothesis) of what a user writes: scenario documents (keys,
types, values, YAML structure) and ROS names.

Properties: reading and checking a scenario (``load_scenario``, then the checks
``simulate`` and ``run`` make before any work) gives a valid scenario or one
:class:`ScenarioError` whose message is one line naming a field, never another
exception, within the profile's deadline per example; the name rules of
:mod:`formation_ros.core.names` accept exactly what rclpy's own validators accept.
"""
from __future__ import annotations

import os

import pytest
import yaml
from hypothesis import given, settings, strategies as st

from formation_ros.core import names
from formation_ros.core.scenario import SIMULATOR_SECTION_KEYS, load_scenario
from formation_ros.core.schema import RECORDER_KEYS, SHARED_KEYS, ScenarioError
from formation_ros.core.simulation import check_simulate_memory
from formation_ros.runner import preflight

PAPER = os.path.join(os.path.dirname(__file__), "..", "config", "paper.yaml")
PAPER_TEXT = open(PAPER).read()
SECTIONS = {"/**": SHARED_KEYS, "simulator": SIMULATOR_SECTION_KEYS, "recorder": RECORDER_KEYS}


def checked(path) -> None:
    """Load a scenario file and make the checks ``simulate`` and ``run`` make before any
    work; a refusal must be one ScenarioError line naming a field."""
    try:
        sc = load_scenario(path)
        check_simulate_memory(sc)
        preflight(sc, False)
    except ScenarioError as err:
        assert err.field and err.reason and "\n" not in str(err), repr(str(err))


# -- documents: keys, types and values --------------------------------------------------------

FLOATS = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                   st.sampled_from([1e308, -1e308, 5e-324, -5e-324, 2.2e-308, -0.0, 1e-300]))
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(-2 ** 70, 2 ** 70), FLOATS, st.text(max_size=12))
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                       st.dictionaries(st.text(max_size=6), inner, max_size=3)),
                      max_leaves=8)


@st.composite
def edited_documents(draw):
    """The paper's document with one to four keys (known ones, or any name) set to any
    value, or removed."""
    doc = yaml.safe_load(PAPER_TEXT)
    for _ in range(draw(st.integers(1, 4))):
        section = draw(st.sampled_from([*SECTIONS, "bogus"]))
        key = draw(st.one_of(st.sampled_from(sorted(SECTIONS.get(section, SHARED_KEYS))), st.text(max_size=8)))
        body = doc.setdefault(section, {"ros__parameters": {}})["ros__parameters"]
        if draw(st.booleans()):
            body.pop(key, None)
        else:
            body[key] = draw(VALUES)
    return doc


@settings(max_examples=40)  # each example reads and checks a whole scenario
@given(edited_documents())
def test_any_edit_of_a_scenario_is_valid_or_one_line(tmp_path_factory, doc):
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    checked(path)


# -- documents: YAML structure ------------------------------------------------------------------

#: YAML written the ways a file may be: anchors, aliases, merge keys, tags, flow and block
#: collections, deep nesting, huge numbers, numbers other ways (hex, octal, underscores).
YAML_VALUES = st.one_of(
    st.sampled_from(["1e308", "-1e308", "1e400", ".nan", "-.inf", "0x10", "0o17", "1_000.0", "2001-12-14",
                     "~", "!!binary aGVsbG8=", "!!set {a, b}", "!!str 1.0", "!!float 3", "[1.0, 2.0]",
                     "{a: 1.0}", "&a 1.0", "*a", "&b [*a, *a]", "{<<: {k_a: 1.0}}", "'quoted'", "[" * 40 + "]" * 40,
                     "{x: " * 40 + "1.0" + "}" * 40, "!!python/object/apply:os.system [ls]", "9" * 400,
                     "1.0 # comment", "[robot_0, robot_0]", "\"\\u0000\"", "? [a]\n: 1.0"]),
    FLOATS.map(repr), st.integers().map(str), st.text(max_size=10).map(lambda s: yaml.safe_dump(s).split("\n")[0]))
KEYS = st.one_of(st.sampled_from(sorted(SHARED_KEYS) + ["<<", "initial_poses", "obstacles", "ros__parameters"]),
                 st.text(st.characters(codec="utf-8"), max_size=8).map(repr))


@settings(max_examples=40)
@given(st.lists(st.tuples(st.integers(0, PAPER_TEXT.count("\n")), st.sampled_from([0, 2, 4, 6]), KEYS,
                          YAML_VALUES), min_size=1, max_size=3),
       st.lists(st.integers(0, PAPER_TEXT.count("\n")), max_size=2))
def test_any_yaml_structure_is_valid_or_one_line(tmp_path_factory, inserts, duplicated):
    lines = PAPER_TEXT.split("\n")
    for at in duplicated:  # a line given twice: a key twice, or a section
        lines.insert(at, lines[at])
    for at, indent, key, value in inserts:
        lines.insert(at, f"{' ' * indent}{key}: {value}")
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text("\n".join(lines))
    checked(path)


@settings(max_examples=20)
@given(st.integers(33, 5000), st.sampled_from(["[", "{a: "]))
def test_deep_nesting_is_refused_naming_its_line(tmp_path_factory, depth, opener):
    closer = "]" if opener == "[" else "}"
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(PAPER_TEXT + f"    deep: {opener * depth}{'1.0' if opener != '[' else ''}{closer * depth}\n")
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.field.endswith(f":line {PAPER_TEXT.count(chr(10)) + 1}"), str(info.value)
    assert "nested" in info.value.reason or "nesting" in info.value.reason


# -- ROS names: the same verdict as rclpy's validators ------------------------------------------

NAME_CHARS = st.sampled_from(list("ab_Z/~{}09") + ["-", " ", ".", "é"])
NAMES = st.one_of(
    st.text(NAME_CHARS, max_size=12),
    st.builds(lambda head, n, tail: head + "a" * n + tail, st.sampled_from(["", "/", "~/", "_"]),
              st.integers(225, 260), st.sampled_from(["", "/b", "/obstacle_clearance"])))


def _accepted(validate, name) -> bool:
    try:
        validate(name)
    except Exception:  # rclpy's Invalid*Exception (or a ValueError)
        return False
    return True


@settings(max_examples=400)
@given(NAMES)
def test_name_rules_agree_with_rclpy(name):
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name
    from rclpy.validate_topic_name import validate_topic_name

    for mine, theirs in ((names.topic_name_problem, validate_topic_name),
                         (names.full_topic_name_problem, validate_full_topic_name),
                         (names.namespace_problem, validate_namespace),
                         (names.node_name_problem, validate_node_name)):
        problem = mine(name)
        assert (problem is None) == _accepted(theirs, name), (mine.__name__, name, problem)
        assert problem is None or "\n" not in problem


@settings(max_examples=400)
@given(st.lists(st.sampled_from(list("ab_/~{}1") + ["{node}", "{ns}", "{namespace}", "{robot}"]),
                max_size=8).map("".join),
       st.sampled_from(["/", "/robot_0", "/a/b"]))
def test_topic_expansion_agrees_with_rclpy(name, namespace):
    from rclpy.expand_topic_name import expand_topic_name

    if names.topic_name_problem(name):
        return
    try:
        theirs = expand_topic_name(name, "agent", namespace)
    except Exception:
        theirs = None
    try:
        mine = names.expand_topic_name(name, "agent", namespace)
    except ValueError:
        mine = None
    assert mine == theirs


def test_a_nul_in_a_name_is_refused_where_rcl_would_cut_it():
    """rcl reads a C string: ``robot\\0x`` would silently be ``robot``."""
    assert names.node_name_problem("robot\x00x") and names.topic_name_problem("/a\x00b")


@given(st.text(NAME_CHARS, min_size=1, max_size=8), st.integers(1, 300))
def test_robot_names_are_refused_exactly_when_ros_would_refuse_them(tmp_path_factory, stem, length):
    """A robot's name is refused by the scenario check iff rclpy refuses its agent's
    namespace or one of its topics: no run that ``simulate`` accepts fails in ``run``."""
    from rclpy.validate_full_topic_name import validate_full_topic_name
    from rclpy.validate_namespace import validate_namespace
    from rclpy.validate_node_name import validate_node_name

    from formation_ros.nodes import interfaces

    name = (stem * length)[:length]
    doc = yaml.safe_load(PAPER_TEXT)
    doc["/**"]["ros__parameters"]["robots"] = [name]
    poses = doc["simulator"]["ros__parameters"]["initial_poses"]
    doc["simulator"]["ros__parameters"]["initial_poses"] = {name: poses["robot_0"]}
    path = tmp_path_factory.mktemp("fuzz") / "s.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    topics = [f(name) for f in (interfaces.odom_topic, interfaces.cmd_topic, interfaces.pose_topic,
                                interfaces.trail_topic, interfaces.target_distance_topic, interfaces.clearance_topic)]
    ros_ok = (_accepted(validate_node_name, name) and _accepted(validate_namespace, f"/{name}")
              and all(_accepted(validate_full_topic_name, t) for t in topics))
    try:
        load_scenario(path)
        refused = None
    except ScenarioError as err:
        refused = err
    assert (refused is None) == ros_ok, (name, refused)
    if refused is not None:
        assert refused.field == "robots" and "\n" not in str(refused)
