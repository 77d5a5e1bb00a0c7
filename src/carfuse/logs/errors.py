"""Error types of :mod:`carfuse.logs`.

Every error raised on purpose by the log reader/writer derives from :class:`LogError`,
itself a :class:`ValueError`, so a caller can catch one type for "this log or topic
map is unusable" and get a message naming the file, signal, topic and field involved.
"""

from __future__ import annotations

from carfuse.errors import CarfuseError

__all__ = [
    "FieldNotFoundError",
    "LogError",
    "LogFormatError",
    "LogWriteError",
    "MessageTypeError",
    "SignalError",
    "TopicMapError",
    "TopicNotFoundError",
]


class LogError(CarfuseError):
    """Base class of every error of :mod:`carfuse.logs`."""


class TopicMapError(LogError):
    """A topic map entry is malformed (names the signal and the key)."""


class LogFormatError(LogError):
    """A file is not a readable MCAP file (not MCAP, truncated, corrupt); names the file."""


class TopicNotFoundError(LogError):
    """A topic named by the topic map is absent from the bag; lists the bag's topics."""


class MessageTypeError(LogError):
    """The bag's topic carries another message type than the topic map says (names both)."""


class FieldNotFoundError(LogError):
    """A field path does not exist in the message type (names the type and the path)."""


class SignalError(LogError):
    """An in-memory signal handed to the writer is malformed (names the signal)."""


class LogWriteError(LogError):
    """Writing a bag failed for a reason other than a malformed signal or topic map."""
