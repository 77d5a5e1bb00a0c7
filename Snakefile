# carfuse: reproduction of "Positioning a Four-Wheeled Autonomous Vehicle using
# Sensor Fusion" (Aminian & Khayatian, 2009) as a Snakemake workflow.
#
# This file only loads and validates the config, includes the stage rules and
# defines the default target. The stages live in workflow/rules/<stage>.smk.

import os


# Beside this file, not in the working directory: `snakemake -d DIR` runs elsewhere.
configfile: os.path.join(workflow.basedir, "config", "config.yaml")


report: "workflow/report/workflow.rst"


include: "workflow/rules/common.smk"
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
        FINAL_OUTPUTS,
