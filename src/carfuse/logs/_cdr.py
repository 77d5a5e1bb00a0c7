"""Vectorised extraction of fields from many CDR-encoded ROS 2 messages at once.

Decoding each message in Python costs ~30 µs (``mcap_ros2``), i.e. ~17 s for an hour of
eight topics at 20 Hz.  Messages on one topic almost always share one *layout*: the same
frame_id, the same joint names, the same sequence lengths, hence the same byte offset for
every field.  So one prototype message per layout is walked here (in Python) to find the
offsets, every message is checked to share the prototype's *structural bytes* (the
encapsulation header, every string and every length prefix, which together fix all
offsets), and the wanted fields are then gathered for all matching messages with one
numpy fancy-index each.  Messages that do not match are handed back to the caller, which
decodes them one by one with ``mcap_ros2`` (the reference decoder).

Only little-endian plain CDR (encapsulation ``00 01``, what ROS 2 writes) takes the fast
path; anything else goes to the reference decoder.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from carfuse.errors import CarfuseError
from carfuse.logs.msgs import ARRAY, BASE, NAME, NUMERIC_TYPES, FieldDefs
from carfuse.logs.topicmap import FieldStep

__all__ = ["DTYPES", "CdrLayoutError", "Layout", "Leaf", "gather", "locate", "matches", "walk"]

DTYPES = {
    "bool": "u1",
    "byte": "u1",
    "char": "i1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "float32": "<f4",
    "int64": "<i8",
    "uint64": "<u8",
    "float64": "<f8",
}
_U32 = struct.Struct("<I")
#: A string or sequence longer than this in a prototype means a corrupt message.
_MAX_COUNT = 1 << 24


class CdrLayoutError(CarfuseError):
    """A prototype message cannot be walked (truncated, corrupt or not LE CDR)."""


@dataclass(frozen=True)
class Leaf:
    """A primitive value at ``offset`` bytes from the start of the serialized message."""

    offset: int
    base: str


@dataclass
class Layout:
    """The walked structure of one prototype message.

    Attributes
    ----------
    tree : dict
        Message as nested dicts (messages), lists (arrays, sequences), :class:`Leaf`
        (numbers) and str (strings).
    struct_pos : numpy.ndarray of int64
        Byte positions that fix the layout (encapsulation, strings, length prefixes).
    struct_bytes : numpy.ndarray of uint8
        The prototype's bytes at those positions.
    size : int
        Bytes the walk consumed (``<= len(data)``; CDR may pad the end).
    """

    tree: dict[str, Any]
    struct_pos: np.ndarray
    struct_bytes: np.ndarray
    size: int


def walk(defs: FieldDefs, type_name: str, data: bytes) -> Layout:
    """Walk one little-endian CDR message of ``type_name`` and record its layout.

    Raises
    ------
    CdrLayoutError
        If the data is not LE plain CDR or ends early.
    """
    n = len(data)
    if n < 4 or data[0] != 0 or data[1] != 1:
        raise CdrLayoutError("not little-endian plain CDR")
    ranges: list[tuple[int, int]] = [(0, 2)]
    pos = 4

    def align(k: int) -> None:
        nonlocal pos
        pos += (-(pos - 4)) % k

    def need(k: int) -> None:
        if pos + k > n:
            raise CdrLayoutError("message ends early")

    def count() -> int:
        nonlocal pos
        align(4)
        need(4)
        (c,) = _U32.unpack_from(data, pos)
        ranges.append((pos, pos + 4))
        pos += 4
        if c > _MAX_COUNT:
            raise CdrLayoutError("implausible length prefix")
        return c

    def base(name: str) -> Any:
        nonlocal pos
        if name in ("string", "wstring"):
            if name == "wstring":
                raise CdrLayoutError("wstring not supported on the fast path")
            c = count()
            need(c)
            text = bytes(data[pos : pos + c]).rstrip(b"\x00").decode("utf-8", "replace")
            pos += c
            ranges[-1] = (ranges[-1][0], pos)  # the prefix and the characters
            return text
        k = NUMERIC_TYPES[name]
        align(k)
        need(k)
        leaf = Leaf(pos, name)
        pos += k
        return leaf

    def node(nd: tuple[int, Any]) -> Any:
        nonlocal pos
        kind, args = nd
        if kind == BASE:
            return base(args[0])
        if kind == NAME:
            return message(args)
        length = args[1] if kind == ARRAY else count()
        sub = args[0]
        if sub[0] == BASE and sub[1][0] in NUMERIC_TYPES:
            # Primitive arrays are packed after one alignment.
            k = NUMERIC_TYPES[sub[1][0]]
            if length:
                align(k)
            need(k * length)
            out = [Leaf(pos + i * k, sub[1][0]) for i in range(length)]
            pos += k * length
            return out
        return [node(sub) for _ in range(length)]

    def message(name: str) -> dict[str, Any]:
        if name not in defs:
            raise CdrLayoutError(f"definition of {name} missing")
        fields = defs[name][1]
        if not fields:  # an empty ROS 2 message is serialized as one uint8
            base("uint8")
            return {}
        return {fname: node(fnode) for fname, fnode in fields}

    tree = message(type_name)
    pos_arr = (
        np.concatenate([np.arange(a, b, dtype=np.int64) for a, b in ranges])
        if ranges
        else np.zeros(0, np.int64)
    )
    raw = np.frombuffer(data, dtype=np.uint8)
    return Layout(tree=tree, struct_pos=pos_arr, struct_bytes=raw[pos_arr].copy(), size=pos)


def locate(tree: dict[str, Any], path: tuple[FieldStep, ...]) -> Any:
    """Follow a parsed field path in a walked tree; None when an index/selection is absent.

    A selection ``[key=X]`` looks ``X`` up in the sibling string list ``key`` of the
    message holding the array.
    """
    obj: Any = tree
    parent: Any = tree
    for step in path:
        if step.kind == "attr":
            parent = obj
            obj = obj[step.name]
        elif step.kind == "index":
            if step.index >= len(obj):
                return None
            obj = obj[step.index]
        else:
            names = parent[step.key]
            if step.value not in names:
                return None
            i = names.index(step.value)
            if i >= len(obj):
                return None
            obj = obj[i]
    return obj


def gather(buf: np.ndarray, starts: np.ndarray, leaf: Leaf) -> np.ndarray:
    """Read one primitive at ``starts + leaf.offset`` for every message, as float64/int64.

    Parameters
    ----------
    buf : numpy.ndarray of uint8
        Buffer holding the messages.
    starts : numpy.ndarray of int64, shape (n,)
        Offsets of the messages in ``buf``.
    leaf : Leaf

    Returns
    -------
    numpy.ndarray, shape (n,)
        Integer types as int64 (exact), floating types as float64.
    """
    dtype = np.dtype(DTYPES[leaf.base])
    k = dtype.itemsize
    idx = (starts + leaf.offset)[:, None] + np.arange(k, dtype=np.int64)
    vals = np.ascontiguousarray(buf[idx]).view(dtype).reshape(-1)
    if dtype.kind == "f":
        return vals.astype(np.float64)
    return vals.astype(np.int64)


def matches(buf: np.ndarray, starts: np.ndarray, layout: Layout) -> np.ndarray:
    """Boolean mask of the messages whose structural bytes equal the prototype's."""
    if layout.struct_pos.size == 0:
        return np.ones(starts.shape, dtype=bool)
    got = buf[starts[:, None] + layout.struct_pos[None, :]]
    return np.all(got == layout.struct_bytes[None, :], axis=1)
