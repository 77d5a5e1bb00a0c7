"""Config validation, versioned artifacts and the metrics contract."""

from __future__ import annotations

import json
import os

import pytest

from carfuse.artifacts import (
    ArtifactError,
    atomic_write,
    provenance,
    read_json_artifact,
    sha256_file,
    write_json_artifact,
)
from carfuse.config import ConfigError, validate_config
from carfuse.metrics import MetricsError, merge_metrics, read_metrics, write_metrics


def test_default_config_is_valid(default_config, schema_path):
    validate_config(default_config, schema_path)


@pytest.mark.parametrize(
    ("mutate", "key"),
    [
        (lambda c: c["vehicle"].__setitem__("r", -0.05), "vehicle.r"),
        (lambda c: c["vehicle"].__setitem__("mass", 5.0), "vehicle"),
        (lambda c: c["sensors"]["tachometer"].__setitem__("a", 1.2), "sensors.tachometer.a"),
        (
            lambda c: c["scenarios"]["paper"].__setitem__("sample_time_s", "fast"),
            "scenarios.paper.sample_time_s",
        ),
        (
            lambda c: c["topic_map"]["accel_x"].__setitem__("topic", "imu"),
            "topic_map.accel_x.topic",
        ),
    ],
)
def test_bad_config_value_names_the_key(default_config, schema_path, mutate, key):
    mutate(default_config)
    with pytest.raises(ConfigError, match=f"key '{key}'"):
        validate_config(default_config, schema_path, source="config/config.yaml")


def test_atomic_write_keeps_the_old_file_on_error(tmp_path):
    target = tmp_path / "a.json"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target, "w") as fh:
        fh.write("half")
        raise RuntimeError("boom")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["a.json"]  # no temp file left behind


def test_artifact_round_trip_and_provenance(tmp_path):
    inp = tmp_path / "in.bin"
    inp.write_bytes(b"abc")
    prov = provenance("unit", [inp], {"x": 1}, seed=3)
    assert prov["inputs"][str(inp)] == sha256_file(inp)
    assert prov["seed"] == 3 and prov["artifact_schema"] == 1
    assert "numpy" in prov["packages"]
    p = write_json_artifact(tmp_path / "o.json", "thing", {"v": [1.0, float("nan")]}, prov)
    doc = read_json_artifact(p, kind="thing", schema_version=1)
    assert doc["data"]["v"] == [1.0, "nan"]
    b1 = p.read_bytes()
    write_json_artifact(tmp_path / "o.json", "thing", {"v": [1.0, float("nan")]}, prov)
    assert p.read_bytes() == b1  # deterministic bytes (no timestamps)
    with pytest.raises(ArtifactError, match="field 'kind'"):
        read_json_artifact(p, kind="other")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ArtifactError, match="bad.json: not valid JSON"):
        read_json_artifact(tmp_path / "bad.json")


def test_metrics_contract(tmp_path):
    prov = provenance("simulate")
    write_metrics(
        tmp_path / "a.json", {"simulate.paper.duration_s": 19.968}, prov, stage="simulate"
    )
    write_metrics(tmp_path / "b.json", {"noise.compass.model": "gauss_markov"}, prov, stage="noise")
    merged = merge_metrics([tmp_path / "a.json", tmp_path / "b.json"])
    assert merged == {"noise.compass.model": "gauss_markov", "simulate.paper.duration_s": 19.968}
    assert read_metrics(tmp_path / "a.json") == {"simulate.paper.duration_s": 19.968}
    with pytest.raises(MetricsError, match="must start with 'noise.'"):
        write_metrics(tmp_path / "c.json", {"simulate.x": 1}, prov, stage="noise")
    with pytest.raises(MetricsError, match="not of the form"):
        write_metrics(tmp_path / "c.json", {"Simulate": 1}, prov, stage="simulate")
    with pytest.raises(MetricsError, match="written by both"):
        merge_metrics([tmp_path / "a.json", tmp_path / "a.json"])
    with pytest.raises(MetricsError, match="not finite"):
        write_metrics(tmp_path / "c.json", {"simulate.x": float("inf")}, prov, stage="simulate")
    assert not (tmp_path / "c.json").exists()
    assert json.loads((tmp_path / "a.json").read_text())["kind"] == "metrics"
