# carfuse: reproduction of "Positioning a Four-Wheeled Autonomous Vehicle using
# Sensor Fusion" (Aminian & Khayatian, 2009) as a Snakemake workflow.
#
# This file only loads and validates the config, includes the stage rules and
# defines the default target. The stages live in workflow/rules/<stage>.smk; what
# the workflow builds (stages, figures, tables) is declared once, in
# carfuse.stages.registry (a light module: no numerics are imported at start-up),
# and turned into targets by workflow/rules/targets.smk.


configfile: "config/config.yaml"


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
