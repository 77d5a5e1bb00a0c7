# Shared set-up of every rule file: config validation (before any job runs) and
# the helpers that the stage rules use.

import os

from carfuse.config import validate_config

# Refuse a bad config before anything runs; the error names the key.
validate_config(
    config,
    os.path.join(workflow.basedir, "workflow", "schemas", "config.schema.yaml"),
    source="config",
)


SCENARIOS = sorted(config["scenarios"])

# Each stage's rule file appends its stage metrics file here; the rule `metrics`
# merges them into results/metrics.json.
STAGE_METRICS = []

# Each stage's rule file appends its final outputs (figures, tables, ...) here.
FINAL_OUTPUTS = ["results/metrics.json"]


def final_outputs():
    return FINAL_OUTPUTS


def scenario_params(name):
    """Everything that determines a simulated scenario (changes trigger a rerun)."""
    return {
        "scenario": config["scenarios"][name],
        "vehicle": config["vehicle"],
        "motors": config["motors"],
        "sensors": config["sensors"],
        "topic_map": config["topic_map"],
        "seed": config["seed"],
        "start_time_ns": config["start_time_ns"],
    }
