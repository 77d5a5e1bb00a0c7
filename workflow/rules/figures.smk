# Stage figures: the paper's figures 5-16 and the figures beyond the paper, drawn
# from the artifacts only (docs/contracts.md, "Stage artifacts"). One rule per
# figure; each writes results/figures/<id>.png (in the report, with a caption from
# workflow/report/<id>.rst) and <id>.pdf for print. The figure ids are the keys of
# carfuse.stages.figures.FIGURES.
#
# A figure joins the default target (FINAL_OUTPUTS) as soon as a rule included
# before this file can produce its input artifact, so the figures of a stage switch
# on when the stage's rule file is included (include it before this one).

# Figures 5-10 show the evaluation run: the simulated ``paper`` scenario by default
# (config logs.evaluation), or a recorded bag that is simply there (null: none).
EVALUATION_BAG = config["logs"].get("evaluation")
FIGURE_FORMATS = ["png", "pdf"]

SIGNAL_FIGURES = [
    "fig05_steer_current",
    "fig06_drive_current",
    "fig07_tachometer",
    "fig08_accel_x",
    "fig09_accel_y",
    "fig10_compass",
]
FUSION_FIGURES = [
    "fig11_position_x",
    "fig12_position_error_x",
    "fig13_position_y",
    "fig14_position_error_y",
    "fig15_heading",
    "fig16_heading_error",
]
# figure beyond the paper -> the artifact it draws from
EXTRA_FIGURES = {
    "estimator_errors": "results/fusion/estimates.parquet",
    "trajectory": "results/fusion/estimates.parquet",
    "observability": "results/fusion/observability.json",
    "mc_envelopes": "results/fusion/mc_envelopes.parquet",
    # the Monte-Carlo ANEES/ANIS when the campaign runs, else the single run's NEES/NIS
    "nees_nis": (
        "results/fusion/mc/level0/consistency.parquet"
        if int(config["fusion"]["mc"]["n_runs"]) > 0
        else "results/fusion/nees.parquet"
    ),
}


rule fig05_steer_current:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig05_steer_current.png",
            caption="../report/fig05_steer_current.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="motor currents",
        ),
        pdf="results/figures/fig05_steer_current.pdf",
    log:
        "results/logs/figures/fig05_steer_current.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig05_steer_current",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig06_drive_current:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig06_drive_current.png",
            caption="../report/fig06_drive_current.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="motor currents",
        ),
        pdf="results/figures/fig06_drive_current.pdf",
    log:
        "results/logs/figures/fig06_drive_current.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig06_drive_current",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig07_tachometer:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig07_tachometer.png",
            caption="../report/fig07_tachometer.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="sensor outputs",
        ),
        pdf="results/figures/fig07_tachometer.pdf",
    log:
        "results/logs/figures/fig07_tachometer.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig07_tachometer",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig08_accel_x:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig08_accel_x.png",
            caption="../report/fig08_accel_x.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="sensor outputs",
        ),
        pdf="results/figures/fig08_accel_x.pdf",
    log:
        "results/logs/figures/fig08_accel_x.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig08_accel_x",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig09_accel_y:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig09_accel_y.png",
            caption="../report/fig09_accel_y.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="sensor outputs",
        ),
        pdf="results/figures/fig09_accel_y.pdf",
    log:
        "results/logs/figures/fig09_accel_y.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig09_accel_y",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig10_compass:
    input:
        bag=lambda wc: config["logs"]["evaluation"],
    output:
        png=report(
            "results/figures/fig10_compass.png",
            caption="../report/fig10_compass.rst",
            category="1. Simulated signals (paper figs. 5-10)",
            subcategory="sensor outputs",
        ),
        pdf="results/figures/fig10_compass.pdf",
    log:
        "results/logs/figures/fig10_compass.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig10_compass",
        topic_map=config["topic_map"],
    script:
        "../scripts/figures_render.py"


rule fig11_position_x:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig11_position_x.png",
            caption="../report/fig11_position_x.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="position",
        ),
        pdf="results/figures/fig11_position_x.pdf",
    log:
        "results/logs/figures/fig11_position_x.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig11_position_x",
    script:
        "../scripts/figures_render.py"


rule fig12_position_error_x:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig12_position_error_x.png",
            caption="../report/fig12_position_error_x.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="position",
        ),
        pdf="results/figures/fig12_position_error_x.pdf",
    log:
        "results/logs/figures/fig12_position_error_x.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig12_position_error_x",
        sigma=2.0,
    script:
        "../scripts/figures_render.py"


rule fig13_position_y:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig13_position_y.png",
            caption="../report/fig13_position_y.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="position",
        ),
        pdf="results/figures/fig13_position_y.pdf",
    log:
        "results/logs/figures/fig13_position_y.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig13_position_y",
    script:
        "../scripts/figures_render.py"


rule fig14_position_error_y:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig14_position_error_y.png",
            caption="../report/fig14_position_error_y.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="position",
        ),
        pdf="results/figures/fig14_position_error_y.pdf",
    log:
        "results/logs/figures/fig14_position_error_y.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig14_position_error_y",
        sigma=2.0,
    script:
        "../scripts/figures_render.py"


rule fig15_heading:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig15_heading.png",
            caption="../report/fig15_heading.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="heading",
        ),
        pdf="results/figures/fig15_heading.pdf",
    log:
        "results/logs/figures/fig15_heading.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig15_heading",
    script:
        "../scripts/figures_render.py"


rule fig16_heading_error:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/fig16_heading_error.png",
            caption="../report/fig16_heading_error.rst",
            category="5. Fusion (paper figs. 11-16)",
            subcategory="heading",
        ),
        pdf="results/figures/fig16_heading_error.pdf",
    log:
        "results/logs/figures/fig16_heading_error.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="fig16_heading_error",
        sigma=2.0,
    script:
        "../scripts/figures_render.py"


rule estimator_errors:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/estimator_errors.png",
            caption="../report/estimator_errors.rst",
            category="6. Beyond the paper",
            subcategory="single run",
        ),
        pdf="results/figures/estimator_errors.pdf",
    log:
        "results/logs/figures/estimator_errors.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="estimator_errors",
    script:
        "../scripts/figures_render.py"


rule trajectory:
    input:
        estimates="results/fusion/estimates.parquet",
    output:
        png=report(
            "results/figures/trajectory.png",
            caption="../report/trajectory.rst",
            category="6. Beyond the paper",
            subcategory="single run",
        ),
        pdf="results/figures/trajectory.pdf",
    log:
        "results/logs/figures/trajectory.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="trajectory",
    script:
        "../scripts/figures_render.py"


rule observability:
    input:
        observability="results/fusion/observability.json",
    output:
        png=report(
            "results/figures/observability.png",
            caption="../report/observability.rst",
            category="6. Beyond the paper",
            subcategory="observability",
        ),
        pdf="results/figures/observability.pdf",
    log:
        "results/logs/figures/observability.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="observability",
    script:
        "../scripts/figures_render.py"


rule mc_envelopes:
    input:
        mc_envelopes="results/fusion/mc_envelopes.parquet",
    output:
        png=report(
            "results/figures/mc_envelopes.png",
            caption="../report/mc_envelopes.rst",
            category="6. Beyond the paper",
            subcategory="Monte-Carlo",
        ),
        pdf="results/figures/mc_envelopes.pdf",
    log:
        "results/logs/figures/mc_envelopes.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="mc_envelopes",
    script:
        "../scripts/figures_render.py"


rule nees_nis:
    input:
        nees=EXTRA_FIGURES["nees_nis"],
    output:
        png=report(
            "results/figures/nees_nis.png",
            caption="../report/nees_nis.rst",
            category="6. Beyond the paper",
            subcategory="consistency",
        ),
        pdf="results/figures/nees_nis.pdf",
    log:
        "results/logs/figures/nees_nis.log",
    conda:
        "../envs/carfuse.yaml"
    resources:
        mem_mb=1000,
        runtime=5,
    params:
        figure="nees_nis",
        level=0.95,
        nis_dof=3,
    script:
        "../scripts/figures_render.py"


# A figure joins the default target when a rule included before this file produces
# its input (a stage's rule file switches its figures on) or, for a recorded
# evaluation bag, when the file is there.
FIGURE_SOURCES_READY = {
    src: any(r.is_producer(src) for r in workflow.rules)
    for src in ["results/fusion/estimates.parquet", *EXTRA_FIGURES.values()]
}
FIGURE_SOURCES_READY["evaluation"] = bool(EVALUATION_BAG) and (
    any(r.is_producer(EVALUATION_BAG) for r in workflow.rules)
    or os.path.exists(EVALUATION_BAG)
)
# config figures.skip: figures a log cannot feed (e.g. no motor currents recorded).
FIGURES_SKIP = set(config.get("figures", {}).get("skip", []))
FINAL_OUTPUTS.extend(
    expand(
        "results/figures/{name}.{ext}",
        name=[
            n
            for n in (
                (SIGNAL_FIGURES if FIGURE_SOURCES_READY["evaluation"] else [])
                + (
                    FUSION_FIGURES
                    if FIGURE_SOURCES_READY["results/fusion/estimates.parquet"]
                    else []
                )
                + [n for n, src in EXTRA_FIGURES.items() if FIGURE_SOURCES_READY[src]]
            )
            if n not in FIGURES_SKIP
        ],
        ext=FIGURE_FORMATS,
    )
)
