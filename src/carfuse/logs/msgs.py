"""ROS 2 message definitions: the standard ones (from ``rosbags``) plus carfuse's own.

``carfuse_msgs/msg/MotorState`` (``src/carfuse/msg/MotorState.msg``) carries a DC
motor's armature voltage and current, for which no standard message fits::

    std_msgs/Header header
    float64 voltage   # V
    float64 current   # A
    float64 velocity  # rad/s, shaft speed if known, NaN otherwise

This module also resolves topic-map field paths against a message definition (either
the writer's typestore or the ``ros2msg`` schema embedded in a bag) so that a wrong
path is reported once, naming the message type and the path, before any message is
decoded.
"""

from __future__ import annotations

import functools
import importlib.resources
from dataclasses import dataclass
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from carfuse.logs.errors import FieldNotFoundError, LogFormatError, TopicMapError
from carfuse.logs.topicmap import SignalSpec

__all__ = [
    "ARRAY",
    "BASE",
    "HEADER_TYPE",
    "MOTOR_STATE_TYPE",
    "NAME",
    "NUMERIC_TYPES",
    "QUATERNION_TYPE",
    "SEQUENCE",
    "TIME_TYPE",
    "FieldDefs",
    "Terminal",
    "message_template",
    "motor_state_msg_text",
    "msgdef_text",
    "parse_schema",
    "resolve_path",
    "typestore",
]

MOTOR_STATE_TYPE = "carfuse_msgs/msg/MotorState"
QUATERNION_TYPE = "geometry_msgs/msg/Quaternion"
HEADER_TYPE = "std_msgs/msg/Header"
TIME_TYPE = "builtin_interfaces/msg/Time"

#: ``rosbags`` field definitions: type name → (constants, [(field, (nodetype, args)), ...]).
FieldDefs = dict[str, tuple[list[Any], list[tuple[str, tuple[int, Any]]]]]

# rosbags Nodetype values (rosbags.typesys.base.Nodetype); kept as ints for speed.
BASE, NAME, ARRAY, SEQUENCE = 1, 2, 3, 4
NUMERIC_TYPES = {
    "bool": 1,
    "byte": 1,
    "char": 1,
    "int8": 1,
    "uint8": 1,
    "int16": 2,
    "uint16": 2,
    "int32": 4,
    "uint32": 4,
    "float32": 4,
    "int64": 8,
    "uint64": 8,
    "float64": 8,
}
_SEPARATOR = "=" * 80


def motor_state_msg_text() -> str:
    """Return the text of ``carfuse/msg/MotorState.msg`` (the shipped definition)."""
    return importlib.resources.files("carfuse").joinpath("msg/MotorState.msg").read_text("utf-8")


@functools.lru_cache(maxsize=1)
def typestore() -> Typestore:
    """Return a ROS 2 Humble typestore with ``carfuse_msgs/msg/MotorState`` registered.

    A private copy (``get_typestore`` builds a new store per call), so registering the
    custom type does not leak into other users of ``rosbags``.
    """
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(motor_state_msg_text(), MOTOR_STATE_TYPE))
    return store


@functools.lru_cache(maxsize=64)
def msgdef_text(type_name: str) -> str:
    """Return the concatenated ``ros2msg`` definition of a type, as embedded in MCAP schemas.

    The main definition comes first, then each dependency once after a line of 80 ``=``
    and ``MSG: pkg/Name`` (the rosbag2 convention).  For ``MotorState`` the shipped
    ``.msg`` text (with its unit comments) is the main definition.

    Raises
    ------
    TopicMapError
        If the type is unknown to the typestore.
    """
    store = typestore()
    if type_name not in store.fielddefs:
        raise TopicMapError(
            f"message type {type_name!r} is not a known ROS 2 Humble type nor "
            f"{MOTOR_STATE_TYPE}; the writer cannot build it"
        )
    if type_name == MOTOR_STATE_TYPE:
        header_def = store.generate_msgdef(HEADER_TYPE, ros_version=2)[0]
        return (
            motor_state_msg_text().rstrip("\n")
            + "\n"
            + _SEPARATOR
            + "\nMSG: std_msgs/Header\n"
            + header_def
        )
    return store.generate_msgdef(type_name, ros_version=2)[0]


def _short(type_name: str) -> str:
    pkg, _, name = type_name.split("/")
    return f"{pkg}/{name}"


def parse_schema(schema_name: str, text: str, *, path: str = "?") -> FieldDefs:
    """Parse an embedded ``ros2msg`` schema (main definition + ``MSG:`` sections).

    Parameters
    ----------
    schema_name : str
        The schema's name, ``pkg/msg/Name``.
    text : str
        The schema data.
    path : str
        The bag, for error messages.

    Returns
    -------
    FieldDefs
        Field definitions of the main type and every dependency.

    Raises
    ------
    LogFormatError
        If the text does not parse.
    """
    defs: FieldDefs = {}
    sections: list[tuple[str, list[str]]] = [(schema_name, [])]
    for line in text.splitlines():
        stripped = line.strip()
        if stripped and set(stripped) == {"="} and len(stripped) >= 3:
            sections.append(("", []))
            continue
        if not sections[-1][0] and stripped.startswith("MSG:"):
            sections[-1] = (stripped[4:].strip(), sections[-1][1])
            continue
        sections[-1][1].append(line)
    for name, lines in sections:
        if not name:
            raise LogFormatError(f"{path}: schema {schema_name!r} has a section without 'MSG:'")
        full = name if name.count("/") == 2 else name.replace("/", "/msg/", 1)
        try:
            defs.update(get_types_from_msg("\n".join(lines), full))
        except Exception as exc:  # rosbags raises its own parser errors
            raise LogFormatError(
                f"{path}: cannot parse the ros2msg schema of {full!r} ({exc})"
            ) from exc
    return defs


@dataclass(frozen=True)
class Terminal:
    """What a field path ends on.

    Attributes
    ----------
    kind : {"number", "quaternion"}
    base : str
        Primitive type name (``float64``...) for numbers, the message type otherwise.
    """

    kind: str
    base: str


def _fields(defs: FieldDefs, type_name: str, top: str, where: str) -> dict[str, tuple[int, Any]]:
    if type_name not in defs:
        raise FieldNotFoundError(
            f"message type {top}: definition of {type_name!r} (needed for {where!r}) is missing"
        )
    return dict(defs[type_name][1])


def resolve_path(defs: FieldDefs, spec: SignalSpec, *, type_name: str | None = None) -> Terminal:
    """Check a signal's field path against a message definition.

    Parameters
    ----------
    defs : FieldDefs
        Definitions containing the message type and its dependencies.
    spec : SignalSpec
        The topic-map entry.
    type_name : str, optional
        The message type (default ``spec.type``).

    Returns
    -------
    Terminal
        What the path ends on.

    Raises
    ------
    FieldNotFoundError
        Naming the message type and the path when a step does not exist.
    TopicMapError
        When the end of the path does not fit the transform (a number needs no transform,
        ``transform: yaw`` needs a ``geometry_msgs/msg/Quaternion``).
    """
    top = type_name or spec.type
    node: tuple[int, Any] = (NAME, top)
    parent: str = top
    done: list[str] = []

    def fail(why: str) -> FieldNotFoundError:
        return FieldNotFoundError(
            f"signal {spec.name!r}: message type {top} has no field {spec.field!r} ({why})"
        )

    for step in spec.path:
        here = "".join(("." if s.kind == "attr" and i else "") + str(s) for i, s in enumerate(done))
        if step.kind == "attr":
            if node[0] != NAME:
                raise fail(f"{here or top!r} is not a message, cannot take .{step.name}")
            fields = _fields(defs, node[1], top, spec.field)
            if step.name not in fields:
                raise fail(f"{_short(node[1])} has fields {sorted(fields)}, not {step.name!r}")
            parent = node[1]
            node = fields[step.name]
        elif step.kind == "index":
            if node[0] not in (ARRAY, SEQUENCE):
                raise fail(f"{here!r} is not an array, cannot take [{step.index}]")
            if node[0] == ARRAY and step.index >= node[1][1]:
                raise fail(
                    f"{here!r} has {node[1][1]} elements, index {step.index} is out of range"
                )
            node = node[1][0]
        else:
            if node[0] not in (ARRAY, SEQUENCE):
                raise fail(f"{here!r} is not an array, cannot select [{step.key}={step.value}]")
            fields = _fields(defs, parent, top, spec.field)
            sib = fields.get(step.key)
            if (
                sib is None
                or sib[0] not in (ARRAY, SEQUENCE)
                or sib[1][0][0] != BASE
                or sib[1][0][1][0] != "string"
            ):
                raise fail(f"{_short(parent)} has no string array {step.key!r} to select by")
            node = node[1][0]
        done.append(step)
    if node[0] == BASE and node[1][0] in NUMERIC_TYPES:
        if spec.transform is not None:
            raise TopicMapError(
                f"topic_map.{spec.name}.transform: {spec.transform!r} needs a {QUATERNION_TYPE} "
                f"at {spec.field!r}, but {top} has a {node[1][0]} there"
            )
        return Terminal("number", node[1][0])
    if node[0] == NAME and node[1] == QUATERNION_TYPE:
        comps = dict(_fields(defs, QUATERNION_TYPE, top, spec.field))
        if any(comps.get(k, (0, ("",)))[1][0] not in NUMERIC_TYPES for k in "xyzw"):
            raise FieldNotFoundError(
                f"signal {spec.name!r}: {QUATERNION_TYPE} in the schema of {top} lacks "
                "numeric x, y, z, w"
            )
        if spec.transform != "yaw":
            raise TopicMapError(
                f"topic_map.{spec.name}: {top} field {spec.field!r} is a {QUATERNION_TYPE}; "
                "add 'transform: yaw' or name a numeric component such as "
                f"'{spec.field}.z'"
            )
        return Terminal("quaternion", QUATERNION_TYPE)
    kind = node[1][0] if node[0] == BASE else ("array" if node[0] in (ARRAY, SEQUENCE) else node[1])
    raise FieldNotFoundError(
        f"signal {spec.name!r}: field {spec.field!r} of message type {top} is a {kind}, "
        "expected a number"
    )


def _default(defs: FieldDefs, node: tuple[int, Any]) -> Any:
    kind, args = node
    if kind == BASE:
        name = args[0]
        if name in ("string", "wstring"):
            return ""
        if name == "bool":
            return False
        return 0.0 if name.startswith("float") else 0
    if kind == NAME:
        return message_template(defs, args)
    if kind == ARRAY:
        return [_default(defs, args[0]) for _ in range(args[1])]
    return []


def message_template(defs: FieldDefs, type_name: str) -> dict[str, Any]:
    """Return a message of ``type_name`` as a nested dict with default values.

    Numbers are 0, strings empty, fixed arrays full of defaults, sequences empty, and a
    ``geometry_msgs/Quaternion`` is the identity (w = 1) as in its ROS 2 definition.
    """
    out = {name: _default(defs, node) for name, node in defs[type_name][1]}
    if type_name == QUATERNION_TYPE:
        out["w"] = 1.0
    return out
