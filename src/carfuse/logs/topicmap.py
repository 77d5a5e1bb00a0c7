"""The topic map: where each in-memory signal lives in a ROS 2 bag.

A topic map is a plain mapping (config key ``topic_map``) from a signal name to an
entry::

    accel_x:    {topic: /imu/data_raw, type: sensor_msgs/msg/Imu, field: linear_acceleration.x}
    compass:    {topic: /compass/heading, type: sensor_msgs/msg/Imu, field: orientation,
                 transform: yaw}
    tachometer: {topic: /wheel/tachometer, type: sensor_msgs/msg/JointState,
                 field: "velocity[name=front_left_wheel]"}

Required keys: ``topic``, ``type``, ``field``.  Optional keys: ``scale`` (multiplied
after reading, default 1), ``offset`` (added after scaling, default 0), ``unit``
(documentation only), ``transform`` (``yaw``: geometry_msgs/Quaternion → heading in rad,
``atan2(2(wz + xy), 1 - 2(y² + z²))``), ``stamp`` (``header``, the default, or ``log``
for the MCAP log time), ``clock_offset_s`` (s, added to the stamps of the topic, default
0) and ``frame_id`` (the header frame the writer puts on the topic).  ``stamp``,
``clock_offset_s``, ``frame_id`` and ``type`` are properties of the *topic*: every
signal on one topic must agree on them.

Field paths are dotted attribute names, each optionally followed by ``[i]`` (element
``i`` of an array) or ``[key=X]`` (the element whose position matches the entry ``X``
of the sibling string array ``key``, i.e. ``[name=X]`` for a ``sensor_msgs/JointState``).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from carfuse.logs.errors import TopicMapError

__all__ = [
    "ALLOWED_KEYS",
    "FieldStep",
    "SignalSpec",
    "default_topic_map",
    "normalize_type",
    "parse_field_path",
    "parse_topic_map",
    "topics_of",
]

#: Keys an entry may have (anything else is refused so a typo cannot pass silently).
ALLOWED_KEYS = (
    "topic",
    "type",
    "field",
    "transform",
    "scale",
    "offset",
    "unit",
    "stamp",
    "clock_offset_s",
    "frame_id",
)
_REQUIRED = ("topic", "type", "field")
_TRANSFORMS = ("yaw",)
_STAMPS = ("header", "log")

_IDENT = r"[A-Za-z_][A-Za-z0-9_]*"
_SEGMENT_RE = re.compile(rf"^({_IDENT})((?:\[[^\[\]]*\])*)$")
_BRACKET_RE = re.compile(r"\[([^\[\]]*)\]")
_SELECT_RE = re.compile(rf"^({_IDENT})=(.+)$")
_TOPIC_RE = re.compile(r"^/[A-Za-z0-9_~{}/]*[A-Za-z0-9_}]$")
_TYPE_RE = re.compile(rf"^({_IDENT})/(?:(msg)/)?({_IDENT})$")


@dataclass(frozen=True)
class FieldStep:
    """One step of a parsed field path.

    Attributes
    ----------
    kind : {"attr", "index", "select"}
        ``attr``: take attribute ``name``; ``index``: take element ``index`` of the
        current array; ``select``: take the element at the position where the sibling
        string array ``key`` equals ``value``.
    name : str
        Attribute name (``attr`` only).
    index : int
        Element index (``index`` only).
    key, value : str
        Sibling array name and the entry looked up in it (``select`` only).
    """

    kind: str
    name: str = ""
    index: int = 0
    key: str = ""
    value: str = ""

    def __str__(self) -> str:
        if self.kind == "attr":
            return self.name
        if self.kind == "index":
            return f"[{self.index}]"
        return f"[{self.key}={self.value}]"


@dataclass(frozen=True)
class SignalSpec:
    """A validated topic-map entry for one signal.

    Attributes
    ----------
    name : str
        Signal name (e.g. ``accel_x``).
    topic : str
        ROS topic (e.g. ``/imu/data_raw``).
    type : str
        Message type, normalised to ``pkg/msg/Name``.
    field : str
        The field path as written in the map.
    path : tuple of FieldStep
        The parsed field path.
    transform : str or None
        ``"yaw"`` or None.
    scale, offset : float
        ``value = raw * scale + offset`` (reading); the writer inverts it.
    unit : str or None
        Documentation only.
    stamp : {"header", "log"}
        Which time stamps the signal's samples.
    clock_offset_s : float
        Seconds added to the stamps of this topic (s).
    frame_id : str or None
        Header frame the writer uses for this topic (None: per-type default).
    """

    name: str
    topic: str
    type: str
    field: str
    path: tuple[FieldStep, ...]
    transform: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    unit: str | None = None
    stamp: str = "header"
    clock_offset_s: float = 0.0
    frame_id: str | None = None

    def as_dict(self) -> dict[str, Any]:
        """Return the entry as a plain mapping (the inverse of :func:`parse_topic_map`)."""
        out: dict[str, Any] = {"topic": self.topic, "type": self.type, "field": self.field}
        if self.transform is not None:
            out["transform"] = self.transform
        if self.scale != 1.0:
            out["scale"] = self.scale
        if self.offset != 0.0:
            out["offset"] = self.offset
        if self.unit is not None:
            out["unit"] = self.unit
        if self.stamp != "header":
            out["stamp"] = self.stamp
        if self.clock_offset_s != 0.0:
            out["clock_offset_s"] = self.clock_offset_s
        if self.frame_id is not None:
            out["frame_id"] = self.frame_id
        return out


def normalize_type(type_name: str, *, signal: str = "?") -> str:
    """Normalise a ROS message type name to ``pkg/msg/Name``.

    Parameters
    ----------
    type_name : str
        ``pkg/msg/Name`` or the ROS 1 style ``pkg/Name``.
    signal : str
        Signal name, for the error message.

    Returns
    -------
    str
        ``pkg/msg/Name``.

    Raises
    ------
    TopicMapError
        If the name is not of either form.
    """
    m = _TYPE_RE.match(type_name) if isinstance(type_name, str) else None
    if m is None:
        raise TopicMapError(
            f"topic_map.{signal}.type: expected a ROS message type 'pkg/msg/Name', "
            f"got {type_name!r}"
        )
    return f"{m.group(1)}/msg/{m.group(3)}"


def parse_field_path(field: str, *, signal: str = "?") -> tuple[FieldStep, ...]:
    """Parse a field path such as ``velocity[name=front_left_wheel]`` or ``pose.pose.position.x``.

    Parameters
    ----------
    field : str
        The path.
    signal : str
        Signal name, for the error message.

    Returns
    -------
    tuple of FieldStep

    Raises
    ------
    TopicMapError
        On any syntax error (names the signal, the path and the offending segment).
    """
    if not isinstance(field, str) or not field:
        raise TopicMapError(f"topic_map.{signal}.field: expected a non-empty string, got {field!r}")
    steps: list[FieldStep] = []
    # Split on dots outside brackets: a selector value may itself contain dots.
    segments, depth, cur = [], 0, []
    for ch in field:
        if ch == "[":
            depth += 1
        elif ch == "]":
            depth -= 1
        if ch == "." and depth == 0:
            segments.append("".join(cur))
            cur = []
        else:
            cur.append(ch)
    segments.append("".join(cur))
    for seg in segments:
        m = _SEGMENT_RE.match(seg)
        if m is None:
            raise TopicMapError(
                f"topic_map.{signal}.field: bad segment {seg!r} in {field!r}; expected "
                "'name', 'name[i]' or 'name[key=value]'"
            )
        steps.append(FieldStep("attr", name=m.group(1)))
        for inner in _BRACKET_RE.findall(m.group(2)):
            inner = inner.strip()
            if re.fullmatch(r"\d+", inner):
                steps.append(FieldStep("index", index=int(inner)))
                continue
            sm = _SELECT_RE.match(inner)
            if sm is None:
                raise TopicMapError(
                    f"topic_map.{signal}.field: bad selector [{inner}] in {field!r}; expected "
                    "a non-negative index [i] or [key=value]"
                )
            steps.append(FieldStep("select", key=sm.group(1), value=sm.group(2).strip()))
    return tuple(steps)


def _number(entry: Mapping[str, Any], key: str, default: float, signal: str) -> float:
    value = entry.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise TopicMapError(f"topic_map.{signal}.{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise TopicMapError(f"topic_map.{signal}.{key}: expected a finite number, got {value!r}")
    return value


def _parse_entry(signal: str, entry: Any) -> SignalSpec:
    if isinstance(entry, SignalSpec):
        return entry
    if not isinstance(entry, Mapping):
        raise TopicMapError(
            f"topic_map.{signal}: expected a mapping with keys topic/type/field, "
            f"got {type(entry).__name__}"
        )
    unknown = sorted(set(entry) - set(ALLOWED_KEYS))
    if unknown:
        raise TopicMapError(
            f"topic_map.{signal}: unknown key(s) {unknown}; allowed: {list(ALLOWED_KEYS)}"
        )
    for key in _REQUIRED:
        if key not in entry:
            raise TopicMapError(f"topic_map.{signal}: missing required key '{key}'")
    topic = entry["topic"]
    if not isinstance(topic, str) or not _TOPIC_RE.match(topic) or "//" in topic:
        raise TopicMapError(
            f"topic_map.{signal}.topic: expected an absolute ROS topic like '/imu/data', "
            f"got {topic!r}"
        )
    type_name = normalize_type(entry["type"], signal=signal)
    path = parse_field_path(entry["field"], signal=signal)
    transform = entry.get("transform")
    if transform is not None and transform not in _TRANSFORMS:
        raise TopicMapError(
            f"topic_map.{signal}.transform: expected one of {list(_TRANSFORMS)}, got {transform!r}"
        )
    scale = _number(entry, "scale", 1.0, signal)
    if scale == 0.0:
        raise TopicMapError(
            f"topic_map.{signal}.scale: must be non-zero (the writer divides by it)"
        )
    offset = _number(entry, "offset", 0.0, signal)
    clock_offset = _number(entry, "clock_offset_s", 0.0, signal)
    stamp = entry.get("stamp", "header")
    if stamp not in _STAMPS:
        raise TopicMapError(
            f"topic_map.{signal}.stamp: expected one of {list(_STAMPS)}, got {stamp!r}"
        )
    unit = entry.get("unit")
    if unit is not None and not isinstance(unit, str):
        raise TopicMapError(f"topic_map.{signal}.unit: expected a string, got {unit!r}")
    frame_id = entry.get("frame_id")
    if frame_id is not None and not isinstance(frame_id, str):
        raise TopicMapError(f"topic_map.{signal}.frame_id: expected a string, got {frame_id!r}")
    return SignalSpec(
        name=signal,
        topic=topic,
        type=type_name,
        field=entry["field"],
        path=path,
        transform=transform,
        scale=scale,
        offset=offset,
        unit=unit,
        stamp=stamp,
        clock_offset_s=clock_offset,
        frame_id=frame_id,
    )


def parse_topic_map(topic_map: Mapping[str, Any]) -> dict[str, SignalSpec]:
    """Validate a topic map and return its entries as :class:`SignalSpec`.

    Parameters
    ----------
    topic_map : mapping
        Signal name → entry mapping (see the module docstring), or the output of this
        function (returned unchanged apart from re-validation of the topic consistency).

    Returns
    -------
    dict of str to SignalSpec
        In the map's order.

    Raises
    ------
    TopicMapError
        Naming the signal and key at fault, or the two signals that disagree on a
        per-topic property (``type``, ``stamp``, ``clock_offset_s``, ``frame_id``).
    """
    if not isinstance(topic_map, Mapping):
        raise TopicMapError(f"topic_map: expected a mapping, got {type(topic_map).__name__}")
    specs: dict[str, SignalSpec] = {}
    first_on_topic: dict[str, SignalSpec] = {}
    for name, entry in topic_map.items():
        if not isinstance(name, str) or not name:
            raise TopicMapError(f"topic_map: signal names must be non-empty strings, got {name!r}")
        spec = _parse_entry(name, entry)
        if spec.name != name:
            raise TopicMapError(f"topic_map.{name}: entry is for signal {spec.name!r}")
        first = first_on_topic.setdefault(spec.topic, spec)
        for attr in ("type", "stamp", "clock_offset_s", "frame_id"):
            if getattr(first, attr) != getattr(spec, attr):
                raise TopicMapError(
                    f"topic_map.{name}.{attr}: {getattr(spec, attr)!r} differs from "
                    f"{getattr(first, attr)!r} of signal {first.name!r} on the same topic "
                    f"{spec.topic}; it is a property of the topic"
                )
        specs[name] = spec
    return specs


def topics_of(specs: Mapping[str, SignalSpec]) -> dict[str, list[SignalSpec]]:
    """Group parsed entries by topic (topics and signals in map order)."""
    out: dict[str, list[SignalSpec]] = {}
    for spec in specs.values():
        out.setdefault(spec.topic, []).append(spec)
    return out


def default_topic_map() -> dict[str, dict[str, Any]]:
    """Return the topic map of the simulator's signals (docs/contracts.md, "Signals").

    The layout is that of a ROS 2 car-like robot: raw accelerometer on
    ``/imu/data_raw``, wheel tachometer and steering potentiometer as
    ``sensor_msgs/JointState``, the compass as an orientation-only ``sensor_msgs/Imu``,
    motor voltage/current as ``carfuse_msgs/MotorState``, and the ground truth on
    ``/ground_truth/*`` topics (``nav_msgs/Odometry``, ``JointState``, ``Imu``, and
    ``MotorState`` for the bench logs' true motor speed and current).
    ``config/config.yaml`` carries a copy; at run time the config is the source of truth.

    Returns
    -------
    dict
        Plain signal name → entry mapping, ready for :func:`parse_topic_map` or YAML.
    """
    imu = "sensor_msgs/msg/Imu"
    js = "sensor_msgs/msg/JointState"
    odom = "nav_msgs/msg/Odometry"
    motor = "carfuse_msgs/msg/MotorState"

    def e(topic: str, type_: str, field: str, unit: str, **extra: Any) -> dict[str, Any]:
        return {"topic": topic, "type": type_, "field": field, "unit": unit, **extra}

    wheel, steer = "front_left_wheel", "steering"
    return {
        # Sensors (what the robot records).
        "accel_x": e("/imu/data_raw", imu, "linear_acceleration.x", "m/s^2"),
        "accel_y": e("/imu/data_raw", imu, "linear_acceleration.y", "m/s^2"),
        "tachometer": e("/wheel/tachometer", js, f"velocity[name={wheel}]", "rad/s"),
        "potentiometer": e("/steering/potentiometer", js, f"position[name={steer}]", "rad"),
        "compass": e("/compass/heading", imu, "orientation", "rad", transform="yaw"),
        "drive_voltage": e("/motor/drive", motor, "voltage", "V"),
        "drive_current": e("/motor/drive", motor, "current", "A"),
        "steer_voltage": e("/motor/steer", motor, "voltage", "V"),
        "steer_current": e("/motor/steer", motor, "current", "A"),
        # Ground truth (the simulator's state; a real robot would use mocap/RTK here).
        "truth_x": e("/ground_truth/odom", odom, "pose.pose.position.x", "m"),
        "truth_y": e("/ground_truth/odom", odom, "pose.pose.position.y", "m"),
        "truth_theta": e(
            "/ground_truth/odom", odom, "pose.pose.orientation", "rad", transform="yaw"
        ),
        "truth_vx": e("/ground_truth/odom", odom, "twist.twist.linear.x", "m/s"),
        "truth_vy": e("/ground_truth/odom", odom, "twist.twist.linear.y", "m/s"),
        "truth_yaw_rate": e("/ground_truth/odom", odom, "twist.twist.angular.z", "rad/s"),
        "truth_wheel_angle": e("/ground_truth/joint_states", js, f"position[name={wheel}]", "rad"),
        "truth_delta": e("/ground_truth/joint_states", js, f"position[name={steer}]", "rad"),
        "truth_omega1": e("/ground_truth/joint_states", js, f"velocity[name={wheel}]", "rad/s"),
        "truth_omega_delta": e(
            "/ground_truth/joint_states", js, f"velocity[name={steer}]", "rad/s"
        ),
        "truth_tau_d": e("/ground_truth/joint_states", js, f"effort[name={wheel}]", "N m"),
        "truth_tau_s": e("/ground_truth/joint_states", js, f"effort[name={steer}]", "N m"),
        "truth_accel_x": e("/ground_truth/accel", imu, "linear_acceleration.x", "m/s^2"),
        "truth_accel_y": e("/ground_truth/accel", imu, "linear_acceleration.y", "m/s^2"),
        # Bench logs only: the benched motor's true shaft speed and noise-free current.
        "truth_motor_speed": e("/ground_truth/motor", motor, "velocity", "rad/s"),
        "truth_motor_current": e("/ground_truth/motor", motor, "current", "A"),
    }
