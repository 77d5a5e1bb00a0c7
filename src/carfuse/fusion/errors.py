"""Error types of the fusion stage (:mod:`carfuse.fusion`).

Every error raised on purpose by the navigation, error-model, filter, observability
and Monte-Carlo code derives from :class:`FusionError`, itself a :class:`ValueError`,
so a caller can catch one type and get a message naming the signal, field or
parameter involved and what was expected.
"""

from __future__ import annotations

from carfuse.errors import CarfuseError

__all__ = ["FusionError", "FusionInputError", "FusionConfigError"]


class FusionError(CarfuseError):
    """Base class of every error of :mod:`carfuse.fusion` (except the pre-filter's)."""


class FusionInputError(FusionError):
    """A signal or array handed to the fusion is missing or malformed (names it)."""


class FusionConfigError(FusionError):
    """A fusion or noise-model setting is missing or out of range (names the key)."""
