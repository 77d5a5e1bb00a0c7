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
