# Shared set-up of every rule file: config validation (before any job runs) and
# the scenarios the simulate rules make.

import os

from carfuse.config import validate_config
from carfuse.stages import params as P

# Refuse a bad config before anything runs; the error names the key.
validate_config(
    config,
    os.path.join(workflow.basedir, "workflow", "schemas", "config.schema.yaml"),
    source="config",
)

SCENARIOS = list(config["simulate"]["scenarios"])
_unknown = sorted(set(SCENARIOS) - set(config["scenarios"]))
if _unknown:
    raise ValueError(
        f"config: key 'simulate.scenarios': {_unknown} are not defined under 'scenarios' "
        f"(defined: {sorted(config['scenarios'])})"
    )
