"""The one exception base of carfuse.

Every error the library raises on purpose derives from :class:`CarfuseError`, so a
caller (the workflow scripts, a user's notebook) can catch "carfuse refused this
input" in one ``except`` clause and show its message without a traceback, while a
genuine bug (an ``IndexError`` deep in numpy, say) still surfaces as one.

``CarfuseError`` subclasses :class:`ValueError` because almost every refusal is of
a value (a config key, a log's field, a sample): code written against the earlier
``ValueError`` bases keeps working.

Examples
--------
>>> from carfuse.errors import CarfuseError
>>> from carfuse.config import ConfigError
>>> issubclass(ConfigError, CarfuseError)
True
"""

__all__ = ["CarfuseError", "ParameterError"]


class CarfuseError(ValueError):
    """Base of every error carfuse raises on purpose (bad input, refused data)."""


class ParameterError(CarfuseError):
    """A physical model parameter (vehicle, motor) is missing, unknown or out of range."""
