"""Shared plumbing of the stage entry functions: logging to the rule's log file."""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path

__all__ = ["stage_logging", "bag_truth", "read_stage_log", "save_png_and_pdf"]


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


def read_stage_log(
    bag: str | os.PathLike,
    params: dict,
    names=None,
    *,
    prefix: str,
    gaps_missing: bool = False,
) -> tuple[dict, dict[str, int]]:
    """Read a stage's log under the one log policy (config ``log_policy``).

    Every stage reads its bags through here (:func:`carfuse.logs.read_clean_log`):
    NaN/inf samples, out-of-range values, duplicates, disorder and stamp jumps are
    repaired or refused by the policy, gaps are counted (and, with ``gaps_missing``,
    filled with NaN samples so no consumer bridges them).

    Returns
    -------
    signals : dict of str to DataFrame
    repairs : dict of str to int
        ``<prefix>.repairs.<what>`` for every key of :data:`carfuse.logs.REPAIR_KEYS`,
        for the stage's metrics.
    """
    from carfuse.logs import read_clean_log

    signals, rep = read_clean_log(
        bag,
        params["topic_map"],
        names,
        policy=params.get("log_policy"),
        gaps_missing=gaps_missing,
    )
    if any(rep.values()):
        logging.getLogger("carfuse.stages").warning("%s: log repairs %s", os.fspath(bag), rep)
    return signals, {f"{prefix}.repairs.{k}": int(v) for k, v in rep.items()}


def bag_truth(bag: str | os.PathLike) -> dict | None:
    """The simulator's truth record of a bag (metadata ``carfuse.truth``), or ``None``.

    A recorded log simply has no such record; stages then write no truth-scored metrics.
    """
    import json

    from carfuse.logs import read_metadata

    rec = read_metadata(bag).get("carfuse.truth")
    return json.loads(rec["json"]) if rec and "json" in rec else None


def save_png_and_pdf(fig, png: str | os.PathLike, prov, title: str) -> None:
    """Save a stage figure as ``<name>.png`` (the rule's output) and ``<name>.pdf`` beside it."""
    from carfuse.plots.style import save_figure

    png = os.fspath(png)
    save_figure(fig, [png, png[: -len(".png")] + ".pdf"], prov, title=title)
