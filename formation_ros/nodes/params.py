"""ROS 2 parameters from the schema's key tables: declared with descriptors, read back
into plain Python values and checked by :func:`formation_ros.core.schema.validate`, the
same function that checks a scenario file (:func:`load_parameters`).  Live changes
(:class:`LiveParameters`) are validated in the on-set callback and applied in the
post-set one."""
from __future__ import annotations

from typing import Any, Callable, Mapping

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from ..core.schema import POSE_KEY, Key, ScenarioError, check_value, validate

__all__ = ["declare_keys", "read_values", "parameter_value", "load_parameters", "LiveParameters",
           "parameter_rules", "check_parameter_rules"]

_TYPES = {
    "float": Parameter.Type.DOUBLE,
    "int": Parameter.Type.INTEGER,
    "bool": Parameter.Type.BOOL,
    "float_list": Parameter.Type.DOUBLE_ARRAY,
    "point": Parameter.Type.DOUBLE_ARRAY,
    "pose": Parameter.Type.DOUBLE_ARRAY,
    "string_list": Parameter.Type.STRING_ARRAY,
    "string": Parameter.Type.STRING,
}


def _descriptor(name: str, key: Key, read_only: bool) -> ParameterDescriptor:
    unit = f" [{key.unit}]" if key.unit else ""
    d = ParameterDescriptor(name=name, type=_TYPES[key.kind].value, read_only=read_only,
                            description=f"{key.doc}{unit}", additional_constraints=key.range)
    # Open intervals ("> 0") cannot be a FloatingPointRange: the range goes into
    # additional_constraints and the scenario validator enforces it, with its own reason.
    if key.kind == "int" and "232" in key.range:
        d.integer_range = [IntegerRange(from_value=-1, to_value=232, step=1)]
    return d


def declare_keys(node: Node, keys: Mapping[str, Key], read_only: bool = False) -> None:
    """Declare each key on ``node`` with its descriptor; a bad override becomes a
    :class:`ScenarioError` naming the parameter (one line, no traceback for the user).
    ``read_only`` for nodes that read their parameters once: a live change is then
    refused by rclpy instead of being accepted and ignored."""
    for name, key in keys.items():
        default = key.default
        try:
            if default is None or (isinstance(default, list) and not default):
                node.declare_parameter(name, _TYPES[key.kind], _descriptor(name, key, read_only))
            else:
                node.declare_parameter(name, default, _descriptor(name, key, read_only))
        except InvalidParameterTypeException as err:
            raise ScenarioError(name, f"has the wrong type for a {key.kind} parameter ({err})") from None
        except InvalidParameterValueException as err:
            raise ScenarioError(name, f"refused ({err})") from None


def parameter_value(value: Any) -> Any:
    """A parameter's value as the validators expect it: arrays become lists."""
    if isinstance(value, (list, tuple)) or type(value).__name__ == "array":
        return list(value)
    return value


def read_values(node: Node, names) -> dict[str, Any]:
    """Current values of the declared parameters ``names``; unset ones are left out."""
    out = {}
    for name in names:
        try:
            p = node.get_parameter(name)
        except ParameterUninitializedException:
            continue
        if p.type_ == Parameter.Type.NOT_SET:
            continue
        out[name] = parameter_value(p.value)
    return out


def load_parameters(node: Node, keys: Mapping[str, Key], read_only: bool = False,
                    per_robot_poses: bool = False) -> dict[str, Any]:
    """Declare ``keys`` on ``node``, read them and validate them as a scenario file is
    validated (types, ranges, cross-field rules).  With ``per_robot_poses``, one
    ``initial_poses.<robot>`` is declared for each robot of ``robots`` too.  Raises
    :class:`ScenarioError` (one line) on a bad value."""
    declare_keys(node, keys, read_only)
    values = read_values(node, keys)
    if per_robot_poses:
        robots = validate({"robots": values["robots"]} if "robots" in values else {},
                          {"robots": keys["robots"]})["robots"]
        pose_keys = {f"initial_poses.{r}": POSE_KEY for r in robots}
        declare_keys(node, pose_keys, read_only)
        values.update(read_values(node, pose_keys))
    return validate(values, keys)


class LiveParameters:
    """Live parameter changes of a node: each change is validated with every other
    current value in the on-set callback (refused with the validator's reason) and
    handed to ``apply(values, changed_names)`` in the post-set callback."""

    def __init__(self, node: Node, keys: Mapping[str, Key], values: dict[str, Any],
                 apply: Callable[[dict[str, Any], list[str]], None]):
        self.node, self.keys, self.values, self._apply = node, keys, values, apply
        self._pending: dict[str, Any] | None = None
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._commit)

    def _validate(self, params) -> SetParametersResult:
        new = dict(self.values)
        for p in params:
            if p.name in self.keys:
                new[p.name] = parameter_value(p.value)
        try:
            self._pending = validate(new, self.keys)
        except ScenarioError as err:
            self._pending = None
            self.node.get_logger().warning(f"parameter change refused: {err}")
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _commit(self, params) -> None:
        if self._pending is None:
            return
        new, self._pending = self._pending, None
        changed = [p.name for p in params if p.name in self.keys]
        self.values = new
        self._apply(new, changed)


_KINDS = {v: k for k, v in _TYPES.items() if k not in ("point", "pose")}


def parameter_rules(argv) -> list[tuple[str | None, str, str]]:
    """The ``-p [node:]name:=value`` rules of the ``--ros-args`` sections of ``argv``, as
    ``(node or None, name, value text)``."""
    rules, inside, it = [], False, iter(argv or ())
    for tok in it:
        if tok == "--ros-args":
            inside = True
        elif tok == "--":
            inside = False
        elif inside and tok in ("-p", "--param"):
            rule = next(it, "")
            left, sep, value = rule.partition(":=")
            if not sep:
                continue  # rcl refuses it at init
            node, _, name = left.rpartition(":")
            rules.append((node or None, name, value))
    return rules


def check_parameter_rules(node: Node, argv) -> None:
    """What rcl does silently, said: a ``-p name:=value`` rule for this node is refused
    (one line, :class:`ScenarioError`) when the node has no such parameter or when the
    value has another type than the parameter (rcl then keeps the params file's value
    without a word); a well-typed rule that a params file section overrides (ROS 2 gives
    an entry that comes first in the files precedence) is warned about."""
    from ..core.scenario import yaml_load

    fqn = node.get_fully_qualified_name()
    for target, name, text in parameter_rules(argv):
        if target is not None and f"/{target.lstrip('/')}" != fqn:
            continue  # a rule for another node
        rule = f"-p {target + ':' if target else ''}{name}:={text}"
        if not node.has_parameter(name):
            raise ScenarioError(rule, f"{fqn} has no parameter {name!r}")
        current = node.get_parameter(name)
        try:
            value = yaml_load(text) if text.strip() else ""
        except ScenarioError:
            value = text
        kind = _KINDS.get(current.type_)
        if kind is not None:
            try:
                check_value(name, Key(kind, None, None, "", ""), value)
            except ScenarioError as err:
                raise ScenarioError(rule, err.reason) from None
        if parameter_value(current.value) != value:
            node.get_logger().warning(
                f"{rule} is not applied: a params file section for this node sets {name} "
                f"(ROS 2 precedence); {name} is {current.value!r}")
