# What the workflow builds, from carfuse.stages.registry (stages, figures, tables,
# declared once there): the default target, the stage metrics to merge, and the
# outputs of the generated figure and table rules. The functions that look at the
# rules (can_produce) run only when the DAG is built, after every rule file is
# read, so the include order decides nothing.

import os

from carfuse.stages import registry as REG


def can_produce(path):
    """Whether a rule of this workflow makes ``path``. A metrics merge with nothing
    to merge (a stage with no scenarios, imports or motors) makes nothing."""
    return any(r.is_producer(path) and not _merges_nothing(r) for r in workflow.rules)


def _merges_nothing(r):
    return str(r.script or "").endswith("merge_metrics.py") and not r.input


def get_final_outputs():
    """The default target (carfuse.stages.registry.final_outputs): the merged
    metrics, every figure and table whose inputs this workflow can make, and the
    figures' artifacts; every stage artifact is built on the way."""
    return REG.final_outputs(config, can_produce, os.path.exists)


def get_stage_metrics(wildcards):
    """results/<stage>/metrics.json of every stage this workflow runs."""
    return REG.stage_metrics_files(can_produce)


def figure_job_outputs(job):
    """Output name <id>_<format> -> file (the PNG through report(), with its caption
    workflow/report/<id>.rst and the registry's category)."""
    out = {}
    for fid in REG.figures_of_job(job, config):
        info = REG.FIGURES[fid]
        png, pdf = REG.figure_outputs(fid)
        out[f"{fid}_png"] = report(
            png,
            caption=f"../report/{fid}.rst",
            category=info.category,
            subcategory=info.subcategory,
        )
        out[f"{fid}_pdf"] = pdf
    return out


def table_job_outputs(table):
    """Output name <group>_<format> -> file (the report's formats through report(),
    with the group's caption)."""
    info = REG.TABLES[table]
    out = {}
    for group, (_title, caption) in info.groups.items():
        for ext in REG.TABLE_FORMATS:
            path = f"results/tables/{group}.{ext}"
            if ext in REG.TABLE_REPORT_FORMATS:
                path = report(
                    path,
                    caption=f"../report/{caption}.rst",
                    category=REG.TABLE_CATEGORY,
                    subcategory=info.subcategory,
                )
            out[f"{group}_{ext}"] = path
    return out


def table_stage_inputs(table):
    """Input name (stage) -> function: the stage's JSON artifacts that a rule of
    this workflow produces."""
    arts = REG.table_stage_artifacts(config)

    def inputs(stage):
        return lambda wc: [p for p in arts[stage] if can_produce(p)]

    return {s: inputs(s) for s in REG.TABLES[table].stage_inputs}
