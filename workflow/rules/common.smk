# Shared set-up of every rule file: config validation (before any job runs) and
# the scenarios the simulate rules make.

import os

from snakemake.exceptions import WorkflowError

from carfuse.config import validate_config
from carfuse.errors import CarfuseError
from carfuse.stages import params as P

# Refuse a bad config before anything runs; the error names the key. A WorkflowError
# is printed by Snakemake as its message alone (no Python traceback).
_CONFIG_SOURCE = " + ".join(
    ["config/config.yaml"] + [str(f) for f in workflow.overwrite_configfiles]
)
try:
    validate_config(
        config,
        os.path.join(workflow.basedir, "workflow", "schemas", "config.schema.yaml"),
        source=_CONFIG_SOURCE,
    )
except CarfuseError as exc:
    raise WorkflowError(str(exc)) from None

SCENARIOS = list(config["simulate"]["scenarios"])
_unknown = sorted(set(SCENARIOS) - set(config["scenarios"]))
if _unknown:
    raise WorkflowError(
        f"{_CONFIG_SOURCE}: key 'simulate.scenarios': {_unknown} are not defined under "
        f"'scenarios' (defined: {sorted(config['scenarios'])})"
    )

# Scheduling: the logs that noise characterisation and identification read are made
# first, and those stages run first, because every later stage waits for them
# (measured on `make reproduce`, 2 cores: simulate(stationary) -> noise -> vehicle_id
# is the longest chain; without priorities the stationary bag was simulated 13 s late,
# behind the evaluation scenarios). The stationary log and the noise stage come first
# of all: both the identification and the fusion wait for the noise models. A
# priority orders ready jobs only; it changes no result.
PRIORITY_UPSTREAM = 10
PRIORITY_NOISE = 20
_ident_logs = config["logs"].get("ident") or []
UPSTREAM_LOGS = {
    config["logs"].get("ident_holdout"),
    *(config["logs"].get("motor_bench") or {}).values(),
    *([_ident_logs] if isinstance(_ident_logs, str) else _ident_logs),
}
SCENARIO_PRIORITY = {
    s: (
        PRIORITY_NOISE
        if f"results/simulate/{s}.mcap" == config["logs"].get("stationary")
        else PRIORITY_UPSTREAM if f"results/simulate/{s}.mcap" in UPSTREAM_LOGS else 0
    )
    for s in SCENARIOS
}
