"""Shared plumbing of the stage entry functions: logging to the rule's log file."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path

__all__ = ["stage_logging"]


@contextlib.contextmanager
def stage_logging(log_path: str | os.PathLike | None, name: str) -> Iterator[logging.Logger]:
    """Send the stage's log records (and warnings) to ``log_path``.

    An exception raised inside the block is logged with its traceback before it
    propagates, so the rule's log says why the job failed.
    """
    logger = logging.getLogger(f"carfuse.{name}")
    root = logging.getLogger("carfuse")
    root.setLevel(logging.INFO)
    handler: logging.Handler
    if log_path is None:
        handler = logging.StreamHandler(sys.stderr)
    else:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
        handler = logging.FileHandler(log_path, mode="w", encoding="utf-8")
    handler.setFormatter(logging.Formatter("%(levelname)s %(name)s: %(message)s"))
    root.addHandler(handler)
    logging.captureWarnings(True)
    logging.getLogger("py.warnings").addHandler(handler)
    try:
        yield logger
    except Exception:
        logger.exception("stage %s failed", name)
        raise
    finally:
        root.removeHandler(handler)
        logging.getLogger("py.warnings").removeHandler(handler)
        handler.close()
