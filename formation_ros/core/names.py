"""ROS 2 names, checked by ROS's own rules and length limits without ROS.  No import
beyond the standard library.

Each function returns why a name is refused (one phrase), or ``None`` for a valid name,
with the rules of the C functions rclpy's validators call:

- :func:`topic_name_problem`: ``rcl_validate_topic_name`` (a name as a node is given it:
  relative, ``~/private``, ``{substitution}``; no length limit, which applies once the
  name is expanded);
- :func:`full_topic_name_problem`: ``rmw_validate_full_topic_name`` (an expanded name:
  absolute, at most :data:`TOPIC_MAX_LENGTH` characters);
- :func:`namespace_problem`: ``rmw_validate_namespace`` (``/`` or a full topic name of at
  most :data:`NAMESPACE_MAX_LENGTH`);
- :func:`node_name_problem`: ``rmw_validate_node_name``;

and :func:`expand_topic_name` expands a topic name for a node as ``rcl_expand_topic_name``
does (``~``, ``{node}``, ``{ns}``, ``{namespace}``, a relative name into the namespace).

test/test_fuzz_scenarios.py holds them to ``rclpy.validate_*`` over random names.
"""
from __future__ import annotations

__all__ = ["TOPIC_MAX_LENGTH", "NAMESPACE_MAX_LENGTH", "NODE_NAME_MAX_LENGTH", "topic_name_problem",
           "full_topic_name_problem", "namespace_problem", "node_name_problem", "expand_topic_name"]

#: ``RMW_TOPIC_MAX_NAME_LENGTH``: 255 less the DDS prefix room.
TOPIC_MAX_LENGTH = 255 - 8
#: ``RMW_NAMESPACE_MAX_LENGTH``: room for a name after the namespace.
NAMESPACE_MAX_LENGTH = TOPIC_MAX_LENGTH - 2
#: ``RMW_NODE_NAME_MAX_NAME_LENGTH``.
NODE_NAME_MAX_LENGTH = 255

_DIGITS = frozenset("0123456789")
_ALNUM = frozenset("abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ") | _DIGITS  # ASCII, as rcutils


def _tokens_problem(name: str) -> str | None:
    """Repeated ``/`` or a token starting with a digit, in an absolute name."""
    for a, b in zip(name, name[1:]):
        if a == "/" and b == "/":
            return "must not contain repeated '/'"
        if a == "/" and b in _DIGITS:
            return "must not have a token that starts with a digit"
    return None


def full_topic_name_problem(name: str) -> str | None:
    """Why ``name`` is not a fully qualified ROS topic name, or ``None``."""
    if not name:
        return "must not be empty"
    if name[0] != "/":
        return "must be absolute (start with '/')"
    if name[-1] == "/":
        return "must not end with '/'"
    bad = next((c for c in name if c not in _ALNUM and c not in "_/"), None)
    if bad is not None:
        return f"must hold only letters, digits, '_' and '/' (not {bad!r})"
    problem = _tokens_problem(name)
    if problem:
        return problem
    if len(name) > TOPIC_MAX_LENGTH:
        return f"is {len(name)} characters, more than the {TOPIC_MAX_LENGTH} of a ROS topic name"
    return None


def namespace_problem(name: str) -> str | None:
    """Why ``name`` is not a ROS namespace (``/``, or absolute like ``/robot_0``), or ``None``."""
    if name == "/":
        return None
    problem = full_topic_name_problem(name)
    if problem and not problem.startswith("is "):  # the length is the namespace's own
        return problem
    if len(name) > NAMESPACE_MAX_LENGTH:
        return f"is {len(name)} characters, more than the {NAMESPACE_MAX_LENGTH} of a ROS namespace"
    return None


def node_name_problem(name: str) -> str | None:
    """Why ``name`` is not a ROS node name (one token: letters, digits, ``_``), or ``None``."""
    if not name:
        return "must not be empty"
    bad = next((c for c in name if c not in _ALNUM and c != "_"), None)
    if bad is not None:
        return f"must hold only letters, digits and '_' (not {bad!r})"
    if name[0] in _DIGITS:
        return "must not start with a digit"
    if len(name) > NODE_NAME_MAX_LENGTH:
        return f"is {len(name)} characters, more than the {NODE_NAME_MAX_LENGTH} of a ROS node name"
    return None


def topic_name_problem(name: str) -> str | None:
    """Why ``name`` is not a ROS topic name as a node may be given it (relative, ``~/x``,
    ``{sub}``), or ``None``."""
    if not name:
        return "must not be empty"
    if name[0] in _DIGITS:
        return "must not have a token that starts with a digit"
    if name[-1] == "/":
        return "must not end with '/'"
    brace = None  # index of the open '{'
    for i, c in enumerate(name):
        if c in _ALNUM:
            if c in _DIGITS and brace is not None and i == brace + 1:
                return "must not have a substitution that starts with a digit"
        elif c == "~":
            if i:
                return "must not have '~' except as its first character"
        elif c == "{":
            if brace is not None:
                return "must not nest '{'"
            brace = i
        elif c == "}":
            if brace is None:
                return "must not have an unmatched '}'"
            brace = None
        elif c == "/" and brace is not None:
            return "must not have '/' inside a substitution {...}"
        elif c not in "_/":
            return f"must hold only letters, digits, '_', '/', '~', '{{' and '}}' (not {c!r})"
    if brace is not None:
        return "must not have an unmatched '{'"
    for i in range(len(name) - 1):
        if name[i] == "/":
            if name[i + 1] in _DIGITS:
                return "must not have a token that starts with a digit"
        elif i == 1 and name[0] == "~":
            return "must not have a '~' that is not followed by '/'"
    return None


def expand_topic_name(name: str, node: str, namespace: str) -> str:
    """``name`` (valid by :func:`topic_name_problem`) as node ``node`` in ``namespace``
    subscribes to it: ``~`` is the node's own name, ``{node}``, ``{ns}`` and
    ``{namespace}`` are substituted, a relative name goes into the namespace.  Raises
    ``ValueError`` for another substitution (rcl knows no other)."""
    own = f"{namespace.rstrip('/')}/{node}"
    if name.startswith("~"):
        name = own + name[1:]
    subs = {"node": node, "ns": namespace, "namespace": namespace}
    while "{" in name:
        start = name.index("{")
        end = name.index("}", start)
        key = name[start + 1:end]
        if key not in subs:
            raise ValueError(f"has an unknown substitution {{{key}}} (ROS knows {{node}}, {{ns}}, {{namespace}})")
        name = name[:start] + subs[key] + name[end + 1:]
    return name if name.startswith("/") else f"{namespace.rstrip('/')}/{name}"
