"""Thin adapter: rules table_* → carfuse.stages.tables.run_table."""

from carfuse.stages.tables import run_table

# Output names are <group>_<format> (e.g. reproduction_csv): group them by table group.
outputs = {}
for name, path in snakemake.output.items():
    outputs.setdefault(name.rsplit("_", 1)[0], []).append(path)
run_table(
    snakemake.params.table,
    {
        name: list(files) if not isinstance(files, str) else files
        for name, files in snakemake.input.items()
    },
    outputs,
    log=snakemake.log[0],
)
