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

import sys

__all__ = ["CarfuseError", "ParameterError", "install_excepthook", "sentence"]


class CarfuseError(ValueError):
    """Base of every error carfuse raises on purpose (bad input, refused data)."""


class ParameterError(CarfuseError):
    """A physical model parameter (vehicle, motor) is missing, unknown or out of range."""


def sentence(exc: BaseException) -> str:
    """The line a user sees for a refused input: ``carfuse: <message>``.

    Examples
    --------
    >>> sentence(CarfuseError("run.csv: column 'w' is missing"))
    "carfuse: run.csv: column 'w' is missing"
    """
    return f"carfuse: {exc}"


def _excepthook(kind, value, tb) -> None:
    if isinstance(value, CarfuseError):
        # A refusal of the input, not a bug: its message (file, key, expected value)
        # is the whole story; the traceback stays in the rule's log (stage_logging).
        print(sentence(value), file=sys.stderr)
        return
    _previous_hook(kind, value, tb)


_previous_hook = sys.excepthook


def install_excepthook() -> None:
    """Print an uncaught :class:`CarfuseError` as one sentence on stderr (exit status 1).

    Installed by :mod:`carfuse.stages` for the workflow's scripts (a Snakemake job is
    a Python process that imports a stage); any other exception keeps its traceback.
    Python exits with status 1 after an uncaught exception whatever the hook prints.
    """
    global _previous_hook
    if sys.excepthook is not _excepthook:
        _previous_hook = sys.excepthook
        sys.excepthook = _excepthook
