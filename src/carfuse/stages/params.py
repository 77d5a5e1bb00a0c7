"""What each rule passes as ``params``: the config slices that determine its output.

Snakemake reruns a job when its params change, so each function returns exactly the
configuration a stage depends on, no more (a change elsewhere does not rerun it).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

__all__ = ["scenario_params"]


def scenario_params(config: Mapping[str, Any], name: str) -> dict[str, Any]:
    """Everything that determines the simulated scenario ``name``."""
    return {
        "scenario": config["scenarios"][name],
        "vehicle": config["vehicle"],
        "motors": config["motors"],
        "sensors": config["sensors"],
        "topic_map": config["topic_map"],
        "seed": config["seed"],
        "start_time_ns": config["start_time_ns"],
    }


def stage_params(config: Mapping[str, Any], stage: str) -> dict[str, Any]:
    """The config section of ``stage`` plus the topic map its reader needs."""
    return {
        stage: config[stage],
        "topic_map": config["topic_map"],
        "log_policy": config.get("log_policy"),
    }


__all__.append("stage_params")


# The sensors whose noise-stage artifacts the fusion stage reads (declared once, in
# the workflow's registry).
from carfuse.stages.registry import NOISE_SENSORS  # noqa: E402


def fusion_params(config: Mapping[str, Any]) -> dict[str, Any]:
    """What the fusion stage depends on (the sensors section: to redraw Monte-Carlo noise)."""
    return {
        "fusion": config["fusion"],
        "vehicle": config["vehicle"],
        "sensors": config["sensors"],
        "topic_map": config["topic_map"],
        "start_time_ns": config["start_time_ns"],
        "log_policy": config.get("log_policy"),
    }


__all__ += ["NOISE_SENSORS", "fusion_params"]


def vehicle_id_params(config: Mapping[str, Any]) -> dict[str, Any]:
    """What the vehicle identification depends on."""
    return {
        "vehicle_id": config["vehicle_id"],
        "vehicle": config["vehicle"],
        "motors": config["motors"],
        "topic_map": config["topic_map"],
        "log_policy": config.get("log_policy"),
    }


__all__.append("vehicle_id_params")
