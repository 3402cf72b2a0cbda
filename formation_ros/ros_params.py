"""ROS 2 parameters from the scenario key table: declared with descriptors, read back
into plain Python values for the pure validators in :mod:`formation_ros.scenario`."""
from __future__ import annotations

from typing import Any, Mapping

from rcl_interfaces.msg import IntegerRange, ParameterDescriptor
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterUninitializedException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from .scenario import Key, ScenarioError

__all__ = ["declare_keys", "read_values", "parameter_value"]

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
