# Stage tables: the reproduction table (every number of SPEC section 9 beside ours),
# the identified parameters and the estimator comparison, from the artifacts only.
# The tables are declared once, in carfuse.stages.registry.TABLES; this loop makes
# one rule per table job (outputs: table_job_outputs in targets.smk). Each output
# group is written as CSV (full precision), Markdown, LaTeX and HTML under
# results/tables/; the CSV and the HTML go into the report. Which tables the
# default target asks for is decided by get_final_outputs().

for table in REG.TABLES:

    rule:
        name:
            f"table_{table}"
        input:
            **table_stage_inputs(table),
            metrics="results/metrics.json",
        output:
            **table_job_outputs(table),
        log:
            f"results/logs/tables/{table}.log",
        conda:
            "../envs/carfuse.yaml"
        params:
            table=table,
        script:
            "../scripts/tables.py"
