# Stage tables: the reproduction table (every number of SPEC section 9 beside ours),
# the identified parameters and the estimator comparison, from the artifacts only.
# Each table is written as CSV (full precision), Markdown, LaTeX and HTML under
# results/tables/; the CSV and the HTML go into the report. Output names are
# <group>_<format>; carfuse.stages.tables.TABLES lists the groups of each table.
#
# Like the figures, a table whose inputs come from a stage joins the default target
# when that stage's rule file is included before this one.

TABLE_FORMATS = ["csv", "md", "tex", "html"]
TABLE_CATEGORY = "7. Tables"


# Stage artifacts the parameter table reads (docs/contracts.md, "Stage artifacts").
# Only those a rule included before this file produces are inputs.
ID_ARTIFACTS = {
    stage: [p for p in paths if any(r.is_producer(p) for r in workflow.rules)]
    for stage, paths in {
        "motor_id": expand(
            "results/motor_id/{motor}.json",
            motor=config.get("motor_id", {}).get("motors", sorted(config["motors"])),
        ),
        "vehicle_id": ["results/vehicle_id/params.json"],
        "noise": expand(
            "results/noise/{sensor}.json",
            sensor=["accel_x", "accel_y", "tachometer", "compass"],
        ),
    }.items()
}
FUSION_IN_WORKFLOW = any(
    r.is_producer("results/fusion/estimates.parquet") for r in workflow.rules
)


rule table_reproduction:
    input:
        metrics="results/metrics.json",
    output:
        reproduction_csv=report(
            "results/tables/reproduction.csv",
            caption="../report/table_reproduction.rst",
            category=TABLE_CATEGORY,
            subcategory="reproduction",
        ),
        reproduction_md="results/tables/reproduction.md",
        reproduction_tex="results/tables/reproduction.tex",
        reproduction_html=report(
            "results/tables/reproduction.html",
            caption="../report/table_reproduction.rst",
            category=TABLE_CATEGORY,
            subcategory="reproduction",
        ),
    log:
        "results/logs/tables/reproduction.log",
    conda:
        "../envs/carfuse.yaml"
    params:
        table="reproduction",
    script:
        "../scripts/tables.py"


rule table_parameters:
    input:
        metrics="results/metrics.json",
        motor_id=ID_ARTIFACTS["motor_id"],
        vehicle_id=ID_ARTIFACTS["vehicle_id"],
        noise=ID_ARTIFACTS["noise"],
    output:
        parameters_csv=report(
            "results/tables/parameters.csv",
            caption="../report/table_parameters.rst",
            category=TABLE_CATEGORY,
            subcategory="identified parameters",
        ),
        parameters_md="results/tables/parameters.md",
        parameters_tex="results/tables/parameters.tex",
        parameters_html=report(
            "results/tables/parameters.html",
            caption="../report/table_parameters.rst",
            category=TABLE_CATEGORY,
            subcategory="identified parameters",
        ),
        identification_quality_csv=report(
            "results/tables/identification_quality.csv",
            caption="../report/table_identification_quality.rst",
            category=TABLE_CATEGORY,
            subcategory="identified parameters",
        ),
        identification_quality_md="results/tables/identification_quality.md",
        identification_quality_tex="results/tables/identification_quality.tex",
        identification_quality_html=report(
            "results/tables/identification_quality.html",
            caption="../report/table_identification_quality.rst",
            category=TABLE_CATEGORY,
            subcategory="identified parameters",
        ),
    log:
        "results/logs/tables/parameters.log",
    conda:
        "../envs/carfuse.yaml"
    params:
        table="parameters",
    script:
        "../scripts/tables.py"


rule table_estimators:
    input:
        metrics="results/metrics.json",
    output:
        estimators_single_run_csv=report(
            "results/tables/estimators_single_run.csv",
            caption="../report/table_estimators.rst",
            category=TABLE_CATEGORY,
            subcategory="estimators",
        ),
        estimators_single_run_md="results/tables/estimators_single_run.md",
        estimators_single_run_tex="results/tables/estimators_single_run.tex",
        estimators_single_run_html=report(
            "results/tables/estimators_single_run.html",
            caption="../report/table_estimators.rst",
            category=TABLE_CATEGORY,
            subcategory="estimators",
        ),
        estimators_monte_carlo_csv=report(
            "results/tables/estimators_monte_carlo.csv",
            caption="../report/table_estimators.rst",
            category=TABLE_CATEGORY,
            subcategory="estimators",
        ),
        estimators_monte_carlo_md="results/tables/estimators_monte_carlo.md",
        estimators_monte_carlo_tex="results/tables/estimators_monte_carlo.tex",
        estimators_monte_carlo_html=report(
            "results/tables/estimators_monte_carlo.html",
            caption="../report/table_estimators.rst",
            category=TABLE_CATEGORY,
            subcategory="estimators",
        ),
    log:
        "results/logs/tables/estimators.log",
    conda:
        "../envs/carfuse.yaml"
    params:
        table="estimators",
    script:
        "../scripts/tables.py"


FINAL_OUTPUTS.extend(
    expand(
        "results/tables/{group}.{ext}",
        group=(
            # the paper's numbers are those of the `paper` run (PRIMARY_RUN: fusion.smk)
            (["reproduction"] if PRIMARY_RUN == "paper" else [])
            + (
                ["parameters", "identification_quality"]
                if any(ID_ARTIFACTS.values())
                else []
            )
            + (
                ["estimators_single_run", "estimators_monte_carlo"]
                if FUSION_IN_WORKFLOW
                else []
            )
        ),
        ext=TABLE_FORMATS,
    )
)
