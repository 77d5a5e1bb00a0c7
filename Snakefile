# carfuse: reproduction of "Positioning a Four-Wheeled Autonomous Vehicle using
# Sensor Fusion" (Aminian & Khayatian, 2009) as a Snakemake workflow.
#
# This file only loads and validates the config, includes the stage rules and
# defines the default target. The stages live in workflow/rules/<stage>.smk; what
# the workflow builds (stages, figures, tables) is declared once, in
# carfuse.stages.registry (a light module: no numerics are imported at start-up),
# and turned into targets by workflow/rules/targets.smk.

import os

from snakemake.exceptions import WorkflowError

from carfuse.config import workflow_config
from carfuse.errors import CarfuseError

# config/config.yaml beside this Snakefile (not in the working directory), so
# `snakemake -d DIR` works from anywhere; then every --configfile and --config on
# top, merged as Snakemake merges them, all read by carfuse's YAML loader (syntax
# errors name file, line and column; 1.0e12 is a number). See workflow_config.
try:
    _config = workflow_config(
        os.path.join(workflow.basedir, "config", "config.yaml"),
        [str(f) for f in workflow.overwrite_configfiles],
        workflow.config_settings.config,
    )
except CarfuseError as exc:
    raise WorkflowError(str(exc)) from None
config.clear()
config.update(_config)


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
include: "workflow/rules/targets.smk"
include: "workflow/rules/simulate.smk"
include: "workflow/rules/import.smk"
include: "workflow/rules/motor_id.smk"
include: "workflow/rules/noise.smk"
include: "workflow/rules/vehicle_id.smk"
include: "workflow/rules/fusion.smk"
include: "workflow/rules/figures.smk"
include: "workflow/rules/tables.smk"
include: "workflow/rules/metrics.smk"


rule all:
    default_target: True
    input:
        lambda wc: get_final_outputs(),
