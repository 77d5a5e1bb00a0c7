"""Stage ``simulate``: one scenario → one ROS 2 bag (MCAP) + its metrics fragment.

The bag holds every signal of the scenario under the config's topic map, and three
MCAP metadata records:

``carfuse.provenance``
    ``{"json": <provenance JSON>}`` (see :mod:`carfuse.artifacts`).
``carfuse.scenario``
    ``{"json": <scenario facts: name, kind, duration, sample time, samples>}``.
``carfuse.truth``
    ``{"json": <true sensor-error parameters and, for vehicle scenarios, the
    vehicle and motor parameters>}``: what the identification and noise stages are
    scored against. A recorded log simply has no such record.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

from carfuse.artifacts import dumps_canonical, provenance
from carfuse.metrics import write_metrics
from carfuse.model.vehicle import VehicleParams
from carfuse.sim.scenarios import simulate
from carfuse.stages.common import stage_logging

__all__ = ["scenario_seed", "run_simulate"]


def scenario_seed(master_seed: int, scenario: Mapping[str, Any]) -> int:
    """Seed of a scenario: the master seed plus the scenario's ``seed_offset``."""
    return int(master_seed) + int(scenario.get("seed_offset", 0))


def run_simulate(
    name: str,
    params: Mapping[str, Any],
    out_bag: str | os.PathLike,
    out_metrics: str | os.PathLike,
    inputs: tuple[str, ...] = (),
    log: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """Simulate scenario ``name`` and write its bag and metrics fragment.

    Parameters
    ----------
    name : str
        Scenario name (key of the config's ``scenarios``).
    params : mapping
        ``scenario``, ``vehicle``, ``motors``, ``sensors``, ``topic_map``, ``seed``
        (master seed), ``start_time_ns``; optionally ``vehicle_source`` (a string
        saying where the vehicle parameters came from).
    out_bag, out_metrics : path-like
        Output bag (``.mcap``) and metrics fragment (JSON).
    inputs : tuple of str
        Input files that determined ``params`` (e.g. an identified-parameter
        artifact); hashed into the provenance.
    log : path-like, optional
        Log file.

    Returns
    -------
    dict
        The metrics written.
    """
    from carfuse.logs import write_bag  # imported here: the logs package is heavy

    with stage_logging(log, "simulate") as logger:
        scenario = params["scenario"]
        seed = scenario_seed(params["seed"], scenario)
        vehicle = VehicleParams.from_dict(params["vehicle"])
        identified = [p for p in inputs if os.fspath(p).endswith("vehicle_id/params.json")]
        if identified:
            # The paper's trajectory simulation with the identified model (SPEC §9).
            from carfuse.stages.vehicle_id import load_identified_vehicle

            vehicle = load_identified_vehicle(identified[0], params["vehicle"])
            params = {**params, "vehicle_source": os.fspath(identified[0])}
        logger.info("scenario %s: kind %s, seed %d", name, scenario.get("kind"), seed)
        res = simulate(scenario, vehicle, params["motors"], params["sensors"], seed, name=name)
        prov = provenance("simulate", inputs, params, seed=seed)
        truth: dict[str, Any] = {"sensor_errors": res.error_truth}
        if res.info.get("kind") == "vehicle":
            truth["vehicle"] = vehicle.to_dict()
            truth["vehicle_source"] = params.get("vehicle_source", "config")
        truth["motors"] = params["motors"]
        metadata = {
            "carfuse.provenance": {"json": dumps_canonical(prov)},
            "carfuse.scenario": {"json": dumps_canonical({"name": name, **res.info})},
            "carfuse.truth": {"json": dumps_canonical(truth)},
        }
        write_bag(
            out_bag,
            res.signals,
            params["topic_map"],
            start_time_ns=int(params["start_time_ns"]),
            metadata=metadata,
        )
        logger.info(
            "wrote %s (%d signals, %d samples)", out_bag, len(res.signals), res.info["n_samples"]
        )
        metrics = {
            f"simulate.{name}.duration_s": res.info["duration_s"],
            f"simulate.{name}.sample_time_s": res.info["sample_time_s"],
            f"simulate.{name}.n_samples": res.info["n_samples"],
        }
        write_metrics(out_metrics, metrics, prov, stage="simulate")
        return metrics
