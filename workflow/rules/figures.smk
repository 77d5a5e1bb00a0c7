# Stage figures: the paper's figures 5-16 and the figures beyond the paper, drawn
# from the artifacts only (docs/contracts.md, "Stage artifacts"). The figures are
# declared once, in carfuse.stages.registry.FIGURES (id, paper number, source,
# report category); this loop makes one rule per figure job of
# carfuse.stages.registry.FIGURE_JOBS (signals / fusion / monte_carlo): each draws
# all its figures in one process, writing results/figures/<id>.png (in the report,
# with a caption from workflow/report/<id>.rst) and <id>.pdf for print. Which jobs
# the default target asks for is decided by get_final_outputs() (targets.smk).

# Figures 5-10 show the evaluation run: the simulated ``paper`` scenario by default
# (config logs.evaluation), or a recorded bag that is simply there (null: none).
FIGURE_INPUTS = REG.figure_source_paths(config)


for job, sources in REG.FIGURE_JOBS.items():
    # a job whose figures are all skipped, or without an evaluation bag, has no rule
    drawn = REG.figures_of_job(job, config)
    if not drawn or not all(FIGURE_INPUTS[s] for s in sources):
        continue

    rule:
        name:
            f"figures_{job}"
        input:
            **{s: FIGURE_INPUTS[s] for s in sources},
        output:
            **figure_job_outputs(job),
        log:
            f"results/logs/figures/{job}.log",
        conda:
            "../envs/carfuse.yaml"
        resources:
            mem_mb=1000,
            runtime=10,
        # the registry's drawing parameters (sigma, level, ...), printed by the captions;
        # the figures take them from the registry too
        params:
            **REG.job_params(job, config),
            topic_map=config["topic_map"] if "bag" in sources else None,
        script:
            "../scripts/figures_render.py"
