"""Writing and reading ROS 2 bags (MCAP, CDR, embedded ``ros2msg`` schemas) via the topic map.

Writing builds standard ROS 2 messages (``sensor_msgs/Imu``, ``sensor_msgs/JointState``,
``nav_msgs/Odometry``) plus ``carfuse_msgs/MotorState`` from in-memory signals, so a
simulated log has the layout a real robot records, and any ROS 2 tool can open it.

Reading returns signals for the names of a topic map.  Time base: ``t`` is seconds since
the *log's start*, which is the ``start_time_ns`` the bag was written with (kept in the
``carfuse.log`` metadata record) for carfuse bags and the log time of the bag's first
message otherwise; a caller can impose another origin with ``t0_ns``.  Stamps are the
header stamps by default (``stamp: log`` takes the MCAP log time) plus the topic's
``clock_offset_s``.  Rows are sorted by ``t`` (stable: duplicate stamps keep bag order).

Decoding is vectorised (see :mod:`carfuse.logs._cdr`), with ``mcap_ros2`` as the reference
decoder for messages whose layout differs from their topic's usual one.
"""

from __future__ import annotations

import json
import math
import os
import struct
import tempfile
import zlib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from mcap.writer import CompressionType
from mcap.writer import Writer as McapWriter

from carfuse.logs import _cdr
from carfuse.logs.errors import (
    FieldNotFoundError,
    LogError,
    LogFormatError,
    LogWriteError,
    MessageTypeError,
    SignalError,
    TopicMapError,
    TopicNotFoundError,
)
from carfuse.logs.msgs import (
    HEADER_TYPE,
    TIME_TYPE,
    FieldDefs,
    Terminal,
    message_template,
    msgdef_text,
    parse_schema,
    resolve_path,
    typestore,
)
from carfuse.logs.signals import check_signal
from carfuse.logs.topicmap import SignalSpec, parse_topic_map, topics_of

__all__ = [
    "LOG_RECORD",
    "TOPIC_MAP_RECORD",
    "bag_topics",
    "read_metadata",
    "read_signal_table",
    "read_signals",
    "write_bag",
]

MAGIC = b"\x89MCAP0\r\n"
#: Metadata record carfuse writes with the log's time origin.
LOG_RECORD = "carfuse.log"
#: Metadata record carfuse writes with the topic map used (one JSON entry per signal).
TOPIC_MAP_RECORD = "carfuse.topic_map"
_RESERVED = (LOG_RECORD, TOPIC_MAP_RECORD)
_FORMAT = "carfuse.logs/1"
_LIBRARY = "carfuse.logs (mcap python writer)"
_INT32_MAX = 2**31 - 1
#: Upper bound on a chunk's claimed uncompressed size relative to its compressed size,
#: so a corrupt size field cannot make the reader allocate gigabytes.
_MAX_RATIO = 4096
_MAX_CHUNK = 2**31
#: Prototype layouts tried per segment before the remaining messages are decoded one by one.
_MAX_LAYOUTS = 16
_DEFAULT_FRAME = {
    "sensor_msgs/msg/Imu": "imu_link",
    "nav_msgs/msg/Odometry": "odom",
    "sensor_msgs/msg/JointState": "base_link",
}
_IMU_PARTS = ("orientation", "angular_velocity", "linear_acceleration")


# --------------------------------------------------------------------------- writing


@dataclass
class _TopicPlan:
    topic: str
    type: str
    specs: list[SignalSpec]
    t: np.ndarray
    values: list[np.ndarray]
    template: dict[str, Any]
    stamp: dict[str, Any]
    stamps_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))


def _plan_topic(
    topic: str, specs: list[SignalSpec], signals: Mapping[str, Any], start_time_ns: int
) -> _TopicPlan:
    type_name = specs[0].type
    store = typestore()
    defs: FieldDefs = store.fielddefs  # type: ignore[assignment]
    msgdef_text(type_name)  # raises TopicMapError for an unknown type
    terminals: list[Terminal] = [resolve_path(defs, s) for s in specs]
    t_ref, values = _topic_values(topic, specs, signals, terminals)
    msg = _message_template(defs, type_name, specs)
    has_header = dict(defs[type_name][1]).get("header", (0, ""))[1] == HEADER_TYPE
    if specs[0].stamp == "header" and not has_header:
        raise TopicMapError(
            f"topic_map.{specs[0].name}.stamp: {type_name} has no std_msgs/Header, so its "
            "samples cannot carry header stamps; set 'stamp: log'"
        )
    stamp = msg["header"]["stamp"] if has_header else {}
    if t_ref.size and np.abs(t_ref).max() > 2.0**31:
        raise SignalError(f"signal {specs[0].name!r}: |t| must stay below 2**31 s")
    c_ns = int(round(specs[0].clock_offset_s * 1e9))
    stamps = np.int64(start_time_ns) + np.rint(t_ref * 1e9).astype(np.int64) - np.int64(c_ns)
    if stamps.size and (stamps.min() < 0 or stamps.max() // 1_000_000_000 > _INT32_MAX):
        raise SignalError(
            f"topic {topic}: stamps start_time_ns + t*1e9 - clock_offset must lie in "
            f"[0, {_INT32_MAX}] s for a builtin_interfaces/Time; got "
            f"[{stamps.min()}, {stamps.max()}] ns (signal {specs[0].name!r})"
        )
    return _TopicPlan(
        topic=topic,
        type=type_name,
        specs=specs,
        t=t_ref,
        values=values,
        template=msg,
        stamp=stamp,
        stamps_ns=stamps,
    )


def _topic_values(topic: str, specs: list[SignalSpec], signals, terminals):
    """The checked time vector and values of the signals that share one topic.

    Refuses two signals writing one field, signals of one topic on different time
    vectors, and non-integer values for an integer field.

    Returns
    -------
    t_ref : ndarray, shape (n,)
        The common times [s].
    values : list of ndarray, shape (n,)
        One per spec, in order.
    """
    type_name = specs[0].type
    seen: dict[tuple[str, str | None], str] = {}
    for s in specs:
        key = (s.field.replace(" ", ""), s.transform)
        if key in seen:
            raise SignalError(
                f"signals {seen[key]!r} and {s.name!r} both write {type_name} field {s.field!r} "
                f"on {topic}"
            )
        seen[key] = s.name
    t_ref, v0 = check_signal(specs[0].name, signals[specs[0].name])
    values = [v0]
    for s in specs[1:]:
        t, v = check_signal(s.name, signals[s.name])
        if t.shape != t_ref.shape or not np.array_equal(t, t_ref):
            where = (
                f"{t.size} vs {t_ref.size} samples"
                if t.shape != t_ref.shape
                else f"first difference at sample {int(np.argmax(t != t_ref))}"
            )
            raise SignalError(
                f"signals {specs[0].name!r} and {s.name!r} share topic {topic} but have "
                f"different time vectors ({where}); one message carries both, so they must "
                "be sampled together"
            )
        values.append(v)
    for s, term, v in zip(specs, terminals, values, strict=True):
        if term.kind == "number" and not term.base.startswith("float"):
            raw = (v - s.offset) / s.scale
            if not np.all(np.isfinite(raw)) or np.any(raw != np.rint(raw)):
                raise SignalError(
                    f"signal {s.name!r}: {type_name} field {s.field!r} is {term.base}; "
                    "values must be finite integers after (value - offset) / scale"
                )
    return t_ref, values


def _message_template(defs: FieldDefs, type_name: str, specs: list[SignalSpec]) -> dict:
    """The message every sample of the topic is a copy of: frames, unmeasured markers, arrays.

    Sets the header's frame, marks what the sensor does not measure (REP 145 for
    ``Imu``, NaN for ``MotorState``) and sizes the arrays the specs' paths select into.
    """
    msg = message_template(defs, type_name)
    if "header" in msg and isinstance(msg["header"], dict):
        msg["header"]["frame_id"] = specs[0].frame_id or _DEFAULT_FRAME.get(type_name, "base_link")
    if type_name == "nav_msgs/msg/Odometry":
        msg["child_frame_id"] = "base_link"
    if type_name == "sensor_msgs/msg/Imu":
        # REP 145: element 0 of a covariance = -1 marks a quantity the sensor does not measure.
        named = {s.path[0].name for s in specs}
        for part in _IMU_PARTS:
            if part not in named:
                msg[f"{part}_covariance"][0] = -1.0
    if type_name == "carfuse_msgs/msg/MotorState":
        # MotorState.msg: a quantity not measured is NaN (0 V or 0 A would be a reading).
        for key in ("voltage", "current", "velocity"):
            msg[key] = math.nan
    _size_selected_arrays(msg, specs)
    if type_name == "sensor_msgs/msg/JointState":
        for arr in ("position", "velocity", "effort"):
            msg[arr] = [0.0] * len(msg["name"])
    return msg


def _size_selected_arrays(msg: dict, specs: list[SignalSpec]) -> None:
    """Grow the arrays of ``msg`` the specs' paths index or select into (in place).

    ``[key=X]`` selections: the key array lists the selected names in map order (pass
    1); every array selected into gets one entry per name, 0 where no signal writes
    (pass 2).
    """
    for fill in (False, True):
        for s in specs:
            parent: Any = msg
            obj: Any = msg
            for step in s.path:
                if step.kind == "attr":
                    parent, obj = obj, obj[step.name]
                elif step.kind == "index":
                    while len(obj) <= step.index:
                        obj.append(0.0)
                    obj = obj[step.index]
                else:
                    names = parent[step.key]
                    if not fill:
                        if step.value not in names:
                            names.append(step.value)
                        break
                    while len(obj) < len(names):
                        obj.append(0.0)
                    obj = obj[names.index(step.value)]


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _put(arr: np.ndarray, leaf: _cdr.Leaf, values: np.ndarray, what: str) -> None:
    """Write ``values`` (one per row) into the bytes of ``leaf`` of every row of ``arr``."""
    dtype = np.dtype(_cdr.DTYPES[leaf.base])
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        if values.size and (values.min() < info.min or values.max() > info.max):
            raise SignalError(f"{what}: values outside the range of {leaf.base}")
    k = dtype.itemsize
    arr[:, leaf.offset : leaf.offset + k] = (
        np.ascontiguousarray(values.astype(dtype)).view(np.uint8).reshape(-1, k)
    )


def _encode_topic(plan: _TopicPlan) -> np.ndarray:
    """Serialize every message of a topic: one CDR row per sample, shape (n, bytes).

    The template is encoded once by the reference encoder (``mcap_ros2``); all messages
    share its layout (only numbers change), so the samples are patched into copies of it
    at the offsets :func:`carfuse.logs._cdr.walk` finds.
    """
    from mcap_ros2._dynamic import serialize_dynamic

    encoder = serialize_dynamic(plan.type, msgdef_text(plan.type))[plan.type]
    try:
        proto = encoder(plan.template)
    except Exception as exc:
        raise LogWriteError(f"cannot encode a {plan.type} for {plan.topic} ({exc})") from exc
    layout = _cdr.walk(typestore().fielddefs, plan.type, proto)
    n = plan.stamps_ns.size
    arr = np.empty((n, len(proto)), dtype=np.uint8)
    arr[:] = np.frombuffer(proto, dtype=np.uint8)
    if plan.stamp:
        stamp = layout.tree["header"]["stamp"]
        sec, nsec = np.divmod(plan.stamps_ns, 1_000_000_000)
        _put(arr, stamp["sec"], sec, plan.topic)
        _put(arr, stamp["nanosec"], nsec, plan.topic)
    for spec, v in zip(plan.specs, plan.values, strict=True):
        raw = v if spec.scale == 1.0 and spec.offset == 0.0 else (v - spec.offset) / spec.scale
        loc = _cdr.locate(layout.tree, spec.path)
        if isinstance(loc, dict):  # transform: yaw, a heading-only quaternion
            zeros = np.zeros(n)
            quat = (zeros, zeros, np.sin(0.5 * raw), np.cos(0.5 * raw))
            for key, comp in zip("xyzw", quat, strict=True):
                _put(arr, loc[key], comp, spec.name)
        else:
            if loc.base == "bool":
                raw = raw != 0
            _put(arr, loc, raw, f"signal {spec.name!r}")
    return arr


def _check_metadata(metadata: Mapping[str, Mapping[str, str]] | None) -> dict[str, dict[str, str]]:
    out: dict[str, dict[str, str]] = {}
    if metadata is None:
        return out
    if not isinstance(metadata, Mapping):
        raise LogWriteError(f"metadata: expected a mapping name -> {{str: str}}, got {metadata!r}")
    for name, record in metadata.items():
        if not isinstance(name, str) or name in _RESERVED:
            raise LogWriteError(
                f"metadata: record name {name!r} is not a string or is reserved ({_RESERVED})"
            )
        if not isinstance(record, Mapping) or not all(
            isinstance(k, str) and isinstance(v, str) for k, v in record.items()
        ):
            raise LogWriteError(f"metadata[{name!r}]: expected a mapping of str to str")
        out[name] = dict(record)
    return out


def write_bag(
    path: str | os.PathLike[str],
    signals: Mapping[str, Any],
    topic_map: Mapping[str, Any],
    *,
    start_time_ns: int,
    metadata: Mapping[str, Mapping[str, str]] | None = None,
    chunk_size: int = 1 << 20,
) -> Path:
    """Write signals to a ROS 2 MCAP bag through the topic map, atomically.

    Parameters
    ----------
    path : path-like
        Output ``.mcap`` file; its directory must exist.  Written to a temporary file in
        the same directory and renamed on success; on any error the temporary file is
        removed and an existing ``path`` is left untouched.
    signals : mapping of str to DataFrame
        Signal name → DataFrame with columns ``t`` (s) and ``value`` (SI).  Every name
        must be in ``topic_map``; signals on one topic must have identical ``t``.
    topic_map : mapping
        See :mod:`carfuse.logs.topicmap`.  Only the entries of ``signals`` are used.
    start_time_ns : int
        Absolute time (ns since the Unix epoch) of ``t = 0``.  Header stamp, log time and
        publish time of a sample are ``start_time_ns + round(t * 1e9) - clock_offset``.
    metadata : mapping of str to mapping of str to str, optional
        Extra MCAP metadata records, e.g. ``{"carfuse.provenance": {...}}``.  The names
        ``carfuse.log`` (time origin) and ``carfuse.topic_map`` (the entries used, as
        JSON) are written by this function and reserved.
    chunk_size : int
        MCAP chunk size (bytes, before zstd compression).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    TopicMapError, FieldNotFoundError
        A map entry is malformed or names a field the message type lacks.
    SignalError
        A signal is unknown to the map, malformed, or its time vector differs from
        another signal on the same topic.
    LogWriteError
        Metadata malformed, directory missing, or the encoder failed.

    Notes
    -----
    Messages are written in time order across topics (ties: topic order of the map,
    then sample order).  Identical inputs give identical bytes.  ``sensor_msgs/Imu``
    covariances follow REP 145: element 0 is -1 for each of orientation, angular
    velocity and linear acceleration that no signal fills.  ``MotorState`` fields no
    signal fills are NaN.

    Each topic's message is serialized once by the reference encoder (``mcap_ros2``) and
    the samples are patched into copies of those bytes (every message of a topic has the
    same layout), which is ~10x faster than encoding message by message; the test suite
    decodes the result with plain ``mcap_ros2``.
    """
    path = Path(path)
    specs = parse_topic_map(topic_map)
    if not isinstance(signals, Mapping):
        raise SignalError(f"signals: expected a mapping name -> DataFrame, got {type(signals)}")
    unknown = [n for n in signals if n not in specs]
    if unknown:
        raise SignalError(f"signals {unknown} are not in the topic map (known: {sorted(specs)})")
    if isinstance(start_time_ns, bool) or not isinstance(start_time_ns, int | np.integer):
        raise SignalError(f"start_time_ns: expected an int (ns), got {start_time_ns!r}")
    start_time_ns = int(start_time_ns)
    records = _check_metadata(metadata)
    used = {n: specs[n] for n in specs if n in signals}
    plans = [
        _plan_topic(topic, group, signals, start_time_ns)
        for topic, group in topics_of(used).items()
    ]
    if not path.parent.is_dir():
        raise LogWriteError(f"{path}: directory {path.parent} does not exist")

    # Global time order: stamp, then topic (map order), then sample index.
    stamp_all = np.concatenate([p.stamps_ns for p in plans]) if plans else np.zeros(0, np.int64)
    topic_all = (
        np.concatenate([np.full(p.stamps_ns.size, i, np.int64) for i, p in enumerate(plans)])
        if plans
        else np.zeros(0, np.int64)
    )
    row_all = np.concatenate([np.arange(p.stamps_ns.size) for p in plans]) if plans else stamp_all
    order = np.lexsort((row_all, topic_all, stamp_all))

    encoded = [_encode_topic(p) for p in plans]
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            writer = McapWriter(fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
            writer.start(profile="ros2", library=_LIBRARY)
            writer.add_metadata(
                LOG_RECORD, {"start_time_ns": str(start_time_ns), "format": _FORMAT}
            )
            writer.add_metadata(
                TOPIC_MAP_RECORD,
                {s.name: json.dumps(s.as_dict(), sort_keys=True) for s in used.values()},
            )
            for name, record in records.items():
                writer.add_metadata(name, record)
            channels = []
            for plan in plans:
                sid = writer.register_schema(plan.type, "ros2msg", msgdef_text(plan.type).encode())
                channels.append(writer.register_channel(plan.topic, "cdr", sid))
            stamps = [p.stamps_ns.tolist() for p in plans]
            for ti, row in zip(topic_all[order].tolist(), row_all[order].tolist(), strict=True):
                ns = stamps[ti][row]
                writer.add_message(
                    channels[ti], log_time=ns, data=encoded[ti][row].tobytes(), publish_time=ns
                )
            writer.finish()
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


# --------------------------------------------------------------------------- reading


@dataclass
class _Segment:
    """Messages of one channel in one buffer: data of message i is buf[starts[i]:+lengths[i]]."""

    buf: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    log_times: np.ndarray


_CHUNK_HEAD = struct.Struct("<QQQII")
_U64 = struct.Struct("<Q")
_U32 = struct.Struct("<I")


class _Bag:
    """An open MCAP file with its summary; every failure becomes a LogFormatError."""

    def __init__(self, path: str | os.PathLike[str]):
        self.path = str(path)
        try:
            self.fh = open(self.path, "rb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            raise LogFormatError(f"{self.path}: cannot open ({exc.strerror or exc})") from exc
        try:
            self._open()
        except BaseException:
            self.fh.close()
            raise

    def fail(self, why: str, exc: BaseException | None = None) -> LogFormatError:
        detail = f" ({type(exc).__name__}: {exc})" if exc is not None else ""
        return LogFormatError(f"{self.path}: not a readable MCAP file: {why}{detail}")

    def _open(self) -> None:
        from mcap.reader import SeekingReader

        fh = self.fh
        self.size = os.fstat(fh.fileno()).st_size
        head = fh.read(len(MAGIC))
        if head != MAGIC:
            raise self.fail("missing MCAP magic at the start")
        if self.size < 2 * len(MAGIC) + 9:
            raise self.fail("file too short")
        fh.seek(self.size - len(MAGIC))
        if fh.read(len(MAGIC)) != MAGIC:
            raise self.fail("missing closing magic (truncated or still being written?)")
        fh.seek(0)
        try:
            self.reader = SeekingReader(fh, validate_crcs=True)
            self.summary = self.reader.get_summary()
        except Exception as exc:
            raise self.fail("cannot read the summary", exc) from exc
        self._scan: dict[int, list[tuple[int, bytes]]] | None = None
        if self._needs_scan():
            self._full_scan()
        else:
            self.channels = dict(self.summary.channels)
            self.schemas = dict(self.summary.schemas)
        for ch in self.channels.values():
            if ch.schema_id != 0 and ch.schema_id not in self.schemas:
                raise self.fail(f"channel {ch.topic!r} refers to a missing schema {ch.schema_id}")

    def _needs_scan(self) -> bool:
        """Whether the summary is too thin to find every message through chunk indexes."""
        summ = self.summary
        if summ is None:
            return True
        stats = summ.statistics
        if not summ.chunk_indexes:
            # Unchunked messages (or no index): only a scan finds them, unless the
            # statistics say there are none.
            return stats is None or stats.message_count > 0
        indexed = {cid for ci in summ.chunk_indexes for cid in ci.message_index_offsets}
        if any(cid not in summ.channels for cid in indexed) or not summ.channels:
            return True  # channels not repeated in the summary
        if stats is not None and stats.channel_count > len(summ.channels):
            return True
        return any(
            ch.schema_id != 0 and ch.schema_id not in summ.schemas for ch in summ.channels.values()
        )

    def _full_scan(self) -> None:
        """Read every record in order (files without summary or chunk index)."""
        from mcap.records import Channel, Message, Metadata, Schema
        from mcap.stream_reader import StreamReader

        self.channels, self.schemas = {}, {}
        self._scan_meta: dict[str, dict[str, str]] = {}
        scan: dict[int, list[tuple[int, bytes]]] = {}
        self.fh.seek(0)
        try:
            for rec in StreamReader(self.fh, skip_magic=False, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    self.schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    self.channels[rec.id] = rec
                elif isinstance(rec, Message):
                    scan.setdefault(rec.channel_id, []).append((rec.log_time, rec.data))
                elif isinstance(rec, Metadata):
                    self._scan_meta[rec.name] = dict(rec.metadata)
        except Exception as exc:
            raise self.fail("corrupt record", exc) from exc
        self._scan = scan

    def close(self) -> None:
        self.fh.close()

    def __enter__(self) -> _Bag:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- summary-level queries

    def topics(self) -> dict[str, list[int]]:
        out: dict[str, list[int]] = {}
        for cid in sorted(self.channels):
            out.setdefault(self.channels[cid].topic, []).append(cid)
        return out

    def schema_name(self, cid: int) -> str:
        ch = self.channels[cid]
        return self.schemas[ch.schema_id].name if ch.schema_id in self.schemas else ""

    def counts(self) -> dict[int, int]:
        if self._scan is not None:
            return {cid: len(self._scan.get(cid, [])) for cid in self.channels}
        stats = self.summary.statistics if self.summary else None
        if stats is not None and stats.channel_message_counts:
            return {cid: int(stats.channel_message_counts.get(cid, 0)) for cid in self.channels}
        counts = dict.fromkeys(self.channels, 0)
        for seg_cid, seg in self.segments(list(self.channels)):
            counts[seg_cid] += seg.starts.size
        return counts

    def start_time(self) -> int:
        if self._scan is not None:
            times = [t for msgs in self._scan.values() for t, _ in msgs]
            return int(min(times)) if times else 0
        stats = self.summary.statistics if self.summary else None
        if stats is not None and stats.message_count:
            return int(stats.message_start_time)
        if self.summary and self.summary.chunk_indexes:
            return int(min(ci.message_start_time for ci in self.summary.chunk_indexes))
        return 0

    def metadata(self) -> dict[str, dict[str, str]]:
        if self._scan is not None:
            return dict(self._scan_meta)
        try:
            self.fh.seek(0)
            return {m.name: dict(m.metadata) for m in self.reader.iter_metadata()}
        except Exception as exc:
            raise self.fail("corrupt metadata record", exc) from exc

    # -- messages

    def segments(self, cids: Sequence[int]) -> Iterator[tuple[int, _Segment]]:
        """Yield (channel id, segment) for the messages of the given channels."""
        want = set(cids)
        if self._scan is not None:
            for cid in sorted(want):
                msgs = self._scan.get(cid, [])
                lengths = np.array([len(d) for _, d in msgs], dtype=np.int64)
                starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
                buf = np.frombuffer(b"".join(d for _, d in msgs) + b"\0", dtype=np.uint8)
                times = np.array([t for t, _ in msgs], dtype=np.int64)
                yield cid, _Segment(buf, starts[: lengths.size], lengths, times)
            return
        for ci in self.summary.chunk_indexes:  # type: ignore[union-attr]
            have = [c for c in sorted(ci.message_index_offsets) if c in want]
            if not have and ci.message_index_offsets:
                continue
            records = self._chunk_records(ci)
            if ci.message_index_offsets:
                idx = self._message_index(ci)
                for cid in have:
                    yield cid, self._indexed(records, idx[cid], cid)
            else:
                yield from self._linear(records, want)

    def _read_at(self, offset: int, length: int, what: str) -> bytes:
        if offset < 0 or length < 0 or offset + length > self.size:
            raise self.fail(f"{what} at {offset}+{length} lies beyond the end ({self.size} bytes)")
        self.fh.seek(offset)
        data = self.fh.read(length)
        if len(data) != length:
            raise self.fail(f"short read of {what} at {offset}")
        return data

    def _chunk_records(self, ci: Any) -> np.ndarray:
        rec = self._read_at(ci.chunk_start_offset, ci.chunk_length, "chunk")
        if len(rec) < 9 + _CHUNK_HEAD.size + 4 or rec[0] != 0x06:
            raise self.fail(f"no chunk record at offset {ci.chunk_start_offset}")
        (body_len,) = _U64.unpack_from(rec, 1)
        if body_len + 9 > len(rec):
            raise self.fail(f"chunk at {ci.chunk_start_offset} is cut short")
        _, _, usize, crc, clen = _CHUNK_HEAD.unpack_from(rec, 9)
        p = 9 + _CHUNK_HEAD.size
        if p + clen + 8 > len(rec):
            raise self.fail(f"chunk at {ci.chunk_start_offset} is cut short")
        compression = rec[p : p + clen].decode("utf-8", "replace")
        p += clen
        (rlen,) = _U64.unpack_from(rec, p)
        p += 8
        if p + rlen > len(rec):
            raise self.fail(f"chunk at {ci.chunk_start_offset} is cut short")
        data = rec[p : p + rlen]
        if usize > _MAX_CHUNK or usize > max(_MAX_RATIO * rlen, 1 << 24):
            raise self.fail(f"chunk at {ci.chunk_start_offset} claims {usize} bytes")
        try:
            if compression == "":
                out = data
            elif compression == "zstd":
                import zstandard

                out = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
            elif compression == "lz4":
                import lz4.frame

                out = lz4.frame.decompress(data)
            else:
                raise self.fail(f"unknown chunk compression {compression!r}")
        except LogFormatError:
            raise
        except Exception as exc:
            raise self.fail(f"cannot decompress the chunk at {ci.chunk_start_offset}", exc) from exc
        if len(out) != usize:
            raise self.fail(f"chunk at {ci.chunk_start_offset} decompresses to the wrong size")
        if crc != 0 and zlib.crc32(out) != crc:
            raise self.fail(f"CRC mismatch in the chunk at {ci.chunk_start_offset}")
        return np.frombuffer(out, dtype=np.uint8)

    def _message_index(self, ci: Any) -> dict[int, np.ndarray]:
        base = ci.chunk_start_offset + ci.chunk_length
        blob = self._read_at(base, ci.message_index_length, "message index")
        out: dict[int, np.ndarray] = {}
        for cid, off in ci.message_index_offsets.items():
            p = off - base
            if p < 0 or p + 15 > len(blob) or blob[p] != 0x07:
                raise self.fail(f"no message index record at offset {off}")
            (alen,) = _U32.unpack_from(blob, p + 11)
            if p + 15 + alen > len(blob) or alen % 16:
                raise self.fail(f"message index at offset {off} is cut short")
            pairs = np.frombuffer(blob, dtype="<u8", count=alen // 8, offset=p + 15).reshape(-1, 2)
            out[cid] = pairs[:, 1].astype(np.int64)
        return out

    def _indexed(self, records: np.ndarray, offsets: np.ndarray, cid: int) -> _Segment:
        n = records.size
        if offsets.size and (offsets.min() < 0 or offsets.max() + 31 > n):
            raise self.fail("message index points outside its chunk")
        ops = records[offsets]
        rec_len = _cdr.gather(records, offsets, _cdr.Leaf(1, "uint64"))
        chan = _cdr.gather(records, offsets, _cdr.Leaf(9, "uint16"))
        log_t = _cdr.gather(records, offsets, _cdr.Leaf(15, "uint64"))
        if np.any(log_t < 0):
            raise self.fail("message log time beyond 2**63 ns (year 2262)")
        if (
            np.any(ops != 0x05)
            or np.any(chan != cid)
            or np.any(rec_len < 22)
            or np.any(offsets + 9 + rec_len > n)
        ):
            raise self.fail("message index does not match the chunk's message records")
        return _Segment(records, offsets + 31, rec_len - 22, log_t)

    def _linear(self, records: np.ndarray, want: set[int]) -> Iterator[tuple[int, _Segment]]:
        raw = records.tobytes()
        found: dict[int, tuple[list[int], list[int], list[int]]] = {}
        p, n = 0, len(raw)
        while p + 9 <= n:
            op = raw[p]
            (length,) = _U64.unpack_from(raw, p + 1)
            if p + 9 + length > n:
                raise self.fail("record runs past the end of its chunk")
            if op == 0x05 and length >= 22:
                cid = int.from_bytes(raw[p + 9 : p + 11], "little")
                if cid in want:
                    st, ln, tt = found.setdefault(cid, ([], [], []))
                    st.append(p + 31)
                    ln.append(length - 22)
                    (t,) = _U64.unpack_from(raw, p + 15)
                    if t >= 2**63:
                        raise self.fail("message log time beyond 2**63 ns (year 2262)")
                    tt.append(t)
            p += 9 + length
        for cid, (st, ln, tt) in sorted(found.items()):
            yield (
                cid,
                _Segment(
                    records,
                    np.array(st, np.int64),
                    np.array(ln, np.int64),
                    np.array(tt, dtype=np.uint64).astype(np.int64),
                ),
            )


@dataclass
class _TopicData:
    log_ns: np.ndarray
    header_ns: np.ndarray | None
    values: dict[str, np.ndarray]
    present: dict[str, np.ndarray]


def _yaw(x: np.ndarray, y: np.ndarray, z: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Heading of a quaternion (rad, in (-pi, pi]): ZYX yaw."""
    with np.errstate(over="ignore", invalid="ignore"):  # non-finite quaternions give NaN
        return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _obj_get(obj: Any, spec: SignalSpec) -> Any:
    """Follow a field path in a decoded mcap_ros2 message; None when absent."""
    parent = obj
    for step in spec.path:
        if step.kind == "attr":
            parent = obj
            obj = getattr(obj, step.name)
        elif step.kind == "index":
            if step.index >= len(obj):
                return None
            obj = obj[step.index]
        else:
            names = list(getattr(parent, step.key))
            if step.value not in names:
                return None
            i = names.index(step.value)
            if i >= len(obj):
                return None
            obj = obj[i]
    return obj


def _has_std_header(defs: FieldDefs, type_name: str) -> bool:
    """Whether ``type_name`` starts with a standard ``std_msgs/Header header``."""
    fields = dict(defs[type_name][1])
    hdr = fields.get("header")
    if hdr is None or hdr[1] != HEADER_TYPE or HEADER_TYPE not in defs:
        return False
    stamp = dict(defs[HEADER_TYPE][1]).get("stamp")
    if stamp is None or stamp[1] != TIME_TYPE or TIME_TYPE not in defs:
        return False
    time_fields = dict(defs[TIME_TYPE][1])
    return (
        time_fields.get("sec", (0, ("",)))[1][0] == "int32"
        and time_fields.get("nanosec", (0, ("",)))[1][0] == "uint32"
    )


def _norm_type(name: str) -> str:
    """``pkg/Name`` (ROS 1 style, seen in converted bags) → ``pkg/msg/Name``."""
    return name if name.count("/") != 1 else name.replace("/", "/msg/", 1)


class _TopicDecoder:
    """Decodes the signals of one topic from the segments fed to it (one pass over chunks)."""

    def __init__(self, bag: _Bag, topic: str, specs: list[SignalSpec], need_header: bool):
        from mcap_ros2.decoder import DecoderFactory

        self.bag, self.topic, self.specs, self.need_header = bag, topic, specs, need_header
        self.cids = cids = bag.topics()[topic]
        self.defs_by_cid: dict[int, tuple[str, FieldDefs, list[Terminal]]] = {}
        for cid in cids:
            ch = bag.channels[cid]
            if ch.message_encoding != "cdr":
                raise LogFormatError(
                    f"{bag.path}: topic {topic} is encoded as {ch.message_encoding!r}, expected cdr"
                )
            schema = bag.schemas.get(ch.schema_id)
            if schema is None or schema.encoding != "ros2msg":
                enc = schema.encoding if schema is not None else "none"
                raise LogFormatError(
                    f"{bag.path}: topic {topic} has schema encoding {enc!r}, expected ros2msg"
                )
            try:
                text = schema.data.decode("utf-8")
            except UnicodeDecodeError as exc:
                raise LogFormatError(f"{bag.path}: schema of {topic} is not UTF-8") from exc
            tname = _norm_type(schema.name)
            defs = parse_schema(tname, text, path=bag.path)
            if tname not in defs:
                raise LogFormatError(f"{bag.path}: schema {schema.name!r} does not define itself")
            try:
                terms = [resolve_path(defs, s, type_name=tname) for s in specs]
            except (FieldNotFoundError, TopicMapError) as exc:
                raise type(exc)(f"{bag.path}: topic {topic}: {exc}") from exc
            if need_header and not _has_std_header(defs, tname):
                raise FieldNotFoundError(
                    f"signal {specs[0].name!r}: message type {schema.name} on {topic} has no "
                    "std_msgs/Header 'header'; set 'stamp: log' in the topic map"
                )
            self.defs_by_cid[cid] = (tname, defs, terms)

        self.logs: list[np.ndarray] = []
        self.hdrs: list[np.ndarray] = []
        self.vals: dict[str, list[np.ndarray]] = {s.name: [] for s in specs}
        self.pres: dict[str, list[np.ndarray]] = {s.name: [] for s in specs}
        self.factory = DecoderFactory()

    def feed(self, cid: int, seg: _Segment) -> None:
        """Decode one segment of channel ``cid``."""
        bag, topic, specs, need_header = self.bag, self.topic, self.specs, self.need_header
        type_name, defs, terms = self.defs_by_cid[cid]
        n = seg.starts.size
        hdr = np.zeros(n, np.int64)
        v = {s.name: np.full(n, np.nan) for s in specs}
        p = {s.name: np.zeros(n, bool) for s in specs}
        todo = np.arange(n)
        slow: list[int] = []
        rounds = 0
        while todo.size and rounds < _MAX_LAYOUTS:
            rounds += 1
            i0 = int(todo[0])
            length = int(seg.lengths[i0])
            start = int(seg.starts[i0])
            try:
                layout = _cdr.walk(defs, type_name, seg.buf[start : start + length].tobytes())
            except _cdr.CdrLayoutError:
                slow.append(i0)
                todo = todo[1:]
                continue
            cand = todo[seg.lengths[todo] == length]
            ok = cand[_cdr.matches(seg.buf, seg.starts[cand], layout)]
            st = seg.starts[ok]
            if need_header:
                stamp = layout.tree["header"]["stamp"]
                sec = _cdr.gather(seg.buf, st, stamp["sec"])
                nsec = _cdr.gather(seg.buf, st, stamp["nanosec"])
                hdr[ok] = sec * 1_000_000_000 + nsec
            for s, term in zip(specs, terms, strict=True):
                loc = _cdr.locate(layout.tree, s.path)
                if loc is None:
                    continue
                if term.kind == "quaternion":
                    q = [_cdr.gather(seg.buf, st, loc[k]) for k in ("x", "y", "z", "w")]
                    v[s.name][ok] = _yaw(*q)
                else:
                    v[s.name][ok] = _cdr.gather(seg.buf, st, loc).astype(np.float64)
                p[s.name][ok] = True
            todo = np.setdiff1d(todo, ok, assume_unique=True)
        rest = sorted([*slow, *todo.tolist()])
        if rest:
            schema = bag.schemas[bag.channels[cid].schema_id]
            try:
                decoder = self.factory.decoder_for("cdr", schema)
            except Exception as exc:
                raise LogFormatError(
                    f"{bag.path}: cannot build a decoder for {type_name} on {topic} ({exc})"
                ) from exc
            for i in rest:
                start, length = int(seg.starts[i]), int(seg.lengths[i])
                try:
                    msg = decoder(seg.buf[start : start + length].tobytes())  # type: ignore[misc]
                    if need_header:
                        hdr[i] = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    for s, term in zip(specs, terms, strict=True):
                        got = _obj_get(msg, s)
                        if got is None:
                            continue
                        if term.kind == "quaternion":
                            got = _yaw(*(np.float64(getattr(got, k)) for k in "xyzw"))
                        v[s.name][i] = float(got)
                        p[s.name][i] = True
                except Exception as exc:
                    raise LogFormatError(
                        f"{bag.path}: cannot decode the {type_name} message on {topic} logged "
                        f"at {int(seg.log_times[i])} ns ({type(exc).__name__}: {exc})"
                    ) from exc
        self.logs.append(seg.log_times)
        self.hdrs.append(hdr)
        for s in specs:
            self.vals[s.name].append(v[s.name])
            self.pres[s.name].append(p[s.name])

    def result(self) -> _TopicData:
        """All decoded messages, in the order fed."""
        logs, hdrs, vals, pres = self.logs, self.hdrs, self.vals, self.pres
        need_header = self.need_header

        def cat(parts: list[np.ndarray], dtype: Any) -> np.ndarray:
            return np.concatenate(parts) if parts else np.zeros(0, dtype)

        return _TopicData(
            log_ns=cat(logs, np.int64),
            header_ns=cat(hdrs, np.int64) if need_header else None,
            values={k: cat(x, np.float64) for k, x in vals.items()},
            present={k: cat(x, bool) for k, x in pres.items()},
        )


def _resolve_specs(
    bag: _Bag, topic_map: Mapping[str, Any] | None, names: Sequence[str] | None
) -> tuple[dict[str, SignalSpec], bool]:
    if topic_map is None:
        embedded = bag.metadata().get(TOPIC_MAP_RECORD)
        if embedded is None:
            raise TopicMapError(
                f"{bag.path}: no topic map given and the bag has no {TOPIC_MAP_RECORD!r} record"
            )
        try:
            topic_map = {k: json.loads(v) for k, v in embedded.items()}
        except json.JSONDecodeError as exc:
            raise LogFormatError(f"{bag.path}: corrupt {TOPIC_MAP_RECORD!r} record") from exc
    specs = parse_topic_map(topic_map)
    if names is None:
        return specs, False
    if isinstance(names, str):
        names = [names]
    missing = [n for n in names if n not in specs]
    if missing:
        raise TopicMapError(f"signals {missing} are not in the topic map (known: {sorted(specs)})")
    return {n: specs[n] for n in dict.fromkeys(names)}, True


def _written_fields(bag: _Bag) -> set[tuple[str, str]] | None:
    """(topic, field) pairs a carfuse-written bag carries; None for any other bag."""
    embedded = bag.metadata().get(TOPIC_MAP_RECORD)
    if embedded is None:
        return None
    try:
        entries = [json.loads(v) for v in embedded.values()]
        return {(str(e["topic"]), str(e["field"])) for e in entries}
    except (json.JSONDecodeError, KeyError, TypeError) as exc:
        raise LogFormatError(f"{bag.path}: corrupt {TOPIC_MAP_RECORD!r} record") from exc


def _check_topics(
    bag: _Bag, specs: Mapping[str, SignalSpec], strict: bool
) -> dict[str, SignalSpec]:
    topics = bag.topics()
    written = None if strict else _written_fields(bag)
    kept: dict[str, SignalSpec] = {}
    for name, spec in specs.items():
        if spec.topic not in topics:
            if not strict:
                continue
            have = {t: bag.schema_name(c[0]) for t, c in sorted(topics.items())}
            raise TopicNotFoundError(
                f"{bag.path}: signal {name!r} needs topic {spec.topic}, which the bag lacks; "
                f"the bag has: {have or 'no topics'}"
            )
        for cid in topics[spec.topic]:
            got = bag.schema_name(cid)
            if _norm_type(got) != spec.type:
                raise MessageTypeError(
                    f"{bag.path}: signal {name!r} expects {spec.type} on {spec.topic}, "
                    f"but the bag's topic carries {got or 'no schema'}"
                )
        if written is not None and (spec.topic, spec.field) not in written:
            # Absent, never zeros: carfuse wrote that topic without this field (its
            # message would carry a filler 0, e.g. an imported pose-only truth's twist).
            continue
        kept[name] = spec
    return kept


def _t0(bag: _Bag, t0_ns: int | None) -> int:
    if t0_ns is not None:
        if isinstance(t0_ns, bool) or not isinstance(t0_ns, int | np.integer):
            raise LogError(f"t0_ns: expected an int (ns), got {t0_ns!r}")
        t0 = int(t0_ns)
    else:
        rec = bag.metadata().get(LOG_RECORD)
        if rec is not None and "start_time_ns" in rec:
            try:
                t0 = int(rec["start_time_ns"])
            except ValueError as exc:
                raise LogFormatError(f"{bag.path}: corrupt {LOG_RECORD!r} record") from exc
        else:
            t0 = bag.start_time()
    if not -(2**62) < t0 < 2**62:
        raise LogFormatError(f"{bag.path}: time origin {t0} ns is out of range")
    return t0


def _read(
    path: str | os.PathLike[str],
    topic_map: Mapping[str, Any] | None,
    names: Sequence[str] | None,
    stamp: str | None,
    t0_ns: int | None,
) -> tuple[dict[str, SignalSpec], dict[str, tuple[_TopicData, np.ndarray]], int]:
    if stamp not in (None, "header", "log"):
        raise TopicMapError(f"stamp: expected None, 'header' or 'log', got {stamp!r}")
    with _Bag(path) as bag:
        specs, strict = _resolve_specs(bag, topic_map, names)
        specs = _check_topics(bag, specs, strict)
        t0 = _t0(bag, t0_ns)
        groups = topics_of(specs)
        decoders = {
            topic: _TopicDecoder(bag, topic, group, (stamp or group[0].stamp) == "header")
            for topic, group in groups.items()
        }
        by_cid = {cid: dec for dec in decoders.values() for cid in dec.cids}
        # One pass over the chunks for all topics: each chunk is decompressed once.
        for cid, seg in bag.segments(sorted(by_cid)):
            by_cid[cid].feed(cid, seg)
        out: dict[str, tuple[_TopicData, np.ndarray]] = {}
        for topic, group in groups.items():
            data = decoders[topic].result()
            base = data.header_ns if decoders[topic].need_header else data.log_ns
            c_ns = int(round(group[0].clock_offset_s * 1e9))
            out[topic] = (data, base + np.int64(c_ns))  # type: ignore[operator]
    return specs, out, t0


def _frame_attrs(spec: SignalSpec, source: str, t0: int) -> dict[str, Any]:
    return {
        "topic": spec.topic,
        "type": spec.type,
        "field": spec.field,
        "unit": spec.unit,
        "stamp": source,
        "clock_offset_s": spec.clock_offset_s,
        "t0_ns": t0,
    }


def _scaled(raw: np.ndarray, spec: SignalSpec) -> np.ndarray:
    out = raw
    if spec.scale != 1.0:
        out = out * spec.scale
    if spec.offset != 0.0:
        out = out + spec.offset
    return out


def read_signals(
    path: str | os.PathLike[str],
    topic_map: Mapping[str, Any] | None,
    names: Sequence[str] | None = None,
    *,
    stamp: str | None = None,
    t0_ns: int | None = None,
) -> dict[str, pd.DataFrame]:
    """Read signals from a ROS 2 MCAP bag through the topic map.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.
    topic_map : mapping or None
        See :mod:`carfuse.logs.topicmap`.  None: use the map embedded by
        :func:`write_bag` (metadata record ``carfuse.topic_map``).
    names : sequence of str, optional
        Signals to read (each must be in the map and its topic in the bag).  None: every
        signal of the map whose topic the bag has (the others are skipped).
    stamp : {"header", "log"}, optional
        Override every entry's ``stamp``.
    t0_ns : int, optional
        Time origin (ns); default: the ``start_time_ns`` the bag was written with, else
        the log time of the bag's first message.

    Returns
    -------
    dict of str to DataFrame
        Name → DataFrame with columns ``t`` (float64, s, ``(stamp_ns - t0_ns) / 1e9``),
        ``value`` (float64, ``raw * scale + offset``) and ``stamp_ns`` (int64, absolute
        stamps plus the clock offset, ns); one row per message that carries the field
        (a ``[name=X]`` absent from a message skips it), sorted by ``t`` (stable).
        ``attrs``: ``topic``, ``type``, ``field``, ``unit``, ``stamp``,
        ``clock_offset_s``, ``t0_ns``, and ``n_unsorted`` (how many samples were
        stamped earlier than their predecessor in the file, before the sort).

    Raises
    ------
    LogFormatError
        Not an MCAP file, truncated, corrupt, or undecodable (names the file).
    TopicNotFoundError
        A requested signal's topic is absent (lists the bag's topics and types).
    MessageTypeError
        The topic's type differs from the map's (names both).
    FieldNotFoundError
        The field path does not exist in the bag's message definition (names the type and
        path), or a requested selection/index is absent from every message.
    TopicMapError
        A malformed map, unknown name or bad ``stamp``.
    """
    specs, data, t0 = _read(path, topic_map, names, stamp, t0_ns)
    out: dict[str, pd.DataFrame] = {}
    for name, spec in specs.items():
        td, stamps = data[spec.topic]
        keep = td.present[name]
        if names is not None and keep.size and not keep.any():
            raise FieldNotFoundError(
                f"{path}: signal {name!r}: no {spec.type} message on {spec.topic} has "
                f"{spec.field!r} (index or [name=...] entry absent from every message)"
            )
        st = stamps[keep]
        # Messages stamped earlier than their predecessor in the file: counted before the
        # sort so that carfuse.logs.timebase.clean_signals can report the repair.
        n_unsorted = int(np.count_nonzero(np.diff(st) < 0))
        order = np.argsort(st, kind="stable")
        st = st[order]
        df = pd.DataFrame(
            {
                "t": (st - np.int64(t0)).astype(np.float64) / 1e9,
                "value": _scaled(td.values[name][keep][order], spec),
                "stamp_ns": st,
            }
        )
        df.attrs.update(_frame_attrs(spec, stamp or spec.stamp, t0))
        df.attrs["n_unsorted"] = n_unsorted
        out[name] = df
    return out


def read_signal_table(
    path: str | os.PathLike[str],
    topic_map: Mapping[str, Any] | None,
    names: Sequence[str],
    *,
    stamp: str | None = None,
    t0_ns: int | None = None,
) -> pd.DataFrame:
    """Read several signals of one topic into one table (one row per message).

    Parameters
    ----------
    path, topic_map, stamp, t0_ns
        As in :func:`read_signals`.
    names : sequence of str
        Signals, all on the same topic.

    Returns
    -------
    DataFrame
        Columns ``t`` (s), ``stamp_ns`` (int64 ns) and one float64 column per name (NaN
        where a message lacks that signal's entry); sorted by ``t`` (stable).  ``attrs``:
        ``topic``, ``type``, ``stamp``, ``t0_ns``.

    Raises
    ------
    TopicMapError
        If ``names`` is empty or spans several topics; otherwise as :func:`read_signals`.
    """
    if isinstance(names, str):
        names = [names]
    if not names:
        raise TopicMapError("read_signal_table: names must list at least one signal")
    specs_all = parse_topic_map(topic_map) if topic_map is not None else None
    if specs_all is not None:
        unknown = [n for n in names if n not in specs_all]
        if unknown:
            raise TopicMapError(
                f"signals {unknown} are not in the topic map (known: {sorted(specs_all)})"
            )
        topics = {specs_all[n].topic for n in names}
        if len(topics) > 1:
            raise TopicMapError(
                f"read_signal_table: signals {list(names)} span topics {sorted(topics)}; "
                "a table holds one topic"
            )
    specs, data, t0 = _read(path, topic_map, names, stamp, t0_ns)
    topics = {s.topic for s in specs.values()}
    if len(topics) > 1:
        raise TopicMapError(
            f"read_signal_table: signals {list(names)} span topics {sorted(topics)}"
        )
    first = next(iter(specs.values()))
    td, stamps = data[first.topic]
    order = np.argsort(stamps, kind="stable")
    st = stamps[order]
    cols: dict[str, np.ndarray] = {
        "t": (st - np.int64(t0)).astype(np.float64) / 1e9,
        "stamp_ns": st,
    }
    for name, spec in specs.items():
        v = np.where(td.present[name], td.values[name], np.nan)
        cols[name] = _scaled(v[order], spec)
    df = pd.DataFrame(cols)
    df.attrs.update(
        {"topic": first.topic, "type": first.type, "stamp": stamp or first.stamp, "t0_ns": t0}
    )
    return df


def bag_topics(path: str | os.PathLike[str]) -> dict[str, tuple[str, int]]:
    """List a bag's topics.

    Returns
    -------
    dict of str to (str, int)
        Topic → (message type as in the schema, number of messages), sorted by topic.

    Raises
    ------
    LogFormatError
        If the file is not a readable MCAP file.
    """
    with _Bag(path) as bag:
        counts = bag.counts()
        out = {}
        for topic, cids in sorted(bag.topics().items()):
            out[topic] = (bag.schema_name(cids[0]), sum(counts.get(c, 0) for c in cids))
    return out


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """Return a bag's MCAP metadata records (name → {str: str}).

    Raises
    ------
    LogFormatError
        If the file is not a readable MCAP file.
    """
    with _Bag(path) as bag:
        return bag.metadata()
